// BlobCache: exact keys (a revision is a key of its own), least recently used out past the byte
// budget, and nothing returned for a store that was closed.

#include "sphere_payload.h"

#include "matchers.h"

namespace spheremap::server {
namespace {

std::shared_ptr<mapstore::MapStore> Store() {
  return std::shared_ptr<mapstore::MapStore>(*mapstore::MapStore::Open(mapstore::Options(), mapstore::kInMemoryPath));
}

std::shared_ptr<const std::string> Bytes(size_t n, char c) { return std::make_shared<const std::string>(n, c); }

TEST(BlobCache, KeysAreExactAndTheLeastRecentlyUsedGoFirst) {
  auto a = Store(), b = Store();
  BlobCache cache(1000);
  cache.Put(a, 1, Channel::kDepth, 0, 7, Bytes(200, 'x'));
  cache.Put(a, 1, Channel::kDepth, 0, 8, Bytes(200, 'y'));  // the next revision: its own entry
  cache.Put(b, 1, Channel::kDepth, 0, 7, Bytes(200, 'z'));  // another map
  ASSERT_NE(cache.Get(a.get(), 1, Channel::kDepth, 0, 7), nullptr);
  EXPECT_EQ(*cache.Get(a.get(), 1, Channel::kDepth, 0, 7), std::string(200, 'x'));
  EXPECT_EQ(*cache.Get(a.get(), 1, Channel::kDepth, 0, 8), std::string(200, 'y'));
  EXPECT_EQ(*cache.Get(b.get(), 1, Channel::kDepth, 0, 7), std::string(200, 'z'));
  EXPECT_EQ(cache.Get(a.get(), 1, Channel::kDepth, 1, 7), nullptr);  // another level
  EXPECT_EQ(cache.Get(a.get(), 1, Channel::kRgb, 0, 7), nullptr);    // another channel
  EXPECT_EQ(cache.bytes(), 600);
  // Used just now: a's revision 8 and b's; a's revision 7 was used first of the three.
  cache.Get(a.get(), 1, Channel::kDepth, 0, 8);
  cache.Get(b.get(), 1, Channel::kDepth, 0, 7);
  cache.Put(a, 2, Channel::kDepth, 0, 7, Bytes(200, 'w'));
  cache.Put(a, 3, Channel::kDepth, 0, 7, Bytes(200, 'v'));  // 1000 bytes: the budget
  cache.Put(a, 4, Channel::kDepth, 0, 7, Bytes(200, 'u'));  // over it: the oldest goes
  EXPECT_EQ(cache.Get(a.get(), 1, Channel::kDepth, 0, 7), nullptr);
  EXPECT_NE(cache.Get(a.get(), 1, Channel::kDepth, 0, 8), nullptr);
  EXPECT_LE(cache.bytes(), 1000);
  cache.Put(a, 5, Channel::kRgb, 0, 7, Bytes(400, 'r'));  // over a quarter of the budget: not kept
  EXPECT_EQ(cache.Get(a.get(), 5, Channel::kRgb, 0, 7), nullptr);
}

TEST(BlobCache, AClosedStoresEntriesAreNeverReturned) {
  BlobCache cache(1 << 20);
  auto a = Store();
  const mapstore::MapStore* address = a.get();
  cache.Put(a, 1, Channel::kDepth, 0, 1, Bytes(100, 'x'));
  ASSERT_NE(cache.Get(address, 1, Channel::kDepth, 0, 1), nullptr);
  a.reset();  // the map is closed (deleted); a new store could take its address
  EXPECT_EQ(cache.Get(address, 1, Channel::kDepth, 0, 1), nullptr);
  EXPECT_EQ(cache.bytes(), 0);
}

}  // namespace
}  // namespace spheremap::server
