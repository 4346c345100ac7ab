"""Helpers of the Python tests: the built binaries, a spheremapd subprocess, generated stubs.

The tests run from ctest, which sets SPHEREMAP_BIN_DIR (the build tree), SPHEREMAP_SOURCE_DIR,
SPHEREMAP_PROTOC and SPHEREMAP_GRPC_PYTHON_PLUGIN. Python's gRPC is Debian's python3-grpcio and
python3-protobuf (scripts/install-deps.sh installs both).
"""
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

BIN_DIR = os.environ.get("SPHEREMAP_BIN_DIR", os.path.join(os.path.dirname(__file__), "..", "..", "build"))
SOURCE_DIR = os.environ.get("SPHEREMAP_SOURCE_DIR", os.path.join(os.path.dirname(__file__), "..", ".."))


def binary(name):
    path = os.path.join(BIN_DIR, "bin", name)
    if not os.path.exists(path):
        raise RuntimeError(f"{path} is missing: build the project first")
    return path


def run_cli(*args, timeout=600):
    """Runs the spheremap CLI; returns (exit code, stdout, stderr)."""
    p = subprocess.run([binary("spheremap"), *map(str, args)], capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def generate_stubs(out_dir):
    """Compiles proto/spheremap/v1/map_service.proto into Python modules in out_dir."""
    protoc = os.environ.get("SPHEREMAP_PROTOC") or shutil.which("protoc")
    plugin = os.environ.get("SPHEREMAP_GRPC_PYTHON_PLUGIN") or shutil.which("grpc_python_plugin")
    proto_dir = os.path.join(SOURCE_DIR, "proto")
    os.makedirs(out_dir, exist_ok=True)
    subprocess.run([protoc, f"--proto_path={proto_dir}", f"--python_out={out_dir}", f"--grpc_python_out={out_dir}",
                    f"--plugin=protoc-gen-grpc_python={plugin}", os.path.join(proto_dir, "spheremap/v1/map_service.proto")],
                   check=True)
    sys.path.insert(0, out_dir)
    from spheremap.v1 import map_service_pb2, map_service_pb2_grpc  # noqa: E402
    return map_service_pb2, map_service_pb2_grpc


class Server:
    """spheremapd as a subprocess; `port` is read from its 'port N' line on stdout."""

    def __init__(self, args, timeout=30):
        self.proc = subprocess.Popen([binary("spheremapd"), *map(str, args)], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.stderr_lines = []
        threading.Thread(target=self._drain_stderr, daemon=True).start()
        deadline = time.time() + timeout
        self.port = None
        while time.time() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            if line.startswith("port "):
                self.port = int(line.split()[1])
                break
        if self.port is None:
            self.proc.kill()
            raise RuntimeError("spheremapd did not start: " + "".join(self.stderr_lines))
        self.address = f"127.0.0.1:{self.port}"

    def _drain_stderr(self):
        for line in self.proc.stderr:
            self.stderr_lines.append(line)

    def stop(self, sig=signal.SIGTERM, timeout=30):
        """Sends `sig` and returns the exit code (None if it did not exit in time, then killed)."""
        if self.proc.poll() is not None:
            return self.proc.returncode
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None


def make_certificates(out_dir):
    """A CA, a server certificate for 127.0.0.1/localhost and a client certificate, made by openssl."""
    os.makedirs(out_dir, exist_ok=True)

    def run(*args):
        subprocess.run(["openssl", *args], cwd=out_dir, check=True, capture_output=True)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
        "-subj", "/CN=spheremap-test-ca")
    with open(os.path.join(out_dir, "san.ext"), "w") as f:
        f.write("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    for name, cn in (("server", "localhost"), ("client", "vehicle-1")):
        run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={cn}")
        extra = ["-extfile", "san.ext"] if name == "server" else []
        run("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out",
            f"{name}.pem", "-days", "2", *extra)
    return {"ca": os.path.join(out_dir, "ca.pem"), "server_cert": os.path.join(out_dir, "server.pem"),
            "server_key": os.path.join(out_dir, "server.key"), "client_cert": os.path.join(out_dir, "client.pem"),
            "client_key": os.path.join(out_dir, "client.key")}


def health_check(channel, service=""):
    """grpc.health.v1.Health/Check with hand-encoded messages; returns the status enum value."""
    request = b"" if not service else b"\x0a" + bytes([len(service)]) + service.encode()
    call = channel.unary_unary("/grpc.health.v1.Health/Check", request_serializer=None, response_deserializer=None)
    response = call(request, timeout=5)
    # HealthCheckResponse{status = 1}: field 1, varint.
    return response[1] if len(response) >= 2 and response[0] == 0x08 else 0


def tempdir(prefix):
    return tempfile.mkdtemp(prefix=prefix)


def make_street(tmp, sphere_width):
    """synth + build-gt: a 70 m street, a sphere every 2 m, and a 40 m query run (41 frames at
    10 Hz). Returns (world dir, maps dir holding street.db); raises on a failed step."""
    world, maps = os.path.join(tmp, "world"), os.path.join(tmp, "maps")
    os.makedirs(maps)
    for args in (("synth", "--out", world, "--blocks-x", 1, "--blocks-y", 1, "--sphere-width", sphere_width,
                  "--spacing", 2, "--overlap", 0, "--mapping-length", 70, "--query-length", 40, "-q"),
                 ("build-gt", "--input", world, "--out", os.path.join(maps, "street.db"), "-q")):
        code, _, err = run_cli(*args)
        if code != 0:
            raise AssertionError("spheremap %s failed: %s" % (args[0], err))
    return world, maps
