#include "support/link_proxy.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <deque>
#include <list>
#include <mutex>
#include <random>
#include <thread>
#include <vector>

namespace spheremap::support {
namespace {

using Clock = std::chrono::steady_clock;
constexpr size_t kReadBytes = 16 << 10;  // shaping granularity: one read is one scheduled chunk

double Seconds(Clock::time_point t, Clock::time_point origin) {
  return std::chrono::duration<double>(t - origin).count();
}

void SetNonBlocking(int fd) { fcntl(fd, F_SETFL, fcntl(fd, F_GETFL, 0) | O_NONBLOCK); }

struct Chunk {
  double release_s;  // when it may be written to the far side
  std::string data;
  size_t written = 0;
};

// Data read from fd[from] waiting to be written to the other side.
struct Direction {
  std::deque<Chunk> queue;
  int64_t queued = 0;
  double last_release_s = 0;
  bool eof = false;       // the reading side closed its writing half
  bool shut = false;      // the writing side was shut down after the queue drained
};

struct Conn {
  int fd[2] = {-1, -1};  // 0: the client's side, 1: the server's side
  Direction dir[2];      // dir[k]: from fd[k] to fd[1 - k]; k = 0 is "up"
  bool dead = false;
};

}  // namespace

struct LinkProxy::Impl {
  int listen_fd = -1;
  int wake_fd = -1;
  int port = 0;
  sockaddr_storage target{};
  socklen_t target_len = 0;
  std::thread thread;
  Clock::time_point origin = Clock::now();

  mutable std::mutex mu;
  LinkProfile profile;
  LinkCounters counters;
  bool stop = false;

  // The loop thread only.
  std::list<Conn> conns;
  double link_free_s[2] = {0, 0};  // when each direction's serialiser is free
  std::mt19937_64 rng;

  void Loop();
  void Accept();
  void Read(Conn& c, int k, const LinkProfile& p, double now);
  void Write(Conn& c, int k, double now);
  static int64_t QueueBound(const LinkProfile& p) {
    if (!(p.rate_bps > 0)) return 4 << 20;
    return static_cast<int64_t>(p.rate_bps * p.delay_s / 8) + std::max<int64_t>(p.queue_bytes, kReadBytes);
  }
  static void Close(Conn& c) {
    for (int& fd : c.fd) {
      if (fd >= 0) close(fd);
      fd = -1;
    }
    c.dead = true;
  }
};

void LinkProxy::Impl::Accept() {
  for (;;) {
    const int client = accept(listen_fd, nullptr, nullptr);
    if (client < 0) return;
    const int server = socket(target.ss_family, SOCK_STREAM, 0);
    if (server < 0 || connect(server, reinterpret_cast<const sockaddr*>(&target), target_len) != 0) {
      close(client);
      if (server >= 0) close(server);
      continue;
    }
    const int one = 1, buffer = 128 << 10;
    for (int fd : {client, server}) {
      SetNonBlocking(fd);
      setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
      // Small kernel buffers on the proxy's side: the link's queue is the proxy's, not loopback's.
      setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &buffer, sizeof(buffer));
    }
    Conn c;
    c.fd[0] = client;
    c.fd[1] = server;
    conns.push_back(std::move(c));
    std::lock_guard<std::mutex> lock(mu);
    ++counters.connections;
  }
}

void LinkProxy::Impl::Read(Conn& c, int k, const LinkProfile& p, double now) {
  Direction& d = c.dir[k];
  char buf[kReadBytes];
  const ssize_t n = read(c.fd[k], buf, sizeof(buf));
  if (n == 0) {
    d.eof = true;
    return;
  }
  if (n < 0) {
    if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) Close(c);
    return;
  }
  double leave = now;
  if (p.rate_bps > 0) {
    link_free_s[k] = std::max(now, link_free_s[k]) + 8.0 * static_cast<double>(n) / p.rate_bps;
    leave = link_free_s[k];
  }
  double release = leave + p.delay_s;
  int64_t lost = 0;
  if (p.loss > 0) {
    std::uniform_real_distribution<double> u(0, 1);
    const int mss = std::max(1, p.mss);
    for (ssize_t off = 0; off < n; off += mss) lost += u(rng) < p.loss;
  }
  if (lost > 0) release += p.rto_s + 2 * p.delay_s;  // the retransmission; what follows waits behind it
  release = std::max(release, d.last_release_s);
  d.last_release_s = release;
  d.queue.push_back({release, std::string(buf, static_cast<size_t>(n))});
  d.queued += n;
  if (lost > 0) {
    std::lock_guard<std::mutex> lock(mu);
    counters.segments_lost += lost;
  }
}

void LinkProxy::Impl::Write(Conn& c, int k, double now) {
  Direction& d = c.dir[k];
  int64_t delivered = 0;
  while (!d.queue.empty() && d.queue.front().release_s <= now) {
    Chunk& ch = d.queue.front();
    const ssize_t n = send(c.fd[1 - k], ch.data.data() + ch.written, ch.data.size() - ch.written, MSG_NOSIGNAL);
    if (n < 0) {
      if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) Close(c);
      break;
    }
    ch.written += static_cast<size_t>(n);
    d.queued -= n;
    delivered += n;
    if (ch.written < ch.data.size()) break;  // the socket is full
    d.queue.pop_front();
  }
  if (delivered > 0) {
    std::lock_guard<std::mutex> lock(mu);
    (k == 0 ? counters.bytes_up : counters.bytes_down) += delivered;
  }
  if (!c.dead && d.eof && d.queue.empty() && !d.shut) {
    shutdown(c.fd[1 - k], SHUT_WR);
    d.shut = true;
  }
}

