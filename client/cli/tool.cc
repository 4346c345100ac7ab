#include "tool.h"

#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "support/process_tuning.h"

namespace spheremap::cli {
namespace {

void Usage(const char* tool, const char* summary, const Command* commands, size_t count) {
  std::printf("%s — %s\n\nusage: %s <command> [options]\n\n", tool, summary, tool);
  for (size_t i = 0; i < count; ++i) std::printf("  %-18s %s\n", commands[i].name, commands[i].help);
  std::printf("\n'%s <command> --help' describes a command's options.\n", tool);
}

// The directory of this process's binary (where its siblings are installed).
std::filesystem::path OwnDirectory(const char* argv0) {
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) return self.parent_path();
  return std::filesystem::absolute(argv0, ec).parent_path();
}

int Exec(const Command& c, int argc, char** argv) {
  const std::string path = (OwnDirectory(argv[0]) / c.binary).string();
  std::vector<char*> args;
  args.push_back(const_cast<char*>(path.c_str()));
  for (int i = 1; i < argc; ++i) args.push_back(argv[i]);
  args.push_back(nullptr);
  std::fflush(stdout);
  execv(path.c_str(), args.data());
  std::fprintf(stderr, "spheremap: '%s' is run by %s, which could not be started (%s): %s\n", c.name, c.binary,
               path.c_str(), std::strerror(errno));
  return 1;
}

}  // namespace

int RunTool(const char* tool, const char* summary, const Command* commands, size_t count, int argc, char** argv) {
  if (argc >= 2 && !std::strcmp(argv[1], "--version")) {
    std::printf("%s %s\n", tool, SPHEREMAP_VERSION);
    return 0;
  }
  if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h") || !std::strcmp(argv[1], "help")) {
    Usage(tool, summary, commands, count);
    return argc < 2 ? 2 : 0;
  }
  for (size_t i = 0; i < count; ++i) {
    const Command& c = commands[i];
    if (std::strcmp(argv[1], c.name) != 0) continue;
    if (!c.run) return Exec(c, argc, argv);
    support::TuneMallocForLargeBuffers();
    support::UseOneMallocArena();
    support::TuneMutexesForProduction();
    return c.run(argc - 1, argv + 1);
  }
  std::fprintf(stderr, "%s: unknown command '%s'\n\n", tool, argv[1]);
  Usage(tool, summary, commands, count);
  return 2;
}

}  // namespace spheremap::cli
