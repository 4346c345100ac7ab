#pragma once
// The rate at which a stream's link takes its writes (server/stream_planner.h LinkEstimate): the
// bytes of the writes completed in the last window_s over the time those writes were in flight.
// A write that the transport takes at once (a link with room) counts its bytes and almost no
// time, so the rate is that of the link only while writes wait on it, which is when it matters.
// Times are seconds on any monotonic clock. Thread-safety: none (the stream's lock guards it).

#include <cstdint>
#include <deque>

namespace spheremap::server {

class LinkRate {
 public:
  // Defaults: 2 s of writes; a rate once 64 KiB were written in them.
  explicit LinkRate(double window_s = 2.0, int64_t min_bytes = int64_t(64) << 10)
      : window_s_(window_s), min_bytes_(min_bytes) {}

  // A write of `bytes` started at start_s and completed at done_s.
  void Written(double start_s, double done_s, int64_t bytes) {
    const double busy = done_s > start_s ? done_s - start_s : 0.0;
    samples_.push_back({done_s, busy, bytes});
    busy_s_ += busy;
    bytes_ += bytes;
    while (samples_.size() > kMaxSamples) Pop();
  }

  // Bytes a second at now_s; 0 when fewer than min_bytes were written in the window.
  double BytesPerSecond(double now_s) {
    while (!samples_.empty() && samples_.front().done_s < now_s - window_s_) Pop();
    if (bytes_ < min_bytes_) return 0;
    return static_cast<double>(bytes_) / (busy_s_ > 1e-6 ? busy_s_ : 1e-6);
  }

 private:
  struct Sample {
    double done_s;
    double busy_s;
    int64_t bytes;
  };
  static constexpr size_t kMaxSamples = 4096;
  void Pop() {
    busy_s_ -= samples_.front().busy_s;
    bytes_ -= samples_.front().bytes;
    samples_.pop_front();
    if (samples_.empty()) busy_s_ = 0, bytes_ = 0;
  }
  double window_s_;
  int64_t min_bytes_;
  std::deque<Sample> samples_;
  double busy_s_ = 0;
  int64_t bytes_ = 0;
};

}  // namespace spheremap::server
