// Any bytes as the text files of a run directory (what `spheremap localize --input`, `odometry`
// and `eval` read from users' folders): a TUM trajectory, intrinsics.txt, and rgb.txt/depth.txt
// through OpenRun. The bytes are written to a scratch directory per input.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "localizer/run_io.h"

namespace {

const std::filesystem::path& Scratch() {
  static const std::filesystem::path dir = [] {
    std::filesystem::path d = std::filesystem::temp_directory_path() / ("fuzz_run_readers." + std::to_string(getpid()));
    std::filesystem::create_directories(d);
    return d;
  }();
  return dir;
}

void Write(const std::filesystem::path& p, const uint8_t* data, size_t size) {
  std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace spheremap::localizer;
  const std::filesystem::path& d = Scratch();
  Write(d / "groundtruth.txt", data, size);
  (void)ReadTumTrajectory(d / "groundtruth.txt");
  Write(d / "intrinsics.txt", data, size);
  (void)ReadIntrinsics(d / "intrinsics.txt");
  // The same bytes as the frame lists, the intrinsics given so OpenRun reaches the lists.
  Write(d / "rgb.txt", data, size);
  Write(d / "depth.txt", data, size);
  RunOptions o;
  o.intrinsics = RunIntrinsics{spheremap::CameraModel::Pinhole(64, 48, 50, 50, 32, 24), 5000.0};
  (void)OpenRun(d, o);
  return 0;
}
