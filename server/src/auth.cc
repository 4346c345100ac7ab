#include "server/auth.h"

#include <openssl/crypto.h>
#include <openssl/rand.h>
#include <openssl/sha.h>

#include <algorithm>
#include <array>
#include <sstream>

#include "absl/strings/str_split.h"

#include "core/file_io.h"
#include "server/map_registry.h"

namespace spheremap::server {
namespace {

constexpr std::string_view kTokenPrefix = "smt_";
constexpr size_t kIdHex = 8;
constexpr size_t kSecretHex = 64;

struct MethodScope {
  const char* method;
  uint32_t scope;
};
// Every RPC of spheremap.v1.MapService and the scope it needs. IngestSpheres into a map that does not
// exist yet also needs admin (creating a map); that check is the ingest's own.
constexpr MethodScope kMethods[] = {
    {"ListMaps", kScopeRead},        {"GetMapInfo", kScopeRead},      {"QueryNearest", kScopeRead},
    {"GetSphere", kScopeRead},       {"ListTiles", kScopeRead},       {"GetTile", kScopeRead},
    {"GetTileCloud", kScopeRead},    {"GetGraph", kScopeRead},        {"GetChanges", kScopeRead},
    {"StreamSpheres", kScopeLocalize}, {"RenderView", kScopeLocalize}, {"RankPlaces", kScopeLocalize},
    {"Relocalise", kScopeLocalize},  {"IngestSpheres", kScopeIngest}, {"DeleteMap", kScopeAdmin},
    {"ListStreams", kScopeRead},
};

std::string Hex(const unsigned char* p, size_t n) {
  static const char* digits = "0123456789abcdef";
  std::string out(2 * n, '0');
  for (size_t i = 0; i < n; ++i) {
    out[2 * i] = digits[p[i] >> 4];
    out[2 * i + 1] = digits[p[i] & 15];
  }
  return out;
}

bool IsHex(std::string_view s) {
  return std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

// Debian's abseil keeps its own string_view type.
absl::string_view Absl(std::string_view v) { return absl::string_view(v.data(), v.size()); }

Status CheckMaps(const std::vector<std::string>& maps) {
  if (maps.empty()) return absl::InvalidArgumentError("a token needs at least one map (or *)");
  for (const std::string& m : maps) {
    if (m == "*") continue;
    SM_RETURN_IF_ERROR(MapRegistry::ValidateName(m));
  }
  return absl::OkStatus();
}

}  // namespace

std::string Sha256Hex(std::string_view data) {
  unsigned char digest[SHA256_DIGEST_LENGTH];
  SHA256(reinterpret_cast<const unsigned char*>(data.data()), data.size(), digest);
  return Hex(digest, sizeof(digest));
}

Result<uint32_t> ParseScopes(std::string_view list) {
  uint32_t bits = 0;
  for (const absl::string_view piece : absl::StrSplit(Absl(list), ',')) {
    const std::string s(piece);
    if (s == "read") bits |= kScopeRead;
    else if (s == "localize") bits |= kScopeLocalize;
    else if (s == "ingest") bits |= kScopeIngest;
    else if (s == "admin") bits |= kScopeAdmin | kScopeRead | kScopeLocalize | kScopeIngest;
    else return absl::InvalidArgumentError("unknown scope '" + s + "' (read, localize, ingest, admin)");
  }
  return bits;
}

std::string ScopesToString(uint32_t scopes) {
  if (scopes & kScopeAdmin) return "admin";
  std::string out;
  for (const auto& [bit, name] : {std::pair{kScopeRead, "read"}, std::pair{kScopeLocalize, "localize"},
                                  std::pair{kScopeIngest, "ingest"}}) {
    if (!(scopes & bit)) continue;
    if (!out.empty()) out += ',';
    out += name;
  }
  return out;
}

uint32_t ScopeOfMethod(std::string_view method) {
  for (const MethodScope& m : kMethods) {
    if (method == m.method) return m.scope;
  }
  return 0;
}

std::vector<std::string> AllMethods() {
  std::vector<std::string> out;
  for (const MethodScope& m : kMethods) out.emplace_back(m.method);
  return out;
}

bool Identity::MayUse(const std::string& map) const {
  if (anonymous) return true;
  return std::any_of(maps.begin(), maps.end(), [&](const std::string& m) { return m == "*" || m == map; });
}

Authorizer Authorizer::Anonymous() {
  Authorizer a;
  a.anonymous_ = true;
  return a;
}

Result<Authorizer> Authorizer::Load(const std::filesystem::path& file) {
  SM_ASSIGN_OR_RETURN(const std::string text, ReadWholeFile(file, "the token file"));
  auto parsed = Parse(text);
  if (!parsed.ok()) {
    return absl::InvalidArgumentError("token file " + file.string() + ": " + std::string(parsed.status().message()));
  }
  return parsed;
}

Result<Authorizer> Authorizer::Parse(std::string_view text) {
  Authorizer a;
  int line_no = 0;
  for (const absl::string_view raw : absl::StrSplit(Absl(text), '\n')) {
    ++line_no;
    const std::string line(raw.substr(0, raw.find('#')));
    std::istringstream fields(line);
    std::vector<std::string> f;
    for (std::string w; fields >> w;) f.push_back(w);
    if (f.empty()) continue;
    const std::string where = "line " + std::to_string(line_no) + ": ";
    if (f.size() != 4) return absl::InvalidArgumentError(where + "expected '<id> sha256:<hex> scopes=... maps=...'");
    TokenEntry e;
    e.id = f[0];
    if (e.id.size() != kIdHex || !IsHex(e.id)) return absl::InvalidArgumentError(where + "the id must be 8 hex digits");
    if (f[1].rfind("sha256:", 0) != 0 || f[1].size() != 7 + 64 || !IsHex(f[1].substr(7))) {
      return absl::InvalidArgumentError(where + "the hash must be sha256: and 64 hex digits");
    }
    e.sha256_hex = f[1].substr(7);
    if (f[2].rfind("scopes=", 0) != 0) return absl::InvalidArgumentError(where + "the third field must be scopes=...");
    auto scopes = ParseScopes(f[2].substr(7));
    if (!scopes.ok()) return absl::InvalidArgumentError(where + std::string(scopes.status().message()));
    e.scopes = *scopes;
    if (f[3].rfind("maps=", 0) != 0) return absl::InvalidArgumentError(where + "the fourth field must be maps=...");
    e.maps = absl::StrSplit(Absl(f[3]).substr(5), ',');
    if (Status st = CheckMaps(e.maps); !st.ok()) return absl::InvalidArgumentError(where + std::string(st.message()));
    if (a.entries_.count(e.id)) return absl::InvalidArgumentError(where + "token id " + e.id + " appears twice");
    a.entries_[e.id] = std::move(e);
  }
  return a;
}

Result<Identity> Authorizer::Authenticate(std::string_view authorization) const {
  if (anonymous_) {
    Identity who;
    who.anonymous = true;
    who.scopes = kScopeRead | kScopeLocalize | kScopeIngest | kScopeAdmin;
    return who;
  }
  constexpr std::string_view kBearer = "Bearer ";
  if (authorization.empty()) {
    return absl::UnauthenticatedError("this server needs a token: send 'authorization: Bearer <token>' (--token)");
  }
  if (authorization.substr(0, kBearer.size()) != kBearer) {
    return absl::UnauthenticatedError("the authorization metadata must be 'Bearer <token>'");
  }
  const std::string_view token = authorization.substr(kBearer.size());
  if (token.size() != kTokenPrefix.size() + kIdHex + 1 + kSecretHex || token.substr(0, kTokenPrefix.size()) != kTokenPrefix ||
      token[kTokenPrefix.size() + kIdHex] != '_') {
    return absl::UnauthenticatedError("unknown token");
  }
  const std::string id(token.substr(kTokenPrefix.size(), kIdHex));
  auto it = entries_.find(id);
  if (it == entries_.end()) return absl::UnauthenticatedError("unknown token");
  const std::string hash = Sha256Hex(token);
  if (CRYPTO_memcmp(hash.data(), it->second.sha256_hex.data(), hash.size()) != 0) {
    return absl::UnauthenticatedError("unknown token");
  }
  Identity who;
  who.token_id = id;
  who.scopes = it->second.scopes;
  who.maps = it->second.maps;
  return who;
}

Status Authorizer::Authorize(const Identity& who, uint32_t scope, const std::string& map) {
  if (who.anonymous) return absl::OkStatus();
  if (scope == 0) return absl::PermissionDeniedError("this method is not in the server's scope table");
  const uint32_t have = (who.scopes & kScopeAdmin) ? ~0u : who.scopes;
  if ((have & scope) != scope) {
    return absl::PermissionDeniedError("token " + who.token_id + " lacks the scope '" + ScopesToString(scope) +
                                       "' (it has '" + ScopesToString(who.scopes) + "')");
  }
  if (!map.empty() && !who.MayUse(map)) {
    return absl::PermissionDeniedError("token " + who.token_id + " is not allowed map '" + map + "'");
  }
  return absl::OkStatus();
}

Result<NewToken> CreateToken(uint32_t scopes, const std::vector<std::string>& maps) {
  if (scopes == 0) return absl::InvalidArgumentError("a token needs at least one scope");
  SM_RETURN_IF_ERROR(CheckMaps(maps));
  std::array<unsigned char, kIdHex / 2 + kSecretHex / 2> random{};
  if (RAND_bytes(random.data(), static_cast<int>(random.size())) != 1) {
    return absl::InternalError("OpenSSL's random generator failed");
  }
  const std::string id = Hex(random.data(), kIdHex / 2);
  const std::string secret = Hex(random.data() + kIdHex / 2, kSecretHex / 2);
  NewToken t;
  t.token = std::string(kTokenPrefix) + id + "_" + secret;
  std::string map_list;
  for (const std::string& m : maps) map_list += (map_list.empty() ? "" : ",") + m;
  t.entry = id + " sha256:" + Sha256Hex(t.token) + " scopes=" + ScopesToString(scopes) + " maps=" + map_list;
  return t;
}

}  // namespace spheremap::server
