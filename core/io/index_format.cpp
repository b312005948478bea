// Tables as text (pilebed-query --format): aligned columns for a terminal, CSV, JSON. No SQLite here: a
// Table is plain data (core/io/index.hpp).
#include <nlohmann/json.hpp>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <string>
#include <system_error>

#include "core/io/index.hpp"

namespace pilebed {

namespace {

std::size_t display_width(const std::string& s) {
  std::size_t n = 0;
  for (unsigned char ch : s) n += (ch & 0xC0) != 0x80;  // count UTF-8 code points, not bytes
  return n;
}

// Six significant digits without an exponent where the number is of a size people read in full.
std::string readable(const std::string& text) {
  if (text.find_first_of(".eE") == std::string::npos) return text;  // an integer, or inf/nan
  double x = 0;
  const auto r = std::from_chars(text.data(), text.data() + text.size(), x);
  if (r.ec != std::errc() || !std::isfinite(x) || x == 0) return text;
  char buf[64];
  const double a = std::fabs(x);
  if (a >= 1e-4 && a < 1e15) {
    const int decimals = std::max(0, 5 - static_cast<int>(std::floor(std::log10(a))));
    std::snprintf(buf, sizeof buf, "%.*f", decimals, x);
    std::string s = buf;
    if (s.find('.') != std::string::npos) {
      s.erase(s.find_last_not_of('0') + 1);
      if (s.back() == '.') s.pop_back();
    }
    return s;
  }
  std::snprintf(buf, sizeof buf, "%.6g", x);
  return buf;
}

std::string csv_field(const Table::Cell& c) {
  if (!c.text) return {};
  const std::string& s = *c.text;
  if (!s.empty() && s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char ch : s) {
    if (ch == '"') out += '"';
    out += ch;
  }
  return out + "\"";
}

// A JSON string literal (nlohmann::json's escaping; bytes that are not UTF-8 become U+FFFD, never an
// exception or invalid JSON).
std::string json_string(const std::string& s) {
  return nlohmann::json(s).dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
}

std::string json_value(const Table::Cell& c) {
  if (!c.text) return "null";
  const std::string& s = *c.text;
  // JSON has no inf or nan: those stay strings rather than become invalid JSON or a silent null.
  if (c.number && s.find_first_of("in") == std::string::npos) return s;
  return json_string(s);
}

std::string format_aligned(const Table& t) {
  const std::size_t n = t.columns.size();
  if (n == 0) return {};
  std::vector<std::vector<std::string>> shown;
  std::vector<std::size_t> width(n);
  std::vector<bool> numeric(n, true);
  for (std::size_t c = 0; c < n; ++c) width[c] = display_width(t.columns[c]);
  for (const auto& row : t.rows) {
    auto& out = shown.emplace_back(n);
    for (std::size_t c = 0; c < n && c < row.size(); ++c) {
      if (!row[c].text) continue;
      numeric[c] = numeric[c] && row[c].number;
      out[c] = row[c].number ? readable(*row[c].text) : *row[c].text;
      width[c] = std::max(width[c], display_width(out[c]));
    }
  }
  auto line = [&](const std::vector<std::string>& cells) {
    std::string s;
    for (std::size_t c = 0; c < n; ++c) {
      const std::string pad(width[c] - display_width(cells[c]), ' ');
      if (c) s += "  ";
      s += numeric[c] ? pad + cells[c] : cells[c] + pad;
    }
    s.erase(s.find_last_not_of(' ') + 1);
    return s + "\n";
  };
  std::string out = line(t.columns);
  std::vector<std::string> rule(n);
  for (std::size_t c = 0; c < n; ++c) rule[c] = std::string(width[c], '-');
  out += line(rule);
  for (const auto& row : shown) out += line(row);
  return out;
}

}  // namespace

std::string format_table(const Table& t, TableFormat format) {
  switch (format) {
    case TableFormat::aligned: return format_aligned(t);
    case TableFormat::csv: {
      std::string out;
      for (std::size_t c = 0; c < t.columns.size(); ++c) {
        if (c) out += ',';
        out += csv_field({t.columns[c], false});
      }
      out += '\n';
      for (const auto& row : t.rows) {
        for (std::size_t c = 0; c < row.size(); ++c) {
          if (c) out += ',';
          out += csv_field(row[c]);
        }
        out += '\n';
      }
      return out;
    }
    case TableFormat::json: {
      if (t.rows.empty()) return "[]\n";
      std::string out = "[\n";
      for (std::size_t r = 0; r < t.rows.size(); ++r) {
        out += "  {";
        for (std::size_t c = 0; c < t.columns.size() && c < t.rows[r].size(); ++c) {
          if (c) out += ", ";
          out += json_string(t.columns[c]);
          out += ": ";
          out += json_value(t.rows[r][c]);
        }
        out += r + 1 < t.rows.size() ? "},\n" : "}\n";
      }
      return out + "]\n";
    }
  }
  return {};
}

}  // namespace pilebed
