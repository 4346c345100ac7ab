// End-to-end: the `spheremap` binary on a small synthetic world — synth, build-gt, inspect,
// export-cloud — and its answers to bad input.

#include <cstdio>
#include <cstdlib>
#include <fstream>

#include <nlohmann/json.hpp>

#include "matchers.h"
#include "support/pg_cluster.h"

namespace spheremap {
namespace {

namespace fs = std::filesystem;

struct CommandResult {
  int exit_code = -1;
  std::string out, err;
};

std::string Binary() {
  const char* dir = std::getenv("SPHEREMAP_BIN_DIR");
  return (fs::path(dir ? dir : ".") / "bin" / "spheremap").string();
}

CommandResult RunCli(const std::string& args, const fs::path& tmp) {
  const fs::path out = tmp / "stdout.txt", err = tmp / "stderr.txt";
  const std::string cmd = Binary() + " " + args + " >" + out.string() + " 2>" + err.string();
  CommandResult r;
  const int status = std::system(cmd.c_str());
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream o(out), e(err);
  r.out.assign(std::istreambuf_iterator<char>(o), {});
  r.err.assign(std::istreambuf_iterator<char>(e), {});
  return r;
}

class CliTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new testing::TempDir();
    const auto r = RunCli("synth --out " + (dir_->path() / "world").string() +
                           " --blocks-x 1 --blocks-y 1 --sphere-width 256 --spacing 12 --overlap 0"
                           " --query-length 10 --query-fps 30 --json -q",
                       dir_->path());
    ASSERT_EQ(r.exit_code, 0) << r.err;
    synth_ = nlohmann::json::parse(r.out);
  }
  static void TearDownTestSuite() { delete dir_; }
  static testing::TempDir* dir_;
  static nlohmann::json synth_;
};
testing::TempDir* CliTest::dir_ = nullptr;
nlohmann::json CliTest::synth_;

TEST_F(CliTest, SynthWritesTheRunsOfTheConventions) {
  const fs::path w = dir_->path() / "world";
  EXPECT_GT(synth_["spheres"].get<int>(), 20);
  EXPECT_EQ(synth_["query_frames"].get<int>(), 31);
  for (const char* f : {"mapping/rgb.txt", "mapping/depth.txt", "mapping/groundtruth.txt", "mapping/ins.txt",
                        "mapping/intrinsics.txt", "query0/rgb.txt", "query0/right.txt", "query0/stereo.txt", "query0/groundtruth.txt"}) {
    EXPECT_TRUE(fs::exists(w / f)) << f;
  }
  std::ifstream intr(w / "mapping/intrinsics.txt");
  std::string content((std::istreambuf_iterator<char>(intr)), {});
  EXPECT_NE(content.find("equirectangular 256 128"), std::string::npos);
}

