#pragma once
// The flags of every command that talks to spheremapd: --server, --token (or SPHEREMAP_TOKEN),
// --ca (TLS with that CA), --tls (TLS with the system's roots), --client-cert/--client-key (mTLS),
// --tls-server-name. One place, so every client command authenticates the same way.

#include <string>

#include <CLI/CLI.hpp>

#include "client/map_client.h"
#include "core/status.h"

namespace spheremap::cli {

struct ServerFlags {
  std::string server;
  std::string token;
  std::string ca;
  bool tls = false;
  std::string client_cert, client_key, server_name;
};

// `server_help` describes --server for the command; `required` makes it mandatory.
void AddServerFlags(CLI::App& app, ServerFlags* flags, const std::string& server_help, bool required = false);
// After parsing: the address and credentials into `co` (the token from SPHEREMAP_TOKEN when
// --token is not given).
void ApplyServerFlags(const ServerFlags& flags, client::ClientOptions* co);

}  // namespace spheremap::cli
