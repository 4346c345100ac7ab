#pragma once
// The command table of the command-line tools. `spheremap` runs the user commands itself and hands
// the rest to a sibling binary in its directory (spheremap-places: learned place recognition, on
// libtorch; spheremap-bench: the demo and the benchmarks), so that a command links and loads only
// what it uses (`spheremap --help`, inspect or eval start in milliseconds instead of loading
// libtorch's ~300 libraries) while every command stays `spheremap <command>`.

#include <cstddef>

namespace spheremap::cli {

struct Command {
  const char* name;
  int (*run)(int argc, char** argv);  // null: run by `binary`
  const char* help;
  const char* binary = nullptr;       // the sibling binary that runs it (when run is null)
};

// Runs `argv[1]` from `commands`: its Run function with argv shifted by one (argv[0] is the
// command's name), or execs its sibling binary with the same arguments. No command, --help: the
// table. An unknown command: exit 2. A sibling that cannot be started: exit 1, saying where it
// was looked for.
int RunTool(const char* tool, const char* summary, const Command* commands, size_t count, int argc, char** argv);

}  // namespace spheremap::cli
