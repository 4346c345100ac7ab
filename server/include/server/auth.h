#pragma once
// Authentication and authorisation of spheremapd, in one place: bearer tokens with scopes and a
// per-map allow list, and the table of which scope each RPC needs.
//
// A token is `smt_<id>_<secret>`: an 8-hex-digit id (named in logs; not secret) and 64 hex digits
// drawn from OpenSSL's RAND_bytes. The server's token file holds one entry a line, the token only
// as its SHA-256:
//
//   # comment
//   <id> sha256:<64 hex of SHA-256(token)> scopes=read,localize maps=city,harbour
//
// Scopes: `read` (map info, nearest, spheres, tiles, graph, changes), `localize` (streaming,
// relocalisation, rendering), `ingest` (write spheres and edges into an existing map, replace
// them), `admin` (create and delete maps; includes the other three). `maps=*` allows every map.
//
// Clients send `authorization: Bearer <token>` metadata. A missing or unknown token is
// UNAUTHENTICATED, a known one without the scope or the map PERMISSION_DENIED. Without a token file
// (Authorizer::Anonymous) every caller has every scope: the server then listens on loopback only
// (ServerOptions, map_server.h).
// Thread-safety: an Authorizer is immutable once loaded; every method may be called from any thread.

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "core/status.h"

namespace spheremap::server {

enum Scope : uint32_t {
  kScopeRead = 1,
  kScopeLocalize = 2,
  kScopeIngest = 4,
  kScopeAdmin = 8,
};
// "read,localize" -> bits (admin implies the other three); InvalidArgument naming an unknown scope.
Result<uint32_t> ParseScopes(std::string_view list);
std::string ScopesToString(uint32_t scopes);

// The scope an RPC of spheremap.v1.MapService needs, by method name ("GetSphere"); 0 for a name not
// in the table (refused: a new RPC must be added to the table to be served).
uint32_t ScopeOfMethod(std::string_view method);
// Every method of the table, for tests that go over all of them.
std::vector<std::string> AllMethods();

// Who made a call. `anonymous` when the server has no token file.
struct Identity {
  std::string token_id;  // "" for anonymous
  uint32_t scopes = 0;
  std::vector<std::string> maps;  // "*" = all
  bool anonymous = false;
  bool MayUse(const std::string& map) const;
};

struct TokenEntry {
  std::string id;
  std::string sha256_hex;
  uint32_t scopes = 0;
  std::vector<std::string> maps;
};

class Authorizer {
 public:
  // Every caller may do everything (no token file).
  static Authorizer Anonymous();
  // Reads a token file (format above). InvalidArgument naming the line of a malformed entry.
  static Result<Authorizer> Load(const std::filesystem::path& file);
  static Result<Authorizer> Parse(std::string_view text);

  bool anonymous() const { return anonymous_; }
  size_t size() const { return entries_.size(); }

  // From the value of the `authorization` metadata ("" when absent).
  Result<Identity> Authenticate(std::string_view authorization) const;
  // PERMISSION_DENIED unless `who` has `scope` (admin has all) and, when `map` is not empty, may use it.
  static Status Authorize(const Identity& who, uint32_t scope, const std::string& map);

 private:
  bool anonymous_ = false;
  std::map<std::string, TokenEntry> entries_;  // by id
};

// A new token and its token-file line (what `spheremap token create` prints).
struct NewToken {
  std::string token;
  std::string entry;
};
Result<NewToken> CreateToken(uint32_t scopes, const std::vector<std::string>& maps);

// SHA-256 of `data` as 64 lower-case hex digits.
std::string Sha256Hex(std::string_view data);

}  // namespace spheremap::server
