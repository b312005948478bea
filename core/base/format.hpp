#pragma once
// Numbers in messages and logs.
#include <charconv>
#include <cstdio>
#include <string>

namespace pilebed {

// printf-formatted number, "%.6g" unless told otherwise.
inline std::string num(double v, const char* format = "%.6g") {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

// To `digits` significant figures: num(x, 4).
inline std::string num(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  return buf;
}

// The same with the format first, as the log lines read: fmt("%.4g", x).
inline std::string fmt(const char* format, double v) { return num(v, format); }

// The shortest text that reads back to the same double (an input value named in a message, a number an
// index query returns): every digit that matters, none that does not.
inline std::string shortest(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

}  // namespace pilebed
