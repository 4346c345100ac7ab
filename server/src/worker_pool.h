#pragma once
// A fixed pool of threads with a bounded queue: the server's database work runs here, never on
// gRPC's own callback threads. TrySubmit refuses (returns false) when the queue is full, so an
// overloaded server answers RESOURCE_EXHAUSTED at once instead of queueing without bound.
// Two lanes: interactive tasks (a unary request somebody waits for) run before bulk tasks (the next
// sphere of a stream or a download, an ingest commit), so that a query is not queued behind the
// streaming of a fleet; after kInteractiveStreak interactive tasks in a row with bulk work waiting,
// one bulk task runs, so bulk work is slowed under load but never starved.
// Thread-safety: every method may be called from any thread.

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

namespace spheremap::server {

enum class Lane { kInteractive, kBulk };

class WorkerPool {
 public:
  static constexpr int kInteractiveStreak = 8;

  WorkerPool(int threads, size_t max_queue);
  ~WorkerPool();  // runs what is queued, then joins
  WorkerPool(const WorkerPool&) = delete;
  WorkerPool& operator=(const WorkerPool&) = delete;

  // The queue bound counts both lanes.
  bool TrySubmit(Lane lane, std::function<void()> task);
  // Submits even past the queue bound (work that must not be dropped: a stream's next step).
  void Submit(Lane lane, std::function<void()> task);
  size_t queued() const;  // both lanes
  int threads() const { return static_cast<int>(threads_.size()); }
  // Tasks that ended by an exception (caught: the worker goes on).
  int64_t failed_tasks() const { return failed_tasks_.load(std::memory_order_relaxed); }

 private:
  void Loop();

  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> interactive_;
  std::deque<std::function<void()>> bulk_;
  int streak_ = 0;  // interactive tasks taken in a row while bulk work waited
  size_t max_queue_;
  bool stop_ = false;
  std::atomic<int64_t> failed_tasks_{0};
  std::vector<std::thread> threads_;
};

}  // namespace spheremap::server