TEST_F(CliTest, BuildGtInspectAndExportCloud) {
  const fs::path map = dir_->path() / "map.db";
  auto r = RunCli("build-gt --input " + (dir_->path() / "world").string() + " --out " + map.string() +
                   " --salient-points 2000 --json -q",
               dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const int spheres = synth_["spheres"].get<int>();
  EXPECT_EQ(nlohmann::json::parse(r.out)["spheres"].get<int>(), spheres);
  r = RunCli("inspect " + map.string() + " --json --tiles", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto info = nlohmann::json::parse(r.out);
  EXPECT_EQ(info["spheres"].get<int>(), spheres);
  EXPECT_EQ(info["edges"].get<int>(), spheres - 1);
  EXPECT_EQ(info["edges_by_kind"]["odometry"].get<int>(), spheres - 1);
  bool salient = false;
  int64_t tile_spheres = 0;
  for (const auto& c : info["channels"]) salient |= c["channel"] == "salient_points";
  for (const auto& t : info["tile_list"]) tile_spheres += t["spheres"].get<int64_t>();
  EXPECT_TRUE(salient);
  EXPECT_EQ(tile_spheres, spheres);
  // The text form too.
  r = RunCli("inspect " + map.string(), dir_->path());
  ASSERT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("salient_points"), std::string::npos);

  r = RunCli("export-cloud " + map.string() + " --out " + (dir_->path() / "c.drc").string() + " --json -q", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto cloud = nlohmann::json::parse(r.out);
  EXPECT_GT(cloud["points"].get<int>(), 1000);
  EXPECT_GT(cloud["max_position_error_m"].get<double>(), 0);
  EXPECT_GT(fs::file_size(dir_->path() / "c.drc"), 1000u);
  r = RunCli("export-cloud " + map.string() + " --box -1000 -1000 -10 1000 1000 10 --out " +
              (dir_->path() / "c.ply").string() + " -q",
          dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_GT(fs::file_size(dir_->path() / "c.ply"), 15000u);
  // An existing map is not overwritten by accident.
  r = RunCli("build-gt --input " + (dir_->path() / "world").string() + " --out " + map.string() + " -q", dir_->path());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("--overwrite"), std::string::npos);
  // A map without a geodetic origin is not placed on the earth; one with it is, as GeoJSON whose
  // spheres sit near the origin (the synthetic world spans a few hundred metres).
  r = RunCli("export-geojson " + map.string() + " --out " + (dir_->path() / "no.geojson").string(), dir_->path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("no geodetic origin"), std::string::npos) << r.err;
  const fs::path earth = dir_->path() / "new" / "folder" / "earth.db";  // its folder made as mkdir -p would
  r = RunCli("build-gt --input " + (dir_->path() / "world").string() + " --out " + earth.string() +
                 " --salient-points 0 --geodetic-origin 48.85,2.35,35 -q",
             dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunCli("inspect " + earth.string() + " --json", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_DOUBLE_EQ(nlohmann::json::parse(r.out)["origin"]["lat_deg"].get<double>(), 48.85);
  const fs::path gj = dir_->path() / "map.geojson";
  r = RunCli("export-geojson " + earth.string() + " --out " + gj.string() + " -q", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream in(gj);
  const auto geo = nlohmann::json::parse(in);
  EXPECT_EQ(geo["type"], "FeatureCollection");
  int points = 0;
  for (const auto& f : geo["features"]) {
    if (f["geometry"]["type"] != "Point") continue;
    ++points;
    EXPECT_NEAR(f["geometry"]["coordinates"][0].get<double>(), 2.35, 0.01);   // lon
    EXPECT_NEAR(f["geometry"]["coordinates"][1].get<double>(), 48.85, 0.01);  // lat
  }
  EXPECT_EQ(points, spheres);
  r = RunCli("build-gt --input " + (dir_->path() / "world").string() + " --out " + (dir_->path() / "x.db").string() +
                 " --geodetic-origin 95,2,0",
             dir_->path());
  EXPECT_EQ(r.exit_code, 2);  // an invalid argument
  EXPECT_NE(r.err.find("--geodetic-origin"), std::string::npos) << r.err;
}

// The demo on a one-block city (a ~185 m loop, 512x256 spheres): the real builder closes the loop,
// the served map localises the query, the pictures are written; then the map is scored with
// export-trajectory + eval and rendered from with `render`.
TEST_F(CliTest, CopyToAPostgresqlDatabaseAndBack) {
  // The throwaway cluster (support/pg_cluster.h): never skipped, a missing PostgreSQL fails.
  auto started = support::PgCluster::Start();
  ASSERT_TRUE(started.ok()) << started.status();
  std::unique_ptr<support::PgCluster> pg = std::move(*started);
  ASSERT_TRUE(pg->Psql("CREATE DATABASE maps").ok());
  const fs::path map = dir_->path() / "copy_src.db", back = dir_->path() / "copy_back.db";
  auto r = RunCli("build-gt --input " + (dir_->path() / "world").string() + " --out " + map.string() +
                      " --salient-points 500 --json -q",
                  dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string url = pg->url("maps") + "?map=city";
  r = RunCli("copy " + map.string() + " '" + url + "' --json --batch 4", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto there = nlohmann::json::parse(r.out);
  const int spheres = synth_["spheres"].get<int>();
  EXPECT_EQ(there["spheres"].get<int>(), spheres);
  EXPECT_EQ(there["edges"].get<int>(), spheres - 1);
  EXPECT_GT(there["tiles_verified"].get<int>(), 0);
  EXPECT_NE(r.err.find("spheres ("), std::string::npos) << "no progress on stderr: " << r.err;
  // The database map is a map like any other: inspect, check, copy back.
  r = RunCli("inspect '" + url + "' --json", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["spheres"].get<int>(), spheres);
  r = RunCli("check '" + url + "' --json -q", dir_->path());
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  r = RunCli("copy '" + url + "' " + back.string() + " --json -q", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["blob_bytes"], there["blob_bytes"]);
  r = RunCli("export-trajectory " + back.string() + " --out " + (dir_->path() / "back.tum").string(), dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunCli("export-trajectory " + map.string() + " --out " + (dir_->path() / "src.tum").string(), dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream a(dir_->path() / "src.tum"), b(dir_->path() / "back.tum");
  const std::string ta((std::istreambuf_iterator<char>(a)), {}), tb((std::istreambuf_iterator<char>(b)), {});
  EXPECT_FALSE(ta.empty());
  EXPECT_EQ(ta, tb);
  // Into a map that exists: refused, exit 1, the existing map untouched.
  r = RunCli("copy " + map.string() + " '" + url + "'", dir_->path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("exists"), std::string::npos) << r.err;
  r = RunCli("inspect '" + url + "' --json", dir_->path());
  EXPECT_EQ(nlohmann::json::parse(r.out)["spheres"].get<int>(), spheres);
}

TEST(CliDemo, EndToEndOnASmallCityThenExportAndRender) {
  testing::TempDir tmp;
  const fs::path out = tmp.path() / "demo";
  auto r = RunCli("demo --out " + out.string() + " --blocks-x 1 --blocks-y 1 --block-pitch 50 --sphere-width 512"
                  " --query-length 40 --json -q",
                  tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  for (const char* key : {"ate_rmse_m", "ate_rot_rmse_deg", "hz", "lost_frames", "drift_before_pct", "drift_after_pct",
                          "bytes_streamed", "bytes_per_m", "level", "spheres", "edges", "loop_closures"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  std::printf("small demo: ATE %.3f m (fused with VO %.3f m), map ATE %.3f m, drift %.3f%% -> %.3f%%\n",
              j["ate_rmse_m"].get<double>(), j["fused_ate_rmse_m"].get<double>(), j["map_ate_rmse_m"].get<double>(),
              j["drift_before_pct"].get<double>(), j["drift_after_pct"].get<double>());
  EXPECT_GE(j["loop_closures"].get<int>(), 1);  // the map's loop-closure edges
  EXPECT_GE(j["loops_accepted"].get<int>(), j["loop_closures"].get<int>());
  EXPECT_LT(j["drift_after_pct"].get<double>(), j["drift_before_pct"].get<double>());
  // The drive follows the map: with keys every ~8 m (the builder's threshold of 10 at 512 px) the
  // map had a ~10 cm along-track slip between two neighbours and the lean drive was 2.2 or 7.6 cm
  // by stream timing (session 27, CI saw 7.56). With the default threshold of 8 below 1024 px
  // (72 keys, map 3.0-3.3 cm): measured 0.9, 1.3, 2.8, 2.9 cm in 4 runs (still bimodal by which
  // spheres each frame registers on); bounded below against the same drive on the full level too.
  EXPECT_EQ(j["lost_frames"].get<int>(), 0) << j["lost_at_frames"].dump();
  EXPECT_LT(j["ate_rmse_m"].get<double>(), 0.05);
  // The same drive with stereo VO fused with the map (a correction every 10 frames).
  for (const char* key : {"fused_ate_rmse_m", "fused_ate_world_rmse_m", "fused_corrections", "fused_lost_frames", "fused_hz"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(j["fused_lost_frames"].get<int>(), 0);
  EXPECT_GE(j["fused_corrections"].get<int>(), 4);
  EXPECT_LT(j["fused_ate_rmse_m"].get<double>(), 0.15);  // measured 9.6-9.7 cm (13.4 cm before session 24)
  // The lean stream: the salient sectors the pinhole sees, no full level.
  EXPECT_EQ(j["level"].get<std::string>(), "salient");
  EXPECT_EQ(j["spheres_streamed"].get<int>(), 0);
  EXPECT_GT(j["bytes_streamed"].get<int64_t>(), 100000);
  EXPECT_GT(j["bytes_per_m"].get<double>(), 0);
  EXPECT_GT(fs::file_size(out / "map.png"), 10000u);
  EXPECT_GT(fs::file_size(out / "views.png"), 10000u);

  // bench-stream on the same city (--reuse): the figures, one speed through one link.
  r = RunCli("bench-stream --reuse --out " + out.string() + " --speeds 20 --links 50:20 --json -q", tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto b = nlohmann::json::parse(r.out);
  for (const char* key : {"bytes_per_m_full", "bytes_per_m_lean", "ate_rmse_m_full", "ate_rmse_m_lean", "hz_lean",
                          "hz_full", "stalls_lean", "lost_frames_lean", "time_to_first_fix_s",
                          "repeat_drive_bytes_ratio"}) {
    EXPECT_TRUE(b.contains(key)) << key;
  }
  EXPECT_EQ(b["cases"].size(), 2u);  // full and lean through the one link at the one speed
  EXPECT_EQ(b["lost_frames_lean"].get<double>(), 0);
  EXPECT_LT(b["bytes_per_m_lean"].get<double>(), b["bytes_per_m_full"].get<double>());
  EXPECT_GT(b["time_to_first_fix_s"].get<double>(), 0);
  EXPECT_LT(b["repeat_drive_bytes_ratio"].get<double>(), 0.5);  // the repeat comes from the disk cache
  EXPECT_GT(b["repeat_drive"]["disk_loads"].get<int>(), 0);
  r = RunCli("bench-stream --reuse --out " + out.string() + " --links 10 -q", tmp.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("MBIT_PER_S:RTT_MS"), std::string::npos) << r.err;

  const fs::path map = out / "maps" / "city.db", poses = tmp.path() / "poses.txt";
  r = RunCli("export-trajectory " + map.string() + " --out " + poses.string() + " -q", tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunCli("eval --gt " + (out / "world" / "mapping" / "groundtruth.txt").string() + " --est " + poses.string() +
                 " --json",
             tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto e = nlohmann::json::parse(r.out);
  EXPECT_EQ(e["matched"].get<int>(), j["spheres"].get<int>());
  std::printf("small demo's map against the mapping run's ground truth: ATE %.3f m\n", e["ate_rmse_m"].get<double>());
  EXPECT_LT(e["ate_rmse_m"].get<double>(), 0.06);  // measured 3.0 cm (12.2 cm before session 27, 19.4 before 24)

  // The same drive on the map file's full level (no stream: the same answer every run), aligned as
  // the demo's, and the lean stream's no worse (issue 23's criterion, a margin of 10% and 5 mm).
  const fs::path full_traj = tmp.path() / "full.tum";
  r = RunCli("localize --map " + map.string() + " --input " + (out / "world" / "query0").string() + " --out " +
                 full_traj.string() + " --init-from-gt --json -q",
             tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["lost"].get<int>(), 0) << r.out;
  r = RunCli("eval --gt " + (out / "world" / "query0" / "groundtruth.txt").string() + " --est " + full_traj.string() +
                 " --json",
             tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const double full_ate = nlohmann::json::parse(r.out)["ate_rmse_m"].get<double>();
  std::printf("small demo's drive on the full level from the map file: ATE %.3f m (lean stream %.3f m)\n", full_ate,
              j["ate_rmse_m"].get<double>());
  EXPECT_LT(full_ate, 0.07);  // measured 3.5 cm (7.6 cm on the map of 35 keys)
  EXPECT_LE(j["ate_rmse_m"].get<double>(), 1.1 * full_ate + 0.005);

  // A map compared with itself: every tile the same; --apply then writes nothing.
  fs::copy_file(map, tmp.path() / "copy.db");
  r = RunCli("map-diff " + (tmp.path() / "copy.db").string() + " " + map.string() + " --apply --json -q", tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto d = nlohmann::json::parse(r.out);
  EXPECT_EQ(d["counts"]["same"].get<int>(), static_cast<int>(d["tiles"].size()));
  EXPECT_EQ(d["applied"]["tiles"].get<int>(), 0);

  // A view from the map at the first query pose.
  std::ifstream gt(out / "world" / "query0" / "groundtruth.txt");
  std::string line;
  while (std::getline(gt, line) && line[0] == '#') {
  }
  const std::string pose = line.substr(line.find(' ') + 1);
  r = RunCli("render --map " + map.string() + " --pose \"" + pose + "\" --camera \"500 500 319.5 239.5 640 480\" --out " +
                 (tmp.path() / "view.png").string() + " --json -q",
             tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_GT(nlohmann::json::parse(r.out)["coverage"].get<double>(), 0.5);
  EXPECT_GT(fs::file_size(tmp.path() / "view.png"), 10000u);
  r = RunCli("render --map " + map.string() + " --pose \"1e6 0 0 0 0 0 1\" --camera \"500 500 319.5 239.5 640 480\" --out " +
                 (tmp.path() / "far.png").string() + " -q",
             tmp.path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("no sphere"), std::string::npos) << r.err;
  r = RunCli("render --map " + map.string() + " --pose \"0 0 0 0 0 0 1\" --camera \"500 500\" --out x.png -q", tmp.path());
  EXPECT_EQ(r.exit_code, 2);
}

TEST(CliLocalize, ASmallCityOnTheFullLevelFromTheFirstFrame) {
  // Seed 2's small city (where the failure below was found; seeds 3 and 4 are the held-out
  // figures in docs/PERFORMANCE.md), its ground-truth map and a 40 m
  // drive at 10 m/s: frame 1 has no motion prior and is 1.1 m ahead of frame 0. Before the cold
  // hypotheses were ranked by MAD (converged or not, then registered again from the best) and a
  // converged wrong minimum stopped beating a not-converged pose 2 cm from the truth in a turn,
  // this drive was 15.3 cm off (max 0.31 m) on this map, and 7.2 m on the builder's map of the
  // same city (frame 1 stuck at frame 0's pose). Measured since: 3.7 cm, max 5.8 cm, 0 lost.
  testing::TempDir tmp;
  const fs::path world = tmp.path() / "world", map = tmp.path() / "city.db";
  auto r = RunCli("synth --out " + world.string() +
                      " --seed 2 --blocks-x 1 --blocks-y 1 --block-pitch 50 --sphere-width 512 --query-length 40 -q",
                  tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunCli("build-gt --input " + (world / "mapping").string() + " --out " + map.string() + " -q", tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunCli("localize --map " + map.string() + " --input " + (world / "query0").string() + " --out " +
                 (tmp.path() / "t.txt").string() + " --init-from-gt --json -q",
             tmp.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  std::printf("seed 2 small city, full level: ATE %.3f m (max %.3f m), %d lost\n", j["ate_rmse_m"].get<double>(),
              j["ate_max_m"].get<double>(), j["lost"].get<int>());
  EXPECT_EQ(j["ate_alignment"].get<std::string>(), "none");
  EXPECT_EQ(j["lost"].get<int>(), 0);
  EXPECT_LT(j["ate_rmse_m"].get<double>(), 0.07);
  EXPECT_LT(j["ate_max_m"].get<double>(), 0.12);
}

TEST_F(CliTest, BenchStereoOnTheSyntheticQueryRun) {
  auto r = RunCli("bench-stereo --input " + (dir_->path() / "world" / "query0").string() + " --json -q", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["ok"].get<int>(), j["frames"].get<int>());
  EXPECT_GT(j["hz"].get<double>(), 0);
  ASSERT_TRUE(j.contains("drift_pct"));
  EXPECT_LT(j["drift_pct"].get<double>(), 10.0);  // 10 m at 30 Hz
  r = RunCli("bench-stereo --input " + (dir_->path() / "world" / "mapping").string() + " -q", dir_->path());
  EXPECT_NE(r.exit_code, 0);  // spheres, no stereo pair
}

TEST_F(CliTest, BenchPeersScoresEveryMethodOnTheSamePairs) {
  const fs::path q = dir_->path() / "world" / "query0";
  auto r = RunCli("bench-peers --input " + q.string() + " --gap 1 --max-pairs 12 --json -q", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_TRUE(j.is_array());
  ASSERT_GE(j.size(), 1u);
  const int common = j[0]["common_pairs"].get<int>();
  for (const auto& m : j) {
    SCOPED_TRACE(m["method"].get<std::string>());
    EXPECT_EQ(m["pairs"].get<int>(), 12);
    EXPECT_EQ(m["common_pairs"].get<int>(), common);  // one set of pairs for every method
    EXPECT_GE(m["own_pairs"].get<int>(), common);
    EXPECT_LE(m["own_pairs"].get<int>(), 12);
    for (const char* key : {"rpe_trans_rmse_m", "rpe_trans_median_m", "rpe_trans_rmse_m_own", "rpe_rot_rmse_deg_own",
                            "failures", "ms_per_pair"}) {
      EXPECT_TRUE(m.contains(key)) << key;
    }
    if (m["own_pairs"].get<int>() == common) {
      EXPECT_DOUBLE_EQ(m["rpe_trans_rmse_m"].get<double>(), m["rpe_trans_rmse_m_own"].get<double>());
    }
  }
  EXPECT_EQ(j[0]["method"], "spheremap");
  EXPECT_EQ(j[0]["own_pairs"].get<int>(), 12);
  // 33 cm steps at 30 Hz in the tiny city: spheremap's median 1.4 mm over its 12 pairs (measured;
  // OpenCV's RgbdOdometry returned 1 of them, 34 cm off: most of the street is beyond its 4 m).
  EXPECT_LT(j[0]["rpe_trans_median_m_own"].get<double>(), 0.003);
}

TEST_F(CliTest, OdometryAndEvalOnTheSyntheticQueryRun) {
  const fs::path q = dir_->path() / "world" / "query0";
  auto r = RunCli("odometry --input " + q.string() + " --out " + (dir_->path() / "vo.txt").string() + " --json -q",
                  dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto vo = nlohmann::json::parse(r.out);
  EXPECT_EQ(vo["frames"].get<int>(), 31);
  EXPECT_EQ(vo["failures"].get<int>(), 0);
  r = RunCli("eval --gt " + (q / "groundtruth.txt").string() + " --est " + (dir_->path() / "vo.txt").string() + " --json",
             dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto e = nlohmann::json::parse(r.out);
  EXPECT_EQ(e["matched"].get<int>(), 31);
  EXPECT_EQ(e["ate_alignment"], "rigid");  // says which ATE it is (localize's is "none")
  // 33 cm steps (10 m/s at 30 Hz) in the synthetic street, moving cars and lighting noise.
  EXPECT_LT(e["rpe_trans_rmse_m"].get<double>(), 0.005);  // measured 0.7 mm
  for (const char* key : {"ate_rmse_m", "rpe_trans_rmse_m", "rpe_rot_rmse_deg", "matched"}) EXPECT_TRUE(e.contains(key));
  r = RunCli("eval --gt " + (q / "groundtruth.txt").string() + " --est " + (q / "rgb.txt").string(), dir_->path());
  EXPECT_NE(r.exit_code, 0);
}

TEST_F(CliTest, RegisterFramesAndMapSpheres) {
  const fs::path q = dir_->path() / "world" / "query0";
  auto r = RunCli("register --ref " + q.string() + ":0 --cur " + q.string() + ":1 --json", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["status"], "converged");
  EXPECT_LT(j["error_translation_m"].get<double>(), 5e-3);
  // A sphere of a map (built by the test above or here) against a query frame, from the known poses.
  const fs::path map = dir_->path() / "register_map.db";
  r = RunCli("build-gt --input " + (dir_->path() / "world").string() + " --out " + map.string() + " -q", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // A stored sphere against itself: decoded exactly as prepared, so the identity is the answer.
  r = RunCli("register --ref " + map.string() + ":2 --cur " + map.string() + ":2 --json", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["status"], "converged");
  EXPECT_LT(j["error_translation_m"].get<double>(), 1e-4);
  // A stored (256x128) sphere against a pinhole query frame 2.3 m away, from the known poses: runs
  // and reports its error (the tiny test sphere is too coarse for an accurate pose).
  r = RunCli("register --ref " + map.string() + ":2 --cur " + q.string() + ":0 --init-gt --json", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j.contains("error_translation_m"));
  EXPECT_GT(j["num_valid"].get<int>(), 0);
  r = RunCli("register --ref " + map.string() + ":999 --cur " + q.string() + ":0", dir_->path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("unknown sphere 999"), std::string::npos) << r.err;
  r = RunCli("register --ref " + q.string() + " --cur " + q.string() + ":0", dir_->path());
  EXPECT_EQ(r.exit_code, 2);
}

TEST_F(CliTest, BenchPlacesRanksOverASequenceWithTheStereoOdometry) {
  const fs::path map = dir_->path() / "places.db";
  auto r = RunCli("build-gt --input " + (dir_->path() / "world").string() + " --out " + map.string() +
                   " --salient-points 2000 -q",
               dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunCli("train-places " + map.string() + " --epochs 1 --views 8 --channels 4 -q", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string query = (dir_->path() / "world" / "query0").string();
  r = RunCli("bench-places --map " + map.string() + " --queries " + query +
                 " --every 20 --no-reloc --sequence 3 --sequence-step 5 --json",
             dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["sequence_frames"].get<int>(), 3);
  EXPECT_EQ(j["sequence_step"].get<int>(), 5);
  EXPECT_GT(j["queries"].get<int>(), 0);
  // The command's plumbing, not its accuracy: one epoch on this tiny world ranks 0 of its 2
  // queries right (measured); places_test and tests/zind_places_test assert the accuracy.
  EXPECT_LE(j["top1"].get<double>(), j["top5"].get<double>());
  EXPECT_LE(j["top5"].get<double>(), 1.0);
  EXPECT_EQ(j["ranked_by_signatures"].get<double>(), 1.0);
  // One frame relocalised with its depth (the query runs are RGB-D; the depth scale from the run's
  // intrinsics.txt): the refinement registers it. This tiny map may or may not place the frame
  // (exit 0, or 1 saying why); a depth of another size is a clear error.
  auto first_file = [&](const fs::path& run, const char* list) {
    std::ifstream in(run / list);
    std::string line;
    while (std::getline(in, line)) {
      if (!line.empty() && line[0] != '#') return (run / line.substr(line.find(' ') + 1)).string();
    }
    return std::string();
  };
  const std::string rgb0 = first_file(query, "rgb.txt"), depth0 = first_file(query, "depth.txt");
  const std::string sphere_depth = first_file(dir_->path() / "world" / "mapping", "depth.txt");  // 2:1, not 4:3
  ASSERT_FALSE(rgb0.empty());
  ASSERT_FALSE(depth0.empty());
  ASSERT_FALSE(sphere_depth.empty());
  const std::string camera = (fs::path(query) / "intrinsics.txt").string();
  r = RunCli("relocalise --map " + map.string() + " --image " + rgb0 + " --depth " + depth0 + " --camera " + camera +
                 " --json",
             dir_->path());
  ASSERT_TRUE(r.exit_code == 0 || r.exit_code == 1) << r.err;
  const auto reloc = nlohmann::json::parse(r.out);
  EXPECT_TRUE(reloc["used_depth"].get<bool>()) << r.out;
  EXPECT_EQ(reloc["ok"].get<bool>(), r.exit_code == 0);
  r = RunCli("relocalise --map " + map.string() + " --image " + rgb0 + " --depth " + sphere_depth + " --camera " +
                 camera + " -q",
             dir_->path());
  EXPECT_EQ(r.exit_code, 2);  // bad input (the README's exit codes)
  EXPECT_NE(r.err.find("the depth is"), std::string::npos) << r.err;
  // A run without right images cannot give the odometry: a clear error, not a guess.
  r = RunCli("bench-places --map " + map.string() + " --queries " + (dir_->path() / "world" / "mapping").string() +
                 " --sequence 3",
             dir_->path());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("right images"), std::string::npos) << r.err;
  // Localisation against the map file, relocalising through its place models: the first frame
  // without a given pose (this tiny map may or may not place it: exit 0, or 1 saying so), and a
  // run from the true first pose with VO and relocalisation on loss.
  const std::string traj = (dir_->path() / "local.txt").string();
  r = RunCli("localize --map " + map.string() + " --input " + query + " --out " + traj + " --max-frames 4 --json -q",
             dir_->path());
  EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 1) << r.err;
  if (r.exit_code == 1) EXPECT_NE(r.err.find("did not relocalise"), std::string::npos) << r.err;
  // A first pose far from the map: a clear error before any frame.
  r = RunCli("localize --map " + map.string() + " --input " + query + " --out " + traj +
                 " --init '5000 0 0 0 0 0 1' --max-frames 4 --json -q",
             dir_->path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("no sphere within 20 m of the first pose"), std::string::npos) << r.err;
  // Registrations that cannot converge (one iteration on 8 points, no odometry): every frame
  // lost, so the command fails and says why (the trajectory is written all the same); with
  // --max-lost 1 it is accepted.
  fs::remove(traj);
  const std::string hopeless = " --init-from-gt --iterations 1 --points 8 --no-odometry --max-frames 4 --json -q";
  r = RunCli("localize --map " + map.string() + " --input " + query + " --out " + traj + hopeless, dir_->path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_NE(r.err.find("of 4 frames lost"), std::string::npos) << r.err;
  EXPECT_TRUE(fs::exists(traj));
  r = RunCli("localize --map " + map.string() + " --input " + query + " --out " + traj + hopeless + " --max-lost 1",
             dir_->path());
  EXPECT_EQ(r.exit_code, 0) << r.err;
  const fs::path plot = dir_->path() / "plot";
  r = RunCli("localize --map " + map.string() + " --input " + query + " --out " + traj +
                 " --init-from-gt --vo --relocalise --max-frames 8 --plot " + plot.string() + " --json -q",
             dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto local = nlohmann::json::parse(r.out);
  EXPECT_EQ(local["map"], "file");
  EXPECT_EQ(local["frames"].get<int>(), 8);
  // --plot: the demo's pictures of this run (the map from above, real and synthesised views).
  EXPECT_GT(fs::file_size(plot / "map.png"), 10000u);
  EXPECT_GT(fs::file_size(plot / "views.png"), 10000u);
  EXPECT_TRUE(local.contains("view_mean_abs_diff"));
  r = RunCli("localize --server 127.0.0.1:1 --map city --input " + query + " --out " + traj + " --init-from-gt --plot " +
                 plot.string(),
             dir_->path());
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("--plot draws from a map file"), std::string::npos) << r.err;
  // A map without place models cannot relocalise: a clear error before any frame.
  const fs::path plain = dir_->path() / "plain.db";
  r = RunCli("build-gt --input " + (dir_->path() / "world").string() + " --out " + plain.string() + " -q", dir_->path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = RunCli("localize --map " + plain.string() + " --input " + query + " --out " + traj + " --relocalise", dir_->path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("train-places"), std::string::npos) << r.err;
}

TEST_F(CliTest, BadInputGetsClearErrors) {
  auto r = RunCli("inspect " + (dir_->path() / "nope.db").string(), dir_->path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("no map file"), std::string::npos) << r.err;
  const fs::path bad = dir_->path() / "bad.db";
  std::ofstream(bad) << std::string(4096, 'x');
  r = RunCli("inspect " + bad.string(), dir_->path());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("DATA_LOSS"), std::string::npos) << r.err;
  r = RunCli("train-places " + bad.string() + " --signature-offsets '-3,0.7,0;1,2'", dir_->path());
  EXPECT_EQ(r.exit_code, 2);  // invalid argument, before the map is opened
  EXPECT_NE(r.err.find("'1,2' is not an offset"), std::string::npos) << r.err;
  r = RunCli("build-gt --input " + dir_->path().string() + " --out " + (dir_->path() / "x.db").string(), dir_->path());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.err.find("intrinsics.txt"), std::string::npos) << r.err;
  // GNSS priors in WGS84: a malformed fix is named by its line; without an origin, refused.
  const fs::path gnss = dir_->path() / "gnss.txt";
  std::ofstream(gnss) << "# stamp lat lon height\n0.0 48.85 2.35 35\n0.1 48.85 oops 35\n";
  r = RunCli("build --input " + (dir_->path() / "world").string() + " --out " + (dir_->path() / "g.db").string() +
                 " --geodetic-origin 48.85,2.35,35 --prior-position-sigma 1 --gnss " + gnss.string(),
             dir_->path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("gnss.txt:3"), std::string::npos) << r.err;
  r = RunCli("build --input " + (dir_->path() / "world").string() + " --out " + (dir_->path() / "g.db").string() +
                 " --prior-position-sigma 1 --gnss " + gnss.string(),
             dir_->path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--gnss needs --geodetic-origin"), std::string::npos) << r.err;
  r = RunCli("frobnicate", dir_->path());
  EXPECT_EQ(r.exit_code, 2);
  r = RunCli("synth", dir_->path());  // --out is required
  EXPECT_EQ(r.exit_code, 2);
  r = RunCli("export-cloud " + (dir_->path() / "nope.db").string() + " --out x.txt", dir_->path());
  EXPECT_EQ(r.exit_code, 2);
  // `spheremap` hands localize to spheremap-places beside it (the same arguments); without it
  // there, a clear error that names it. Its own commands still run.
  const fs::path alone = dir_->path() / "alone";
  fs::create_directories(alone);
  fs::copy_file(Binary(), alone / "spheremap", fs::copy_options::overwrite_existing);
  const std::string cmd = (alone / "spheremap").string() + " localize --help >" + (alone / "out.txt").string() +
                          " 2>" + (alone / "err.txt").string();
  const int status = std::system(cmd.c_str());
  EXPECT_EQ(WIFEXITED(status) ? WEXITSTATUS(status) : -1, 1);
  std::ifstream err(alone / "err.txt");
  const std::string said((std::istreambuf_iterator<char>(err)), {});
  EXPECT_NE(said.find("spheremap-places"), std::string::npos) << said;
  EXPECT_EQ(std::system(((alone / "spheremap").string() + " eval --help >/dev/null").c_str()), 0);
  r = RunCli("localize --help", dir_->path());  // through the sibling in bin/
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("--map"), std::string::npos);
}

}  // namespace
}  // namespace spheremap
