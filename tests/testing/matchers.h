#pragma once
// Local status and Eigen matchers (this abseil release has no status_matchers.h).

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "core/status.h"
#include "shared_data.h"

namespace spheremap::testing {

inline const absl::Status& GetStatus(const absl::Status& s) { return s; }
template <typename T>
const absl::Status& GetStatus(const absl::StatusOr<T>& s) { return s.status(); }

MATCHER(IsOk, "is OK") {
  const absl::Status& st = GetStatus(arg);
  if (!st.ok()) *result_listener << "status: " << st.ToString();
  return st.ok();
}

MATCHER_P2(StatusIs, code, substr, "has code " + absl::StatusCodeToString(code) + " and message with '" +
                                       std::string(substr) + "'") {
  const absl::Status& st = GetStatus(arg);
  *result_listener << "status: " << st.ToString();
  return st.code() == code && std::string(st.message()).find(substr) != std::string::npos;
}

MATCHER_P(EigenNear, tol, "") { return (std::get<0>(arg) - std::get<1>(arg)).norm() <= tol; }

#define ASSERT_OK(expr) ASSERT_THAT((expr), ::spheremap::testing::IsOk())
#define EXPECT_OK(expr) EXPECT_THAT((expr), ::spheremap::testing::IsOk())
#define ASSERT_OK_AND_ASSIGN(lhs, expr) \
  ASSERT_OK_AND_ASSIGN_IMPL_(SM_STATUS_CONCAT_(sm_test_or_, __LINE__), lhs, expr)
#define ASSERT_OK_AND_ASSIGN_IMPL_(tmp, lhs, expr) \
  auto tmp = (expr);                               \
  ASSERT_TRUE(tmp.ok()) << tmp.status().ToString(); \
  lhs = std::move(tmp).value()

// A fresh directory under the system temp dir, removed when the object dies.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// Skips the current test, saying so, when a shared data folder is absent.
#define SKIP_WITHOUT_SHARED_DATA(dir, name)                                                        \
  const std::filesystem::path dir = ::spheremap::testing::SharedDataDir(name);                    \
  if (dir.empty()) GTEST_SKIP() << "SKIPPED: ../shared/data/" << name << " is not present on this machine"

}  // namespace spheremap::testing
