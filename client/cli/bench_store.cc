// spheremap bench-store: the map store's figures (docs/PERFORMANCE.md).
//   * nearest-k (k = 1, 4) latency over a map of N spheres (default 1,000,000), p50 and p99
//   * time to open that map (nothing is loaded eagerly)
//   * header ingest rate, and end-to-end ingest of full 2048x1024 spheres
//   * per channel: size and encode/decode time of every codec against PNG, measured in this run,
//     on the synthetic world and on ../shared/data when present

#include <cstdlib>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <random>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/image_io.h"
#include "core/image.h"
#include "bench_util.h"
#include "cli_util.h"
#include "commands.h"
#include "localizer/reference.h"
#include "localizer/run_io.h"
#include "localizer/synth/world.h"
#include "mapstore/codec.h"
#include "mapstore/map_store.h"

namespace spheremap::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

Status BenchQueries(const fs::path& path, int64_t n, int queries, json* out) {
  mapstore::Options o;
  o.read_only = true;
  o.create_if_missing = false;
  std::vector<double> open_ms;
  for (int i = 0; i < 5; ++i) {
    const auto a = Clock::now();
    SM_ASSIGN_OR_RETURN(auto s, mapstore::MapStore::Open(o, path));
    SM_RETURN_IF_ERROR(s->GetMapInfo().status());  // first read: schema checked, header parsed
    open_ms.push_back(Ms(a, Clock::now()));
  }
  (*out)["open_ms"] = Percentile(open_ms, 0.5);
  SM_ASSIGN_OR_RETURN(auto store, mapstore::MapStore::Open(o, path));
  const int64_t streets = StreetsFor(n);
  std::mt19937_64 rng(42);
  std::uniform_int_distribution<int64_t> pick(0, n - 1);
  std::uniform_real_distribution<double> jitter(-6, 6);
  for (int k : {1, 4}) {
    // Warm-up (page cache, statement preparation), then the measured queries.
    for (int i = 0; i < 200; ++i) SM_RETURN_IF_ERROR(store->Nearest(StreetPosition(pick(rng), streets), k).status());
    std::vector<double> us;
    us.reserve(queries);
    int64_t found = 0;
    for (int i = 0; i < queries; ++i) {
      const Eigen::Vector3d q = StreetPosition(pick(rng), streets) + Eigen::Vector3d(jitter(rng), jitter(rng), 0);
      const auto a = Clock::now();
      SM_ASSIGN_OR_RETURN(auto r, store->Nearest(q, k));
      us.push_back(Ms(a, Clock::now()) * 1000.0);
      found += static_cast<int64_t>(r.size());
    }
    if (found != int64_t(k) * queries) return absl::InternalError("nearest returned fewer than k spheres");
    (*out)["nearest_k" + std::to_string(k) + "_p50_us"] = Percentile(us, 0.5);
    (*out)["nearest_k" + std::to_string(k) + "_p99_us"] = Percentile(us, 0.99);
  }
  return absl::OkStatus();
}

std::string Png16(const ImageF& depth_m, double* decode_ms, double* to_metres_ms = nullptr) {
  cv::Mat m(depth_m.height, depth_m.width, CV_16UC1);
  for (int y = 0; y < depth_m.height; ++y)
    for (int x = 0; x < depth_m.width; ++x) {
      const double v = std::round(depth_m.at(x, y) * 1000.0);
      m.at<uint16_t>(y, x) = (v > 0 && v <= 65535) ? uint16_t(v) : 0;
    }
  std::vector<uint8_t> buf;
  cv::imencode(".png", m, buf, {cv::IMWRITE_PNG_COMPRESSION, 9});
  *decode_ms = TimeMs(9, [&] { cv::Mat d = cv::imdecode(buf, cv::IMREAD_UNCHANGED); });
  if (to_metres_ms) {
    *to_metres_ms = TimeMs(9, [&] {
      cv::Mat d = cv::imdecode(buf, cv::IMREAD_UNCHANGED), f;
      d.convertTo(f, CV_32F, 0.001);
    });
  }
  return std::string(buf.begin(), buf.end());
}

