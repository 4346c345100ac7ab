// spheremap-places: the commands that run the learned place recognition (libtorch): train-places,
// relocalise, localize. `spheremap <command>` runs them here (tool.h).

#include "commands.h"
#include "tool.h"

namespace {

using namespace spheremap::cli;  // NOLINT: the command table

constexpr Command kCommands[] = {
    {"train-places", RunTrainPlaces, "train the map's place recognition (a CNN per tile group) into the map"},
    {"relocalise", RunRelocalise, "a pose from one image without a prior: place candidates + dense registration"},
    {"localize", RunLocalize, "localise a pinhole or stereo run against a map file or a map served by spheremapd"},
};

}  // namespace

int main(int argc, char** argv) {
  return RunTool("spheremap-places", "learned place recognition: training, relocalisation, localisation",
                 kCommands, sizeof(kCommands) / sizeof(kCommands[0]), argc, argv);
}
