// spheremapd facing a network (issue 22), in-process on loopback: tokens and scopes for every RPC
// (a table over auth.h's method list), protected mode, TLS and mTLS with certificates made here by
// `openssl`, and the probes of the issue re-run over the wire: poison blobs, a far-away sphere,
// positions beyond the world extent, a huge image claim, an ingest that never commits, DeleteMap
// during an ingest, SIGHUP's reload, a 0-byte map file, server paths in messages. After each, the
// server still answers.

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <set>

#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>
#include <condition_variable>
#include <mutex>
#include <thread>

#include "client/map_client.h"
#include "mapstore/codec.h"
#include "mapstore/map_store.h"
#include "forged_blob.h"
#include "grpc_health.h"
#include "matchers.h"
#include "proto/convert.h"
#include "server/auth.h"
#include "server/map_server.h"
#include "spheremap/v1/map_service.grpc.pb.h"

namespace spheremap::server {
namespace {

namespace fs = std::filesystem;
namespace v1 = ::spheremap::v1;
using ::spheremap::testing::StatusIs;
using absl::StatusCode;

SphereHeader Sphere(SphereId id, const Eigen::Vector3d& p) {
  SphereHeader h;
  h.id = id;
  h.pose.translation = p;
  h.camera = CameraModel::Equirectangular(64, 32);
  h.provenance = "security_test";
  return h;
}

std::vector<mapstore::EncodedBlob> Blobs() {
  ImageU8 img(64, 32, 1);
  for (size_t i = 0; i < img.data.size(); ++i) img.data[i] = uint8_t(i * 13);
  ImageF d(64, 32, 1, 4.0f);
  return {{Channel::kIntensity, 0, *mapstore::EncodeImage(img)}, {Channel::kDepth, 0, *mapstore::EncodeDepth(d)}};
}

void MakeMap(const fs::path& path, int spheres) {
  mapstore::Options o;
  o.tile_size = 20;
  auto store = *mapstore::MapStore::Open(o, path);
  mapstore::WriteBatch b;
  for (int i = 1; i <= spheres; ++i) b.PutSphere(Sphere(i, {2.0 * i, 0, 0}), Blobs());
  ASSERT_OK(store->Write(b).status());
}

using ::spheremap::testing::ForgedBlob;

struct Tokens {
  std::string read_city, localize_city, ingest_city, admin_all, read_other;
};

class SecurityTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    fs::create_directories(dir_->path() / "maps");
    MakeMap(dir_->path() / "maps" / "city.db", 6);
    MakeMap(dir_->path() / "maps" / "other.db", 2);
    tokens_ = new Tokens();
    std::ofstream file(dir_->path() / "tokens");
    file << "# spheremapd tokens\n";
    auto add = [&](const char* scopes, std::vector<std::string> maps, std::string* out) {
      auto t = CreateToken(*ParseScopes(scopes), maps);
      ASSERT_TRUE(t.ok()) << t.status();
      *out = t->token;
      file << t->entry << "\n";
    };
    add("read", {"city"}, &tokens_->read_city);
    add("localize", {"city"}, &tokens_->localize_city);
    add("ingest", {"city", "fresh"}, &tokens_->ingest_city);
    add("admin", {"*"}, &tokens_->admin_all);
    add("read", {"other"}, &tokens_->read_other);
    file.close();
    ServerOptions o;
    o.maps_dir = dir_->path() / "maps";
    o.listen = "127.0.0.1:0";
    o.worker_threads = 2;
    o.tokens_file = dir_->path() / "tokens";
    auto s = MapServer::Start(o);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = s->release();
    address_ = "127.0.0.1:" + std::to_string(server_->port());
  }
  static void TearDownTestSuite() {
    delete server_;
    delete tokens_;
    delete dir_;
  }

  static std::unique_ptr<client::MapClient> Client(const std::string& map, const std::string& token) {
    client::ClientOptions o;
    o.address = address_;
    o.map = map;
    o.token = token;
    o.timeout_s = 10;
    return *client::MapClient::Connect(o);
  }
  static std::unique_ptr<v1::MapService::Stub> Stub() {
    return v1::MapService::NewStub(grpc::CreateChannel(address_, grpc::InsecureChannelCredentials()));
  }
  // The server still serves: a GetSphere from an allowed client answers.
  static void ExpectServing() {
    const auto t0 = std::chrono::steady_clock::now();
    auto s = Client("city", tokens_->admin_all)->GetSphere(1);
    ASSERT_TRUE(s.ok()) << s.status();
    EXPECT_EQ(s->header.id, 1);
    EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 5.0);
  }

  static testing::TempDir* dir_;
  static MapServer* server_;
  static std::string address_;
  static Tokens* tokens_;
};
testing::TempDir* SecurityTest::dir_ = nullptr;
MapServer* SecurityTest::server_ = nullptr;
std::string SecurityTest::address_;
Tokens* SecurityTest::tokens_ = nullptr;

