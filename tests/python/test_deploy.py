"""deploy/: spheremapd started the way the systemd unit starts it, with the example config.

The unit's ExecStart (binary replaced by the build's, config path by the repository's example)
plus a maps directory, an ephemeral port and the test's own token file and TLS certificate
(command-line flags win over the config) must come up healthy over TLS, survive the unit's
ExecReload (SIGHUP), and stop on the unit's KillSignal within its TimeoutStopSec with exit code 0.
"""
import configparser
import json
import os
import shlex
import shutil
import signal
import ssl
import subprocess
import sys
import time
import unittest
import urllib.error
import urllib.request

import grpc

sys.path.insert(0, os.path.dirname(__file__))
import spheremap_testing as st  # noqa: E402


def read_unit(path):
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.optionxform = str
    with open(path) as f:
        parser.read_string(f.read())
    return parser


def make_served_map(tmp):
    """A small map `m` (a synthetic block, 128-wide spheres, from ground truth) in tmp/maps."""
    maps = os.path.join(tmp, "maps")
    os.makedirs(maps)
    code, _, err = st.run_cli("synth", "--out", os.path.join(tmp, "w"), "--blocks-x", 1, "--blocks-y", 1,
                              "--sphere-width", 128, "--spacing", 30, "--overlap", 0, "--query-runs", 0, "-q")
    if code != 0:
        raise RuntimeError("synth: " + err)
    code, _, err = st.run_cli("build-gt", "--input", os.path.join(tmp, "w"), "--out", os.path.join(maps, "m.db"), "-q")
    if code != 0:
        raise RuntimeError("build-gt: " + err)
    return maps