void LinkProxy::Impl::Loop() {
  std::vector<pollfd> fds;
  std::vector<std::pair<Conn*, int>> owner;  // per pollfd beyond the first two: its connection and side
  for (;;) {
    LinkProfile p;
    {
      std::lock_guard<std::mutex> lock(mu);
      if (stop) break;
      p = profile;
    }
    const int64_t bound = QueueBound(p);
    double now = Seconds(Clock::now(), origin);
    fds.assign({{listen_fd, POLLIN, 0}, {wake_fd, POLLIN, 0}});
    owner.clear();
    double next_s = now + 1.0;
    for (Conn& c : conns) {
      for (int side = 0; side < 2; ++side) {
        const Direction& from = c.dir[side];      // read from this side
        const Direction& to = c.dir[1 - side];    // written to this side
        short ev = 0;
        if (!from.eof && from.queued < bound) ev |= POLLIN;
        if (!to.queue.empty()) {
          if (to.queue.front().release_s <= now) {
            ev |= POLLOUT;
          } else {
            next_s = std::min(next_s, to.queue.front().release_s);
          }
        }
        fds.push_back({c.fd[side], ev, 0});
        owner.push_back({&c, side});
      }
    }
    const double wait_s = std::max(0.0, next_s - now);
    timespec ts{static_cast<time_t>(wait_s), static_cast<long>((wait_s - std::floor(wait_s)) * 1e9)};
    if (ppoll(fds.data(), fds.size(), &ts, nullptr) < 0 && errno != EINTR) break;
    if (fds[1].revents & POLLIN) {
      uint64_t v;
      (void)!read(wake_fd, &v, sizeof(v));
    }
    if (fds[0].revents & POLLIN) Accept();
    now = Seconds(Clock::now(), origin);
    for (size_t i = 2; i < fds.size(); ++i) {
      auto [c, side] = owner[i - 2];
      if (c->dead) continue;
      const short rev = fds[i].revents;
      if (rev & POLLERR) {
        Close(*c);
      } else if ((rev & (POLLIN | POLLHUP)) && (fds[i].events & POLLIN)) {
        Read(*c, side, p, now);
      } else if (rev & POLLHUP) {
        // This side is gone both ways and has nothing more to read: what waits for it is dropped.
        Direction& to = c->dir[1 - side];
        to.queued = 0;
        to.queue.clear();
        to.eof = to.shut = true;
      }
    }
    now = Seconds(Clock::now(), origin);
    for (Conn& c : conns) {
      for (int k = 0; k < 2 && !c.dead; ++k) Write(c, k, now);
      // Both ways finished (or a side failed): the connection is done.
      if (!c.dead && c.dir[0].shut && c.dir[1].shut) Close(c);
    }
    conns.remove_if([](const Conn& c) { return c.dead; });
  }
  for (Conn& c : conns) Close(c);
  conns.clear();
}

Result<std::unique_ptr<LinkProxy>> LinkProxy::Start(const std::string& target_host, int target_port,
                                                    const LinkProfile& profile) {
  if (!(profile.rate_bps >= 0) || !(profile.delay_s >= 0) || profile.delay_s > 10 || !(profile.loss >= 0) ||
      !(profile.loss < 1) || !(profile.rto_s >= 0) || profile.mss < 1 || profile.queue_bytes < 0) {
    return absl::InvalidArgumentError("LinkProxy: rate, delay (<= 10 s), loss in [0, 1), rto and mss must be sane");
  }
  if (target_port <= 0 || target_port > 65535) return absl::InvalidArgumentError("LinkProxy: bad target port");
  std::unique_ptr<LinkProxy> proxy(new LinkProxy());
  proxy->impl_ = std::make_unique<Impl>();
  Impl& impl = *proxy->impl_;
  impl.profile = profile;
  impl.rng.seed(profile.seed);

  addrinfo hints{}, *res = nullptr;
  hints.ai_socktype = SOCK_STREAM;
  if (getaddrinfo(target_host.c_str(), std::to_string(target_port).c_str(), &hints, &res) != 0 || !res) {
    return absl::InvalidArgumentError("LinkProxy: cannot resolve " + target_host);
  }
  std::memcpy(&impl.target, res->ai_addr, res->ai_addrlen);
  impl.target_len = res->ai_addrlen;
  freeaddrinfo(res);

  impl.listen_fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  const int one = 1;
  setsockopt(impl.listen_fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  socklen_t len = sizeof(addr);
  if (impl.listen_fd < 0 || bind(impl.listen_fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      listen(impl.listen_fd, 64) != 0 || getsockname(impl.listen_fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    const std::string why = std::strerror(errno);
    if (impl.listen_fd >= 0) close(impl.listen_fd);
    return absl::UnavailableError("LinkProxy: cannot listen on loopback: " + why);
  }
  SetNonBlocking(impl.listen_fd);
  impl.port = ntohs(addr.sin_port);
  impl.wake_fd = eventfd(0, EFD_NONBLOCK);
  if (impl.wake_fd < 0) {
    close(impl.listen_fd);
    return absl::UnavailableError("LinkProxy: eventfd failed");
  }
  impl.thread = std::thread([&impl] { impl.Loop(); });
  return proxy;
}

LinkProxy::~LinkProxy() {
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    impl_->stop = true;
  }
  const uint64_t one = 1;
  (void)!write(impl_->wake_fd, &one, sizeof(one));
  impl_->thread.join();
  close(impl_->listen_fd);
  close(impl_->wake_fd);
}

int LinkProxy::port() const { return impl_->port; }

void LinkProxy::SetProfile(const LinkProfile& profile) {
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    impl_->profile = profile;
  }
  const uint64_t one = 1;
  (void)!write(impl_->wake_fd, &one, sizeof(one));
}

LinkCounters LinkProxy::counters() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->counters;
}

}  // namespace spheremap::support
