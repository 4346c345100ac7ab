"""Operating spheremapd and its tools as a user would (issue 22): the binaries themselves.

--listen errors exit 1 with a message (no segfault, no silent default port, no shared port),
--version on both binaries, SIGHUP serves a map file added to --maps and keeps serving, request
logs stay parseable JSON whatever a client sends as a map name, error messages carry no server
paths, `spheremap check` finds a corrupt blob (exit 1, the sphere named) and passes a sound map and
its `spheremap backup` taken while the server serves, and `spheremap token create` prints a token
the server accepts.
"""
import json
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import time
import unittest

import grpc

sys.path.insert(0, os.path.dirname(__file__))
import spheremap_testing as st  # noqa: E402


def run_server_expecting_failure(args, timeout=20):
    p = subprocess.run([st.binary("spheremapd"), *map(str, args)], capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stderr


class OperationsTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = st.tempdir("spheremap_ops_")
        cls.pb, cls.rpc = st.generate_stubs(os.path.join(cls.tmp, "stubs"))
        world = os.path.join(cls.tmp, "world")
        cls.maps = os.path.join(cls.tmp, "maps")
        os.makedirs(cls.maps)
        code, _, err = st.run_cli("synth", "--out", world, "--blocks-x", 1, "--blocks-y", 1, "--sphere-width", 128,
                                  "--spacing", 30, "--overlap", 0, "--query-runs", 0, "-q")
        assert code == 0, err
        cls.map_file = os.path.join(cls.tmp, "town.db")
        code, _, err = st.run_cli("build-gt", "--input", world, "--out", cls.map_file, "-q")
        assert code == 0, err
        shutil.copy(cls.map_file, os.path.join(cls.maps, "town.db"))

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_version_flags(self):
        for name in ("spheremap", "spheremapd"):
            p = subprocess.run([st.binary(name), "--version"], capture_output=True, text=True, timeout=20)
            self.assertEqual(p.returncode, 0, p.stderr)
            self.assertRegex(p.stdout.strip(), r"^%s \d+\.\d+\.\d+$" % name)

    def test_bad_listen_addresses_and_a_held_port_exit_1_with_a_message(self):
        for listen, words in (("garbage", "no port"), ("127.0.0.1", "no port"), (":99999", "0..65535"),
                              ("127.0.0.1:abc", "0..65535"), ("0.0.0.0:0", "without a token file")):
            code, err = run_server_expecting_failure(["--maps", self.maps, "--listen", listen])
            self.assertEqual(code, 1, f"{listen}: {err}")
            self.assertIn(words, err, listen)
        held = socket.socket()
        held.bind(("127.0.0.1", 0))
        held.listen(1)
        try:
            port = held.getsockname()[1]
            code, err = run_server_expecting_failure(["--maps", self.maps, "--listen", f"127.0.0.1:{port}"])
            self.assertEqual(code, 1, err)
            self.assertIn("held by another process", err)
        finally:
            held.close()
        # A second spheremapd on the port of a running one does not share it.
        server = st.Server(["--maps", self.maps, "--listen", "127.0.0.1:0", "--no-request-log"])
        try:
            code, err = run_server_expecting_failure(["--maps", self.maps, "--listen", f"127.0.0.1:{server.port}"])
            self.assertEqual(code, 1, err)
        finally:
            self.assertEqual(server.stop(), 0)

    def test_sighup_serves_new_files_and_logs_stay_json_whatever_the_map_name(self):
        maps = os.path.join(self.tmp, "hup_maps")
        os.makedirs(maps)
        shutil.copy(self.map_file, os.path.join(maps, "first.db"))
        server = st.Server(["--maps", maps, "--listen", "127.0.0.1:0", "--log-json"])
        try:
            with grpc.insecure_channel(server.address) as channel:
                stub = self.rpc.MapServiceStub(channel)
                names = [m.name for m in stub.ListMaps(self.pb.ListMapsRequest()).maps]
                self.assertEqual(names, ["first"])
                shutil.copy(self.map_file, os.path.join(maps, "second.db"))
                server.proc.send_signal(signal.SIGHUP)
                deadline = time.time() + 10
                while time.time() < deadline:
                    names = [m.name for m in stub.ListMaps(self.pb.ListMapsRequest()).maps]
                    if "second" in names:
                        break
                    time.sleep(0.05)
                self.assertIn("second", names)
                info = stub.GetMapInfo(self.pb.GetMapInfoRequest(map="second"))
                self.assertGreater(info.sphere_count, 0)
                # A hostile map name: refused, and the log line it makes still parses.
                with self.assertRaises(grpc.RpcError) as e:
                    stub.GetMapInfo(self.pb.GetMapInfoRequest(map='x","code":"0"}\n{"forged":"1'))
                self.assertEqual(e.exception.code(), grpc.StatusCode.NOT_FOUND)
                # No server path in what clients see.
                with open(os.path.join(maps, "broken.db"), "w") as f:
                    f.write("not a database at all, nor SQLite")
                server.proc.send_signal(signal.SIGHUP)
                deadline = time.time() + 10
                broken = None
                while time.time() < deadline and broken is None:
                    broken = next((m for m in stub.ListMaps(self.pb.ListMapsRequest()).maps if m.name == "broken"), None)
                    time.sleep(0.05)
                self.assertIsNotNone(broken)
                self.assertFalse(broken.available)
                self.assertNotIn(maps, broken.error)
                self.assertNotIn(self.tmp, broken.error)
        finally:
            self.assertEqual(server.stop(), 0)
        log = "".join(server.stderr_lines)
        self.assertIn('"msg":"reloaded"', log)
        for line in log.splitlines():
            parsed = json.loads(line)  # every line one JSON object: nothing forged a field or a line
            self.assertNotIn("forged", parsed)

    def test_check_finds_a_corrupt_blob_and_backup_while_serving_passes_check(self):
        code, out, err = st.run_cli("check", self.map_file, "--json")
        self.assertEqual(code, 0, err)
        report = json.loads(out)
        self.assertTrue(report["ok"])
        self.assertGreater(report["blobs"], 0)
        damaged = os.path.join(self.tmp, "damaged.db")
        shutil.copy(self.map_file, damaged)
        db = sqlite3.connect(damaged)
        sphere = db.execute("SELECT sphere_id FROM blobs ORDER BY sphere_id LIMIT 1 OFFSET 3").fetchone()[0]
        db.execute("UPDATE blobs SET data = substr(data, 1, 60) || x'00' || substr(data, 62) WHERE sphere_id = ? "
                   "AND channel = 3 AND level = 0", (sphere,))
        db.commit()
        db.close()
        code, out, err = st.run_cli("check", damaged, "--json")
        self.assertEqual(code, 1, err)
        report = json.loads(out)
        self.assertFalse(report["ok"])
        self.assertEqual([b["id"] for b in report["bad_spheres"]], [sphere])
        self.assertIn("checksum", report["bad_spheres"][0]["errors"][0])
        # Backup of the served map while the server serves it; the copy passes check.
        server = st.Server(["--maps", self.maps, "--listen", "127.0.0.1:0", "--no-request-log"])
        try:
            copy = os.path.join(self.tmp, "backup.db")
            code, out, err = st.run_cli("backup", os.path.join(self.maps, "town.db"), "--out", copy, "--json")
            self.assertEqual(code, 0, err)
            self.assertGreater(json.loads(out)["bytes"], 0)
            code, out, err = st.run_cli("check", copy, "--json")
            self.assertEqual(code, 0, err)
            self.assertTrue(json.loads(out)["ok"])
            code, _, err = st.run_cli("backup", os.path.join(self.maps, "town.db"), "--out", copy)
            self.assertEqual(code, 1)
            self.assertIn("exists", err)
        finally:
            self.assertEqual(server.stop(), 0)

    def test_token_create_gives_a_token_the_server_accepts_and_the_cli_sends_it(self):
        code, out, err = st.run_cli("token", "create", "--scope", "read", "--maps", "town", "--json")
        self.assertEqual(code, 0, err)
        t = json.loads(out)
        self.assertEqual(sorted(t), ["entry", "token"])
        self.assertNotIn(t["token"].split("_")[2], t["entry"])
        tokens = os.path.join(self.tmp, "tokens")
        with open(tokens, "w") as f:
            f.write(t["entry"] + "\n")
        code, _, err = st.run_cli("token", "create", "--scope", "fly")
        self.assertEqual(code, 2)  # a usage error
        self.assertIn("unknown scope", err)
        server = st.Server(["--maps", self.maps, "--listen", "127.0.0.1:0", "--tokens", tokens, "--no-request-log"])
        try:
            code, _, err = st.run_cli("inspect", "--server", server.address, "--map", "town", "--json")
            self.assertEqual(code, 1)
            self.assertIn("token", err)
            code, out, err = st.run_cli("inspect", "--server", server.address, "--map", "town", "--json",
                                        "--token", t["token"])
            self.assertEqual(code, 0, err)
            self.assertGreater(json.loads(out)["spheres"], 0)
            env = dict(os.environ, SPHEREMAP_TOKEN=t["token"])
            p = subprocess.run([st.binary("spheremap"), "inspect", "--server", server.address, "--map", "town", "-q"],
                               capture_output=True, text=True, env=env, timeout=60)
            self.assertEqual(p.returncode, 0, p.stderr)
        finally:
            self.assertEqual(server.stop(), 0)


if __name__ == "__main__":
    unittest.main()
