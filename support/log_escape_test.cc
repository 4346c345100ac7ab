#include "support/log_escape.h"

#include <nlohmann/json.hpp>

#include "matchers.h"

namespace spheremap::support {
namespace {

TEST(LogEscape, PlainValuesStayAndOthersAreQuotedAndEscaped) {
  EXPECT_EQ(LogfmtValue("city-1.v2"), "city-1.v2");
  EXPECT_EQ(LogfmtValue(""), "\"\"");
  EXPECT_EQ(LogfmtValue("a b"), "\"a b\"");
  // A map name that tries to forge a field and a new log line.
  EXPECT_EQ(LogfmtValue("x code=0\nfake=1 \"q\""), "\"x code=0\\nfake=1 \\\"q\\\"\"");
  EXPECT_EQ(LogfmtValue(std::string("\x01\xff", 2)), "\"\\x01\\xff\"");
}

TEST(LogEscape, JsonLinesWithHostileValuesStillParse) {
  for (const std::string v : {std::string("x\",\"code\":0,\"y\":\""), std::string("line\nbreak\\"),
                              std::string("\x01\x1f\x7f\xc3", 4)}) {
    const std::string line = "{\"map\":\"" + JsonString(v) + "\",\"code\":\"13\"}";
    const auto j = nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false);
    ASSERT_FALSE(j.is_discarded()) << line;
    EXPECT_EQ(j["code"], "13");
    EXPECT_EQ(j.size(), 2u);
  }
}

}  // namespace
}  // namespace spheremap::support
