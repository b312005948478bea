#include "core/model/json_read.hpp"

#include <algorithm>
#include <utility>
#include <vector>

#include "core/base/error.hpp"

namespace pilebed {

namespace {

std::string limit_text() { return "arrays and objects nested at most " + std::to_string(kMaxJsonDepth) + " levels deep"; }

}  // namespace

JsonNesting json_text_nesting(std::string_view t) {
  JsonNesting n;
  std::size_t d = 0;
  bool in_string = false;
  for (std::size_t i = 0; i < t.size(); ++i) {
    const char c = t[i];
    if (in_string) {
      // An escape is a backslash and one character (\uXXXX's four are hex digits, never a quote).
      if (c == '\\') ++i;
      else if (c == '"') in_string = false;
      continue;
    }
    switch (c) {
      case '"': in_string = true; break;
      case '[':
      case '{':
        if (++d > n.depth) n.depth = d;
        if (d > kMaxJsonDepth && n.first_over == std::string_view::npos) n.first_over = i;
        break;
      case ']':
      case '}':
        if (d > 0) --d;  // an unmatched close: a parser stops here
        break;
      default: break;
    }
  }
  return n;
}

std::size_t json_depth(const nlohmann::json& j) {
  std::size_t deepest = 0;
  std::vector<std::pair<const nlohmann::json*, std::size_t>> todo{{&j, 0}};
  while (!todo.empty()) {
    const auto [v, d] = todo.back();
    todo.pop_back();
    if (!v->is_structured()) continue;
    if (d + 1 > deepest) deepest = d + 1;
    for (const nlohmann::json& child : *v) todo.emplace_back(&child, d + 1);
  }
  return deepest;
}

nlohmann::json parse_json(std::string_view text, const std::string& file, const std::string& field) {
  const JsonNesting n = json_text_nesting(text);
  if (n.depth > kMaxJsonDepth) {
    // Where an editor finds it: the line, and the byte as nlohmann counts them (from 1).
    const auto line = 1 + std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(n.first_over), '\n');
    throw InputError(file, field + " at line " + std::to_string(line) + ", byte " + std::to_string(n.first_over + 1),
                     limit_text(), std::to_string(n.depth) + " levels");
  }
  return nlohmann::json::parse(text.begin(), text.end());
}

void check_json_depth(const nlohmann::json& j, const std::string& file, const std::string& field) {
  const std::size_t d = json_depth(j);
  if (d > kMaxJsonDepth) throw InputError(file, field, limit_text(), std::to_string(d) + " levels");
}

}  // namespace pilebed
