#pragma once
// Writes the synthetic world's runs in the TUM-like layout of docs/CONVENTIONS.md:
//   OUT/mapping/   equirectangular RGB-D spheres along the loop route (+ an overlap past the
//                  start, for loop closure), ground-truth poses, and ins.txt: the poses a
//                  simulated GNSS-aided INS reported (synth/ins.h; the builder's priors)
//   OUT/queryK/    a pinhole RGB-D camera (+ the right image of a stereo pair) driving a
//                  different path: lane offset, an overtaking manoeuvre around a slower car,
//                  another speed, other lighting, moving cars and pedestrians
//   OUT/synth.txt  the options used, for reproducibility

#include <filesystem>
#include <functional>
#include <string>

#include "localizer/progress.h"
#include "localizer/synth/ins.h"
#include "localizer/synth/world.h"
#include "core/status.h"

namespace spheremap::localizer::synth {

struct MappingRunOptions {
  int width = 1024, height = 512;  // sphere size
  double spacing = 2.0;            // metres between spheres along the route
  double offset = 3.0;             // lateral offset right of the centreline (metres)
  double height_m = 2.2;           // rig height
  double overlap = 40.0;           // metres driven past the start
  double length = 0;               // metres mapped from the start; 0 = the loop plus the overlap
  double speed = 8.0;              // m/s, sets the time stamps
  double depth_scale = 500.0;      // PNG value per metre: 2 mm steps, up to 131 m
  bool traffic = false;            // moving objects in the mapping run
  double intensity_noise_sigma = 0.5;
  Lighting lighting;
};

struct QueryRunOptions {
  CameraModel camera = CameraModel::Pinhole(640, 480, 500, 500, 319.5, 239.5);
  double fps = 10;
  double speed = 10.0;          // m/s
  double start = 10.0;          // arc length where the query starts (metres)
  double length = 0;            // metres driven; 0 = one loop
  double offset = 2.0;          // lane offset right of the centreline (the mapping run uses 3.0)
  double height_m = 1.5;        // camera height
  bool overtake = true;         // swing to `overtake_offset` to pass a slower car
  double overtake_offset = 0.0;
  double stereo_baseline = 0.5; // metres; 0 writes no right images
  double depth_scale = 1000.0;  // PNG value per metre (millimetres)
  bool traffic = true;          // oncoming cars and pedestrians
  double intensity_noise_sigma = 1.0;
  double inverse_depth_noise_sigma = 0.0;
  Lighting lighting = [] {
    Lighting l;
    l.gain = 0.85;
    l.bias = 8;
    l.sun_azimuth_deg = 200;
    l.sun_elevation_deg = 35;
    l.cloud_shadow = 0.5;
    return l;
  }();
};

struct SynthOptions {
  WorldOptions world;
  MappingRunOptions mapping;
  QueryRunOptions query;
  int query_runs = 1;  // query K > 0 shifts the start and lighting a little
  InsOptions ins;      // the mapping rig's navigation unit (mapping/ins.txt)
  int threads = 2;
};

struct SynthSummary {
  int spheres = 0;
  int query_frames = 0;
  double route_length_m = 0;
  double seconds = 0;
};

Result<SynthSummary> WriteSynthRuns(const SynthOptions& options, const std::filesystem::path& out,
                                    const localizer::Progress& progress = nullptr);

// The traffic of query run k (deterministic).
Traffic QueryTraffic(const World& world, const QueryRunOptions& q, uint32_t seed);
// Lateral offset of the query path at arc length s (overtaking manoeuvre included).
double QueryOffset(const QueryRunOptions& q, double s, double s_begin);

}  // namespace spheremap::localizer::synth
