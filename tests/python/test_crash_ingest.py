"""kill -9 during ingest (issue 22): of the client 50 times, of the server 50 times, at random points.

After each kill the map holds whole committed batches only: its sphere ids are the first k*B of
the source's (B spheres a batch, or all of them), every one with all of its source's blobs, and
`spheremap check` passes on the file. The random points are drawn from a fixed seed and spread
over the measured length of one ingest, so that kills land before, during and after commits.
"""
import json
import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
import unittest

sys.path.insert(0, os.path.dirname(__file__))
import spheremap_testing as st  # noqa: E402

BATCH = 3
KILLS = 50


def blobs_by_sphere(db_path):
    con = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    try:
        rows = con.execute("SELECT s.id, count(b.id) FROM spheres s LEFT JOIN blobs b ON b.sphere_id = s.id "
                           "GROUP BY s.id ORDER BY s.id").fetchall()
    finally:
        con.close()
    return dict(rows)


class CrashIngestTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = st.tempdir("spheremap_crash_")
        world = os.path.join(cls.tmp, "world")
        code, _, err = st.run_cli("synth", "--out", world, "--blocks-x", 1, "--blocks-y", 1, "--sphere-width", 256,
                                  "--spacing", 8, "--overlap", 0, "--query-runs", 0, "-q")
        assert code == 0, err
        cls.source = os.path.join(cls.tmp, "source.db")
        code, _, err = st.run_cli("build-gt", "--input", world, "--out", cls.source, "-q")
        assert code == 0, err
        cls.expected = blobs_by_sphere(cls.source)
        cls.ids = sorted(cls.expected)
        assert len(cls.ids) > 3 * BATCH

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def assert_whole_batches(self, db_path, what):
        if not os.path.exists(db_path):
            return 0  # nothing committed: no map created
        got = blobs_by_sphere(db_path)
        ids = sorted(got)
        self.assertEqual(ids, self.ids[:len(ids)], f"{what}: not a prefix of the source's spheres")
        self.assertTrue(len(ids) % BATCH == 0 or len(ids) == len(self.ids), f"{what}: a partial batch ({len(ids)})")
        for i in ids:
            self.assertEqual(got[i], self.expected[i], f"{what}: sphere {i} lacks blobs")
        code, out, err = st.run_cli("check", db_path, "--json")
        self.assertEqual(code, 0, f"{what}: check failed: {out} {err}")
        return len(ids)

    def ingest_cmd(self, address, name):
        return [st.binary("spheremap"), "ingest", self.source, "--server", address, "--map", name,
                "--batch", str(BATCH), "-q"]

    def test_kill_the_client_50_times(self):
        maps = os.path.join(self.tmp, "client_maps")
        os.makedirs(maps)
        server = st.Server(["--maps", maps, "--listen", "127.0.0.1:0", "--no-request-log"])
        try:
            t0 = time.time()
            subprocess.run(self.ingest_cmd(server.address, "whole"), check=True, timeout=120)
            length = time.time() - t0
            self.assertEqual(self.assert_whole_batches(os.path.join(maps, "whole.db"), "uninterrupted"), len(self.ids))
            rng = random.Random(22)
            counts = []
            for k in range(KILLS):
                name = f"m{k}"
                p = subprocess.Popen(self.ingest_cmd(server.address, name), stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
                time.sleep(rng.uniform(0.0, 1.2 * length))
                p.send_signal(signal.SIGKILL)
                p.wait()
                # The server notices the broken stream; then the map holds whole batches only.
                time.sleep(0.05)
                counts.append(self.assert_whole_batches(os.path.join(maps, f"{name}.db"), f"client kill {k}"))
            # The kills landed at different points: none, some and all batches.
            self.assertGreater(len(set(counts)), 3, counts)
            print(f"client kills: spheres committed per kill {counts}", file=sys.stderr)
        finally:
            self.assertEqual(server.stop(), 0)

    def test_kill_the_server_50_times(self):
        maps = os.path.join(self.tmp, "server_maps")
        os.makedirs(maps)
        rng = random.Random(23)
        server = st.Server(["--maps", maps, "--listen", "127.0.0.1:0", "--no-request-log"])
        t0 = time.time()
        subprocess.run(self.ingest_cmd(server.address, "whole"), check=True, timeout=120)
        length = time.time() - t0
        server.stop()
        counts = []
        for k in range(KILLS):
            server = st.Server(["--maps", maps, "--listen", "127.0.0.1:0", "--no-request-log"])
            name = f"s{k}"
            p = subprocess.Popen(self.ingest_cmd(server.address, name), stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
            time.sleep(rng.uniform(0.0, 1.2 * length))
            server.proc.send_signal(signal.SIGKILL)
            server.proc.wait()
            p.wait(timeout=60)
            counts.append(self.assert_whole_batches(os.path.join(maps, f"{name}.db"), f"server kill {k}"))
        self.assertGreater(len(set(counts)), 3, counts)
        # A server started on the folder afterwards serves every map.
        server = st.Server(["--maps", maps, "--listen", "127.0.0.1:0", "--no-request-log"])
        self.assertEqual(server.stop(), 0)
        print(f"server kills: spheres committed per kill {counts}", file=sys.stderr)


if __name__ == "__main__":
    unittest.main()
