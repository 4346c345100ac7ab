// proto::BlobSplitter and proto::BlobAssembler: a round trip over chunk sizes (blobs larger and
// smaller than a chunk, empty ones, shared messages), and what a hostile sender can do: gaps,
// duplicates, a chunk past its total size, an oversize total size, a blob cut short.

#include "proto/blob_chunks.h"

#include <random>

#include "matchers.h"

namespace spheremap::proto {
namespace {

std::vector<mapstore::EncodedBlob> SomeBlobs() {
  std::mt19937 rng(5);
  std::vector<mapstore::EncodedBlob> blobs;
  const std::pair<Channel, size_t> shapes[] = {
      {Channel::kIntensity, 10000}, {Channel::kDepth, 1}, {Channel::kSaliency, 0}, {Channel::kRgb, 2500}, {Channel::kDepth, 999}};
  int level = 0;
  for (const auto& [channel, size] : shapes) {
    mapstore::EncodedBlob b{channel, level++ % 3, std::string(size, '\0')};
    for (char& c : b.bytes) c = static_cast<char>(rng());
    blobs.push_back(std::move(b));
  }
  return blobs;
}

// Every chunk of `blobs` split at `chunk_bytes`, one message after the other (Fill).
std::vector<v1::BlobChunk> Split(std::vector<mapstore::EncodedBlob>* blobs, size_t chunk_bytes, bool consume,
                                 int* messages = nullptr) {
  BlobSplitter split(42, blobs, chunk_bytes, consume);
  std::vector<v1::BlobChunk> out;
  v1::GetSphereResponse msg;
  int n = 0;
  while (split.Fill(msg.mutable_chunks())) {
    ++n;
    size_t data = 0;
    for (const auto& c : msg.chunks()) data += c.data().size();
    EXPECT_LE(data, chunk_bytes);
    for (auto& c : *msg.mutable_chunks()) out.push_back(std::move(c));
    msg.Clear();
  }
  if (messages) *messages = n;
  return out;
}

TEST(BlobChunks, SplitAndReassembleIsTheIdentityAtEveryChunkSize) {
  const auto original = SomeBlobs();
  for (size_t chunk : {size_t(1), size_t(7), size_t(1000), size_t(4096), kBlobChunkBytes}) {
    for (bool consume : {false, true}) {
      auto blobs = original;
      int messages = 0;
      std::vector<v1::BlobChunk> chunks = Split(&blobs, chunk, consume, &messages);
      for (const auto& c : chunks) {
        EXPECT_EQ(c.sphere_id(), 42);
        EXPECT_LE(c.data().size(), chunk);
      }
      BlobAssembler join;
      for (auto& c : chunks) ASSERT_OK(join.Add(&c));
      EXPECT_FALSE(join.open());
      EXPECT_EQ(join.bytes(), 10000 + 1 + 0 + 2500 + 999);
      ASSERT_OK_AND_ASSIGN(std::vector<mapstore::EncodedBlob> back, join.Take());
      ASSERT_EQ(back.size(), original.size()) << "chunk " << chunk;
      for (size_t i = 0; i < back.size(); ++i) {
        EXPECT_EQ(back[i].channel, original[i].channel);
        EXPECT_EQ(back[i].level, original[i].level);
        EXPECT_EQ(back[i].bytes, original[i].bytes) << "blob " << i << " chunk " << chunk;
      }
      if (!consume) {
        for (size_t i = 0; i < blobs.size(); ++i) EXPECT_EQ(blobs[i].bytes, original[i].bytes);  // left as they were
      }
      if (chunk == kBlobChunkBytes) EXPECT_EQ(messages, 1);  // small blobs share one message
      // Take starts afresh.
      ASSERT_OK_AND_ASSIGN(auto none, join.Take());
      EXPECT_TRUE(none.empty());
      EXPECT_EQ(join.bytes(), 0);
    }
  }
}

TEST(BlobChunks, AnEmptyBlobIsOneChunkAndNoBlobsNone) {
  std::vector<mapstore::EncodedBlob> empty = {{Channel::kDepth, 1, {}}};
  BlobSplitter split(1, &empty);
  v1::BlobChunk c;
  ASSERT_TRUE(split.Next(&c));
  EXPECT_EQ(c.total_size(), 0u);
  EXPECT_FALSE(split.Next(&c));
  std::vector<mapstore::EncodedBlob> none;
  BlobSplitter nothing(1, &none);
  EXPECT_FALSE(nothing.Next(&c));
  EXPECT_TRUE(nothing.done());
  EXPECT_TRUE(BlobSplitter().done());
}

// The chunks of one 100-byte depth blob in 10-byte pieces.
std::vector<v1::BlobChunk> Pieces() {
  std::vector<mapstore::EncodedBlob> blobs = {{Channel::kDepth, 0, std::string(100, 'x')}};
  return Split(&blobs, 10, false);
}

Status AddAll(BlobAssembler* join, std::vector<v1::BlobChunk> chunks) {
  for (auto& c : chunks) SM_RETURN_IF_ERROR(join->Add(&c));
  return absl::OkStatus();
}

TEST(BlobChunks, GapsDuplicatesAndOverrunsAreRefused) {
  using ::spheremap::testing::StatusIs;
  ASSERT_EQ(Pieces().size(), 10u);
  {  // A gap: the third piece missing.
    auto chunks = Pieces();
    chunks.erase(chunks.begin() + 2);
    BlobAssembler join;
    EXPECT_THAT(AddAll(&join, chunks), StatusIs(absl::StatusCode::kInvalidArgument, "out of order"));
  }
  {  // A duplicate piece.
    auto chunks = Pieces();
    chunks.insert(chunks.begin() + 3, chunks[3]);
    BlobAssembler join;
    EXPECT_THAT(AddAll(&join, chunks), StatusIs(absl::StatusCode::kInvalidArgument, "out of order"));
  }
  {  // The first piece not at offset 0.
    auto chunks = Pieces();
    chunks.erase(chunks.begin());
    BlobAssembler join;
    EXPECT_THAT(AddAll(&join, chunks), StatusIs(absl::StatusCode::kInvalidArgument, "offset 0"));
  }
  {  // A piece past the total size.
    auto chunks = Pieces();
    chunks.back().set_data(std::string(11, 'x'));
    BlobAssembler join;
    EXPECT_THAT(AddAll(&join, chunks), StatusIs(absl::StatusCode::kInvalidArgument, "past"));
    v1::BlobChunk one = Pieces()[0];
    one.set_total_size(5);  // a first chunk larger than its whole blob
    BlobAssembler again;
    EXPECT_THAT(again.Add(&one), StatusIs(absl::StatusCode::kInvalidArgument, "past"));
  }
  {  // A blob cut short: another blob begins, or the stream ends.
    auto chunks = Pieces();
    chunks.resize(5);
    BlobAssembler join;
    ASSERT_OK(AddAll(&join, chunks));
    EXPECT_TRUE(join.open());
    EXPECT_THAT(join.Take(), StatusIs(absl::StatusCode::kInvalidArgument, "before its total_size"));
    v1::BlobChunk other = Pieces()[0];
    other.set_channel(v1::INTENSITY);
    EXPECT_THAT(join.Add(&other), StatusIs(absl::StatusCode::kInvalidArgument, "interleaved"));
  }
  {  // An unknown channel.
    v1::BlobChunk c = Pieces()[0];
    c.set_channel(static_cast<v1::Channel>(99));
    BlobAssembler join;
    EXPECT_EQ(join.Add(&c).code(), absl::StatusCode::kInvalidArgument);
  }
}

TEST(BlobChunks, AnOversizeTotalIsRefusedBeforeAnythingIsAllocated) {
  using ::spheremap::testing::StatusIs;
  v1::BlobChunk c;
  c.set_channel(v1::DEPTH);
  c.set_offset(0);
  c.set_total_size(uint64_t(1) << 62);  // would throw bad_alloc if reserved
  c.set_data("abc");
  BlobAssembler join;
  EXPECT_THAT(join.Add(&c), StatusIs(absl::StatusCode::kInvalidArgument, "over the limit"));
  EXPECT_FALSE(join.open());
  BlobAssembler small(100);
  c.set_total_size(101);
  EXPECT_THAT(small.Add(&c), StatusIs(absl::StatusCode::kInvalidArgument, "over the limit"));
  c.set_total_size(100);
  EXPECT_OK(small.Add(&c));
  EXPECT_TRUE(small.open());
}

}  // namespace
}  // namespace spheremap::proto
