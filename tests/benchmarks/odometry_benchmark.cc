// Google Benchmark cases of one RGB-D odometry pair, step by step, as `spheremap bench-peers`
// spends it: the source frame prepared as a reference (pyramids and saliency order), its points
// and Jacobians, the current frame's pyramid and the registration. On frames 0 and 1 of
// ../shared/data/livingroom1_micro when present (skipped, saying so, when not) and on a synthetic
// 640x480 pinhole pair of the built-in world. Run: build/tests/odometry_benchmark.

#include <benchmark/benchmark.h>

#include <filesystem>

#include "core/image_io.h"
#include "localizer/reference.h"
#include "localizer/registration.h"
#include "localizer/run_io.h"
#include "localizer/synth/world.h"
#include "support/process_tuning.h"
#include "shared_data.h"

namespace spheremap {
namespace {

struct Pair {
  CameraModel camera;
  ImageU8 rgb[2];
  ImageF depth[2];
  bool ok = false;
};

// arg 0: livingroom1_micro frames 0 and 1; arg 1: the synthetic world, 0.3 m apart.
const Pair& GetPair(int which) {
  static const Pair pairs[2] = {
      [] {
        Pair p;
        const std::filesystem::path dir = testing::SharedDataDir("livingroom1_micro");
        if (dir.empty()) return p;
        auto run = localizer::OpenRun(dir);
        if (!run.ok() || run->frames.size() < 2) return p;
        p.camera = run->intrinsics.camera;
        for (int i = 0; i < 2; ++i) {
          auto rgb = LoadRgb(run->frames[i].rgb);
          auto depth = LoadDepth(run->frames[i].depth, run->intrinsics.depth_scale);
          if (!rgb.ok() || !depth.ok()) return p;
          p.rgb[i] = std::move(*rgb);
          p.depth[i] = std::move(*depth);
        }
        p.ok = true;
        return p;
      }(),
      [] {
        Pair p;
        const auto world = localizer::synth::World::Generate({});
        p.camera = CameraModel::Pinhole(640, 480, 500, 500, 319.5, 239.5);
        for (int i = 0; i < 2; ++i) {
          const auto r = world->Render(world->VehiclePose(35 + 0.3 * i, 2, 1.5), p.camera, {});
          p.rgb[i] = r.rgb;
          p.depth[i] = r.depth;
        }
        p.ok = true;
        return p;
      }()};
  return pairs[which];
}

bool Have(benchmark::State& state, const Pair& p) {
  if (!p.ok) {
    state.SkipWithError("SKIPPED: ../shared/data/livingroom1_micro is not present");
    return false;
  }
  state.SetLabel(state.range(0) == 0 ? "livingroom1_micro" : "synthetic");
  return true;
}

// What bench-peers uses for spheremap.
localizer::ReferenceOptions Options() {
  localizer::ReferenceOptions ro;
  ro.keep_rgb = false;
  ro.salient_points = 0;
  ro.max_salient = {40000, 10000, 2500};
  return ro;
}

void BM_PrepareReference(benchmark::State& state) {
  const Pair& p = GetPair(int(state.range(0)));
  if (!Have(state, p)) return;
  for (auto _ : state) benchmark::DoNotOptimize(localizer::PrepareReference(p.rgb[0], p.depth[0], p.camera, Options()));
}
BENCHMARK(BM_PrepareReference)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

// The saliency order of one level (range(1)) of the prepared reference alone.
void BM_SaliencyOrder(benchmark::State& state) {
  const Pair& p = GetPair(int(state.range(0)));
  if (!Have(state, p)) return;
  const auto prepared = localizer::PrepareReference(p.rgb[0], p.depth[0], p.camera, Options());
  const localizer::ReferenceLevel& lv = prepared->levels[size_t(state.range(1))];
  for (auto _ : state) benchmark::DoNotOptimize(localizer::SaliencyOrder(lv.intensity, lv.depth, lv.camera, Options().MaxSalientAt(int(state.range(1)))));
  state.counters["order"] = double(lv.saliency.size());
}
BENCHMARK(BM_SaliencyOrder)->Args({0, 0})->Args({0, 1})->Args({0, 2})->Args({1, 0})->Unit(benchmark::kMicrosecond);

void BM_ReferencePoints(benchmark::State& state) {
  const Pair& p = GetPair(int(state.range(0)));
  if (!Have(state, p)) return;
  const auto prepared = localizer::PrepareReference(p.rgb[0], p.depth[0], p.camera, Options());
  for (auto _ : state) benchmark::DoNotOptimize(localizer::RegistrationReference::FromPrepared(*prepared));
}
BENCHMARK(BM_ReferencePoints)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

void BM_CurrentFrame(benchmark::State& state) {
  const Pair& p = GetPair(int(state.range(0)));
  if (!Have(state, p)) return;
  for (auto _ : state) benchmark::DoNotOptimize(localizer::CurrentFrame::Build(p.rgb[1], p.camera, 3));
}
BENCHMARK(BM_CurrentFrame)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

void BM_Register(benchmark::State& state) {
  const Pair& p = GetPair(int(state.range(0)));
  if (!Have(state, p)) return;
  const auto prepared = localizer::PrepareReference(p.rgb[0], p.depth[0], p.camera, Options());
  const auto ref = localizer::RegistrationReference::FromPrepared(*prepared);
  const auto cur = localizer::CurrentFrame::Build(p.rgb[1], p.camera, 3);
  localizer::RegistrationOptions o;
  o.max_points = {40000, 10000, 2500};
  localizer::RegistrationResult r;
  for (auto _ : state) benchmark::DoNotOptimize(r = localizer::Register(*ref, *cur, SE3d(), o));
  state.counters["iterations"] = double(r.iterations[0] + r.iterations[1] + r.iterations[2]);
}
BENCHMARK(BM_Register)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

// A map sphere as the localiser's streamer receives it (1024x512 of the synthetic world, prepared
// as the map builder prepares key spheres: 4 levels, 120,000-pixel orders; the streamed channels:
// intensity, depth, saliency), decoded (arg 0) and turned into registration points (arg 1).
struct MapSphere {
  SphereHeader header;
  std::vector<mapstore::EncodedBlob> blobs;
  localizer::PreparedSphere prepared;
};
const MapSphere& GetMapSphere() {
  static const MapSphere m = [] {
    MapSphere m;
    const auto world = localizer::synth::World::Generate({});
    const CameraModel cam = CameraModel::Equirectangular(1024, 512);
    const auto r = world->Render(world->VehiclePose(35, 0, 2.0), cam, {});
    localizer::ReferenceOptions ro;
    ro.levels = 4;
    auto prepared = localizer::PrepareReference(r.rgb, r.depth, cam, ro);
    auto blobs = localizer::EncodeReference(*prepared, {});
    for (auto& b : *blobs) {
      if (b.channel == Channel::kIntensity || b.channel == Channel::kDepth || b.channel == Channel::kSaliency) {
        m.blobs.push_back(std::move(b));
      }
    }
    m.header.id = 1;
    m.header.camera = cam;
    m.header.num_levels = ro.levels;
    m.prepared = *localizer::DecodePreparedSphere(m.header, m.blobs);
    return m;
  }();
  return m;
}

void BM_MapSphere(benchmark::State& state) {
  const MapSphere& m = GetMapSphere();
  state.SetLabel(state.range(0) == 0 ? "decode" : "points");
  for (auto _ : state) {
    if (state.range(0) == 0) {
      benchmark::DoNotOptimize(localizer::DecodePreparedSphere(m.header, m.blobs));
    } else {
      benchmark::DoNotOptimize(localizer::RegistrationReference::FromPrepared(m.prepared));
    }
  }
}
BENCHMARK(BM_MapSphere)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace spheremap

// The malloc policy of the `spheremap` CLI, whose localiser and bench-peers these cases measure
// (without it, fresh pages of the megabyte outputs are most of FromPrepared's time).
int main(int argc, char** argv) {
  spheremap::support::TuneMallocForLargeBuffers();
  spheremap::support::UseOneMallocArena();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