class DeployTest(unittest.TestCase):
    def test_unit_and_config_start_a_healthy_server_that_stops_cleanly(self):
        deploy = os.path.join(st.SOURCE_DIR, "deploy")
        unit = read_unit(os.path.join(deploy, "spheremapd.service"))
        service = unit["Service"]
        argv = shlex.split(service["ExecStart"])
        self.assertTrue(argv[0].endswith("/spheremapd"))
        self.assertIn("--config", argv)
        config_index = argv.index("--config") + 1
        self.assertEqual(os.path.basename(argv[config_index]), "spheremapd.toml")
        argv[config_index] = os.path.join(deploy, "spheremapd.toml")
        tmp = st.tempdir("spheremap_deploy_")
        try:
            maps = make_served_map(tmp)
            # The config serves TLS with a token file at /etc paths: the test's own files replace them.
            certs = st.make_certificates(os.path.join(tmp, "tls"))
            tokens = os.path.join(tmp, "tokens")
            code, out, err = st.run_cli("token", "create", "--scope", "read", "--maps", "m", "--json")
            self.assertEqual(code, 0, err)
            with open(tokens, "w") as f:
                f.write(json.loads(out)["entry"] + "\n")
            server = st.Server(argv[1:] + ["--maps", maps, "--listen", "127.0.0.1:0", "--tokens", tokens,
                                           "--tls-cert", certs["server_cert"], "--tls-key", certs["server_key"]])
            with open(certs["ca"], "rb") as f:
                creds = grpc.ssl_channel_credentials(root_certificates=f.read())
            with grpc.secure_channel(server.address, creds) as channel:
                self.assertEqual(st.health_check(channel), 1)
            # SIGHUP (the unit's ExecReload) reloads; the server keeps serving.
            self.assertIn("-HUP", service["ExecReload"])
            server.proc.send_signal(signal.SIGHUP)
            deadline = time.time() + 10
            while time.time() < deadline and not any('"msg":"reloaded"' in l for l in server.stderr_lines):
                time.sleep(0.05)
            with grpc.secure_channel(server.address, creds) as channel:
                self.assertEqual(st.health_check(channel), 1)
            kill = getattr(signal, service.get("KillSignal", "SIGTERM"))
            timeout = float(service.get("TimeoutStopSec", "90"))
            self.assertEqual(server.stop(kill, timeout=timeout), 0)
            log = "".join(server.stderr_lines)
            # The config asks for JSON logs: every line is one JSON object.
            self.assertIn('"msg":"map loaded"', log)
            self.assertIn('"msg":"stopped"', log)
            self.assertIn('"msg":"reloaded"', log)
            for line in log.splitlines():
                self.assertTrue(line.startswith("{") and line.endswith("}"), line)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def test_web_unit_serves_https_over_a_tls_spheremapd_with_the_pages_token(self):
        """deploy/spheremap-web.service's ExecStart, its paths replaced by the test's: HTTPS with the
        page's token passed on to a TLS spheremapd (with the unit's CA flags), 401 without one, and
        the unit's KillSignal stops it with exit code 0."""
        unit = read_unit(os.path.join(st.SOURCE_DIR, "deploy", "spheremap-web.service"))
        service = unit["Service"]
        argv = shlex.split(service["ExecStart"].replace("\\\n", " "))
        self.assertTrue(argv[0].endswith("/spheremap-web"))
        for flag in ("--server", "--ca", "--listen", "--tls-cert", "--tls-key", "--web-root"):
            self.assertIn(flag, argv)
        tmp = st.tempdir("spheremap_deploy_web_")
        try:
            maps = make_served_map(tmp)
            certs = st.make_certificates(os.path.join(tmp, "tls"))
            code, out, err = st.run_cli("token", "create", "--scope", "read", "--maps", "m", "--json")
            self.assertEqual(code, 0, err)
            token = json.loads(out)
            with open(os.path.join(tmp, "tokens"), "w") as f:
                f.write(token["entry"] + "\n")
            server = st.Server(["--maps", maps, "--listen", "127.0.0.1:0", "--tokens", os.path.join(tmp, "tokens"),
                                "--tls-cert", certs["server_cert"], "--tls-key", certs["server_key"]])
            replace = {"--server": server.address, "--ca": certs["ca"], "--tls-server-name": "localhost",
                       "--listen": "127.0.0.1:0", "--web-root": os.path.join(st.BIN_DIR, "share", "spheremap", "web"),
                       "--tls-cert": certs["server_cert"], "--tls-key": certs["server_key"]}
            args = [st.binary("spheremap-web")]
            i = 1
            while i < len(argv):
                args.append(argv[i])
                if argv[i] in replace:
                    args.append(replace[argv[i]])
                    i += 1
                i += 1
            web = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            try:
                line = web.stdout.readline()
                self.assertTrue(line.startswith("listening on "), line + web.stderr.read() if not line else line)
                port = int(line.split()[2])
                context = ssl.create_default_context(cafile=certs["ca"])

                def get(path, bearer):
                    req = urllib.request.Request(f"https://localhost:{port}{path}")
                    if bearer:
                        req.add_header("Authorization", "Bearer " + bearer)
                    try:
                        with urllib.request.urlopen(req, context=context, timeout=20) as r:
                            return r.status, r.read()
                    except urllib.error.HTTPError as e:
                        return e.code, e.read()

                status, body = get("/api/maps", token["token"])
                self.assertEqual(status, 200, body)
                self.assertEqual([m["name"] for m in json.loads(body)["maps"]], ["m"])
                status, body = get("/api/maps/m", "")
                self.assertEqual(status, 401, body)
                self.assertEqual(json.loads(body)["code"], "UNAUTHENTICATED")
                status, body = get("/", "")
                self.assertEqual(status, 200)
                self.assertIn(b"spheremap inspector", body)
                web.send_signal(getattr(signal, service.get("KillSignal", "SIGTERM")))
                self.assertEqual(web.wait(timeout=float(service.get("TimeoutStopSec", "90"))), 0)
            finally:
                if web.poll() is None:
                    web.kill()
                    web.wait()
                server.stop()
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def test_unit_is_hardened_and_restarts(self):
        unit = read_unit(os.path.join(st.SOURCE_DIR, "deploy", "spheremapd.service"))
        s = unit["Service"]
        self.assertEqual(s["User"], "spheremap")
        self.assertEqual(s["Restart"], "on-failure")
        self.assertEqual(s["NoNewPrivileges"], "yes")
        self.assertIn("/var/lib/spheremap", s["ReadWritePaths"])
        self.assertEqual(unit["Install"]["WantedBy"], "multi-user.target")

    def test_config_and_container_serve_tls_with_a_token_file(self):
        deploy = os.path.join(st.SOURCE_DIR, "deploy")
        with open(os.path.join(deploy, "spheremapd.toml")) as f:
            config = f.read()
        for key in ("tokens = ", "tls-cert = ", "tls-key = "):
            self.assertIn("\n" + key, config)
        self.assertNotIn("\ninsecure", config)
        with open(os.path.join(deploy, "Dockerfile")) as f:
            docker = f.read()
        self.assertNotIn("--insecure", docker)
        self.assertIn("/etc/spheremap/tls", docker)


if __name__ == "__main__":
    unittest.main()
