#include "server/listen_address.h"

#include <arpa/inet.h>

#include <charconv>

namespace spheremap::server {

std::string ListenAddress::ToGrpc() const {
  const bool v6 = host.find(':') != std::string::npos;
  return (v6 ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

Result<ListenAddress> ParseListenAddress(std::string_view text) {
  const std::string shown(text);
  const size_t colon = text.rfind(':');
  if (colon == std::string_view::npos) {
    return absl::InvalidArgumentError("--listen '" + shown + "' has no port: give HOST:PORT (e.g. 127.0.0.1:50051)");
  }
  std::string_view host = text.substr(0, colon);
  const std::string_view port_text = text.substr(colon + 1);
  int port = -1;
  const auto [end, ec] = std::from_chars(port_text.data(), port_text.data() + port_text.size(), port);
  if (port_text.empty() || ec != std::errc() || end != port_text.data() + port_text.size() || port < 0 || port > 65535) {
    return absl::InvalidArgumentError("--listen '" + shown + "': the port must be a number in 0..65535");
  }
  ListenAddress out;
  out.port = port;
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') {
    out.host = std::string(host.substr(1, host.size() - 2));
    in6_addr a6{};
    if (inet_pton(AF_INET6, out.host.c_str(), &a6) != 1) {
      return absl::InvalidArgumentError("--listen '" + shown + "': '" + out.host + "' is not an IPv6 address");
    }
    out.loopback = IN6_IS_ADDR_LOOPBACK(&a6);
    return out;
  }
  if (host == "*") host = "0.0.0.0";
  out.host = std::string(host);
  if (host == "localhost") {
    out.host = "127.0.0.1";  // resolved here: "localhost" may also name ::1, and gRPC would bind both
    out.loopback = true;
    return out;
  }
  in_addr a4{};
  if (host.empty() || inet_pton(AF_INET, out.host.c_str(), &a4) != 1) {
    return absl::InvalidArgumentError("--listen '" + shown + "': '" + out.host +
                                      "' is not an IPv4 address, [IPv6], localhost or *");
  }
  out.loopback = (ntohl(a4.s_addr) >> 24) == 127;
  return out;
}

}  // namespace spheremap::server
