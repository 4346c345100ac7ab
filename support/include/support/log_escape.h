#pragma once
// Escaping of values in the binaries' structured logs, so that a value from the network (a map
// name with a newline or a quote) cannot forge fields or break a JSON log line.
//   LogfmtValue: as is when it is plain ([A-Za-z0-9_.:/@+-], non-empty); otherwise in double quotes
//     with \", \\, \n, \r, \t and \xHH for other control bytes and bytes >= 0x7f.
//   JsonString: the body of a JSON string (RFC 8259): \", \\, \n, \r, \t, \u00HH for other controls
//     and for bytes >= 0x7f that are not valid UTF-8 (kept as \u00HH of the byte).
// Thread-safety: pure functions.

#include <cstdio>
#include <string>
#include <string_view>

namespace spheremap::support {

// Appends v to out with the escapes both dialects share (\", \\, \n, \r, \t) and `control`
// (a printf format taking one byte) for the other bytes below 0x20 or from 0x7f.
inline void AppendEscaped(std::string_view v, const char* control, std::string* out) {
  for (char ch : v) {
    const unsigned char c = static_cast<unsigned char>(ch);
    switch (c) {
      case '"': *out += "\\\""; break;
      case '\\': *out += "\\\\"; break;
      case '\n': *out += "\\n"; break;
      case '\r': *out += "\\r"; break;
      case '\t': *out += "\\t"; break;
      default:
        if (c < 0x20 || c >= 0x7f) {
          char buf[8];
          std::snprintf(buf, sizeof(buf), control, c);
          *out += buf;
        } else {
          *out += static_cast<char>(c);
        }
    }
  }
}

inline std::string LogfmtValue(std::string_view v) {
  bool plain = !v.empty();
  for (char ch : v) {
    const unsigned char c = static_cast<unsigned char>(ch);
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
                    c == '.' || c == ':' || c == '/' || c == '@' || c == '+' || c == '-';
    if (!ok) plain = false;
  }
  if (plain) return std::string(v);
  std::string out = "\"";
  AppendEscaped(v, "\\x%02x", &out);
  return out + "\"";
}

inline std::string JsonString(std::string_view v) {
  std::string out;
  out.reserve(v.size());
  AppendEscaped(v, "\\u%04x", &out);
  return out;
}

}  // namespace spheremap::support