// Depth clipped to what PNG-16 at 1 mm can hold, so that every codec encodes identical data.
ImageF ClipForPng16(ImageF d) {
  for (float& v : d.data) {
    v = std::round(v * 1000.f) / 1000.f;
    if (!(v > 0) || v > 65.535f) v = 0;
  }
  return d;
}

Result<json> BenchDepth(const ImageF& depth_in) {
  const ImageF depth = ClipForPng16(depth_in);
  json j;
  double png_dec = 0, png_metres = 0;
  const std::string png = Png16(depth, &png_dec, &png_metres);
  double png_reuse = 0;
  {
    const std::vector<uint8_t> buf(png.begin(), png.end());
    cv::Mat dst;
    png_reuse = TimeMs(9, [&] { cv::imdecode(buf, cv::IMREAD_UNCHANGED, &dst); });
  }
  j["png16_decode_reused_ms"] = png_reuse;
  j["png16_bytes"] = png.size();
  j["png16_decode_ms"] = png_dec;
  j["png16_decode_to_metres_ms"] = png_metres;
  struct Variant {
    const char* name;
    mapstore::DepthCodecOptions o;
  };
  mapstore::DepthCodecOptions med, left, planar, inv, inv_rgbd, lossless;
  // Structured-light RGB-D noise is about 1.5e-3 1/m in inverse depth (sigma_z ~ 1.5 mm * z^2):
  // the step a noise-matched encoding of such data would use.
  inv_rgbd.codec = mapstore::Codec::kDepthInverse;
  inv_rgbd.inverse_step = 1e-3;
  med.predictor = mapstore::Predictor::kMed;
  planar.predictor = mapstore::Predictor::kPlanar;
  left.predictor = mapstore::Predictor::kLeft;
  inv.codec = mapstore::Codec::kDepthInverse;
  for (const Variant& v : {Variant{"lossless", lossless}, Variant{"lossless_med", med}, Variant{"lossless_left", left}, Variant{"lossless_planar", planar},
                          Variant{"inverse_1e-4", inv}, Variant{"inverse_1e-3", inv_rgbd}}) {
    std::string blob;
    const double enc = TimeMs(3, [&] { blob = *mapstore::EncodeDepth(depth, v.o); });
    const double dec = TimeMs(9, [&] { auto d = mapstore::DecodeDepth(blob); });
    // Into a reused image, against PNG into a reused cv::Mat (what a decode thread does).
    ImageF reused;
    const double dec_reuse = TimeMs(9, [&] { (void)mapstore::DecodeDepthInto(blob, &reused); });
    SM_ASSIGN_OR_RETURN(ImageF back, mapstore::DecodeDepth(blob));
    double max_err = 0;
    for (size_t i = 0; i < depth.data.size(); ++i) max_err = std::max(max_err, double(std::abs(back.data[i] - depth.data[i])));
    j[v.name] = {{"bytes", blob.size()}, {"vs_png16_size", double(blob.size()) / png.size()}, {"encode_ms", enc},
                 {"decode_ms", dec}, {"decode_speedup_vs_png16", png_dec / dec},
                 {"decode_speedup_vs_png16_to_metres", png_metres / dec}, {"max_abs_error_m", max_err},
                 {"decode_reused_ms", dec_reuse}, {"decode_reused_speedup_vs_png16_reused", png_reuse / dec_reuse}};
  }
  return j;
}

Result<json> BenchImage(const ImageU8& img) {
  json j;
  struct Variant {
    const char* name;
    mapstore::Codec codec;
  };
  double png_bytes = 0, png_dec = 0;
  for (const Variant& v : {Variant{"png", mapstore::Codec::kImagePng}, Variant{"zstd_filtered", mapstore::Codec::kImageZstdFiltered},
                           Variant{"webp_lossless", mapstore::Codec::kImageWebpLossless},
                           Variant{"jpeg_q90", mapstore::Codec::kImageJpeg}}) {
    mapstore::ImageCodecOptions o;
    o.codec = v.codec;
    std::string blob;
    const double enc = TimeMs(v.codec == mapstore::Codec::kImageWebpLossless ? 1 : 3, [&] { blob = *mapstore::EncodeImage(img, o); });
    const double dec = TimeMs(3, [&] { auto d = mapstore::DecodeImage(blob); });
    if (v.codec == mapstore::Codec::kImagePng) {
      png_bytes = double(blob.size());
      png_dec = dec;
    }
    j[v.name] = {{"bytes", blob.size()}, {"vs_png_size", blob.size() / png_bytes}, {"encode_ms", enc},
                 {"decode_ms", dec}, {"decode_speedup_vs_png", png_dec / dec}};
  }
  return j;
}

