// spheremap: the command-line tool. A table of subcommands, each a thin Run<Name> over the
// libraries (client/cli/*.cc).

#include <cstdio>
#include <cstring>
#include <string>

#include "commands.h"
#include "mapstore/process_tuning.h"

namespace {

struct Command {
  const char* name;
  int (*run)(int, char**);
  const char* help;
};

constexpr Command kCommands[] = {
    {"demo", spheremap::cli::RunDemo, "end to end on the synthetic city: synth, build, serve, localise, figures"},
    {"synth", spheremap::cli::RunSynth, "generate the synthetic city: a mapping run and query runs"},
    {"build", spheremap::cli::RunBuild, "build a map from an RGB-D run: odometry, key spheres, loop closure, pose graph"},
    {"export-trajectory", spheremap::cli::RunExportTrajectory, "the spheres' poses of a map as a TUM trajectory"},
    {"map-diff", spheremap::cli::RunMapDiff, "compare a re-mapped area with a map tile by tile; --apply as a new revision"},
    {"train-places", spheremap::cli::RunTrainPlaces, "train the map's place recognition (a CNN per tile group) into the map"},
    {"relocalise", spheremap::cli::RunRelocalise, "a pose from one image without a prior: place candidates + dense registration"},
    {"build-gt", spheremap::cli::RunBuildGt, "make a map from a run with known (ground-truth) poses"},
    {"inspect", spheremap::cli::RunInspect, "map info, tiles, sphere counts, sizes per channel, edges (file or server)"},
    {"export-cloud", spheremap::cli::RunExportCloud, "the map's 3-D points as a Draco (.drc) or PLY point cloud"},
    {"odometry", spheremap::cli::RunOdometry, "dense RGB-D odometry over a pinhole run, TUM trajectory out"},
    {"register", spheremap::cli::RunRegister, "one registration of a frame or sphere against a sphere or key-frame"},
    {"render", spheremap::cli::RunRender, "synthesise a camera view at any pose from the nearest spheres (file or server)"},
    {"localize", spheremap::cli::RunLocalize, "localise a pinhole or stereo run against a map served by spheremapd"},
    {"ingest", spheremap::cli::RunIngest, "upload a local map into a map served by spheremapd"},
    {"eval", spheremap::cli::RunEval, "ATE and RPE of a trajectory against ground truth (TUM definitions)"},
    {"bench-store", spheremap::cli::RunBenchStore, "benchmark the map store: queries, open, codecs, ingest"},
    {"bench-register", spheremap::cli::RunBenchRegister, "speed of one registration in the paper's configuration"},
    {"bench-server", spheremap::cli::RunBenchServer, "map server throughput and latency against bare gRPC"},
    {"bench-stereo", spheremap::cli::RunBenchStereo, "stereo visual odometry over a rectified sequence: rate, drift"},
    {"bench-places", spheremap::cli::RunBenchPlaces, "place recognition and relocalisation without a prior on a query run"},
    {"bench-peers", spheremap::cli::RunBenchPeers, "relative-pose accuracy and speed against OpenCV and Open3D"},
};

void Usage() {
  std::printf("spheremap — map database and localiser for augmented spheres\n\nusage: spheremap <command> [options]\n\n");
  for (const Command& c : kCommands) std::printf("  %-14s %s\n", c.name, c.help);
  std::printf("\n'spheremap <command> --help' describes a command's options.\n");
}

}  // namespace

int main(int argc, char** argv) {
  spheremap::mapstore::TuneMallocForLargeBuffers();
  spheremap::mapstore::UseOneMallocArena();
  spheremap::mapstore::TuneMutexesForProduction();
  if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h") || !std::strcmp(argv[1], "help")) {
    Usage();
    return argc < 2 ? 2 : 0;
  }
  for (const Command& c : kCommands) {
    if (std::string(argv[1]) == c.name) return c.run(argc - 1, argv + 1);
  }
  std::fprintf(stderr, "spheremap: unknown command '%s'\n\n", argv[1]);
  Usage();
  return 2;
}
