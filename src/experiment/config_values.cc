// Values of the configuration: numbers parsed and formatted, and ShowValue for messages.
#include "atc/experiment/config.h"

#include <cmath>
#include <cfloat>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <sstream>

#include "config_internal.h"

namespace atc::experiment {
using namespace detail;

namespace detail {

std::string FormatDouble(double v) {
  char buf[40];
  for (int digits = 15; digits <= 17; ++digits) {
    std::snprintf(buf, sizeof(buf), "%.*g", digits, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}


[[noreturn]] void Fail(const std::string& key, const std::string& value, const std::string& why) {
  throw ConfigError(ShowValue(key) + " = '" + ShowValue(value) + "': " + why);
}

double ParseNumber(const std::string& key, const std::string& value, const std::string& token) {
  if (token.empty()) Fail(key, value, "expected a number");
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(token.c_str(), &end);
  const std::string shown = "'" + ShowValue(token) + "'";
  if (end != token.c_str() + token.size()) Fail(key, value, shown + " is not a number");
  if (errno == ERANGE && std::isinf(v)) Fail(key, value, shown + " is beyond the largest number (1.8e308)");
  if (!std::isfinite(v)) Fail(key, value, shown + " is not a finite number");
  if (errno == ERANGE)  // glibc: a subnormal result, or an underflow to 0
    Fail(key, value, shown + " is below the smallest normal number (2.2e-308) in magnitude: write 0 or a larger value");
  return v;
}

std::vector<double> ParseList(const std::string& key, const std::string& value) {
  std::vector<double> out;
  std::string token;
  auto flush = [&] {
    if (!token.empty()) out.push_back(ParseNumber(key, value, token));
    token.clear();
  };
  for (char ch : value) {
    if (ch == ' ' || ch == ',' || ch == '\t') flush();
    else token += ch;
  }
  flush();
  return out;
}

std::vector<double> ParseFixed(const std::string& key, const std::string& value, int n) {
  std::vector<double> v = ParseList(key, value);
  if (static_cast<int>(v.size()) != n)
    Fail(key, value, "expected " + std::to_string(n) + " numbers, got " + std::to_string(v.size()));
  return v;
}

/// One number, or `n` numbers (a diagonal given as a vector, or a scalar times identity).
std::vector<double> ParseScalarOrN(const std::string& key, const std::string& value, int n) {
  std::vector<double> v = ParseList(key, value);
  if (v.size() == 1) v.assign(n, v[0]);
  if (static_cast<int>(v.size()) != n)
    Fail(key, value, "expected 1 or " + std::to_string(n) + " numbers, got " + std::to_string(v.size()));
  return v;
}

double ParseScalar(const std::string& key, const std::string& value) {
  return ParseFixed(key, value, 1)[0];
}

long ParseInteger(const std::string& key, const std::string& value) {
  const double v = ParseScalar(key, value);
  if (v != std::floor(v) || std::fabs(v) > 9.0e15) Fail(key, value, "expected an integer");
  return static_cast<long>(v);
}

bool ParseBool(const std::string& key, const std::string& value) {
  if (value == "true" || value == "1" || value == "yes" || value == "on") return true;
  if (value == "false" || value == "0" || value == "no" || value == "off") return false;
  Fail(key, value, "expected true or false");
}


void Require(bool ok, const std::string& key, const std::string& value, const std::string& why) {
  if (!ok) Fail(key, value, why);
}

}  // namespace detail

std::string ShowValue(const std::string& value, size_t max) {
  std::string out;
  size_t i = 0;
  auto hex = [&](unsigned c) {
    char buf[8];
    std::snprintf(buf, sizeof buf, "\\x%02x", c);
    out += buf;
  };
  for (; i < value.size() && i < max;) {
    const auto c = static_cast<unsigned char>(value[i]);
    if (c < 0x20 || c == 0x7f) {
      hex(c);
      ++i;
      continue;
    }
    if (c < 0x80) {
      out += static_cast<char>(c);
      ++i;
      continue;
    }
    // A UTF-8 sequence: its length from the lead byte, continuation bytes 10xxxxxx.
    const int n = (c & 0xE0) == 0xC0 ? 2 : (c & 0xF0) == 0xE0 ? 3 : (c & 0xF8) == 0xF0 ? 4 : 0;
    bool valid = n > 0 && i + n <= value.size();
    unsigned cp = n == 2 ? c & 0x1F : n == 3 ? c & 0x0F : c & 0x07;
    for (int k = 1; valid && k < n; ++k) {
      const auto cc = static_cast<unsigned char>(value[i + k]);
      valid = (cc & 0xC0) == 0x80;
      cp = (cp << 6) | (cc & 0x3F);
    }
    if (valid && ((n == 2 && cp < 0x80) || (n == 3 && cp < 0x800) || (n == 4 && (cp < 0x10000 || cp > 0x10FFFF)) ||
                  (cp >= 0xD800 && cp <= 0xDFFF)))
      valid = false;  // overlong, out of range, or a surrogate
    if (!valid) {
      hex(c);
      ++i;
      continue;
    }
    const bool invisible = cp == 0xFEFF || cp == 0x00A0 || (cp >= 0x200B && cp <= 0x200F) || cp == 0x2060 ||
                           (cp >= 0x2028 && cp <= 0x202E) || (cp >= 0x80 && cp < 0xA0);
    if (invisible) {
      char buf[12];
      std::snprintf(buf, sizeof buf, "\\u%04X", cp);
      out += buf;
    } else {
      out.append(value, i, n);
    }
    i += n;
  }
  if (i < value.size()) out += "... (" + std::to_string(value.size()) + " bytes)";
  return out;
}

}  // namespace atc::experiment
