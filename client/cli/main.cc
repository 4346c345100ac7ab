// spheremap: the command-line tool. A table of subcommands, each a thin Run<Name> over the
// libraries (client/cli/*.cc); those that need libtorch (places) or the benchmarks' peers run in
// the sibling binaries spheremap-places and spheremap-bench (tool.h), with the same arguments.

#include "commands.h"
#include "tool.h"

namespace {

using namespace spheremap::cli;  // NOLINT: the command table

constexpr Command kCommands[] = {
    {"demo", nullptr, "end to end on the synthetic city: synth, build, serve, localise, figures", "spheremap-bench"},
    {"synth", RunSynth, "generate the synthetic city: a mapping run and query runs"},
    {"build", RunBuild, "build a map from an RGB-D run: odometry, key spheres, loop closure, pose graph"},
    {"export-trajectory", RunExportTrajectory, "the spheres' poses of a map as a TUM trajectory"},
    {"export-geojson", RunExportGeoJson, "the map's spheres, edges and tiles as GeoJSON in WGS84"},
    {"map-diff", RunMapDiff, "compare a re-mapped area with a map tile by tile; --apply as a new revision"},
    {"train-places", nullptr, "train the map's place recognition (a CNN per tile group) into the map", "spheremap-places"},
    {"relocalise", nullptr, "a pose from one image without a prior: place candidates + dense registration", "spheremap-places"},
    {"build-gt", RunBuildGt, "make a map from a run with known (ground-truth) poses"},
    {"inspect", RunInspect, "map info, tiles, sphere counts, sizes per channel, edges (file or server)"},
    {"export-cloud", RunExportCloud, "the map's 3-D points as a Draco (.drc) or PLY point cloud"},
    {"odometry", RunOdometry, "dense RGB-D odometry over a pinhole run, TUM trajectory out"},
    {"register", RunRegister, "one registration of a frame or sphere against a sphere or key-frame"},
    {"render", RunRender, "synthesise a camera view at any pose from the nearest spheres (file or server)"},
    {"localize", nullptr, "localise a pinhole or stereo run against a map file or a map served by spheremapd", "spheremap-places"},
    {"ingest", RunIngest, "upload a local map into a map served by spheremapd"},
    {"check", RunCheck, "verify a map file: SQLite integrity and every blob decoded against its sphere"},
    {"copy", RunCopy, "copy a map between backends (map file <-> PostgreSQL database), verified"},
    {"backup", RunBackup, "a consistent copy of a map file while spheremapd serves it (SQLite online backup)"},
    {"loadtest", RunLoadtest, "N streaming vehicles plus QueryNearest and GetSphere traffic against a spheremapd"},
    {"token", RunToken, "create bearer tokens (and their token-file lines) for spheremapd"},
    {"eval", RunEval, "ATE and RPE of a trajectory against ground truth (TUM definitions)"},
    {"bench-store", nullptr, "benchmark the map store: queries, open, codecs, ingest", "spheremap-bench"},
    {"bench-register", nullptr, "speed of one registration in the paper's configuration", "spheremap-bench"},
    {"bench-stream", nullptr, "remote localisation over shaped links: full levels and the lean stream, disk cache", "spheremap-bench"},
    {"bench-server", nullptr, "map server throughput and latency against bare gRPC", "spheremap-bench"},
    {"bench-stereo", nullptr, "stereo visual odometry over a rectified sequence: rate, drift", "spheremap-bench"},
    {"bench-places", nullptr, "place recognition and relocalisation without a prior on a query run", "spheremap-bench"},
    {"bench-peers", nullptr, "relative-pose accuracy and speed against OpenCV and Open3D", "spheremap-bench"},
    {"bench-fleet", nullptr, "SQLite and PostgreSQL, 1 and 3 replicas, concurrent clients, a replica killed, changes", "spheremap-bench"},
};

}  // namespace

int main(int argc, char** argv) {
  return RunTool("spheremap", "map database and localiser for augmented spheres",
                 kCommands, sizeof(kCommands) / sizeof(kCommands[0]), argc, argv);
}
