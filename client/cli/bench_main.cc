// spheremap-bench: the end-to-end demo (the server in-process) and the benchmarks, with their
// peers (OpenCV's rgbd module, Open3D). `spheremap <command>` runs them here (tool.h).

#include "commands.h"
#include "tool.h"

namespace {

using namespace spheremap::cli;  // NOLINT: the command table

constexpr Command kCommands[] = {
    {"demo", RunDemo, "end to end on the synthetic city: synth, build, serve, localise, figures"},
    {"bench-store", RunBenchStore, "benchmark the map store: queries, open, codecs, ingest"},
    {"bench-register", RunBenchRegister, "speed of one registration in the paper's configuration"},
    {"bench-stream", RunBenchStream, "remote localisation over shaped links: full levels and the lean stream, disk cache"},
    {"bench-server", RunBenchServer, "map server throughput and latency against bare gRPC"},
    {"bench-stereo", RunBenchStereo, "stereo visual odometry over a rectified sequence: rate, drift"},
    {"bench-places", RunBenchPlaces, "place recognition and relocalisation without a prior on a query run"},
    {"bench-peers", RunBenchPeers, "relative-pose accuracy and speed against OpenCV and Open3D"},
    {"bench-fleet", RunBenchFleet, "SQLite and PostgreSQL, 1 and 3 replicas, concurrent clients, a replica killed, changes"},
};

}  // namespace

int main(int argc, char** argv) {
  return RunTool("spheremap-bench", "the end-to-end demo and the benchmarks",
                 kCommands, sizeof(kCommands) / sizeof(kCommands[0]), argc, argv);
}
