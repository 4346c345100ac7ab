// The throwaway cluster is real: libpq connects to it, PostGIS answers a nearest-neighbour query
// through a GiST index as brute force does, and Stop() leaves neither a server nor a folder.
// Needs Debian's postgresql-15 and postgresql-15-postgis-3 (scripts/install-deps.sh): without
// them the test fails, it never skips (issue 24: CI starts real services).

#include "support/pg_cluster.h"

#include <libpq-fe.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <string>
#include <vector>

namespace spheremap::support {
namespace {

struct Conn {
  PGconn* c = nullptr;
  ~Conn() {
    if (c) PQfinish(c);
  }
};

// One statement; its rows (first column as text).
std::vector<std::string> Query(PGconn* c, const std::string& sql) {
  PGresult* r = PQexec(c, sql.c_str());
  std::vector<std::string> rows;
  const ExecStatusType st = PQresultStatus(r);
  EXPECT_TRUE(st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK) << sql << ": " << PQerrorMessage(c);
  for (int i = 0; st == PGRES_TUPLES_OK && i < PQntuples(r); ++i) rows.push_back(PQgetvalue(r, i, 0));
  PQclear(r);
  return rows;
}

TEST(PgCluster, StartsServesPostgisAndLeavesNothingBehind) {
  auto started = PgCluster::Start();
  ASSERT_TRUE(started.ok()) << started.status();
  std::unique_ptr<PgCluster> pg = std::move(*started);
  const std::filesystem::path dir = pg->dir();
  EXPECT_TRUE(std::filesystem::exists(dir / "data" / "PG_VERSION"));
  ASSERT_TRUE(pg->Psql("CREATE DATABASE maps").ok());
  Conn conn;
  conn.c = PQconnectdb(pg->conninfo("maps").c_str());
  ASSERT_EQ(PQstatus(conn.c), CONNECTION_OK) << PQerrorMessage(conn.c);
  EXPECT_EQ(Query(conn.c, "SHOW fsync"), std::vector<std::string>{"off"});
  Query(conn.c, "CREATE EXTENSION postgis");
  Query(conn.c, "CREATE TABLE s (id bigint PRIMARY KEY, p geometry(PointZ))");
  Query(conn.c, "CREATE INDEX s_p ON s USING gist (p gist_geometry_ops_nd)");
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-500, 500);
  std::vector<std::array<double, 3>> pts(2000);
  std::string insert = "INSERT INTO s VALUES ";
  for (size_t i = 0; i < pts.size(); ++i) {
    pts[i] = {u(rng), u(rng), u(rng) / 50};
    insert += (i ? "," : "") + std::string("(") + std::to_string(i) + ", ST_MakePoint(" + std::to_string(pts[i][0]) +
              "," + std::to_string(pts[i][1]) + "," + std::to_string(pts[i][2]) + "))";
  }
  Query(conn.c, insert);
  Query(conn.c, "ANALYZE s");
  // The 5 nearest of a query point in 3-D (<<->> is the n-D distance the GiST index orders by).
  const std::array<double, 3> q = {12.5, -40.25, 1.0};
  const std::vector<std::string> got = Query(
      conn.c, "SELECT id FROM s ORDER BY p <<->> ST_MakePoint(12.5, -40.25, 1.0) LIMIT 5");
  std::vector<std::pair<double, size_t>> brute;
  for (size_t i = 0; i < pts.size(); ++i) {
    const double dx = pts[i][0] - q[0], dy = pts[i][1] - q[1], dz = pts[i][2] - q[2];
    brute.push_back({dx * dx + dy * dy + dz * dz, i});
  }
  std::sort(brute.begin(), brute.end());
  ASSERT_EQ(got.size(), 5u);
  for (size_t i = 0; i < 5; ++i) EXPECT_EQ(got[i], std::to_string(brute[i].second)) << i;
  // The plan uses the index.
  const std::vector<std::string> plan = Query(
      conn.c, "EXPLAIN SELECT id FROM s ORDER BY p <<->> ST_MakePoint(12.5, -40.25, 1.0) LIMIT 5");
  bool index = false;
  for (const std::string& line : plan) index |= line.find("s_p") != std::string::npos;
  EXPECT_TRUE(index) << "the nearest-neighbour query did not use the GiST index";
  PQfinish(conn.c);
  conn.c = nullptr;
  const int port = pg->port();
  ASSERT_TRUE(pg->Stop().ok());
  EXPECT_FALSE(std::filesystem::exists(dir));
  Conn gone;
  gone.c = PQconnectdb(("host=127.0.0.1 port=" + std::to_string(port) + " user=postgres connect_timeout=2").c_str());
  EXPECT_NE(PQstatus(gone.c), CONNECTION_OK) << "the server still answers after Stop()";
  EXPECT_TRUE(pg->Stop().ok());  // idempotent
}

TEST(PgCluster, AMissingBinaryIsAClearError) {
  PgClusterOptions o;
  o.bin_dir = "/nonexistent/bin";
  auto started = PgCluster::Start(o);
  ASSERT_FALSE(started.ok());
  EXPECT_EQ(started.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(std::string(started.status().message()).find("/nonexistent/bin/initdb"), std::string::npos);
}

}  // namespace
}  // namespace spheremap::support
