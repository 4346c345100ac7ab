#include "pg_util.h"

#include <endian.h>

#include <cstring>

namespace spheremap::mapstore::internal {

namespace {

// Type OIDs of the PostgreSQL catalogue (pg_type.dat): stable across versions.
constexpr unsigned kBool = 16, kBytea = 17, kInt8 = 20, kInt2 = 21, kInt4 = 23, kText = 25, kFloat4 = 700,
                   kFloat8 = 701, kVarchar = 1043;

bool ValidMapName(std::string_view name) {
  if (name.empty() || name.size() > 48 || name[0] == '.') return false;
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
                    c == '-' || c == '.';
    if (!ok) return false;
  }
  return true;
}

std::string PercentDecode(std::string_view s) {
  auto hex = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    c = static_cast<char>(c | 32);
    return c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1;
  };
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size() && hex(s[i + 1]) >= 0 && hex(s[i + 2]) >= 0) {
      out += static_cast<char>(hex(s[i + 1]) * 16 + hex(s[i + 2]));
      i += 2;
    } else {
      out += s[i];
    }
  }
  return out;
}

}  // namespace

bool IsPgUrl(std::string_view path) {
  return path.rfind("postgresql://", 0) == 0 || path.rfind("postgres://", 0) == 0;
}

Result<PgLocation> ParsePgUrl(std::string_view url) {
  if (!IsPgUrl(url)) return absl::InvalidArgumentError("not a postgresql:// URL");
  PgLocation loc;
  loc.map = "map";
  const size_t q = url.find('?');
  std::string base(url.substr(0, q));
  std::string rest;
  if (q != std::string_view::npos) {
    std::string_view query = url.substr(q + 1);
    while (!query.empty()) {
      const size_t amp = query.find('&');
      const std::string_view kv = query.substr(0, amp);
      if (kv.rfind("map=", 0) == 0) {
        loc.map = PercentDecode(kv.substr(4));
      } else if (!kv.empty()) {
        rest += (rest.empty() ? "" : "&") + std::string(kv);
      }
      if (amp == std::string_view::npos) break;
      query = query.substr(amp + 1);
    }
  }
  if (!ValidMapName(loc.map)) {
    return absl::InvalidArgumentError("map name '" + loc.map +
                                      "' in the URL must be 1-48 characters of [A-Za-z0-9_.-], not starting with '.'");
  }
  loc.conninfo = rest.empty() ? base : base + "?" + rest;
  loc.schema = "map_" + loc.map;
  const size_t authority = base.find("://") + 3;
  const size_t path = base.find('/', authority);
  loc.several_hosts = base.substr(authority, path == std::string::npos ? std::string::npos : path - authority)
                          .find(',') != std::string::npos;
  loc.primary_conninfo = loc.reader_conninfo = loc.conninfo;
  if (loc.several_hosts && rest.find("target_session_attrs=") == std::string::npos) {
    const std::string sep = rest.empty() ? "?" : "&";
    loc.primary_conninfo = loc.conninfo + sep + "target_session_attrs=read-write";
    loc.reader_conninfo = loc.conninfo + sep + "target_session_attrs=prefer-standby";
  }
  return loc;
}

std::string RedactPgUrl(std::string_view url) {
  // scheme://user:password@host -> scheme://user:***@host
  const size_t scheme = url.find("://");
  if (scheme == std::string_view::npos) return std::string(url);
  const size_t start = scheme + 3;
  const size_t at = url.find('@', start);
  const size_t slash = url.find('/', start);
  if (at == std::string_view::npos || (slash != std::string_view::npos && slash < at)) return std::string(url);
  const size_t colon = url.find(':', start);
  if (colon == std::string_view::npos || colon > at) return std::string(url);
  return std::string(url.substr(0, colon + 1)) + "***" + std::string(url.substr(at));
}

