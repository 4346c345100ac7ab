// The link model measured: rate within +-20%, the delay, loss that costs time but no byte, and
// one rate shared by the connections.
#include "support/link_proxy.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cstring>
#include <functional>
#include <string>
#include <thread>
#include <vector>

namespace spheremap::support {
namespace {

using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

// A loopback server that runs `serve(fd)` for each of `connections` accepted connections.
class TestServer {
 public:
  TestServer(int connections, std::function<void(int)> serve) {
    fd_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    socklen_t len = sizeof(a);
    EXPECT_EQ(bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
    EXPECT_EQ(listen(fd_, 8), 0);
    getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
    port_ = ntohs(a.sin_port);
    thread_ = std::thread([this, connections, serve] {
      std::vector<std::thread> workers;
      for (int i = 0; i < connections; ++i) {
        const int c = accept(fd_, nullptr, nullptr);
        if (c < 0) break;
        workers.emplace_back([c, serve] {
          serve(c);
          close(c);
        });
      }
      for (auto& w : workers) w.join();
    });
  }
  ~TestServer() {
    thread_.join();
    close(fd_);
  }
  int port() const { return port_; }

 private:
  int fd_ = -1, port_ = 0;
  std::thread thread_;
};

int Connect(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<uint16_t>(port));
  EXPECT_EQ(connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a)), 0);
  return fd;
}

bool SendAll(int fd, const std::string& s) {
  for (size_t off = 0; off < s.size();) {
    const ssize_t n = send(fd, s.data() + off, s.size() - off, MSG_NOSIGNAL);
    if (n <= 0) return false;
    off += static_cast<size_t>(n);
  }
  return true;
}