// One call of `method` on `map` with `token` ("" = none) through a raw stub; the status code.
grpc::StatusCode Call(v1::MapService::Stub& stub, const std::string& method, const std::string& map,
                      const std::string& token) {
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  if (!token.empty()) ctx.AddMetadata("authorization", "Bearer " + token);
  v1::Pose pose;
  pose.mutable_translation()->set_x(2);
  pose.mutable_rotation()->set_w(1);
  if (method == "ListMaps") {
    v1::ListMapsResponse r;
    return stub.ListMaps(&ctx, {}, &r).error_code();
  }
  if (method == "GetMapInfo") {
    v1::GetMapInfoRequest q;
    q.set_map(map);
    v1::MapInfo r;
    return stub.GetMapInfo(&ctx, q, &r).error_code();
  }
  if (method == "QueryNearest") {
    v1::QueryNearestRequest q;
    q.set_map(map);
    q.set_k(1);
    q.mutable_position()->set_x(1);
    v1::QueryNearestResponse r;
    return stub.QueryNearest(&ctx, q, &r).error_code();
  }
  if (method == "GetSphere") {
    v1::GetSphereRequest q;
    q.set_map(map);
    q.set_id(1);
    q.set_level(-1);
    auto reader = stub.GetSphere(&ctx, q);
    v1::GetSphereResponse r;
    while (reader->Read(&r)) {}
    return reader->Finish().error_code();
  }
  if (method == "ListTiles") {
    v1::ListTilesRequest q;
    q.set_map(map);
    v1::ListTilesResponse r;
    return stub.ListTiles(&ctx, q, &r).error_code();
  }
  if (method == "GetTile" || method == "GetTileCloud") {
    if (method == "GetTile") {
      v1::GetTileRequest q;
      q.set_map(map);
      auto reader = stub.GetTile(&ctx, q);
      v1::GetTileResponse r;
      while (reader->Read(&r)) {}
      return reader->Finish().error_code();
    }
    v1::GetTileCloudRequest q;
    q.set_map(map);
    auto reader = stub.GetTileCloud(&ctx, q);
    v1::GetTileCloudResponse r;
    while (reader->Read(&r)) {}
    return reader->Finish().error_code();
  }
  if (method == "GetGraph") {
    v1::GetGraphRequest q;
    q.set_map(map);
    q.mutable_box()->mutable_min()->set_x(-10);
    q.mutable_box()->mutable_max()->set_x(10);
    v1::GetGraphResponse r;
    return stub.GetGraph(&ctx, q, &r).error_code();
  }
  if (method == "GetChanges") {
    v1::GetChangesRequest q;
    q.set_map(map);
    v1::GetChangesResponse r;
    return stub.GetChanges(&ctx, q, &r).error_code();
  }
  if (method == "ListStreams") {
    v1::ListStreamsRequest q;
    q.set_map(map);
    v1::ListStreamsResponse r;
    return stub.ListStreams(&ctx, q, &r).error_code();
  }
  if (method == "StreamSpheres") {
    auto stream = stub.StreamSpheres(&ctx);
    v1::StreamSpheresRequest q;
    q.set_map(map);
    *q.mutable_pose() = pose;
    stream->Write(q);
    stream->WritesDone();
    v1::StreamSpheresResponse r;
    while (stream->Read(&r)) {}
    return stream->Finish().error_code();
  }
  if (method == "RenderView") {
    v1::RenderViewRequest q;
    q.set_map(map);
    *q.mutable_pose() = pose;
    proto::ToProto(CameraModel::Pinhole(64, 48, 40, 40, 32, 24), q.mutable_camera());
    v1::RenderViewResponse r;
    return stub.RenderView(&ctx, q, &r).error_code();
  }
  if (method == "RankPlaces" || method == "Relocalise") {
    v1::RankPlacesRequest q;
    q.set_map(map);
    q.mutable_place_descriptor()->add_values(1);
    v1::RankPlacesResponse r;
    return (method == "RankPlaces" ? stub.RankPlaces(&ctx, q, &r) : stub.Relocalise(&ctx, q, &r)).error_code();
  }
  if (method == "IngestSpheres") {
    v1::IngestSpheresResponse r;
    auto w = stub.IngestSpheres(&ctx, &r);
    v1::IngestSpheresRequest q;
    q.set_map(map);
    w->Write(q);
    w->WritesDone();
    return w->Finish().error_code();
  }
  if (method == "DeleteMap") {
    // A map that does not exist: an allowed caller gets NOT_FOUND, nothing is deleted.
    v1::DeleteMapRequest q;
    q.set_map(map + "-absent");
    v1::DeleteMapResponse r;
    return stub.DeleteMap(&ctx, q, &r).error_code();
  }
  ADD_FAILURE() << "the test does not know how to call " << method << ": add it to Call()";
  return grpc::StatusCode::UNKNOWN;
}

