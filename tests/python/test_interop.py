"""The wire API from another language: Python stubs generated from proto/ talk to spheremapd.

Every read RPC, the blob format checked independently (magic, sizes and CRC-32 with Python's
zlib), the predictive stream, health checking, and error codes for bad input.
"""
import os
import shutil
import struct
import sys
import threading
import unittest
import zlib

import grpc

sys.path.insert(0, os.path.dirname(__file__))
import spheremap_testing as st  # noqa: E402


class InteropTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = st.tempdir("spheremap_py_interop_")
        cls.pb, cls.rpc = st.generate_stubs(os.path.join(cls.tmp, "stubs"))
        world = os.path.join(cls.tmp, "world")
        maps = os.path.join(cls.tmp, "maps")
        os.makedirs(maps)
        code, _, err = st.run_cli("synth", "--out", world, "--blocks-x", 1, "--blocks-y", 1, "--sphere-width", 256,
                                  "--spacing", 12, "--overlap", 0, "--query-length", 10, "--baseline", 0, "-q")
        assert code == 0, err
        code, _, err = st.run_cli("build-gt", "--input", world, "--out", os.path.join(maps, "town.db"), "-q")
        assert code == 0, err
        cls.server = st.Server(["--maps", maps, "--listen", "127.0.0.1:0", "--no-request-log"])
        cls.channel = grpc.insecure_channel(cls.server.address)
        cls.stub = cls.rpc.MapServiceStub(cls.channel)

    @classmethod
    def tearDownClass(cls):
        cls.channel.close()
        assert cls.server.stop() == 0
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_list_maps_and_info(self):
        maps = self.stub.ListMaps(self.pb.ListMapsRequest(), timeout=10).maps
        self.assertEqual([m.name for m in maps], ["town"])
        self.assertTrue(maps[0].available)
        info = self.stub.GetMapInfo(self.pb.GetMapInfoRequest(map="town"), timeout=10)
        self.assertGreater(info.sphere_count, 10)
        self.assertEqual(info.edge_count, info.sphere_count - 1)
        self.assertLessEqual(info.bounds.min.x, info.bounds.max.x)

    def test_query_nearest_is_sorted_by_distance(self):
        req = self.pb.QueryNearestRequest(map="town", position=self.pb.Vec3(x=10, y=0, z=2), k=4)
        near = self.stub.QueryNearest(req, timeout=10).neighbors
        self.assertEqual(len(near), 4)
        d = [n.distance for n in near]
        self.assertEqual(d, sorted(d))
        p = near[0].header.pose.translation
        self.assertAlmostEqual(((p.x - 10) ** 2 + p.y ** 2 + (p.z - 2) ** 2) ** 0.5, d[0], places=9)

    def test_get_sphere_blobs_verify_with_zlib(self):
        near = self.stub.QueryNearest(self.pb.QueryNearestRequest(map="town", position=self.pb.Vec3(), k=1),
                                      timeout=10).neighbors
        header, blobs, current = None, [], None
        for msg in self.stub.GetSphere(self.pb.GetSphereRequest(map="town", id=near[0].header.id, level=-1), timeout=30):
            if msg.HasField("header"):
                header = msg.header
            for c in msg.chunks:
                if c.offset == 0:
                    current = bytearray()
                    blobs.append((c.channel, c.level, current))
                self.assertEqual(c.offset, len(current))
                current.extend(c.data)
        self.assertIsNotNone(header)
        self.assertEqual(len(blobs), len(header.blobs))
        for channel, level, blob in blobs:
            # 40-byte header: magic, version, codec, channel, elements, width, height, raw size,
            # parameter, payload size, CRC-32 of bytes [0, 36) continued over the payload.
            magic, version, codec, ch, _, width, height, _, _, payload_size, crc = struct.unpack(
                "<4sBBBBIIQdII", bytes(blob[:40]))
            self.assertEqual(magic, b"SMB1")
            self.assertEqual(ch, channel)
            self.assertEqual(len(blob), 40 + payload_size)
            self.assertEqual(zlib.crc32(bytes(blob[40:]), zlib.crc32(bytes(blob[:36]))), crc)
            if channel == self.pb.DEPTH:
                self.assertEqual(width, header.camera.width >> level)

    def _stream_lods(self, limit=12, **state):
        # A moving client keeps its request stream open (the server ends the stream after the
        # current sphere once the client half-closes): the generator waits until the test is done.
        done = threading.Event()

        def requests():
            yield self.pb.StreamSpheresRequest(map="town", pose=self.pb.Pose(translation=self.pb.Vec3(x=5)),
                                               velocity=self.pb.Vec3(x=10), radius=20, **state)
            done.wait(30)
        lods = []
        stream = self.stub.StreamSpheres(requests(), timeout=30)
        try:
            for msg in stream:
                if msg.HasField("header"):
                    lods.append(msg.lod)
                if self.pb.LOD_FULL in lods or len(lods) >= limit:
                    stream.cancel()
                    break
        except grpc.RpcError as e:
            if e.code() != grpc.StatusCode.CANCELLED:
                raise
        finally:
            done.set()
        return lods

    def test_stream_spheres_pushes_salient_first_then_full(self):
        lods = self._stream_lods(max_lod=self.pb.LOD_FULL)
        self.assertEqual(lods[0], self.pb.LOD_SALIENT)
        self.assertIn(self.pb.LOD_FULL, lods)

    def test_stream_spheres_is_lean_by_default(self):
        lods = self._stream_lods(limit=4)
        self.assertGreater(len(lods), 0)
        self.assertEqual(set(lods), {self.pb.LOD_SALIENT})

    def test_changes_tiles_and_graph(self):
        ch = self.stub.GetChanges(self.pb.GetChangesRequest(map="town", since_revision=0), timeout=10)
        tiles = self.stub.ListTiles(self.pb.ListTilesRequest(map="town"), timeout=10).tiles
        self.assertEqual(len(ch.changed_tiles), len(tiles))
        info = self.stub.GetMapInfo(self.pb.GetMapInfoRequest(map="town"), timeout=10)
        graph = self.stub.GetGraph(self.pb.GetGraphRequest(map="town", box=info.bounds), timeout=10)
        self.assertEqual(len(graph.nodes), info.sphere_count)

    def test_health_and_errors(self):
        self.assertEqual(st.health_check(self.channel), 1)  # SERVING
        self.assertEqual(st.health_check(self.channel, "spheremap.v1.MapService"), 1)
        with self.assertRaises(grpc.RpcError) as e:
            self.stub.GetMapInfo(self.pb.GetMapInfoRequest(map="nowhere"), timeout=10)
        self.assertEqual(e.exception.code(), grpc.StatusCode.NOT_FOUND)
        with self.assertRaises(grpc.RpcError) as e:
            self.stub.QueryNearest(self.pb.QueryNearestRequest(map="town", position=self.pb.Vec3(x=float("nan")), k=1),
                                   timeout=10)
        self.assertEqual(e.exception.code(), grpc.StatusCode.INVALID_ARGUMENT)
        with self.assertRaises(grpc.RpcError) as e:
            list(self.stub.GetSphere(self.pb.GetSphereRequest(map="town", id=424242), timeout=10))
        self.assertEqual(e.exception.code(), grpc.StatusCode.NOT_FOUND)


if __name__ == "__main__":
    unittest.main()
