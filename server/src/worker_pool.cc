#include "worker_pool.h"

namespace spheremap::server {

WorkerPool::WorkerPool(int threads, size_t max_queue) : max_queue_(max_queue) {
  if (threads < 1) threads = 1;
  threads_.reserve(threads);
  for (int i = 0; i < threads; ++i) threads_.emplace_back([this] { Loop(); });
}

WorkerPool::~WorkerPool() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  for (auto& t : threads_) t.join();
}

bool WorkerPool::TrySubmit(Lane lane, std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stop_ || interactive_.size() + bulk_.size() >= max_queue_) return false;
    (lane == Lane::kInteractive ? interactive_ : bulk_).push_back(std::move(task));
  }
  cv_.notify_one();
  return true;
}

void WorkerPool::Submit(Lane lane, std::function<void()> task) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    (lane == Lane::kInteractive ? interactive_ : bulk_).push_back(std::move(task));
  }
  cv_.notify_one();
}

size_t WorkerPool::queued() const {
  std::lock_guard<std::mutex> lock(mu_);
  return interactive_.size() + bulk_.size();
}

void WorkerPool::Loop() {
  for (;;) {
    std::function<void()> task;
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [&] { return stop_ || !interactive_.empty() || !bulk_.empty(); });
      if (interactive_.empty() && bulk_.empty()) return;  // stop_ and drained
      const bool take_bulk = !bulk_.empty() && (interactive_.empty() || streak_ >= kInteractiveStreak);
      auto& queue = take_bulk ? bulk_ : interactive_;
      streak_ = take_bulk || bulk_.empty() ? 0 : streak_ + 1;
      task = std::move(queue.front());
      queue.pop_front();
    }
    // A task that throws must not take the worker (and the process) with it: handlers guard their
    // own work (guard.h) and answer the call; this catches what is left.
    try {
      task();
    } catch (...) {
      failed_tasks_.fetch_add(1, std::memory_order_relaxed);
    }
  }
}

}  // namespace spheremap::server
