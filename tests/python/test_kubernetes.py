"""deploy/kubernetes: the replicas' manifests, checked offline (no cluster in CI).

Every manifest parses; the Deployment, headless Service and PodDisruptionBudget select the same
pods; probes are gRPC health checks on the served port (and the service name spheremapd serves);
every mount names a volume, every volume a ConfigMap or Secret of the set, every secret key used
exists in the example Secrets; the ConfigMap's spheremapd.toml uses only options of `spheremapd
--help`, its files lie under the mounts, and spheremapd accepts it (with the test's own TLS and
token files, and the store pointed at a closed port: it must get as far as connecting).
"""
import os
import re
import subprocess
import sys
import tomllib
import unittest

import yaml

sys.path.insert(0, os.path.dirname(__file__))
import spheremap_testing as st  # noqa: E402

K8S = os.path.join(st.SOURCE_DIR, "deploy", "kubernetes")


def load(name):
    with open(os.path.join(K8S, name)) as f:
        return [d for d in yaml.safe_load_all(f) if d]


class KubernetesManifestsTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.docs = {}
        kustomization = load("kustomization.yaml")[0]
        for name in kustomization["resources"] + ["secrets.example.yaml"]:
            for d in load(name):
                for key in ("apiVersion", "kind", "metadata"):
                    assert key in d, f"{name}: no {key}"
                cls.docs[(d["kind"], d["metadata"]["name"])] = d
        cls.deployment = cls.docs[("Deployment", "spheremapd")]
        cls.pod = cls.deployment["spec"]["template"]["spec"]
        cls.container = cls.pod["containers"][0]

    def test_deployment_service_and_budget_select_the_same_pods(self):
        labels = self.deployment["spec"]["template"]["metadata"]["labels"]
        selector = self.deployment["spec"]["selector"]["matchLabels"]
        self.assertTrue(set(selector.items()) <= set(labels.items()))
        service = self.docs[("Service", "spheremapd")]
        self.assertEqual(service["spec"]["clusterIP"], "None", "client-side balancing needs a headless Service")
        self.assertTrue(set(service["spec"]["selector"].items()) <= set(labels.items()))
        port_names = {p["name"]: p["containerPort"] for p in self.container["ports"]}
        self.assertIn(service["spec"]["ports"][0]["targetPort"], port_names)
        pdb = self.docs[("PodDisruptionBudget", "spheremapd")]
        self.assertEqual(pdb["apiVersion"], "policy/v1")
        self.assertTrue(set(pdb["spec"]["selector"]["matchLabels"].items()) <= set(labels.items()))
        replicas = self.deployment["spec"]["replicas"]
        self.assertGreaterEqual(replicas, 3)
        self.assertLess(pdb["spec"]["minAvailable"], replicas)
        self.assertEqual(self.deployment["spec"]["strategy"]["rollingUpdate"]["maxUnavailable"], 0)

    def test_probes_are_grpc_health_checks_on_the_served_port(self):
        port = self.container["ports"][0]["containerPort"]
        ready, live = self.container["readinessProbe"], self.container["livenessProbe"]
        self.assertEqual(ready["grpc"]["port"], port)
        self.assertEqual(ready["grpc"]["service"], "spheremap.v1.MapService")
        self.assertEqual(live["grpc"]["port"], port)
        # The grace period covers the server's drain.
        toml = tomllib.loads(self.docs[("ConfigMap", "spheremapd-config")]["data"]["spheremapd.toml"])
        self.assertGreater(self.pod["terminationGracePeriodSeconds"], toml["drain-seconds"])

    def test_mounts_volumes_and_secrets_agree(self):
        volumes = {v["name"]: v for v in self.pod["volumes"]}
        for m in self.container["volumeMounts"]:
            self.assertIn(m["name"], volumes)
        for v in volumes.values():
            if "configMap" in v:
                self.assertIn(("ConfigMap", v["configMap"]["name"]), self.docs)
            if "secret" in v:
                secret = self.docs[("Secret", v["secret"]["secretName"])]
                for item in v["secret"].get("items", []):
                    self.assertIn(item["key"], secret["stringData"])
        for env in self.container["env"]:
            ref = env["valueFrom"]["secretKeyRef"]
            self.assertIn(ref["key"], self.docs[("Secret", ref["name"])]["stringData"])
        self.assertNotIn("REPLACE-ME", yaml.safe_dump(self.deployment), "the Deployment holds no secret value")

    def test_the_config_is_spheremapds_and_its_files_are_mounted(self):
        text = self.docs[("ConfigMap", "spheremapd-config")]["data"]["spheremapd.toml"]
        config = tomllib.loads(text)
        self.assertTrue(config["store"].startswith("postgresql://"))
        self.assertNotIn("maps", config)
        self.assertNotRegex(config["store"], r"://[^/@]*:[^/@]*@", "no password in the config")
        help_text = subprocess.run([st.binary("spheremapd"), "--help"], capture_output=True, text=True).stdout
        for key in config:
            self.assertIn("--" + key, help_text, f"{key} is not an option of spheremapd")
        mounts = [m["mountPath"] for m in self.container["volumeMounts"]]
        files = [config["tokens"], config["tls-cert"], config["tls-key"]]
        files += re.findall(r"sslrootcert=([^&]+)", config["store"])
        for path in files:
            self.assertTrue(any(path.startswith(m.rstrip("/") + "/") for m in mounts), f"{path} is not mounted")
        # spheremapd accepts the file: it gets as far as connecting to the (closed) database.
        tmp = st.tempdir("spheremap-k8s-")
        certs = st.make_certificates(os.path.join(tmp, "tls"))
        tokens = os.path.join(tmp, "tokens")
        open(tokens, "w").close()
        config_path = os.path.join(tmp, "spheremapd.toml")
        with open(config_path, "w") as f:
            f.write(text)
        r = subprocess.run([st.binary("spheremapd"), "--config", config_path, "--listen", "127.0.0.1:0",
                            "--store", "postgresql://spheremap@127.0.0.1:1/maps?connect_timeout=2",
                            "--tokens", tokens, "--tls-cert", certs["server_cert"], "--tls-key", certs["server_key"]],
                           capture_output=True, text=True, timeout=60)
        self.assertEqual(r.returncode, 1, r.stderr)
        self.assertIn("cannot connect to PostgreSQL", r.stderr)


if __name__ == "__main__":
    unittest.main()
