// Google Benchmark cases of the map store: codecs on a synthetic 2048x1024 sphere against PNG,
// and nearest-k over a map of spheres along a street grid. Run: build/tests/store_benchmark.
// (`spheremap bench-store --json` measures the 1,000,000-sphere figures of docs/PERFORMANCE.md.)

#include <benchmark/benchmark.h>

#include <filesystem>
#include <random>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/image_io.h"
#include "core/image.h"
#include "localizer/run_io.h"
#include "localizer/synth/world.h"
#include "mapstore/codec.h"
#include "mapstore/map_store.h"
#include "shared_data.h"

namespace spheremap {
namespace {

const localizer::synth::Rendered& Sphere() {
  static const localizer::synth::Rendered r = [] {
    const auto world = localizer::synth::World::Generate({});
    return world->Render(world->VehiclePose(35, 3, 2.2), CameraModel::Equirectangular(2048, 1024), {});
  }();
  return r;
}

void BM_DepthDecode(benchmark::State& state) {
  mapstore::DepthCodecOptions o;
  o.codec = state.range(0) == 2 ? mapstore::Codec::kDepthInverse : mapstore::Codec::kDepthLosslessMm;
  o.predictor = state.range(0) == 1 ? mapstore::Predictor::kMed : mapstore::Predictor::kLeft;
  const std::string blob = *mapstore::EncodeDepth(Sphere().depth, o);
  for (auto _ : state) benchmark::DoNotOptimize(mapstore::DecodeDepth(blob));
  state.counters["bytes"] = double(blob.size());
  state.SetLabel(state.range(0) == 0 ? "lossless-left" : state.range(0) == 1 ? "lossless-med" : "inverse");
}
BENCHMARK(BM_DepthDecode)->Arg(0)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

void BM_DepthEncode(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(mapstore::EncodeDepth(Sphere().depth));
}
BENCHMARK(BM_DepthEncode)->Unit(benchmark::kMillisecond);

// `d` (metres) as PNG-16 of millimetres at compression 9 (values beyond 65.535 m: unknown).
std::vector<uint8_t> Png16(const ImageF& d) {
  cv::Mat m(d.height, d.width, CV_16UC1);
  for (int y = 0; y < d.height; ++y)
    for (int x = 0; x < d.width; ++x) {
      const double v = std::round(d.at(x, y) * 1000.0);
      m.at<uint16_t>(y, x) = (v > 0 && v <= 65535) ? uint16_t(v) : 0;
    }
  std::vector<uint8_t> buf;
  cv::imencode(".png", m, buf, {cv::IMWRITE_PNG_COMPRESSION, 9});
  return buf;
}

void BM_Png16Decode(benchmark::State& state) {
  const std::vector<uint8_t> buf = Png16(Sphere().depth);
  for (auto _ : state) benchmark::DoNotOptimize(cv::imdecode(buf, cv::IMREAD_UNCHANGED));
  state.counters["bytes"] = double(buf.size());
}
BENCHMARK(BM_Png16Decode)->Unit(benchmark::kMillisecond);

void BM_ImageDecode(benchmark::State& state) {
  const ImageU8 grey = ToGrey(Sphere().rgb);
  mapstore::ImageCodecOptions o;
  o.codec = static_cast<mapstore::Codec>(state.range(0));
  const std::string blob = *mapstore::EncodeImage(state.range(1) ? Sphere().rgb : grey, o);
  for (auto _ : state) benchmark::DoNotOptimize(mapstore::DecodeImage(blob));
  state.counters["bytes"] = double(blob.size());
  state.SetLabel(std::string(mapstore::CodecName(o.codec)) + (state.range(1) ? " rgb" : " grey"));
}
BENCHMARK(BM_ImageDecode)
    ->Args({int(mapstore::Codec::kImageZstdFiltered), 0})
    ->Args({int(mapstore::Codec::kImagePng), 0})
    ->Args({int(mapstore::Codec::kImageWebpLossless), 0})
    ->Args({int(mapstore::Codec::kImageZstdFiltered), 1})
    ->Args({int(mapstore::Codec::kImagePng), 1})
    ->Unit(benchmark::kMillisecond);

const char* kRealRuns[] = {"livingroom1_micro", "open3d_rgbd"};

// First depth image of a real 640x480 run, in metres; false (the benchmark skipped, saying so)
// when the data is not on this machine.
bool RealDepth(benchmark::State& state, ImageF* depth) {
  const std::string run = kRealRuns[state.range(0)];
  const std::filesystem::path dir = testing::SharedDataDir(run);
  Result<ImageF> d = dir.empty() ? absl::NotFoundError("absent") : LoadDepth(dir / "depth" / "00000.png", 1000.0);
  if (!d.ok()) {
    state.SkipWithError(("SKIPPED: ../shared/data/" + run + " is not present").c_str());
    return false;
  }
  *depth = std::move(*d);
  state.SetLabel(run);
  return true;
}

// Lossless depth of the real runs into a reused image (what a decode thread does), and PNG-16 of
// the same depth into a reused cv::Mat: the ratio is issue 2's "decoding >= 5x faster".
void BM_RealDepthDecode(benchmark::State& state) {
  ImageF depth;
  if (!RealDepth(state, &depth)) return;
  mapstore::DepthCodecOptions o;
  o.palette = state.range(1) != 0;
  const std::string blob = *mapstore::EncodeDepth(depth, o);
  ImageF out;
  for (auto _ : state) benchmark::DoNotOptimize(mapstore::DecodeDepthInto(blob, &out));
  state.counters["bytes"] = double(blob.size());
  if (!o.palette) state.SetLabel(std::string(kRealRuns[state.range(0)]) + ", no palette");
}
BENCHMARK(BM_RealDepthDecode)->Args({0, 1})->Args({1, 1})->Args({1, 0})->Unit(benchmark::kMicrosecond);

void BM_RealDepthPng16Decode(benchmark::State& state) {
  ImageF depth;
  if (!RealDepth(state, &depth)) return;
  const std::vector<uint8_t> buf = Png16(depth);
  cv::Mat dst;
  for (auto _ : state) cv::imdecode(buf, cv::IMREAD_UNCHANGED, &dst);
  state.counters["bytes"] = double(buf.size());
}
BENCHMARK(BM_RealDepthPng16Decode)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

mapstore::MapStore& StreetMap() {
  static std::unique_ptr<mapstore::MapStore> store = [] {
    const auto path = std::filesystem::temp_directory_path() / "spheremap_store_benchmark.db";
    for (const char* s : {"", "-wal", "-shm"}) std::filesystem::remove(path.string() + s);
    auto s = *mapstore::MapStore::Open({}, path);
    // 100,000 spheres every 2 m along a 100 m street grid.
    mapstore::WriteBatch b;
    for (int i = 0; i < 100000; ++i) {
      SphereHeader h;
      const int street = i / 1000, along = i % 1000;
      h.pose.translation = street % 2 ? Eigen::Vector3d(100.0 * (street / 2), 2.0 * along, 2) : Eigen::Vector3d(2.0 * along, 100.0 * (street / 2), 2);
      h.camera = CameraModel::Equirectangular(2048, 1024);
      b.PutSphere(h, {});
    }
    (void)s->Write(b);
    s.reset();  // closing checkpoints the WAL; reopen as a server would
    return *mapstore::MapStore::Open({}, path);
  }();
  return *store;
}

void BM_Nearest(benchmark::State& state) {
  mapstore::MapStore& s = StreetMap();
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> U(0, 2000);
  for (auto _ : state) {
    const Eigen::Vector3d q(U(rng), 100.0 * int(U(rng) / 100) + 3, 2);
    benchmark::DoNotOptimize(s.Nearest(q, int(state.range(0))));
  }
}
BENCHMARK(BM_Nearest)->Arg(1)->Arg(4)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace spheremap

BENCHMARK_MAIN();