std::string PgIdent(std::string_view name) {
  std::string out = "\"";
  for (char c : name) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

Status PgStatus(const char* sqlstate, const std::string& message, const char* what) {
  const std::string state = sqlstate ? sqlstate : "";
  std::string msg = std::string("PostgreSQL, ") + what + ": " + message;
  while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
  if (!state.empty()) msg += " (SQLSTATE " + state + ")";
  const std::string cls = state.substr(0, 2);
  if (state.empty() || cls == "08" || state.rfind("57P", 0) == 0) return absl::UnavailableError(msg);
  if (cls == "40") return absl::AbortedError(msg);
  if (state == "25006") return absl::FailedPreconditionError(msg);
  if (cls == "23" || cls == "22") return absl::InvalidArgumentError(msg);
  if (cls == "53") return absl::ResourceExhaustedError(msg);
  if (cls == "XX") return absl::DataLossError(msg);
  if (cls == "42" && state == "42501") return absl::PermissionDeniedError(msg);
  return absl::InternalError(msg);
}

bool PgRelationMissing(const Status& st) {
  const std::string m(st.message());
  return m.find("(SQLSTATE 42P01)") != std::string::npos || m.find("(SQLSTATE 3F000)") != std::string::npos;
}

PgParams& PgParams::Add(unsigned type, std::string bytes) {
  types_.push_back(type);
  owned_at_.push_back(static_cast<int>(owned_.size()));
  owned_.push_back(std::move(bytes));
  values_.push_back(nullptr);
  lengths_.push_back(static_cast<int>(owned_.back().size()));
  formats_.push_back(1);
  return *this;
}

PgParams& PgParams::AddView(unsigned type, std::string_view v) {
  types_.push_back(type);
  owned_at_.push_back(-1);
  values_.push_back(v.data() ? v.data() : "");
  lengths_.push_back(static_cast<int>(v.size()));
  formats_.push_back(1);
  return *this;
}

PgParams& PgParams::Int64(int64_t v) {
  const uint64_t be = htobe64(static_cast<uint64_t>(v));
  return Add(kInt8, std::string(reinterpret_cast<const char*>(&be), 8));
}
PgParams& PgParams::Int32(int32_t v) {
  const uint32_t be = htobe32(static_cast<uint32_t>(v));
  return Add(kInt4, std::string(reinterpret_cast<const char*>(&be), 4));
}
PgParams& PgParams::Double(double v) {
  uint64_t bits;
  std::memcpy(&bits, &v, 8);
  const uint64_t be = htobe64(bits);
  return Add(kFloat8, std::string(reinterpret_cast<const char*>(&be), 8));
}
PgParams& PgParams::Text(std::string_view v) { return AddView(kText, v); }
PgParams& PgParams::Bytes(std::string_view v) { return AddView(kBytea, v); }

int64_t PgRows::Int(int row, int col) const {
  if (null(row, col)) return 0;
  const char* v = PQgetvalue(r_.get(), row, col);
  const int n = PQgetlength(r_.get(), row, col);
  switch (PQftype(r_.get(), col)) {
    case kInt8:
      if (n == 8) {
        uint64_t be;
        std::memcpy(&be, v, 8);
        return static_cast<int64_t>(be64toh(be));
      }
      break;
    case kInt4:
      if (n == 4) {
        uint32_t be;
        std::memcpy(&be, v, 4);
        return static_cast<int32_t>(be32toh(be));
      }
      break;
    case kInt2:
      if (n == 2) {
        uint16_t be;
        std::memcpy(&be, v, 2);
        return static_cast<int16_t>(be16toh(be));
      }
      break;
    case kBool:
      if (n == 1) return v[0] != 0;
      break;
  }
  return 0;
}

double PgRows::Double(int row, int col) const {
  if (null(row, col)) return 0;
  const char* v = PQgetvalue(r_.get(), row, col);
  const int n = PQgetlength(r_.get(), row, col);
  const unsigned type = PQftype(r_.get(), col);
  if (type == kFloat8 && n == 8) {
    uint64_t be;
    std::memcpy(&be, v, 8);
    const uint64_t bits = be64toh(be);
    double d;
    std::memcpy(&d, &bits, 8);
    return d;
  }
  if (type == kFloat4 && n == 4) {
    uint32_t be;
    std::memcpy(&be, v, 4);
    const uint32_t bits = be32toh(be);
    float f;
    std::memcpy(&f, &bits, 4);
    return f;
  }
  if (type == kInt8 || type == kInt4 || type == kInt2) return static_cast<double>(Int(row, col));
  return 0;
}

std::string_view PgRows::Bytes(int row, int col) const {
  if (null(row, col)) return {};
  const unsigned type = PQftype(r_.get(), col);
  if (type != kBytea && type != kText && type != kVarchar && type != 19 /* name */) return {};
  return {PQgetvalue(r_.get(), row, col), static_cast<size_t>(PQgetlength(r_.get(), row, col))};
}

int64_t PgRows::affected() const {
  const char* n = r_ ? PQcmdTuples(r_.get()) : "";
  return n && *n ? std::strtoll(n, nullptr, 10) : 0;
}

PgConn::~PgConn() {
  if (c_) PQfinish(c_);
}

Status PgConn::Connect(const std::string& conninfo) {
  if (c_) PQfinish(c_);
  // A connect timeout of 10 s unless the URL says otherwise (the URL, expanded from `dbname`,
  // overrides the keywords before it).
  const char* keys[] = {"connect_timeout", "dbname", nullptr};
  const char* values[] = {"10", conninfo.c_str(), nullptr};
  c_ = PQconnectdbParams(keys, values, /*expand_dbname=*/1);
  if (!c_) return absl::ResourceExhaustedError("PostgreSQL: out of memory for a connection");
  if (PQstatus(c_) != CONNECTION_OK) {
    std::string msg = PQerrorMessage(c_);
    while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
    PQfinish(c_);
    c_ = nullptr;
    return absl::UnavailableError("cannot connect to PostgreSQL: " + msg);
  }
  // libpq prints the server's notices and warnings to stderr by default; a library never prints.
  PQsetNoticeProcessor(c_, [](void*, const char*) {}, nullptr);
  return absl::OkStatus();
}

Status PgConn::Error(PGresult* r, const char* what) {
  const char* state = r ? PQresultErrorField(r, PG_DIAG_SQLSTATE) : nullptr;
  const std::string msg = r ? PQresultErrorMessage(r) : PQerrorMessage(c_);
  return PgStatus(state, msg.empty() ? std::string(PQerrorMessage(c_)) : msg, what);
}

Status PgConn::Exec(const std::string& sql) {
  if (!c_) return absl::UnavailableError("PostgreSQL: not connected");
  PGresult* r = PQexec(c_, sql.c_str());
  const ExecStatusType st = PQresultStatus(r);
  if (st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK) {
    PQclear(r);
    return absl::OkStatus();
  }
  Status s = Error(r, sql.size() > 80 ? (sql.substr(0, 77) + "...").c_str() : sql.c_str());
  PQclear(r);
  return s;
}

Result<PgRows> PgConn::Query(const char* sql, const PgParams& params) {
  if (!c_) return absl::UnavailableError("PostgreSQL: not connected");
  std::vector<const char*> values(params.values_);
  for (size_t i = 0; i < values.size(); ++i) {
    if (params.owned_at_[i] >= 0) values[i] = params.owned_[params.owned_at_[i]].data();
  }
  PGresult* r = PQexecParams(c_, sql, params.size(), params.types_.data(), values.data(), params.lengths_.data(),
                             params.formats_.data(), /*resultFormat=*/1);
  const ExecStatusType st = PQresultStatus(r);
  if (st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK) return PgRows(r);
  const std::string what(sql, std::min<size_t>(std::strlen(sql), 80));
  Status s = Error(r, what.c_str());
  PQclear(r);
  return s;
}

bool PgConn::in_transaction() const { return c_ && PQtransactionStatus(c_) != PQTRANS_IDLE; }

}  // namespace spheremap::mapstore::internal
