// Google Benchmark cases of the synthetic world's renderer (2 threads, as `spheremap synth`).

#include <benchmark/benchmark.h>

#include "localizer/synth/world.h"

namespace spheremap {
namespace {

void BM_RenderSphere(benchmark::State& state) {
  static const auto world = localizer::synth::World::Generate({});
  const int w = int(state.range(0));
  localizer::synth::RenderOptions o;
  o.threads = int(state.range(1));
  for (auto _ : state) {
    benchmark::DoNotOptimize(world->Render(world->VehiclePose(35, 3, 2.2), CameraModel::Equirectangular(w, w / 2), o));
  }
}
BENCHMARK(BM_RenderSphere)->Args({1024, 1})->Args({1024, 2})->Args({2048, 2})->Unit(benchmark::kMillisecond)->UseRealTime();

void BM_RenderPinhole(benchmark::State& state) {
  static const auto world = localizer::synth::World::Generate({});
  localizer::synth::RenderOptions o;
  const CameraModel cam = CameraModel::Pinhole(640, 480, 500, 500, 319.5, 239.5);
  for (auto _ : state) benchmark::DoNotOptimize(world->Render(world->VehiclePose(35, 2, 1.5), cam, o));
}
BENCHMARK(BM_RenderPinhole)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace
}  // namespace spheremap

BENCHMARK_MAIN();
