// Any bytes as a token file (what SIGHUP re-reads) and as an `authorization` value (what every
// caller sends), and as a --listen address.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "server/listen_address.h"
#include "server/auth.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace spheremap::server;
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  (void)ParseListenAddress(text);
  (void)ParseScopes(text);
  auto parsed = Authorizer::Parse(text);
  if (parsed.ok()) {
    // Every line's id as a token: the lookup and the hash comparison run.
    (void)parsed->Authenticate(text);
    (void)parsed->Authenticate("Bearer smt_" + std::string(text.substr(0, 8)) + "_" + std::string(64, 'a'));
  }
  static const Authorizer one = *Authorizer::Parse(
      "0123abcd sha256:0000000000000000000000000000000000000000000000000000000000000000 scopes=read maps=*");
  auto who = one.Authenticate(text);
  if (who.ok()) (void)Authorizer::Authorize(*who, kScopeRead, std::string(text));
  return 0;
}
