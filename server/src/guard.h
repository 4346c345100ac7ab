#pragma once
// The server's last line against exceptions: every handler's work runs through Guard, so that an
// exception escaping a library (std::bad_alloc, std::length_error, an OpenCV or torch error)
// becomes INTERNAL for that call instead of std::terminate for the process. Nothing of the
// exception's text reaches the client beyond its type (it may name server paths).

#include <exception>
#include <new>

#include "core/status.h"

namespace spheremap::server {

template <typename Fn>
auto Guard(Fn&& fn) -> decltype(fn()) {
  try {
    return fn();
  } catch (const std::bad_alloc&) {
    return absl::InternalError("internal error: out of memory for this request");
  } catch (const std::exception&) {
    return absl::InternalError("internal error while serving the request");
  } catch (...) {
    return absl::InternalError("internal error while serving the request");
  }
}

}  // namespace spheremap::server