std::string ReadAll(int fd, size_t want) {
  std::string out;
  char buf[65536];
  while (out.size() < want) {
    const ssize_t n = read(fd, buf, std::min(sizeof(buf), want - out.size()));
    if (n <= 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  return out;
}

// The proxy counts a write once it returns, which may be after the reader has the bytes.
LinkCounters SettledCounters(const LinkProxy& link, int64_t down, int64_t up) {
  const auto t0 = Clock::now();
  LinkCounters c = link.counters();
  while ((c.bytes_down < down || c.bytes_up < up) && Since(t0) < 2.0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    c = link.counters();
  }
  return c;
}

std::string Pattern(size_t n, uint32_t seed) {
  std::string s(n, '\0');
  for (size_t i = 0; i < n; ++i) {
    seed = seed * 1664525u + 1013904223u;
    s[i] = static_cast<char>(seed >> 24);
  }
  return s;
}

TEST(LinkProxyTest, DownstreamRateIsTheProfileWithinTwentyPercent) {
  const std::string payload = Pattern(1250000, 1);  // 10 Mbit
  TestServer server(1, [&](int fd) {
    ReadAll(fd, 1);  // the client's request
    SendAll(fd, payload);
  });
  LinkProfile p;
  p.rate_bps = 10e6;
  p.delay_s = 0.02;
  auto link = LinkProxy::Start("127.0.0.1", server.port(), p);
  ASSERT_TRUE(link.ok()) << link.status();
  const int fd = Connect((*link)->port());
  const auto t0 = Clock::now();
  ASSERT_TRUE(SendAll(fd, "x"));
  const std::string got = ReadAll(fd, payload.size());
  const double s = Since(t0);
  close(fd);
  EXPECT_EQ(got, payload);
  // 1 s of serialisation plus a round trip.
  const double rate = 8.0 * static_cast<double>(payload.size()) / (s - 2 * p.delay_s);
  EXPECT_GT(rate, 0.8 * p.rate_bps) << s << " s";
  EXPECT_LT(rate, 1.2 * p.rate_bps) << s << " s";
  const LinkCounters c = SettledCounters(**link, static_cast<int64_t>(payload.size()), 1);
  EXPECT_EQ(c.bytes_down, static_cast<int64_t>(payload.size()));
  EXPECT_EQ(c.bytes_up, 1);
}

TEST(LinkProxyTest, UpstreamRateIsTheProfileWithinTwentyPercent) {
  const std::string payload = Pattern(500000, 2);  // 4 Mbit
  std::string received;
  TestServer server(1, [&](int fd) {
    received = ReadAll(fd, payload.size());
    SendAll(fd, "k");
  });
  LinkProfile p;
  p.rate_bps = 4e6;
  p.delay_s = 0.01;
  auto link = LinkProxy::Start("127.0.0.1", server.port(), p);
  ASSERT_TRUE(link.ok());
  const int fd = Connect((*link)->port());
  const auto t0 = Clock::now();
  ASSERT_TRUE(SendAll(fd, payload));
  EXPECT_EQ(ReadAll(fd, 1), "k");
  const double s = Since(t0);
  close(fd);
  EXPECT_EQ(received, payload);
  const double rate = 8.0 * static_cast<double>(payload.size()) / (s - 2 * p.delay_s);
  EXPECT_GT(rate, 0.8 * p.rate_bps) << s;
  EXPECT_LT(rate, 1.2 * p.rate_bps) << s;
}

TEST(LinkProxyTest, RoundTripIsTwiceTheDelay) {
  TestServer server(1, [](int fd) {
    for (int i = 0; i < 5; ++i) {
      if (ReadAll(fd, 1).size() != 1 || !SendAll(fd, "p")) return;
    }
  });
  LinkProfile p;
  p.delay_s = 0.04;
  auto link = LinkProxy::Start("127.0.0.1", server.port(), p);
  ASSERT_TRUE(link.ok());
  const int fd = Connect((*link)->port());
  for (int i = 0; i < 5; ++i) {
    const auto t0 = Clock::now();
    ASSERT_TRUE(SendAll(fd, "q"));
    ASSERT_EQ(ReadAll(fd, 1), "p");
    const double rtt = Since(t0);
    EXPECT_GT(rtt, 0.08 * 0.95);
    EXPECT_LT(rtt, 0.08 * 1.2);
  }
  close(fd);
}

TEST(LinkProxyTest, LossCostsTimeButNoByte) {
  const std::string payload = Pattern(400000, 3);
  auto transfer = [&](double loss, LinkCounters* counters) {
    TestServer server(1, [&](int fd) {
      ReadAll(fd, 1);
      SendAll(fd, payload);
    });
    LinkProfile p;
    p.rate_bps = 20e6;
    p.delay_s = 0.01;
    p.loss = loss;
    p.seed = 5;
    auto link = LinkProxy::Start("127.0.0.1", server.port(), p);
    EXPECT_TRUE(link.ok());
    const int fd = Connect((*link)->port());
    const auto t0 = Clock::now();
    SendAll(fd, "x");
    EXPECT_EQ(ReadAll(fd, payload.size()), payload);
    const double s = Since(t0);
    close(fd);
    *counters = (*link)->counters();
    return s;
  };
  LinkCounters clean, lossy;
  const double t_clean = transfer(0, &clean);
  const double t_lossy = transfer(0.03, &lossy);  // ~8 of 277 segments
  EXPECT_EQ(clean.segments_lost, 0);
  EXPECT_GT(lossy.segments_lost, 0);
  EXPECT_GT(t_lossy, t_clean + 0.2) << t_clean << " " << t_lossy;  // at least one retransmission timeout
}

TEST(LinkProxyTest, ConnectionsShareOneRate) {
  const std::string payload = Pattern(625000, 4);  // 5 Mbit each, 10 Mbit in all
  TestServer server(2, [&](int fd) {
    ReadAll(fd, 1);
    SendAll(fd, payload);
  });
  LinkProfile p;
  p.rate_bps = 10e6;
  auto link = LinkProxy::Start("127.0.0.1", server.port(), p);
  ASSERT_TRUE(link.ok());
  const auto t0 = Clock::now();
  std::vector<std::thread> clients;
  for (int i = 0; i < 2; ++i) {
    clients.emplace_back([&] {
      const int fd = Connect((*link)->port());
      SendAll(fd, "x");
      EXPECT_EQ(ReadAll(fd, payload.size()).size(), payload.size());
      close(fd);
    });
  }
  for (auto& c : clients) c.join();
  const double s = Since(t0);
  EXPECT_GT(s, 0.8);
  EXPECT_LT(s, 1.25);
  EXPECT_EQ((*link)->counters().connections, 2);
}

TEST(LinkProxyTest, RefusesAnInsaneProfile) {
  LinkProfile p;
  p.loss = 1.0;
  EXPECT_EQ(LinkProxy::Start("127.0.0.1", 1, p).status().code(), absl::StatusCode::kInvalidArgument);
  p = LinkProfile();
  p.delay_s = -1;
  EXPECT_EQ(LinkProxy::Start("127.0.0.1", 1, p).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(LinkProxy::Start("127.0.0.1", 0, LinkProfile()).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace spheremap::support
