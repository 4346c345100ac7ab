// spheremap token create --scope read,localize --maps city [--json]
//
// A new bearer token for spheremapd and the line to append to the server's token file (the file
// keeps only the token's SHA-256; the token itself is printed once, here). Then SIGHUP the server
// or restart it.
#include <iostream>

#include "absl/strings/str_split.h"

#include "cli_util.h"
#include "commands.h"
#include "server/auth.h"

namespace spheremap::cli {

int RunToken(int argc, char** argv) {
  CLI::App app{"Bearer tokens for spheremapd (server/auth.h)."};
  app.name("spheremap token");
  app.require_subcommand(1);
  CLI::App* create = app.add_subcommand("create", "a new token and its token-file entry");
  std::string scopes_text, maps_text = "*";
  CommonFlags flags;
  create->add_option("--scope", scopes_text, "comma-separated: read, localize, ingest, admin")->required();
  create->add_option("--maps", maps_text, "comma-separated map names the token may use, or *")->capture_default_str();
  AddCommonFlags(*create, &flags, "print {\"token\", \"entry\"} as JSON");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  auto scopes = server::ParseScopes(scopes_text);
  if (!scopes.ok()) return Fail(scopes.status(), "token create --scope");
  const std::vector<std::string> maps = absl::StrSplit(maps_text, ',');
  auto token = server::CreateToken(*scopes, maps);
  if (!token.ok()) return Fail(token.status(), "token create");
  if (flags.json) {
    PrintJson({{"token", token->token}, {"entry", token->entry}});
  } else {
    std::cout << "token: " << token->token << "\n"
              << "append to the server's token file (--tokens), then SIGHUP or restart it:\n"
              << token->entry << "\n";
  }
  return 0;
}

}  // namespace spheremap::cli
