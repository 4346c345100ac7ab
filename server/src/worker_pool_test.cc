#include "worker_pool.h"

#include <gtest/gtest.h>

#include <chrono>
#include <condition_variable>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace spheremap::server {
namespace {

// A one-thread pool held on a gate while tasks queue, so that the order they run in is the
// pool's choice alone.
class Gate {
 public:
  void Wait() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [&] { return open_; });
  }
  void Open() {
    std::lock_guard<std::mutex> lock(mu_);
    open_ = true;
    cv_.notify_all();
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool open_ = false;
};

TEST(WorkerPool, InteractiveTasksRunBeforeQueuedBulkWork) {
  std::vector<std::string> order;
  std::mutex mu;
  Gate gate;
  {
    WorkerPool pool(1, 100);
    ASSERT_TRUE(pool.TrySubmit(Lane::kBulk, [&] { gate.Wait(); }));
    while (pool.queued() > 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));  // the worker holds it
    for (int i = 0; i < 3; ++i) {
      pool.Submit(Lane::kBulk, [&, i] {
        std::lock_guard<std::mutex> lock(mu);
        order.push_back("b" + std::to_string(i));
      });
    }
    for (int i = 0; i < 2; ++i) {
      ASSERT_TRUE(pool.TrySubmit(Lane::kInteractive, [&, i] {
        std::lock_guard<std::mutex> lock(mu);
        order.push_back("i" + std::to_string(i));
      }));
    }
    gate.Open();
  }  // the destructor runs what is queued
  EXPECT_EQ(order, (std::vector<std::string>{"i0", "i1", "b0", "b1", "b2"}));
}

TEST(WorkerPool, BulkWorkIsNotStarvedByInteractiveTasks) {
  std::vector<char> order;
  std::mutex mu;
  Gate gate;
  const int n = 3 * WorkerPool::kInteractiveStreak;
  {
    WorkerPool pool(1, 1000);
    ASSERT_TRUE(pool.TrySubmit(Lane::kBulk, [&] { gate.Wait(); }));
    while (pool.queued() > 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    for (int i = 0; i < 2; ++i) {
      pool.Submit(Lane::kBulk, [&] {
        std::lock_guard<std::mutex> lock(mu);
        order.push_back('b');
      });
    }
    for (int i = 0; i < n; ++i) {
      ASSERT_TRUE(pool.TrySubmit(Lane::kInteractive, [&] {
        std::lock_guard<std::mutex> lock(mu);
        order.push_back('i');
      }));
    }
    gate.Open();
  }
  // One bulk task after each streak of interactive ones while bulk work waits.
  std::string want(WorkerPool::kInteractiveStreak, 'i');
  want += 'b';
  want += std::string(WorkerPool::kInteractiveStreak, 'i');
  want += 'b';
  want += std::string(n - 2 * WorkerPool::kInteractiveStreak, 'i');
  EXPECT_EQ(std::string(order.begin(), order.end()), want);
}

TEST(WorkerPool, TheQueueBoundCountsBothLanesAndSubmitPassesIt) {
  Gate gate;
  WorkerPool pool(1, 2);
  ASSERT_TRUE(pool.TrySubmit(Lane::kBulk, [&] { gate.Wait(); }));
  while (pool.queued() > 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  EXPECT_TRUE(pool.TrySubmit(Lane::kBulk, [] {}));
  EXPECT_TRUE(pool.TrySubmit(Lane::kInteractive, [] {}));
  EXPECT_FALSE(pool.TrySubmit(Lane::kInteractive, [] {}));
  EXPECT_FALSE(pool.TrySubmit(Lane::kBulk, [] {}));
  pool.Submit(Lane::kBulk, [] {});  // must not be dropped
  EXPECT_EQ(pool.queued(), 3u);
  gate.Open();
}

TEST(WorkerPool, AThrowingTaskIsCountedAndTheWorkerGoesOn) {
  bool ran = false;
  {
    WorkerPool pool(1, 10);
    ASSERT_TRUE(pool.TrySubmit(Lane::kInteractive, [] { throw std::runtime_error("boom"); }));
    ASSERT_TRUE(pool.TrySubmit(Lane::kBulk, [&] { ran = true; }));
    while (pool.queued() > 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    EXPECT_EQ(pool.failed_tasks(), 1);
  }
  EXPECT_TRUE(ran);
}

}  // namespace
}  // namespace spheremap::server
