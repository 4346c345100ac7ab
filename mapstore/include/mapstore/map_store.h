#pragma once
// MapStore: the map database, one SQLite file per map or a map of a PostgreSQL database
// (postgresql://...?map=NAME; docs/MAPSTORE.md).
//
//   auto store = MapStore::Open(options, "city.db");       // Result<std::unique_ptr<MapStore>>
//   WriteBatch batch; batch.PutSphere(header, blobs);       // blobs from mapstore/codec.h
//   auto written = (*store)->Write(batch);                 // all or nothing
//   auto near = (*store)->Nearest(position, 4);
//
// Thread-safety: a MapStore may be used from many threads at once. Reads run concurrently on a
// pool of reader connections (WAL mode); writes are serialised on one writer connection. Every
// method returns a Status: NotFound for unknown ids, InvalidArgument for malformed input (NaN
// poses, bad blobs, unknown edge ends), DataLoss for corrupt or truncated files and blobs,
// FailedPrecondition for a database of another schema version.

#include <filesystem>
#include <limits>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"
#include "mapstore/types.h"

namespace spheremap::mapstore {

// Path that opens a private in-memory map (tests, scratch maps).
inline constexpr char kInMemoryPath[] = ":memory:";
// Schema version written into PRAGMA user_version; Open migrates older files forward.
inline constexpr int kSchemaVersion = 2;  // 2: artifacts

struct Options {
  // Create the map when the file does not exist. Default: true.
  bool create_if_missing = true;
  // Fail with AlreadyExists when the file exists. Default: false.
  bool error_if_exists = false;
  // Open without write access; Write() then fails with FailedPrecondition. Default: false.
  bool read_only = false;
  // Name of a new map. Default: the file's stem ("map" for in-memory).
  std::string map_name;
  // Tile size of a new map in metres (ignored for existing maps). Default: 50.
  double tile_size = 50.0;
  // Optional geodetic origin of a new map's local frame.
  bool has_geodetic_origin = false;
  double origin_lat_deg = 0, origin_lon_deg = 0, origin_alt_m = 0;
  // Recorded as the map's creator. Default: "spheremap".
  std::string creator = "spheremap";
  // Upper bound of idle reader connections kept open. Default: 8.
  int max_readers = 8;
  // Bytes of the file each connection memory-maps for reads (0 = none). Default: 1 GiB.
  int64_t mmap_bytes = int64_t(1) << 30;
  // SQLite page cache per connection, KiB. Default: 32768 (32 MiB).
  int cache_kib_per_connection = 32768;
  // Nearest() and SpheresInBox() from memory instead of the R*Tree and SQLite: a grid of the sphere
  // positions and every sphere's header and blob list (~250 bytes plus ~24 per blob a sphere; built
  // on the first such query from one scan, kept up to date by this store's writes). For a server answering many queries. Writes to the file by
  // another process are not seen. Default: false.
  bool memory_index = false;
  // Write() decodes every blob of a batch and checks it against its sphere's camera and level
  // (mapstore/blob_check.h), so nothing stored can fail a reader. Costs the decode of each blob at
  // write time (docs/PERFORMANCE.md). Default: true.
  bool validate_blobs = true;
  // PRAGMA synchronous: false = NORMAL (WAL: a committed batch survives a process crash; a power
  // loss may lose the last commits but never corrupts the file), true = FULL (also survives a power
  // loss: an fsync per commit). The cost per batch is in docs/PERFORMANCE.md. Default: false.
  bool synchronous_full = false;
  // Sphere positions beyond this distance from the origin on any axis are InvalidArgument on
  // write. Default: 1e7 m (the map frame is local: a city is 1e4-1e5 m across).
  double world_extent_m = 1e7;

