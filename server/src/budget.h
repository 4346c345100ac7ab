#pragma once
// A counted resource with a hard cap (concurrent streams, ingests, renders, buffered bytes): a call
// takes its share with TryTake before it starts, and over the cap is answered RESOURCE_EXHAUSTED at
// once instead of queueing. The share is returned when the Lease is destroyed. KeyedBudget is the
// same per key (per token).
// Thread-safety: every method may be called from any thread.

#include <atomic>
#include <cstdint>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <utility>

namespace spheremap::server {

class Budget {
 public:
  explicit Budget(int64_t cap) : cap_(cap) {}
  Budget(const Budget&) = delete;
  Budget& operator=(const Budget&) = delete;

  class Lease {
   public:
    Lease() = default;
    Lease(Lease&& o) noexcept : budget_(std::exchange(o.budget_, nullptr)), n_(std::exchange(o.n_, 0)) {}
    Lease& operator=(Lease&& o) noexcept {
      if (this != &o) {
        Release();
        budget_ = std::exchange(o.budget_, nullptr);
        n_ = std::exchange(o.n_, 0);
      }
      return *this;
    }
    ~Lease() { Release(); }
    void Release() {
      if (budget_) budget_->used_.fetch_sub(n_, std::memory_order_relaxed);
      budget_ = nullptr;
      n_ = 0;
    }
    explicit operator bool() const { return budget_ != nullptr; }
    // Takes `more`'s units into this lease (both of one budget, or this one empty): a stream that
    // takes its share piece by piece holds one lease.
    void Merge(Lease&& more) {
      if (!more.budget_) return;
      if (!budget_) budget_ = more.budget_;
      n_ += std::exchange(more.n_, 0);
      more.budget_ = nullptr;
    }

   private:
    friend class Budget;
    Lease(Budget* b, int64_t n) : budget_(b), n_(n) {}
    Budget* budget_ = nullptr;
    int64_t n_ = 0;
  };

  // A lease of n units, or nullopt when used + n would pass the cap.
  std::optional<Lease> TryTake(int64_t n = 1) {
    int64_t cur = used_.load(std::memory_order_relaxed);
    do {
      if (cur + n > cap_) return std::nullopt;
    } while (!used_.compare_exchange_weak(cur, cur + n, std::memory_order_relaxed));
    return Lease(this, n);
  }
  int64_t used() const { return used_.load(std::memory_order_relaxed); }
  int64_t cap() const { return cap_; }

 private:
  const int64_t cap_;
  std::atomic<int64_t> used_{0};
};

class KeyedBudget {
 public:
  explicit KeyedBudget(int64_t cap_per_key) : cap_(cap_per_key) {}

  class Lease {
   public:
    Lease() = default;
    Lease(Lease&& o) noexcept : owner_(std::exchange(o.owner_, nullptr)), key_(std::move(o.key_)) {}
    Lease& operator=(Lease&& o) noexcept {
      if (this != &o) {
        Release();
        owner_ = std::exchange(o.owner_, nullptr);
        key_ = std::move(o.key_);
      }
      return *this;
    }
    ~Lease() { Release(); }
    void Release() {
      if (!owner_) return;
      std::lock_guard<std::mutex> lock(owner_->mu_);
      auto it = owner_->used_.find(key_);
      if (it != owner_->used_.end() && --it->second == 0) owner_->used_.erase(it);
      owner_ = nullptr;
    }

   private:
    friend class KeyedBudget;
    Lease(KeyedBudget* o, std::string key) : owner_(o), key_(std::move(key)) {}
    KeyedBudget* owner_ = nullptr;
    std::string key_;
  };

  std::optional<Lease> TryTake(const std::string& key) {
    std::lock_guard<std::mutex> lock(mu_);
    int64_t& n = used_[key];
    if (n >= cap_) {
      if (n == 0) used_.erase(key);
      return std::nullopt;
    }
    ++n;
    return Lease(this, key);
  }
  int64_t cap() const { return cap_; }

 private:
  const int64_t cap_;
  std::mutex mu_;
  std::map<std::string, int64_t> used_;
};

}  // namespace spheremap::server