TEST_F(SecurityTest, EveryRpcRefusesAnonymousUnknownWrongScopeAndWrongMapCallers) {
  auto stub = Stub();
  const std::string unknown = "smt_00000000_" + std::string(64, 'a');
  // Every RPC of the service as the proto defines it: a new RPC without its row in auth.cc's table
  // (or in Call above) fails here.
  const google::protobuf::ServiceDescriptor* service = v1::MapInfo::descriptor()->file()->FindServiceByName("MapService");
  ASSERT_NE(service, nullptr);
  std::set<std::string> in_proto;
  for (int i = 0; i < service->method_count(); ++i) in_proto.insert(service->method(i)->name());
  const std::vector<std::string> table = AllMethods();
  EXPECT_EQ(in_proto, std::set<std::string>(table.begin(), table.end()));
  for (const std::string& method : in_proto) {
    SCOPED_TRACE(method);
    ASSERT_NE(ScopeOfMethod(method), 0u) << "no scope for " << method;
    EXPECT_EQ(Call(*stub, method, "city", ""), grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(Call(*stub, method, "city", unknown), grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(Call(*stub, method, "city", "garbage"), grpc::StatusCode::UNAUTHENTICATED);
    const uint32_t scope = ScopeOfMethod(method);
    const std::string& right = scope == kScopeRead       ? tokens_->read_city
                               : scope == kScopeLocalize ? tokens_->localize_city
                               : scope == kScopeIngest   ? tokens_->ingest_city
                                                         : tokens_->admin_all;
    // Another scope than the method's: PERMISSION_DENIED (admin has every scope).
    for (const std::string* wrong : {&tokens_->read_city, &tokens_->localize_city, &tokens_->ingest_city}) {
      if (*wrong == right) continue;
      EXPECT_EQ(Call(*stub, method, "city", *wrong), grpc::StatusCode::PERMISSION_DENIED);
    }
    const grpc::StatusCode allowed = Call(*stub, method, "city", right);
    EXPECT_NE(allowed, grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_NE(allowed, grpc::StatusCode::PERMISSION_DENIED);
    if (method != "ListMaps" && method != "DeleteMap") {
      // The right scope on a map the token is not allowed.
      EXPECT_EQ(Call(*stub, method, "other", right), grpc::StatusCode::PERMISSION_DENIED);
    }
  }
}

TEST_F(SecurityTest, ListMapsShowsOnlyTheMapsATokenMayReadAndHealthStaysOpen) {
  ASSERT_OK_AND_ASSIGN(auto city_only, Client("", tokens_->read_city)->ListMaps());
  ASSERT_EQ(city_only.size(), 1u);
  EXPECT_EQ(city_only[0].name, "city");
  ASSERT_OK_AND_ASSIGN(auto all, Client("", tokens_->admin_all)->ListMaps());
  EXPECT_GE(all.size(), 2u);
  // Health checking needs no token.
  std::string reply;
  const grpc::Status health = ::spheremap::testing::HealthCheck(grpc::CreateChannel(address_, grpc::InsecureChannelCredentials()), &reply);
  EXPECT_TRUE(health.ok()) << health.error_message();
  EXPECT_EQ(reply, std::string("\x08\x01", 2));
}

TEST_F(SecurityTest, CreatingAMapNeedsAdminAndExistingIdsNeedReplace) {
  mapstore::Options mo;
  auto local = *mapstore::MapStore::Open(mo, fs::path(mapstore::kInMemoryPath));
  mapstore::WriteBatch b;
  b.PutSphere(Sphere(1, {2.5, 0, 0}), Blobs());
  ASSERT_OK(local->Write(b).status());
  // `ingest` on a map it is allowed that does not exist yet: creating it is admin's.
  EXPECT_THAT(Client("fresh", tokens_->ingest_city)->Ingest(*local).status(),
              StatusIs(StatusCode::kPermissionDenied, ""));
  // Sphere 1 of city exists: refused without replace (nothing written), accepted with it.
  auto writer = Client("city", tokens_->ingest_city);
  ASSERT_OK_AND_ASSIGN(MapInfo before, Client("city", tokens_->admin_all)->GetMapInfo());
  EXPECT_THAT(writer->Ingest(*local).status(), StatusIs(StatusCode::kAlreadyExists, "sphere 1 exists"));
  ASSERT_OK_AND_ASSIGN(MapInfo unchanged, Client("city", tokens_->admin_all)->GetMapInfo());
  EXPECT_EQ(unchanged.revision, before.revision);
  client::IngestOptions replace;
  replace.replace = true;
  ASSERT_OK_AND_ASSIGN(client::IngestReport r, writer->Ingest(*local, replace));
  EXPECT_GT(r.revision, before.revision);
  ASSERT_OK_AND_ASSIGN(auto changes, Client("city", tokens_->read_city)->GetChanges(before.revision));
  EXPECT_EQ(changes.tiles.size(), 1u);  // the replaced sphere's tile is in the change feed
  // The same again: nothing differs, so nothing is written and the revision stays.
  ASSERT_OK_AND_ASSIGN(client::IngestReport again, writer->Ingest(*local, replace));
  EXPECT_EQ(again.revision, r.revision);
  EXPECT_EQ(again.unchanged_spheres, 1);
  ASSERT_OK_AND_ASSIGN(auto no_changes, Client("city", tokens_->read_city)->GetChanges(r.revision));
  EXPECT_TRUE(no_changes.tiles.empty());
  ExpectServing();
}

// Ingest of one sphere with the given blobs and position through a raw stream; its status.
grpc::Status RawIngest(v1::MapService::Stub& stub, const std::string& token, const std::string& map,
                       const SphereHeader& h, const std::vector<mapstore::EncodedBlob>& blobs, bool commit,
                       bool replace = true) {
  grpc::ClientContext ctx;
  ctx.AddMetadata("authorization", "Bearer " + token);
  v1::IngestSpheresResponse resp;
  auto w = stub.IngestSpheres(&ctx, &resp);
  v1::IngestSpheresRequest m;
  m.set_map(map);
  m.set_create_if_missing(true);
  m.set_replace(replace);
  w->Write(m);
  m.Clear();
  proto::ToProto(h, m.mutable_header());
  w->Write(m);
  std::vector<mapstore::EncodedBlob> copy = blobs;
  proto::BlobSplitter split(h.id, &copy, 64 * 1024);
  while (!split.done()) {
    m.Clear();
    if (!split.Next(m.mutable_chunk())) break;
    if (!w->Write(m)) break;
  }
  if (commit) {
    m.Clear();
    m.set_commit(true);
    w->Write(m);
  }
  w->WritesDone();
  return w->Finish();
}

TEST_F(SecurityTest, PoisonBlobsAndPositionsAreRefusedOverTheWireAndNothingIsStored) {
  auto stub = Stub();
  const std::string& admin = tokens_->admin_all;
  ASSERT_OK_AND_ASSIGN(MapInfo before, Client("city", admin)->GetMapInfo());
  // Saliency claiming 2^31-1 x 2^31-1 (it aborted GetSphere with bad_alloc, for good: stored).
  std::string n_all(4, '\xff');
  n_all += char(4);
  auto poison = Blobs();
  poison.push_back({Channel::kSaliency, 0,
                    ForgedBlob(Channel::kSaliency, mapstore::Codec::kSaliencyChunked, 0, 0x7fffffff, 0x7fffffff,
                           uint64_t(0xffffffff) * 4, mapstore::kSaliencyChunk, n_all)});
  grpc::Status st = RawIngest(*stub, admin, "city", Sphere(50, {3, 0, 0}), poison, true);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << st.error_message();
  // RGB of 4294967295 x 1 (length_error in GetTileCloud and RenderView).
  auto rgb = Blobs();
  rgb.push_back({Channel::kRgb, 0, ForgedBlob(Channel::kRgb, mapstore::Codec::kImageZstdFiltered, 3, 0xffffffffu, 1,
                                          uint64_t(0xffffffffu) * 3, 0, "x")});
  st = RawIngest(*stub, admin, "city", Sphere(51, {3, 0, 0}), rgb, true);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << st.error_message();
  // A 65536^2 camera with a 64 x 32 blob, a blob of another size than the camera.
  SphereHeader huge = Sphere(52, {3, 0, 0});
  huge.camera = CameraModel::Equirectangular(65536, 65536);
  st = RawIngest(*stub, admin, "city", huge, Blobs(), true);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << st.error_message();
  // Positions beyond the world extent.
  for (double x : {1e9, 1e300}) {
    st = RawIngest(*stub, admin, "city", Sphere(53, {x, 0, 0}), Blobs(), true);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << x << ": " << st.error_message();
  }
  ASSERT_OK_AND_ASSIGN(MapInfo after, Client("city", admin)->GetMapInfo());
  EXPECT_EQ(after.revision, before.revision);
  EXPECT_EQ(after.sphere_count, before.sphere_count);
  ExpectServing();
}

TEST_F(SecurityTest, AFarAwaySphereLeavesNearestQueriesBounded) {
  auto stub = Stub();
  const std::string& admin = tokens_->admin_all;
  ASSERT_TRUE(RawIngest(*stub, admin, "far", Sphere(1, {0, 0, 0}), Blobs(), true).ok());
  ASSERT_TRUE(RawIngest(*stub, admin, "far", Sphere(2, {9.9e6, 0, 0}), Blobs(), true).ok());
  auto c = Client("far", admin);
  for (const Eigen::Vector3d& q : {Eigen::Vector3d(5e6, 0, 0), Eigen::Vector3d(-4e6, 4e6, 0)}) {
    ASSERT_OK_AND_ASSIGN(auto near, c->QueryNearest(q, 2));
    EXPECT_EQ(near.size(), 2u);
  }
  ExpectServing();
  ASSERT_OK(c->DeleteMap());
}

TEST_F(SecurityTest, AHugeImageClaimIsRefusedBeforeDecoding) {
  // A 16 x 16 PNG whose IHDR claims 20000 x 20000 (+1.1 GB per call before).
  ASSERT_OK_AND_ASSIGN(std::string blob, mapstore::EncodeImage(ImageU8(16, 16, 3), {mapstore::Codec::kImagePng}));
  std::string png = blob.substr(mapstore::kBlobHeaderSize);
  for (int off : {16, 20}) {
    png[off] = 0;
    png[off + 1] = 0;
    png[off + 2] = char(0x4e);
    png[off + 3] = char(0x20);
  }
  EXPECT_THAT(Client("city", tokens_->localize_city)->RankPlaces(png, 5).status(),
              StatusIs(StatusCode::kInvalidArgument, "20000x20000"));
  ExpectServing();
}

TEST_F(SecurityTest, AnIngestThatNeverCommitsWritesNothingAndCreatesNoMap) {
  auto stub = Stub();
  // The stream ends without a commit: FAILED_PRECONDITION, no map file.
  grpc::Status st = RawIngest(*stub, tokens_->admin_all, "uncommitted", Sphere(1, {1, 0, 0}), Blobs(), false);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << st.error_message();
  EXPECT_FALSE(fs::exists(dir_->path() / "maps" / "uncommitted.db"));
  // Cancelled mid-blob: the same.
  {
    grpc::ClientContext ctx;
    ctx.AddMetadata("authorization", "Bearer " + tokens_->admin_all);
    v1::IngestSpheresResponse resp;
    auto w = stub->IngestSpheres(&ctx, &resp);
    v1::IngestSpheresRequest m;
    m.set_map("uncommitted");
    m.set_create_if_missing(true);
    w->Write(m);
    m.Clear();
    proto::ToProto(Sphere(1, {1, 0, 0}), m.mutable_header());
    w->Write(m);
    m.Clear();
    m.mutable_chunk()->set_channel(v1::DEPTH);
    m.mutable_chunk()->set_total_size(1000);
    m.mutable_chunk()->set_data(std::string(500, 'x'));
    w->Write(m);
    ctx.TryCancel();
    EXPECT_FALSE(w->Finish().ok());
  }
  EXPECT_FALSE(fs::exists(dir_->path() / "maps" / "uncommitted.db"));
  ExpectServing();
}

TEST_F(SecurityTest, DeleteMapWaitsForAnIngestInProgress) {
  auto stub = Stub();
  ASSERT_TRUE(RawIngest(*stub, tokens_->admin_all, "busy", Sphere(1, {1, 0, 0}), Blobs(), true).ok());
  grpc::ClientContext ctx;
  ctx.AddMetadata("authorization", "Bearer " + tokens_->admin_all);
  v1::IngestSpheresResponse resp;
  auto w = stub->IngestSpheres(&ctx, &resp);
  v1::IngestSpheresRequest m;
  m.set_map("busy");
  ASSERT_TRUE(w->Write(m));
  // Once the server has read the opening message the stream holds the map's write lease.
  for (int i = 0; i < 500 && server_->registry().writers("busy") == 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_EQ(server_->registry().writers("busy"), 1);
  auto admin = Client("busy", tokens_->admin_all);
  // The open stream holds the map: DeleteMap is refused and loses nothing.
  EXPECT_THAT(admin->DeleteMap(), StatusIs(StatusCode::kFailedPrecondition, "in progress"));
  w->WritesDone();
  EXPECT_TRUE(w->Finish().ok());
  ASSERT_OK(admin->DeleteMap());
}

TEST_F(SecurityTest, ReloadServesNewFilesAndTokensAndListsAnEmptyFileAsAnError) {
  MakeMap(dir_->path() / "maps" / "added.db", 1);
  std::ofstream(dir_->path() / "maps" / "empty.db").close();
  // Not served before the reload.
  EXPECT_THAT(Client("added", tokens_->admin_all)->GetMapInfo().status(), StatusIs(StatusCode::kNotFound, ""));
  auto extra = *CreateToken(kScopeRead, {"added"});
  {
    std::ofstream file(dir_->path() / "tokens", std::ios::app);
    file << extra.entry << "\n";
  }
  ASSERT_OK_AND_ASSIGN(MapServer::ReloadReport r, server_->Reload());
  EXPECT_EQ(r.tokens, 6u);
  ASSERT_OK_AND_ASSIGN(MapInfo info, Client("added", extra.token)->GetMapInfo());
  EXPECT_EQ(info.sphere_count, 1);
  ASSERT_OK_AND_ASSIGN(auto maps, Client("", tokens_->admin_all)->ListMaps());
  bool empty_listed = false;
  for (const auto& m : maps) {
    if (m.name != "empty") continue;
    empty_listed = true;
    EXPECT_FALSE(m.available);
    EXPECT_THAT(m.error, ::testing::HasSubstr("0 bytes"));
    EXPECT_THAT(m.error, ::testing::Not(::testing::HasSubstr(dir_->path().string())));
  }
  EXPECT_TRUE(empty_listed);
  EXPECT_EQ(fs::file_size(dir_->path() / "maps" / "empty.db"), 0u) << "the empty file must not become a map";
  // A removed file is forgotten at the next reload.
  fs::remove(dir_->path() / "maps" / "added.db");
  ASSERT_OK_AND_ASSIGN(MapServer::ReloadReport r2, server_->Reload());
  EXPECT_EQ(r2.removed, std::vector<std::string>{"added"});
  EXPECT_THAT(Client("added", tokens_->admin_all)->GetMapInfo().status(), StatusIs(StatusCode::kNotFound, ""));
  fs::remove(dir_->path() / "maps" / "empty.db");
  // A malformed token file keeps the tokens in force.
  {
    std::ofstream file(dir_->path() / "tokens", std::ios::app);
    file << "not a token line\n";
  }
  EXPECT_THAT(server_->Reload().status(), StatusIs(StatusCode::kInvalidArgument, "line"));
  ExpectServing();
}

TEST(ProtectedMode, OffLoopbackNeedsTokensAndTlsOrInsecure) {
  testing::TempDir dir;
  ServerOptions o;
  o.maps_dir = dir.path();
  o.listen = "0.0.0.0:0";
  EXPECT_THAT(MapServer::Start(o).status(), StatusIs(StatusCode::kFailedPrecondition, "without a token file"));
  auto t = *CreateToken(kScopeRead, {"*"});
  std::ofstream(dir.path() / "tokens") << t.entry << "\n";
  o.tokens_file = dir.path() / "tokens";
  EXPECT_THAT(MapServer::Start(o).status(), StatusIs(StatusCode::kFailedPrecondition, "without TLS"));
  o.insecure = true;
  ASSERT_OK_AND_ASSIGN(auto s, MapServer::Start(o));
  EXPECT_GT(s->port(), 0);
  // The port is not shared: a second server on it is refused.
  ServerOptions again = o;
  again.listen = "0.0.0.0:" + std::to_string(s->port());
  EXPECT_THAT(MapServer::Start(again).status(), StatusIs(StatusCode::kUnavailable, "held by another process"));
  for (const char* bad : {"garbage", "127.0.0.1", ":99999", "127.0.0.1:-1", "[::1:5", "example.com:50051"}) {
    ServerOptions b;
    b.maps_dir = dir.path();
    b.listen = bad;
    EXPECT_THAT(MapServer::Start(b).status(), StatusIs(StatusCode::kInvalidArgument, "--listen")) << bad;
  }
}

// Certificates made here: a CA, a server certificate for 127.0.0.1 and localhost, a client one.
bool MakeCertificates(const fs::path& d) {
  const std::string q = "'" + d.string() + "'";
  const std::string cmd =
      "cd " + q + " && "
      "openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 2 -subj /CN=spheremap-test-ca "
      ">/dev/null 2>&1 && "
      "printf 'subjectAltName=IP:127.0.0.1,DNS:localhost\\n' > san.ext && "
      "openssl req -newkey rsa:2048 -nodes -keyout server.key -out server.csr -subj /CN=localhost >/dev/null 2>&1 && "
      "openssl x509 -req -in server.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out server.pem -days 2 "
      "-extfile san.ext >/dev/null 2>&1 && "
      "openssl req -newkey rsa:2048 -nodes -keyout client.key -out client.csr -subj /CN=vehicle-1 >/dev/null 2>&1 && "
      "openssl x509 -req -in client.csr -CA ca.pem -CAkey ca.key -CAcreateserial -out client.pem -days 2 "
      ">/dev/null 2>&1";
  return std::system(cmd.c_str()) == 0;
}

TEST(Tls, TokensOverTlsAndClientCertificatesWithMtls) {
  testing::TempDir dir;
  ASSERT_TRUE(MakeCertificates(dir.path())) << "openssl failed (it is in scripts/install-deps.sh)";
  fs::create_directories(dir.path() / "maps");
  MakeMap(dir.path() / "maps" / "city.db", 2);
  auto t = *CreateToken(kScopeRead, {"city"});
  std::ofstream(dir.path() / "tokens") << t.entry << "\n";
  ServerOptions o;
  o.maps_dir = dir.path() / "maps";
  o.listen = "127.0.0.1:0";
  o.tokens_file = dir.path() / "tokens";
  o.tls.cert_file = dir.path() / "server.pem";
  o.tls.key_file = dir.path() / "server.key";
  auto tls_client = [&](int port) {
    client::ClientOptions co;
    co.address = "127.0.0.1:" + std::to_string(port);
    co.map = "city";
    co.timeout_s = 10;
    co.token = t.token;
    co.ca_file = (dir.path() / "ca.pem").string();
    return co;
  };
  {
    ASSERT_OK_AND_ASSIGN(auto s, MapServer::Start(o));
    const client::ClientOptions co = tls_client(s->port());
    ASSERT_OK_AND_ASSIGN(MapInfo info, (*client::MapClient::Connect(co))->GetMapInfo());
    EXPECT_EQ(info.sphere_count, 2);
    // Plaintext to a TLS port fails; TLS without the token is UNAUTHENTICATED.
    client::ClientOptions plain = co;
    plain.ca_file.clear();
    EXPECT_FALSE((*client::MapClient::Connect(plain))->GetMapInfo().ok());
    client::ClientOptions no_token = co;
    no_token.token.clear();
    EXPECT_THAT((*client::MapClient::Connect(no_token))->GetMapInfo().status(),
                StatusIs(StatusCode::kUnauthenticated, ""));
  }
  // mTLS: a client certificate signed by the CA is required.
  o.tls.client_ca_file = dir.path() / "ca.pem";
  ASSERT_OK_AND_ASSIGN(auto s, MapServer::Start(o));
  client::ClientOptions co = tls_client(s->port());
  EXPECT_FALSE((*client::MapClient::Connect(co))->GetMapInfo().ok());
  co.client_cert_file = (dir.path() / "client.pem").string();
  co.client_key_file = (dir.path() / "client.key").string();
  ASSERT_OK_AND_ASSIGN(MapInfo info, (*client::MapClient::Connect(co))->GetMapInfo());
  EXPECT_EQ(info.sphere_count, 2);
  // Bad TLS files: a clear error at start.
  ServerOptions bad = o;
  bad.tls.key_file = dir.path() / "tokens";
  EXPECT_THAT(MapServer::Start(bad).status(), StatusIs(StatusCode::kInvalidArgument, "not PEM"));
}

TEST(Tokens, FileParsingAndAuthentication) {
  auto t = *CreateToken(kScopeRead | kScopeLocalize, {"city", "harbour"});
  EXPECT_EQ(t.token.size(), 4u + 8 + 1 + 64);
  EXPECT_EQ(t.entry.find(t.token.substr(13)), std::string::npos) << "the entry must not hold the secret";
  ASSERT_OK_AND_ASSIGN(Authorizer a, Authorizer::Parse("# c\n\n" + t.entry + "  # trailing comment\n"));
  EXPECT_EQ(a.size(), 1u);
  ASSERT_OK_AND_ASSIGN(Identity who, a.Authenticate("Bearer " + t.token));
  EXPECT_TRUE(who.MayUse("harbour"));
  EXPECT_FALSE(who.MayUse("other"));
  EXPECT_OK(Authorizer::Authorize(who, kScopeLocalize, "city"));
  EXPECT_THAT(Authorizer::Authorize(who, kScopeIngest, "city"), StatusIs(StatusCode::kPermissionDenied, "ingest"));
  std::string tampered = t.token;
  tampered.back() = tampered.back() == 'a' ? 'b' : 'a';
  EXPECT_THAT(a.Authenticate("Bearer " + tampered).status(), StatusIs(StatusCode::kUnauthenticated, ""));
  EXPECT_THAT(a.Authenticate(t.token).status(), StatusIs(StatusCode::kUnauthenticated, "Bearer"));
  for (const char* bad : {"abc sha256:00 scopes=read maps=*", "0123abcd md5:00 scopes=read maps=*",
                          "0123abcd sha256:0000000000000000000000000000000000000000000000000000000000000000 scopes=fly maps=*",
                          "0123abcd sha256:0000000000000000000000000000000000000000000000000000000000000000 scopes=read maps=../x"}) {
    EXPECT_THAT(Authorizer::Parse(bad).status(), StatusIs(StatusCode::kInvalidArgument, "line 1")) << bad;
  }
  EXPECT_THAT(ParseScopes("read,admin"), ::testing::Not(StatusIs(StatusCode::kInvalidArgument, "")));
  EXPECT_EQ(*ParseScopes("admin") & kScopeIngest, kScopeIngest);
}

}  // namespace
}  // namespace spheremap::server

namespace spheremap::server {
namespace {

// Global caps: past each, RESOURCE_EXHAUSTED at once, and a GetSphere from another client is
// still answered (its time printed; the 100 ms target is measured by `spheremap loadtest`).
TEST(Overload, CapsRefuseAtOnceAndTheServerStaysResponsive) {
  testing::TempDir dir;
  fs::create_directories(dir.path() / "maps");
  MakeMap(dir.path() / "maps" / "city.db", 4);
  ServerOptions o;
  o.maps_dir = dir.path() / "maps";
  o.listen = "127.0.0.1:0";
  o.worker_threads = 2;
  o.limits.max_streams = 16;
  o.limits.max_ingests = 2;
  ASSERT_OK_AND_ASSIGN(auto server, MapServer::Start(o));
  const std::string address = "127.0.0.1:" + std::to_string(server->port());
  // 200 streams that never send nor read, over 4 connections.
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  std::vector<std::unique_ptr<v1::MapService::Stub>> stubs;
  for (int i = 0; i < 4; ++i) {
    grpc::ChannelArguments args;
    args.SetInt("grpc.channel_id", i);  // distinct connections
    channels.push_back(grpc::CreateCustomChannel(address, grpc::InsecureChannelCredentials(), args));
    stubs.push_back(v1::MapService::NewStub(channels.back()));
  }
  constexpr int kStreams = 3000;
  std::vector<std::unique_ptr<grpc::ClientContext>> contexts;
  std::vector<std::unique_ptr<grpc::ClientReaderWriter<v1::StreamSpheresRequest, v1::StreamSpheresResponse>>> streams;
  for (int i = 0; i < kStreams; ++i) {
    contexts.push_back(std::make_unique<grpc::ClientContext>());
    streams.push_back(stubs[i % 4]->StreamSpheres(contexts.back().get()));
  }
  for (int i = 0; i < 500 && server->stats().refused_over_cap < kStreams - 16; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(server->stats().refused_over_cap, kStreams - 16);
  // Another client's GetSphere is served meanwhile.
  client::ClientOptions co;
  co.address = address;
  co.map = "city";
  co.timeout_s = 5;
  auto c = *client::MapClient::Connect(co);
  ASSERT_OK(c->GetMapInfo().status());  // the connection is up
  double worst_ms = 0;
  for (int i = 0; i < 20; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    ASSERT_OK_AND_ASSIGN(client::RemoteSphere s, c->GetSphere(1 + i % 4));
    worst_ms = std::max(worst_ms, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  std::printf("GetSphere beside %d idle streams (cap 16): worst of 20 %.2f ms\n", kStreams, worst_ms);
  EXPECT_LT(worst_ms, 1000.0);
  int exhausted = 0;
  for (int i = 0; i < kStreams; ++i) {
    streams[i]->WritesDone();  // the accepted ones then end OK, the refused ones already ended
    exhausted += streams[i]->Finish().error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED;
  }
  EXPECT_EQ(exhausted, kStreams - 16);
  // Ingests past the cap: refused at once.
  std::vector<std::unique_ptr<grpc::ClientContext>> ictx;
  std::vector<v1::IngestSpheresResponse> iresp(6);
  std::vector<std::unique_ptr<grpc::ClientWriter<v1::IngestSpheresRequest>>> ingests;
  const int64_t before = server->stats().refused_over_cap;
  for (int i = 0; i < 6; ++i) {
    ictx.push_back(std::make_unique<grpc::ClientContext>());
    ingests.push_back(stubs[0]->IngestSpheres(ictx.back().get(), &iresp[i]));
  }
  for (int i = 0; i < 500 && server->stats().refused_over_cap < before + 4; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(server->stats().refused_over_cap, before + 4);
  for (int i = 0; i < 6; ++i) {
    ictx[i]->TryCancel();
    ingests[i]->Finish();
  }
  ASSERT_OK(c->GetSphere(1).status());
}

TEST(Overload, UncommittedIngestBytesAreCappedAcrossStreams) {
  // 4 streams holding 396 MiB of unfinished blobs took RSS from 163 to 2,213 MiB: all ingests'
  // uncommitted bytes together are capped (here 1 MiB).
  testing::TempDir dir;
  fs::create_directories(dir.path() / "maps");
  MakeMap(dir.path() / "maps" / "city.db", 2);
  ServerOptions o;
  o.maps_dir = dir.path() / "maps";
  o.listen = "127.0.0.1:0";
  o.limits.max_ingest_buffered_bytes = 1 << 20;
  ASSERT_OK_AND_ASSIGN(auto server, MapServer::Start(o));
  auto stub = v1::MapService::NewStub(
      grpc::CreateChannel("127.0.0.1:" + std::to_string(server->port()), grpc::InsecureChannelCredentials()));
  auto open_blob = [&](grpc::ClientContext* ctx, v1::IngestSpheresResponse* resp, SphereId id) {
    auto w = stub->IngestSpheres(ctx, resp);
    v1::IngestSpheresRequest m;
    m.set_map("city");
    w->Write(m);
    m.Clear();
    proto::ToProto(Sphere(id, {1, 0, 0}), m.mutable_header());
    w->Write(m);
    m.Clear();
    m.mutable_chunk()->set_sphere_id(id);
    m.mutable_chunk()->set_channel(v1::DEPTH);
    m.mutable_chunk()->set_total_size(100 << 20);  // a blob that never finishes
    m.mutable_chunk()->set_data(std::string(700 << 10, 'x'));
    w->Write(m);
    return w;
  };
  grpc::ClientContext a_ctx, b_ctx;
  v1::IngestSpheresResponse a_resp, b_resp;
  auto a = open_blob(&a_ctx, &a_resp, 100);
  for (int i = 0; i < 500 && server->stats().ingest_buffered_bytes < (700 << 10); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  ASSERT_GE(server->stats().ingest_buffered_bytes, 700 << 10);
  auto b = open_blob(&b_ctx, &b_resp, 101);
  b->WritesDone();
  const grpc::Status refused = b->Finish();
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED) << refused.error_message();
  EXPECT_NE(refused.error_message().find("uncommitted ingest bytes"), std::string::npos) << refused.error_message();
  a_ctx.TryCancel();
  a->Finish();
  for (int i = 0; i < 500 && server->stats().ingest_buffered_bytes > 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(server->stats().ingest_buffered_bytes, 0);  // given back when the stream ended
}

}  // namespace
}  // namespace spheremap::server
