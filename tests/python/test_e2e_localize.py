"""End to end: synth -> build-gt -> spheremapd -> localize -> eval on the synthetic city.

A 1024x512 sphere every 2 m over 70 m of street; a pinhole RGB-D query run (640x480, 10 Hz,
10 m/s, another lane and height, other light, oncoming traffic) localised against the served map
from its first ground-truth pose, with the left camera and with the stereo pair; the map is also
uploaded under another name (`spheremap ingest`) and both are inspected through the server; then the
same run is localised against the map file without a server (`localize --map FILE`). Bounds
recorded from measured runs (docs/PERFORMANCE.md).
"""
import json
import os
import shutil
import sys
import unittest

sys.path.insert(0, os.path.dirname(__file__))
import spheremap_testing as st  # noqa: E402

ATE_BOUND_M = 0.025  # measured 7.2 mm rmse (17 mm max)


class EndToEndTest(unittest.TestCase):
    def test_localise_a_query_run_against_the_served_map(self):
        tmp = st.tempdir("spheremap_e2e_")
        try:
            world, maps = st.make_street(tmp, 1024)
            server = st.Server(["--maps", maps, "--listen", "127.0.0.1:0", "--no-request-log"])
            try:
                traj = os.path.join(tmp, "traj.txt")
                frames = os.path.join(tmp, "frames.jsonl")
                code, out, err = st.run_cli("localize", "--server", server.address, "--map", "street", "--input",
                                            os.path.join(world, "query0"), "--out", traj, "--init-from-gt",
                                            "--frames-out", frames, "--json", "-q")
                self.assertEqual(code, 0, err)
                # The stereo pair (0.5 m baseline) in one system with the spheres.
                stereo_traj = os.path.join(tmp, "stereo.txt")
                code, stereo_out, err = st.run_cli("localize", "--server", server.address, "--map", "street", "--input",
                                                   os.path.join(world, "query0"), "--out", stereo_traj,
                                                   "--init-from-gt", "--stereo", "--json", "-q")
                self.assertEqual(code, 0, err)
                # Upload the map under another name, then inspect both through the server.
                code, out_ingest, err = st.run_cli("ingest", "--server", server.address, "--map", "copy",
                                                   os.path.join(maps, "street.db"), "--json", "-q")
                self.assertEqual(code, 0, err)
                ingest = json.loads(out_ingest)
                code, out_a, err = st.run_cli("inspect", "--server", server.address, "--map", "street", "--json")
                self.assertEqual(code, 0, err)
                code, out_b, err = st.run_cli("inspect", "--server", server.address, "--map", "copy", "--json")
                self.assertEqual(code, 0, err)
                served, copied = json.loads(out_a), json.loads(out_b)
                self.assertEqual(ingest["spheres"], served["spheres"])
                self.assertEqual(copied["spheres"], served["spheres"])
                self.assertEqual(copied["edges"], served["edges"])
                self.assertEqual(copied["blob_bytes"], served["blob_bytes"])
                code, _, err = st.run_cli("inspect", "--server", server.address, "--map", "nowhere")
                self.assertNotEqual(code, 0)
                self.assertIn("NOT_FOUND", err)
            finally:
                self.assertEqual(server.stop(), 0)
            stereo = json.loads(stereo_out)
            print("localize --stereo:", json.dumps(stereo))
            self.assertEqual(stereo["converged"], stereo["frames"])
            self.assertLess(stereo["ate_rmse_m"], ATE_BOUND_M)
            summary = json.loads(out)
            print("localize:", json.dumps(summary))
            self.assertEqual(summary["frames"], 41)
            self.assertEqual(summary["converged"], summary["frames"])
            # No frame went without a sphere. (The streamer's `stalls` counts lookups that found
            # none; unpaced, the tracker may outrun the stream and then waits for it, stream_wait_s,
            # so a stall there loses nothing.)
            self.assertEqual(summary["no_sphere"], 0)
            self.assertLessEqual(summary["stalls"], 2)
            with open(frames) as f:
                lines = [json.loads(l) for l in f]
            self.assertEqual(len(lines), 41)
            for key in ("status", "spheres", "residual_mad", "inlier_ratio"):
                self.assertIn(key, lines[-1])
            code, out, err = st.run_cli("eval", "--gt", os.path.join(world, "query0", "groundtruth.txt"), "--est", traj,
                                        "--no-align", "--json")
            self.assertEqual(code, 0, err)
            ev = json.loads(out)
            print("eval:", json.dumps(ev))
            self.assertEqual(ev["matched"], 41)
            self.assertLess(ev["ate_rmse_m"], ATE_BOUND_M)
            # The same run against the map file, no server: the same options and output.
            local_traj = os.path.join(tmp, "local.txt")
            code, local_out, err = st.run_cli("localize", "--map", os.path.join(maps, "street.db"), "--input",
                                              os.path.join(world, "query0"), "--out", local_traj, "--init-from-gt",
                                              "--json", "-q")
            self.assertEqual(code, 0, err)
            local = json.loads(local_out)
            print("localize --map FILE:", json.dumps(local))
            self.assertEqual(local["map"], "file")
            self.assertEqual(local["frames"], 41)
            self.assertEqual(local["converged"], local["frames"])
            self.assertEqual(local["decode_errors"], 0)
            self.assertLess(local["ate_rmse_m"], ATE_BOUND_M)
            with open(local_traj) as f:
                self.assertEqual(len([l for l in f if l.strip() and not l.startswith("#")]), 41)
            # A map file that is not there is a clear error.
            code, _, err = st.run_cli("localize", "--map", os.path.join(tmp, "nowhere.db"), "--input",
                                      os.path.join(world, "query0"), "--out", local_traj, "--init-from-gt")
            self.assertEqual(code, 1)
            self.assertIn("nowhere.db", err)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    unittest.main()
