#pragma once
// Parsing of a --listen (spheremapd's, spheremap-web's): `HOST:PORT` with HOST an IPv4 address, `[IPv6]`, `localhost`
// or `*` / `0.0.0.0` / `[::]` (every interface), PORT 0..65535 (0 picks a free one). Anything else
// is InvalidArgument with the reason: no default port is assumed (gRPC would take 443) and no
// out-of-range port wraps to another.
// Thread-safety: reentrant.

#include <string>
#include <string_view>

#include "core/status.h"

namespace spheremap::server {

struct ListenAddress {
  std::string host;  // as given, brackets removed for IPv6
  int port = 0;
  bool loopback = false;  // 127.0.0.0/8, ::1 or localhost
  std::string ToGrpc() const;  // what grpc::ServerBuilder::AddListeningPort takes
};

Result<ListenAddress> ParseListenAddress(std::string_view text);

}  // namespace spheremap::server