  Status Validate() const;
};

// The longest SphereHeader::provenance a write accepts (headers are in every nearest reply).
constexpr size_t kMaxProvenanceBytes = 4096;

// A channel blob as produced by the codecs (header + payload, see mapstore/blob.h).
struct EncodedBlob {
  Channel channel = Channel::kIntensity;
  int level = 0;
  std::string bytes;
};

// An atomic group of changes: Write() applies all of it or none of it.
class WriteBatch {
 public:
  // Adds or replaces a sphere with its blobs. header.id == 0 lets the store assign the id
  // (reported in WriteResult::sphere_ids, in call order). Replacing a sphere replaces all its blobs.
  void PutSphere(SphereHeader header, std::vector<EncodedBlob> blobs);
  // Removes a sphere, its blobs and its edges. Unknown ids make the batch fail with NotFound.
  void DeleteSphere(SphereId id);
  // Adds an edge (edge.id == 0: assigned), or replaces the edge of that id. Both ends must exist
  // after the batch's sphere puts.
  void PutEdge(const Edge& edge);
  // Write protection: with `true`, a put of a sphere id (or an edge id) that already exists fails the
  // whole batch with AlreadyExists instead of replacing it (what a server does for a writer that
  // did not ask to replace). Default false: puts replace.
  void set_refuse_replace(bool refuse) { refuse_replace_ = refuse; }
  bool refuse_replace() const { return refuse_replace_; }
  void Clear();
  bool empty() const { return puts_.empty() && deletes_.empty() && edges_.empty(); }
  size_t ApproximateBytes() const;

  struct Put {
    SphereHeader header;
    std::vector<EncodedBlob> blobs;
  };
  const std::vector<Put>& puts() const { return puts_; }
  const std::vector<SphereId>& deletes() const { return deletes_; }
  const std::vector<Edge>& edges() const { return edges_; }

 private:
  std::vector<Put> puts_;
  std::vector<SphereId> deletes_;
  std::vector<Edge> edges_;
  bool refuse_replace_ = false;
};

struct WriteResult {
  Revision revision = 0;             // the map's revision after the batch
  std::vector<SphereId> sphere_ids;  // one per PutSphere, in order
  std::vector<EdgeId> edge_ids;      // one per PutEdge, in order
  // Replacements (a batch that may replace) of a sphere or edge stored with exactly the same
  // content write nothing; a batch of nothing else changes nothing: no new revision, no tile
  // touched (changed false).
  int64_t unchanged_spheres = 0, unchanged_edges = 0;
  bool changed = true;
};

struct Neighbor {
  SphereHeader header;
  double distance = 0;  // metres, from the query position
};

// Storage statistics of a map (for `spheremap inspect`).
struct ChannelStat {
  Channel channel = Channel::kIntensity;
  int level = 0;
  uint8_t codec = 0;
  int64_t blobs = 0;
  int64_t bytes = 0;
};
struct MapStats {
  std::vector<ChannelStat> channels;  // grouped by channel, level and codec
  int64_t edges_by_kind[4] = {0, 0, 0, 0};  // indexed by EdgeKind value
  int64_t file_bytes = 0;  // size of the database file (0 in memory)
};

// A named artifact of the map: data derived from its spheres (a place-recognition model, its
// descriptors), kept with the map so that it travels and is backed up with it.
struct ArtifactInfo {
  std::string name;
  Revision map_revision = 0;  // the map's revision when the artifact was written
  int64_t bytes = 0;
  bool operator==(const ArtifactInfo& o) const {
    return name == o.name && map_revision == o.map_revision && bytes == o.bytes;
  }
};

struct Graph {
  std::vector<SphereHeader> spheres;
  std::vector<Edge> edges;  // edges with at least one end among `spheres`
};

// Iterates spheres in ascending id order (leveldb iterator contract). Each step reads the
// database afresh: writes committed meanwhile may or may not be seen. Not thread-safe.
class SphereIterator {
 public:
  virtual ~SphereIterator() = default;
  virtual bool Valid() const = 0;
  virtual void SeekToFirst() = 0;
  // Positions at the first sphere with id >= `id`.
  virtual void Seek(SphereId id) = 0;
  // REQUIRES: Valid().
  virtual void Next() = 0;
  // REQUIRES: Valid(). The reference is valid until the next move.
  virtual const SphereHeader& header() const = 0;
  // The first error met; Valid() is false after an error.
  virtual Status status() const = 0;
};

class MapStore {
 public:
  // Opens (or creates, see Options) the map at `path` (or kInMemoryPath).
  static Result<std::unique_ptr<MapStore>> Open(const Options& options, const std::filesystem::path& path);

  MapStore() = default;
  MapStore(const MapStore&) = delete;
  MapStore& operator=(const MapStore&) = delete;
  virtual ~MapStore() = default;

  // Map metadata with counts and the bounds of sphere positions.
  virtual Result<MapInfo> GetMapInfo() = 0;
  // Renames the map and/or sets its geodetic origin (a write: bumps the revision).
  virtual Status UpdateMapInfo(const std::string& name, bool has_origin, double lat_deg, double lon_deg,
                               double alt_m) = 0;