Result<json> BenchReference(const ImageU8& rgb, const ImageF& depth, const CameraModel& cam) {
  json j;
  localizer::PreparedSphere p;
  const double prep = TimeMs(1, [&] { p = *localizer::PrepareReference(rgb, depth, cam); });
  std::vector<mapstore::EncodedBlob> blobs;
  const double enc = TimeMs(1, [&] { blobs = *localizer::EncodeReference(p); });
  int64_t total = 0, salient_bytes = 0;
  size_t salient_points = 0;
  for (const auto& b : blobs) {
    total += static_cast<int64_t>(b.bytes.size());
    if (b.channel == Channel::kSalientPoints) salient_bytes += static_cast<int64_t>(b.bytes.size());
  }
  for (const SalientPoints& sp : p.salient) salient_points += sp.size();
  j["salient_level_kb"] = salient_bytes / 1024.0;  // every level's salient points
  j["salient_points"] = salient_points;
  SM_ASSIGN_OR_RETURN(std::string sal, mapstore::EncodeSaliency(p.levels[0].saliency, cam.width, cam.height));
  j["saliency_level0_kb"] = sal.size() / 1024.0;
  j["saliency_level0_count"] = p.levels[0].saliency.size();
  j["prepare_ms"] = prep;
  j["encode_all_ms"] = enc;
  j["sphere_bytes"] = total;
  // End-to-end ingest: prepare + encode + transactional write.
  SM_ASSIGN_OR_RETURN(auto store, mapstore::MapStore::Open({}, mapstore::kInMemoryPath));
  const int n = 3;
  const auto a = Clock::now();
  for (int i = 0; i < n; ++i) {
    SM_ASSIGN_OR_RETURN(auto prepared, localizer::PrepareReference(rgb, depth, cam));
    SM_ASSIGN_OR_RETURN(auto b, localizer::EncodeReference(prepared));
    mapstore::WriteBatch batch;
    SphereHeader h;
    h.camera = cam;
    h.num_levels = 3;
    h.pose.translation = {double(i), 0, 0};
    batch.PutSphere(h, std::move(b));
    SM_RETURN_IF_ERROR(store->Write(batch).status());
  }
  j["ingest_spheres_per_s"] = n / (Ms(a, Clock::now()) / 1000.0);
  // Store-only write of pre-encoded spheres, one sphere a batch: in memory with every blob decoded
  // and checked against its sphere (the default) and without; into a file with synchronous NORMAL
  // (the default) and FULL (an fsync per commit), unvalidated to show the commit's cost alone.
  const int m = 20;
  auto writes_per_s = [&](mapstore::MapStore& to, double y) -> Result<double> {
    const auto b0 = Clock::now();
    for (int i = 0; i < m; ++i) {
      mapstore::WriteBatch batch;
      SphereHeader h;
      h.camera = cam;
      h.num_levels = 3;
      h.pose.translation = {double(i), y, 0};
      batch.PutSphere(h, blobs);
      SM_RETURN_IF_ERROR(to.Write(batch).status());
    }
    return m / (Ms(b0, Clock::now()) / 1000.0);
  };
  SM_ASSIGN_OR_RETURN(const double validated, writes_per_s(*store, 5));
  j["store_write_spheres_per_s"] = validated;
  mapstore::Options unchecked;
  unchecked.validate_blobs = false;
  SM_ASSIGN_OR_RETURN(auto raw_store, mapstore::MapStore::Open(unchecked, mapstore::kInMemoryPath));
  SM_ASSIGN_OR_RETURN(const double unvalidated, writes_per_s(*raw_store, 5));
  j["store_write_unvalidated_spheres_per_s"] = unvalidated;
  char tmpl[] = "/tmp/spheremap_bench_store_XXXXXX";
  if (const char* dir = mkdtemp(tmpl)) {
    // A first file is slower whatever its setting (measured: ~60 against ~90 spheres/s): a warm-up
    // file first, then FULL and NORMAL alternately, twice each, the better of each kept.
    int pass = 0;
    for (const int mode : {0, 1, 2, 1, 2}) {
      mapstore::Options fo;
      fo.synchronous_full = mode == 1;
      fo.validate_blobs = false;  // the commit's cost alone
      const std::filesystem::path file = std::filesystem::path(dir) / ("f" + std::to_string(pass++) + ".db");
      SM_ASSIGN_OR_RETURN(auto file_store, mapstore::MapStore::Open(fo, file));
      SM_ASSIGN_OR_RETURN(const double rate, writes_per_s(*file_store, 5));
      if (mode == 0) continue;
      const char* key = mode == 1 ? "file_write_full_spheres_per_s" : "file_write_normal_spheres_per_s";
      j[key] = std::max(j.value(key, 0.0), rate);
    }
    std::error_code ec;
    std::filesystem::remove_all(dir, ec);
  }
  return j;
}

}  // namespace

