#pragma once
// libpq, as the PostgreSQL backend uses it (private to mapstore/src): one connection (PgConn), the
// parameters of a statement (PgParams, all sent in binary), the rows of a result (PgRows, asked in
// binary and read by column type), and SQLSTATEs turned into Status codes in one place.
//
// Binary both ways keeps every double exact (no text round trip) and blobs byte for byte.

#include <libpq-fe.h>

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace spheremap::mapstore::internal {

// A `postgresql://` (or `postgres://`) URL split into libpq's URL and the map it names: the query
// parameter `map=NAME` (default "map") is spheremap's, every other one is libpq's.
// A URL naming several hosts (postgresql://primary:5432,standby:5432/DB) is a primary and its hot
// standbys: writes, notifications and the memory index go to the one that accepts writes
// (libpq's target_session_attrs=read-write), other reads prefer a standby (prefer-standby). A URL
// that sets target_session_attrs itself is taken as it is for every connection.
struct PgLocation {
  std::string conninfo;  // the URL without `map=`
  std::string map;       // 1-48 characters of [A-Za-z0-9_.-]
  std::string schema;    // the PostgreSQL schema holding the map: "map_" + map
  bool several_hosts = false;
  std::string primary_conninfo;  // the URL for writes (= conninfo for one host)
  std::string reader_conninfo;   // the URL for reads (= conninfo for one host)
};
bool IsPgUrl(std::string_view path);
Result<PgLocation> ParsePgUrl(std::string_view url);
// The URL with its password (if any) replaced by "***", for messages.
std::string RedactPgUrl(std::string_view url);

// Parameters of one statement, in order ($1, $2, ...). The views passed to Bytes() and Text()
// must outlive the statement's execution.
class PgParams {
 public:
  PgParams& Int64(int64_t v);
  PgParams& Int32(int32_t v);
  PgParams& Double(double v);
  PgParams& Text(std::string_view v);
  PgParams& Bytes(std::string_view v);
  int size() const { return static_cast<int>(types_.size()); }

 private:
  friend class PgConn;
  PgParams& Add(unsigned type, std::string bytes);
  PgParams& AddView(unsigned type, std::string_view v);
  std::vector<unsigned> types_;
  std::vector<std::string> owned_;  // big-endian scalars
  std::vector<const char*> values_;
  std::vector<int> lengths_;
  std::vector<int> formats_;
  std::vector<int> owned_at_;  // index into owned_ or -1 (a view)
};

// The rows of a statement (binary). Accessors check the column's type and size; a NULL reads 0 / "".
class PgRows {
 public:
  PgRows() = default;
  explicit PgRows(PGresult* r) : r_(r, &PQclear) {}
  int rows() const { return r_ ? PQntuples(r_.get()) : 0; }
  bool null(int row, int col) const { return PQgetisnull(r_.get(), row, col) != 0; }
  int64_t Int(int row, int col) const;  // int2, int4, int8, bool
  double Double(int row, int col) const;  // float4, float8
  std::string_view Bytes(int row, int col) const;  // bytea, text (raw)
  std::string Text(int row, int col) const { return std::string(Bytes(row, col)); }
  int64_t affected() const;  // rows an INSERT/UPDATE/DELETE touched

 private:
  std::shared_ptr<PGresult> r_;
};

class PgConn {
 public:
  PgConn() = default;
  ~PgConn();
  PgConn(const PgConn&) = delete;
  PgConn& operator=(const PgConn&) = delete;

  // Connects (connect_timeout from the URL, else 10 s); Unavailable with libpq's reason.
  Status Connect(const std::string& conninfo);
  bool healthy() const { return c_ && PQstatus(c_) == CONNECTION_OK; }
  // One or more statements without parameters or rows (DDL, BEGIN, SET).
  Status Exec(const std::string& sql);
  // One statement with parameters; its rows. The error's code follows its SQLSTATE (PgStatus).
  Result<PgRows> Query(const char* sql, const PgParams& params = PgParams());
  // Whether the connection is inside a transaction block (an error left one aborted).
  bool in_transaction() const;
  PGconn* raw() const { return c_; }

 private:
  Status Error(PGresult* r, const char* what);
  PGconn* c_ = nullptr;
};

// A Status for a failed statement: its SQLSTATE class decides the code (08 connection, 57P server
// shutdown -> Unavailable; 40 -> Aborted; 25006 read-only transaction -> FailedPrecondition;
// 23 integrity -> InvalidArgument; 53 resources -> ResourceExhausted; XX000/XX001/XX002 -> DataLoss;
// else Internal), the message names what was being done. The SQLSTATE is kept in the message.
Status PgStatus(const char* sqlstate, const std::string& message, const char* what);
// A PgStatus of a statement on a table or schema that does not exist (SQLSTATE 42P01, 3F000): a
// map deleted meanwhile, or one a standby has not replayed yet.
bool PgRelationMissing(const Status& st);

// A quoted identifier ("a""b").
std::string PgIdent(std::string_view name);

}  // namespace spheremap::mapstore::internal
