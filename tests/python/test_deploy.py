"""deploy/: spheremapd started the way the systemd unit starts it, with the example config.

The unit's ExecStart (binary replaced by the build's, config path by the repository's example)
plus a maps directory and an ephemeral port (command-line flags win over the config) must come
up healthy, serve, and stop on the unit's KillSignal within its TimeoutStopSec with exit code 0.
"""
import configparser
import os
import shlex
import shutil
import signal
import sys
import unittest

import grpc

sys.path.insert(0, os.path.dirname(__file__))
import spheremap_testing as st  # noqa: E402


def read_unit(path):
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.optionxform = str
    with open(path) as f:
        parser.read_string(f.read())
    return parser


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
            maps = os.path.join(tmp, "maps")
            os.makedirs(maps)
            code, _, err = st.run_cli("synth", "--out", os.path.join(tmp, "w"), "--blocks-x", 1, "--blocks-y", 1,
                                      "--sphere-width", 128, "--spacing", 30, "--overlap", 0, "--query-runs", 0, "-q")
            self.assertEqual(code, 0, err)
            code, _, err = st.run_cli("build-gt", "--input", os.path.join(tmp, "w"), "--out",
                                      os.path.join(maps, "m.db"), "-q")
            self.assertEqual(code, 0, err)
            server = st.Server(argv[1:] + ["--maps", maps, "--listen", "127.0.0.1:0"])
            with grpc.insecure_channel(server.address) as channel:
                self.assertEqual(st.health_check(channel), 1)
            kill = getattr(signal, service.get("KillSignal", "SIGTERM"))
            timeout = float(service.get("TimeoutStopSec", "90"))
            self.assertEqual(server.stop(kill, timeout=timeout), 0)
            log = "".join(server.stderr_lines)
            # The config asks for JSON logs: every line is one JSON object.
            self.assertIn('"msg":"map loaded"', log)
            self.assertIn('"msg":"stopped"', log)
            for line in log.splitlines():
                self.assertTrue(line.startswith("{") and line.endswith("}"), line)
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


if __name__ == "__main__":
    unittest.main()
