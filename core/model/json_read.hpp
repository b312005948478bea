#pragma once
// Every JSON document pilebed reads (scene files, `--set` values, material sets, outline files, the stage
// metadata of a checkpoint) goes through parse_json, and every tree handed to a reader from outside
// (scene_from_json, material_table_from_json) through check_json_depth, so that no document nested deeper
// than kMaxJsonDepth reaches nlohmann's copy, dump and comparison, which recurse once per level: a few
// hundred thousand levels (a file of under a megabyte) overflow the stack, and fewer under a sanitizer.
// The text is scanned before it is parsed, so an over-deep tree is never built.
#include <cstddef>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

namespace pilebed {

// Arrays and objects inside one another, counted from the outermost (`1`: 0, `[1]`: 1, `{"a": [1]}`: 2).
// The project's own documents nest under 10 levels; a --set value adds its own levels to its key path's.
inline constexpr std::size_t kMaxJsonDepth = 64;

// How deep `text` nests, counting the brackets and braces outside strings; `first_over` is the byte offset
// of the first bracket or brace that opens level kMaxJsonDepth + 1 (npos if none). On malformed text this
// is what the text's brackets say up to where a parser would stop, which is all a parser can build.
struct JsonNesting {
  std::size_t depth = 0;
  std::size_t first_over = std::string_view::npos;
};
JsonNesting json_text_nesting(std::string_view text);

// The nesting depth of a tree, walked without recursion.
std::size_t json_depth(const nlohmann::json& j);

// Parses `text` once its nesting is at most kMaxJsonDepth; deeper: InputError naming `file`, `field`, the
// depth found and the limit. Malformed text throws nlohmann's exceptions, for the caller to name.
nlohmann::json parse_json(std::string_view text, const std::string& file, const std::string& field = "JSON");

// InputError naming `file`, `field`, the depth found and the limit if `j` nests deeper than kMaxJsonDepth.
void check_json_depth(const nlohmann::json& j, const std::string& file, const std::string& field);

}  // namespace pilebed
