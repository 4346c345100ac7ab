#pragma once
// LinkProxy: a loopback TCP proxy that shapes what passes through it like a cellular link, for
// tests and benchmarks (issue 23): a rate, a one-way delay and a segment loss, each way.
//
//   auto link = LinkProxy::Start("127.0.0.1", server_port, {10e6, 0.040});  // 10 Mbit/s, 80 ms RTT
//   client connects to 127.0.0.1:(*link)->port()
//
// The model, per direction (client->server "up", server->client "down"):
// - rate: the bytes of every connection share one serialiser (one radio link): a chunk of n
//   bytes read at time t leaves the serialiser at max(t, when the previous one left) + 8 n / rate;
// - delay: it is delivered `delay_s` after it left the serialiser;
// - loss: each `mss`-byte segment is lost with probability `loss`; TCP retransmits it, so it and
//   everything after it on that connection arrive `rto_s` + one round trip later (head-of-line
//   blocking; the congestion window's shrinking after a loss is not modelled);
// - back-pressure: the proxy reads from a socket only while the bytes it holds for that
//   direction are under a queue bound (the link's bandwidth-delay product plus `queue_bytes`,
//   a router's buffer), so a sender sees the link's rate, not loopback's.
// One thread (epoll) serves every connection. Counters are exact; the shaping is good to the
// scheduler's timer resolution (~0.1 ms on Linux).
// Thread-safety: every method may be called from any thread.

#include <cstdint>
#include <memory>
#include <string>

#include "core/status.h"

namespace spheremap::support {

struct LinkProfile {
  double rate_bps = 0;        // bits per second each way; 0 = unshaped
  double delay_s = 0;         // one-way delay each way (round trip = 2 delay_s)
  double loss = 0;            // probability that an mss-byte segment is lost, in [0, 1)
  int mss = 1448;             // TCP segment payload (Ethernet MTU)
  double rto_s = 0.2;         // what a loss costs besides a round trip (Linux's minimum RTO)
  int64_t queue_bytes = 64 << 10;  // the link's buffer beyond its bandwidth-delay product
  uint64_t seed = 1;          // of the loss draws
};

struct LinkCounters {
  int64_t connections = 0;
  int64_t bytes_up = 0;    // client -> server, delivered
  int64_t bytes_down = 0;  // server -> client, delivered
  int64_t segments_lost = 0;
};

class LinkProxy {
 public:
  // Listens on 127.0.0.1 (an ephemeral port) and forwards each connection to target_host:target_port.
  static Result<std::unique_ptr<LinkProxy>> Start(const std::string& target_host, int target_port,
                                                  const LinkProfile& profile);
  ~LinkProxy();  // closes every connection and joins the thread

  int port() const;
  // Applies to data read from now on.
  void SetProfile(const LinkProfile& profile);
  LinkCounters counters() const;

  struct Impl;

 private:
  LinkProxy() = default;
  std::unique_ptr<Impl> impl_;
};

}  // namespace spheremap::support
