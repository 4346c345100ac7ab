#include "server_flags.h"

#include <cstdlib>

namespace spheremap::cli {

void AddServerFlags(CLI::App& app, ServerFlags* f, const std::string& server_help, bool required) {
  auto* s = app.add_option("--server", f->server, server_help);
  if (required) s->required();
  app.add_option("--token", f->token, "bearer token for the server (default: $SPHEREMAP_TOKEN)");
  app.add_option("--ca", f->ca, "TLS: the CA certificate (PEM) that signed the server's certificate")
      ->check(CLI::ExistingFile);
  app.add_flag("--tls", f->tls, "TLS with the system's root certificates");
  app.add_option("--client-cert", f->client_cert, "mTLS: this client's certificate (PEM)")->check(CLI::ExistingFile);
  app.add_option("--client-key", f->client_key, "mTLS: this client's key (PEM)")->check(CLI::ExistingFile);
  app.add_option("--tls-server-name", f->server_name, "TLS: the name on the server's certificate, when not the host");
}

void ApplyServerFlags(const ServerFlags& f, client::ClientOptions* co) {
  if (!f.server.empty()) co->address = f.server;
  co->token = f.token;
  if (co->token.empty()) {
    if (const char* env = std::getenv("SPHEREMAP_TOKEN")) co->token = env;
  }
  co->ca_file = f.ca;
  co->tls = f.tls;
  co->client_cert_file = f.client_cert;
  co->client_key_file = f.client_key;
  co->tls_server_name = f.server_name;
}

}  // namespace spheremap::cli
