#pragma once
// Error vocabulary of spheremap: absl::Status / absl::StatusOr (the same canonical codes as gRPC),
// plus the two macros this abseil release (20220623) lacks. Every module boundary returns these;
// no exception crosses one.

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace spheremap {

using Status = absl::Status;
template <typename T>
using Result = absl::StatusOr<T>;

}  // namespace spheremap

#define SM_STATUS_CONCAT_INNER_(a, b) a##b
#define SM_STATUS_CONCAT_(a, b) SM_STATUS_CONCAT_INNER_(a, b)

// Returns from the current function if `expr` (a Status) is not OK.
#define SM_RETURN_IF_ERROR(expr)                  \
  do {                                            \
    ::absl::Status sm_status_ = (expr);           \
    if (!sm_status_.ok()) return sm_status_;      \
  } while (false)

// `SM_ASSIGN_OR_RETURN(auto x, ComputeX());` binds the value or returns the error.
#define SM_ASSIGN_OR_RETURN(lhs, expr) \
  SM_ASSIGN_OR_RETURN_IMPL_(SM_STATUS_CONCAT_(sm_statusor_, __LINE__), lhs, expr)
#define SM_ASSIGN_OR_RETURN_IMPL_(tmp, lhs, expr) \
  auto tmp = (expr);                              \
  if (!tmp.ok()) return tmp.status();             \
  lhs = std::move(tmp).value()
