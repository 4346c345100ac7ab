"""End to end: relocalisation through the server from a run of frames with stereo VO between them.

A small synthetic street is mapped (build-gt) and its places trained (train-places, a tiny model:
the appearance signatures rank); spheremapd serves it; `spheremap localize --vo --relocalise`
drives the query run with map corrections made impossible (one iteration per level never
converges: `--iterations 1 1 1`; relocalisation's verification has its own), so every few metres (`--max-unanchored-m`) the VO pose is no longer anchored and
the client relocalises by itself: from the frames VO tracked before (`--relocalise-frames`),
each ranked by the server's `Relocalise` only then, voted with the frame's own ranking, verified
here against spheres fetched with `GetSphere`.
"""
import json
import os
import shutil
import sys
import unittest

sys.path.insert(0, os.path.dirname(__file__))
import spheremap_testing as st  # noqa: E402


def read_tum(path):
    poses = {}
    with open(path) as f:
        for line in f:
            if line.startswith("#") or not line.strip():
                continue
            v = [float(x) for x in line.split()]
            poses[round(v[0], 3)] = v[1:4]
    return poses


class RelocaliseEndToEndTest(unittest.TestCase):
    def test_the_client_relocalises_from_a_run_of_frames_through_the_server(self):
        tmp = st.tempdir("spheremap_reloc_")
        try:
            world, maps = st.make_street(tmp, 512)
            db = os.path.join(maps, "street.db")
            code, _, err = st.run_cli("train-places", db, "--epochs", 1, "--views", 8, "--channels", 4, "-q")
            self.assertEqual(code, 0, err)
            server = st.Server(["--maps", maps, "--listen", "127.0.0.1:0", "--no-request-log"])
            try:
                traj = os.path.join(tmp, "traj.txt")
                frames = os.path.join(tmp, "frames.jsonl")
                code, out, err = st.run_cli("localize", "--server", server.address, "--map", "street", "--input",
                                            os.path.join(world, "query0"), "--out", traj, "--init-from-gt", "--vo",
                                            "--relocalise", "--relocalise-frames", 4, "--observe-every", 3,
                                            "--iterations", 1, 1, 1, "--max-unanchored-m", 6, "--frames-out", frames,
                                            # One iteration loses frames by design (8 of 41 measured):
                                            # past localize's default of 10% it would exit 1.
                                            "--max-lost", 0.5, "--json")
                self.assertEqual(code, 0, err)
            finally:
                self.assertEqual(server.stop(), 0)
            print(err[-2000:])
            summary = json.loads(out)
            print("localize:", json.dumps(summary))
            # Hardly a map correction (a single iteration converged once in the runs measured): the
            # client relocalised every few metres (4 times in 41 frames, measured).
            self.assertLessEqual(summary["converged"], 2)
            self.assertGreaterEqual(summary["relocalised"], 2)
            # Each relocalisation used the frames VO tracked before it (kept, ranked only then).
            self.assertIn("relocalisation over", err)
            self.assertNotIn("relocalisation over 1 frames", err)
            with open(frames) as f:
                lines = [json.loads(l) for l in f]
            relocalised = [l for l in lines if l["status"] == "relocalised"]
            self.assertEqual(len(relocalised), summary["relocalised"])
            truth = read_tum(os.path.join(world, "query0", "groundtruth.txt"))
            est = read_tum(traj)
            for l in relocalised:
                t = round(l["stamp"], 3)
                err_m = sum((a - b) ** 2 for a, b in zip(est[t], truth[t])) ** 0.5
                print("relocalised frame", l["index"], "error %.3f m" % err_m)
                self.assertLess(err_m, 0.5)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    unittest.main()