  // Applies the batch atomically. An invalid input anywhere fails the whole batch.
  virtual Result<WriteResult> Write(const WriteBatch& batch) = 0;

  virtual Result<SphereHeader> GetSphereHeader(SphereId id) = 0;
  // The blob of one channel and level exactly as stored (no decode).
  virtual Result<std::string> GetBlob(SphereId id, Channel channel, int level) = 0;
  // Several blobs of one sphere exactly as stored, in the order of `which` (channel, level pairs);
  // the first missing one fails the call as GetBlob would. With `revision` > 0: Aborted unless the
  // blobs are those of the sphere at that revision (it was rewritten since its header was read),
  // so that a header and its blobs read apart always agree. The default calls GetBlob for each
  // and then checks the header's revision; SQLite reads them in one snapshot, PostgreSQL in one
  // statement.
  virtual Result<std::vector<std::string>> GetBlobs(SphereId id, const std::vector<std::pair<Channel, int>>& which,
                                                    Revision revision = 0);

  // The k spheres nearest to `position` (map frame) within `radius` metres, nearest first. The
  // headers carry no blob list (GetSphereHeader has it); every other read fills it.
  virtual Result<std::vector<Neighbor>> Nearest(const Eigen::Vector3d& position, int k,
                                                double radius = std::numeric_limits<double>::infinity()) = 0;
  virtual Result<std::vector<SphereHeader>> SpheresInBox(const Box3& box) = 0;
  // Tiles whose cell overlaps the box in x-y (z ignored); the default box lists all tiles.
  virtual Result<std::vector<TileInfo>> TilesInBox(const Box3& box = Box3()) = 0;
  virtual Result<TileInfo> GetTile(TileKey key) = 0;
  virtual Result<std::vector<SphereHeader>> SpheresOfTile(TileKey key) = 0;
  // Tiles changed by revisions after `since` (tiles that lost all their spheres included).
  virtual Result<std::vector<TileInfo>> TilesChangedSince(Revision since) = 0;

  virtual Result<Edge> GetEdge(EdgeId id) = 0;
  // Edges with `id` at either end.
  virtual Result<std::vector<Edge>> EdgesOf(SphereId id) = 0;
  virtual Result<Graph> GraphInBox(const Box3& box) = 0;

  virtual std::unique_ptr<SphereIterator> NewSphereIterator() = 0;

  virtual Result<MapStats> GetStats() = 0;

  // SQLite's integrity check of the file: the problems it names (empty when the file is sound).
  // Blob contents are checked by mapstore/blob_check.h, not here.
  virtual Result<std::vector<std::string>> IntegrityCheck() = 0;
  // A consistent copy of the map to `to` (which must not exist) by SQLite's online backup, while
  // readers and the writer go on. FailedPrecondition for an in-memory map.
  virtual Status Backup(const std::filesystem::path& to) = 0;

  // Artifacts (see ArtifactInfo). Names are non-empty, at most 256 bytes. Put replaces an artifact
  // of the same name atomically and does not change the map's revision; the data is checksummed
  // (Get of a damaged artifact is DataLoss). Get of an unknown name is NotFound.
  virtual Status PutArtifact(const std::string& name, std::string_view data) = 0;
  virtual Result<std::string> GetArtifact(const std::string& name, ArtifactInfo* info = nullptr) = 0;
  // Artifacts whose name starts with `prefix`, by name.
  virtual Result<std::vector<ArtifactInfo>> ListArtifacts(const std::string& prefix = "") = 0;
  // Deletes the artifacts whose name starts with `prefix` (in one transaction); returns how many.
  virtual Result<int> DeleteArtifacts(const std::string& prefix) = 0;

  // The tile size of this map and the tile holding a map-frame position.
  virtual double tile_size() const = 0;
  TileKey TileOf(const Eigen::Vector3d& p) const;
};

// Tile holding a position: (floor(x / size), floor(y / size)).
TileKey TileOfPosition(const Eigen::Vector3d& p, double tile_size);

// Decode helpers over GetBlob + mapstore/codec.h.
Result<ImageU8> ReadImage(MapStore& store, SphereId id, Channel channel, int level = 0);
Result<ImageF> ReadDepth(MapStore& store, SphereId id, int level = 0);
Result<std::vector<uint32_t>> ReadSaliency(MapStore& store, SphereId id, int level = 0, size_t max_count = 0);
Result<SalientPoints> ReadSalientPoints(MapStore& store, SphereId id, int level = 0);

}  // namespace spheremap::mapstore
