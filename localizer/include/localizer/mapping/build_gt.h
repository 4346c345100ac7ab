#pragma once
// A map from a run whose poses are known (ground truth or an external trajectory): every frame
// (or every `stride`-th, or one per `min_spacing` metres) becomes a sphere with its reference data
// (mapstore channels), linked to the previous one by an odometry edge with the known relative pose.
// The real map builder, which estimates the poses, is localizer/mapping/builder.h.

#include "localizer/progress.h"
#include "localizer/reference.h"
#include "localizer/run_io.h"
#include "mapstore/map_store.h"

namespace spheremap::localizer {

struct BuildGtOptions {
  ReferenceOptions reference;
  EncodeOptions encode;
  int stride = 1;            // use every stride-th frame. Default 1.
  double min_spacing = 0.0;  // metres; skip frames closer than this to the last sphere. Default 0.
  int batch_size = 8;        // spheres per transaction. Default 8.
  int threads = 2;           // frames prepared in parallel. Default 2.
};

struct BuildGtSummary {
  int spheres = 0;
  int edges = 0;
  int64_t bytes = 0;  // encoded blob bytes written
  double seconds = 0;
};

Result<BuildGtSummary> BuildMapFromGroundTruth(const Run& run, mapstore::MapStore& store, const BuildGtOptions& options,
                                               const Progress& progress = nullptr);

}  // namespace spheremap::localizer
