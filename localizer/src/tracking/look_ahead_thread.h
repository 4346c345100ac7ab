#pragma once
// One thread for a whole run that does each frame's look-ahead (the next frame's loading, this
// frame's odometry reference) while the caller's thread registers. A std::async per frame started
// a thread every frame, and with it fresh thread-local scratch (the saliency order's and the
// registration's buffers, megabytes zeroed again each frame). The destructor runs what was
// submitted, then joins: declared after what the jobs use, it outlives every job.
// Thread-safety: Submit from one thread.

#include <condition_variable>
#include <functional>
#include <future>
#include <mutex>
#include <thread>

namespace spheremap::localizer {

template <typename T>
class LookAheadThread {
 public:
  LookAheadThread() : thread_([this] { Loop(); }) {}
  ~LookAheadThread() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  LookAheadThread(const LookAheadThread&) = delete;
  LookAheadThread& operator=(const LookAheadThread&) = delete;

  // One job at a time: the previous one's future has been waited for.
  std::future<T> Submit(std::function<T()> job) {
    std::packaged_task<T()> task(std::move(job));
    std::future<T> done = task.get_future();
    {
      std::lock_guard<std::mutex> lock(mu_);
      task_ = std::move(task);
      pending_ = true;
    }
    cv_.notify_all();
    return done;
  }

 private:
  void Loop() {
    for (;;) {
      std::packaged_task<T()> task;
      {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [&] { return stop_ || pending_; });
        if (!pending_) return;
        task = std::move(task_);
        pending_ = false;
      }
      task();
    }
  }

  std::mutex mu_;
  std::condition_variable cv_;
  std::packaged_task<T()> task_;
  bool pending_ = false, stop_ = false;
  std::thread thread_;  // last: started once the rest is constructed
};

}  // namespace spheremap::localizer