int RunBenchStore(int argc, char** argv) {
  CLI::App app{"Benchmark the map store: nearest-k latency and open time over a large map, ingest rates,\n"
               "and every channel codec against PNG on the synthetic world and on ../shared/data."};
  app.name("spheremap bench-store");
  int64_t spheres = 1000000;
  int queries = 20000, width = 2048;
  std::string work, data;
  int frame = 0;
  bool keep = false, reuse = false;
  CommonFlags flags;
  app.add_option("--spheres", spheres, "spheres in the query benchmark map")->capture_default_str();
  app.add_option("--queries", queries, "measured queries per k")->capture_default_str();
  app.add_option("--sphere-width", width, "width of the codec benchmark sphere")->capture_default_str();
  app.add_option("--work", work, "scratch directory (default: a temp dir)");
  app.add_option("--frame", frame, "frame of each real run whose images are measured (clamped to the run's last)")
      ->capture_default_str()->check(CLI::NonNegativeNumber);
  app.add_option("--data", data, "shared data root (default: $SPHEREMAP_SHARED_DATA, ../shared/data, ../../shared/data)");
  app.add_flag("--keep", keep, "keep the scratch map");
  app.add_flag("--reuse", reuse, "reuse the map a previous --keep run left in --work (must hold --spheres)");
  AddCommonFlags(app, &flags, "print JSON on stdout");
  SPHEREMAP_PARSE(app, argc, argv);
  SetupLogging(flags);
  if (data.empty()) {
    const char* env = std::getenv("SPHEREMAP_SHARED_DATA");
    for (const std::string& c : {std::string(env ? env : ""), std::string("../shared/data"), std::string("../../shared/data")}) {
      if (!c.empty() && fs::is_directory(c)) {
        data = c;
        break;
      }
    }
  }
  if (spheres < 100 || queries < 10) return Fail(absl::InvalidArgumentError("--spheres >= 100, --queries >= 10"), "bench-store");
  const fs::path dir = work.empty() ? fs::temp_directory_path() / ("spheremap_bench_" + std::to_string(::getpid())) : fs::path(work);
  fs::create_directories(dir);
  const fs::path map = dir / "bench.db";
  json j;
  j["spheres"] = spheres;
  j["queries"] = queries;
  if (!(reuse && fs::exists(map))) {
    for (const char* s : {"", "-wal", "-shm"}) fs::remove(map.string() + s);
    spdlog::info("bench-store: building a map of {} sphere headers in {}", spheres, map.string());
    if (Status st = BuildHeaderMap(map, spheres, &j); !st.ok()) return Fail(st, "bench-store");
  }
  spdlog::info("bench-store: queries");
  if (Status st = BenchQueries(map, spheres, queries, &j); !st.ok()) return Fail(st, "bench-store");
  {
    std::error_code ec;
    j["map_file_mb"] = fs::file_size(map, ec) / 1e6;
  }
  if (!keep && !reuse) fs::remove_all(dir);

  // Synthetic sphere.
  spdlog::info("bench-store: codecs on a synthetic {}x{} sphere", width, width / 2);
  const auto world = localizer::synth::World::Generate({});
  const CameraModel cam = CameraModel::Equirectangular(width, width / 2);
  const localizer::synth::Rendered r = world->Render(world->VehiclePose(35, 3, 2.2), cam, {});
  auto depth = BenchDepth(r.depth);
  auto image = BenchImage(r.rgb);
  auto grey = BenchImage(ToGrey(r.rgb));
  auto ref = BenchReference(r.rgb, r.depth, cam);
  for (const auto* s : {&depth, &image, &grey, &ref}) {
    if (!s->ok()) return Fail(s->status(), "bench-store");
  }
  j["synthetic"] = {{"size", {width, width / 2}}, {"depth", *depth}, {"rgb", *image}, {"intensity", *grey}, {"reference", *ref}};
  j["depth_lossless_vs_png_size"] = (*depth)["lossless"]["vs_png16_size"];
  j["depth_lossless_vs_png_decode_speedup"] = (*depth)["lossless"]["decode_speedup_vs_png16"];
  j["depth_inverse_vs_png_size"] = (*depth)["inverse_1e-4"]["vs_png16_size"];
  j["salient_level_kb"] = (*ref)["salient_level_kb"];
  j["ingest_spheres_per_s"] = (*ref)["ingest_spheres_per_s"];

  // Real data, when present.
  json real = json::object();
  for (const char* name : {"courtyard_equirect_rgbd9", "livingroom1_micro", "open3d_rgbd"}) {
    const fs::path run_dir = fs::path(data) / name;
    if (!fs::exists(run_dir / "rgb.txt")) {
      spdlog::warn("bench-store: SKIPPED {} (not present under {})", name, data);
      real[name] = "skipped: not present";
      continue;
    }
    auto run = localizer::OpenRun(run_dir);
    if (!run.ok() || run->frames.empty() || run->frames[0].depth.empty()) {
      real[name] = "skipped: " + (run.ok() ? std::string("no depth") : run.status().ToString());
      continue;
    }
    const size_t fi = std::min(size_t(frame), run->frames.size() - 1);
    const localizer::RunFrame& f = run->frames[fi];
    auto rgb = LoadRgb(f.rgb);
    auto d = LoadDepth(f.depth, run->intrinsics.depth_scale);
    if (!rgb.ok() || !d.ok()) {
      real[name] = "skipped: " + (rgb.ok() ? d.status() : rgb.status()).ToString();
      continue;
    }
    auto rd = BenchDepth(*d);
    auto ri = BenchImage(*rgb);
    auto rr = BenchReference(*rgb, *d, run->intrinsics.camera);
    if (!rd.ok() || !ri.ok() || !rr.ok()) return Fail(!rd.ok() ? rd.status() : !ri.ok() ? ri.status() : rr.status(), name);
    real[name] = {{"frame", fi}, {"size", {rgb->width, rgb->height}}, {"depth", *rd}, {"rgb", *ri}, {"reference", *rr}};
    spdlog::info("bench-store: {}: lossless depth {:.3f} x PNG-16, decode {:.1f} x faster", name,
                 (*rd)["lossless"]["vs_png16_size"].get<double>(),
                 (*rd)["lossless"]["decode_speedup_vs_png16"].get<double>());
  }
  j["real_data"] = real;
  spdlog::info("bench-store: nearest k=4 p50 {:.1f} us, p99 {:.1f} us over {} spheres; open {:.1f} ms",
               j["nearest_k4_p50_us"].get<double>(), j["nearest_k4_p99_us"].get<double>(), spheres,
               j["open_ms"].get<double>());
  if (flags.json) PrintJson(j);
  return 0;
}

}  // namespace spheremap::cli
