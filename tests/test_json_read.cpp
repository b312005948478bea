// The bound on JSON nesting (core/model/json_read.hpp): the text scan and the tree walk against hand-counted
// documents, the limit taken and one level more refused, and every reader (scene file, --set, material set,
// outlines, the Python side's) refusing a document nested far past the stack's reach with an InputError that
// names the file and the depth. (The checkpoint's stage metadata: BadCheckpoint in test_checkpoint.cpp.)
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <string>

#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/model/json_read.hpp"
#include "core/model/materials.hpp"
#include "core/model/outline.hpp"
#include "core/model/scene.hpp"
#include "files.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif

using nlohmann::json;
using namespace pilebed;
using namespace pilebed::testing;

namespace {

std::string arrays(std::size_t depth, const std::string& inner = "1") {
  return std::string(depth, '[') + inner + std::string(depth, ']');
}

// A tree of `depth` arrays around 1, built by moves (no copy, no recursion).
json deep_tree(std::size_t depth) {
  json v = 1;
  for (std::size_t i = 0; i < depth; ++i) {
    json a = json::array();
    a.push_back(std::move(v));
    v = std::move(a);
  }
  return v;
}

// `f` throws an InputError whose message holds every fragment.
template <class F> void expect_input_error(F&& f, const std::vector<std::string>& fragments) {
  try {
    f();
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    const std::string m = e.what();
    for (const std::string& s : fragments) EXPECT_NE(m.find(s), std::string::npos) << "'" << s << "' not in: " << m;
  }
}

}  // namespace

TEST(JsonRead, TextNestingCountsBracketsOutsideStrings) {
  EXPECT_EQ(json_text_nesting("1").depth, 0u);
  EXPECT_EQ(json_text_nesting("[]").depth, 1u);
  EXPECT_EQ(json_text_nesting("{\"a\": [1, {\"b\": 2}], \"c\": [3]}").depth, 3u);
  EXPECT_EQ(json_text_nesting("[\"[[[{{\"]").depth, 1u);             // brackets in a string
  EXPECT_EQ(json_text_nesting("[\"\\\"[[\", [2]]").depth, 2u);       // an escaped quote does not end it
  EXPECT_EQ(json_text_nesting("[\"\\\\\", [[2]]]").depth, 3u);       // an escaped backslash does not escape
  EXPECT_EQ(json_text_nesting("[[1]] [[[2]]]").depth, 3u);           // the deepest, not the first or last
  EXPECT_EQ(json_text_nesting(arrays(kMaxJsonDepth)).first_over, std::string::npos);
  // Level kMaxJsonDepth + 1 opens at byte offset kMaxJsonDepth, after "{"a":" five bytes later.
  EXPECT_EQ(json_text_nesting(arrays(kMaxJsonDepth + 1)).first_over, kMaxJsonDepth);
  EXPECT_EQ(json_text_nesting("{\"a\":" + arrays(kMaxJsonDepth)).first_over, kMaxJsonDepth + 4);
}

TEST(JsonRead, TreeDepthIsTheLongestChainOfContainers) {
  EXPECT_EQ(json_depth(json(1)), 0u);
  EXPECT_EQ(json_depth(json::array()), 1u);
  EXPECT_EQ(json_depth(json::object()), 1u);
  EXPECT_EQ(json_depth(json{{"a", {1, 2}}, {"b", {{"c", json::array({json::array()})}}}}), 4u);
  // A million levels: walked without recursion (a recursive walk overflows the stack here).
  EXPECT_EQ(json_depth(deep_tree(1000000)), 1000000u);
}

TEST(JsonRead, TheLimitIsTakenAndOneLevelMoreIsRefused) {
  EXPECT_EQ(json_depth(parse_json(arrays(kMaxJsonDepth), "at.json")), kMaxJsonDepth);
  expect_input_error([] { (void)parse_json(arrays(kMaxJsonDepth + 1), "over.json", "JSON"); },
                     {"over.json: JSON at line 1, byte 65: expected arrays and objects nested at most 64 levels deep",
                      "got 65 levels"});
  expect_input_error([] { check_json_depth(deep_tree(kMaxJsonDepth + 1), "tree", "scene"); },
                     {"tree: scene: expected", "got 65 levels"});
  EXPECT_NO_THROW(check_json_depth(deep_tree(kMaxJsonDepth), "tree", "scene"));
  // The line of the offending bracket, for an editor.
  expect_input_error([] { (void)parse_json("{\n\"a\":\n" + arrays(kMaxJsonDepth) + "}", "lines.json"); },
                     {"lines.json: JSON at line 3, byte 71"});
}

// The file: one key holding arrays 300,000 deep (600 kB), which overflowed the stack.
TEST(JsonRead, EveryReaderRefusesDeepNestingNamingTheFileAndTheDepth) {
  TempDir tmp("pilebed-json-");
  const std::string scene = tmp / "deep_scene.json";
  std::ofstream(scene) << "{\"description\": " << arrays(300000) << "}";
  expect_input_error([&] { load_scene(scene); }, {scene + ": JSON at line 1, byte 80", "got 300001 levels"});

  // A tree handed in (built by the caller), deeper than the stack takes: refused before it is copied.
  json doc = json::object();
  doc["description"] = deep_tree(1000000);
  expect_input_error([&] { scene_from_json(doc, "handed.json"); }, {"handed.json: scene", "got 1000001 levels"});

  // --set: the value, the key path, and both together (each part of the path is a level).
  const std::string tiny = std::string(PILEBED_SOURCE_DIR) + "/workflows/scales/tiny.json";
  expect_input_error([&] { load_scene(tiny, {"description=" + arrays(1000000)}); },
                     {tiny + ": override of description", "got 1000000 levels"});
  std::string path = "a";
  for (std::size_t i = 1; i < kMaxJsonDepth + 1; ++i) path += ".a";
  expect_input_error([&] { load_scene(tiny, {path + "=1"}); }, {"a key path of at most 64 parts", "got 65 parts"});
  // {"description": [63 levels]}: 64 levels, the scene's bound; one more (through pile.) is refused.
  EXPECT_NO_THROW(load_scene(tiny, {"description=" + arrays(kMaxJsonDepth - 1)}));
  expect_input_error([&] { load_scene(tiny, {"pile.x=" + arrays(kMaxJsonDepth - 1)}); },
                     {tiny + ": scene with its overrides", "got 65 levels"});

  expect_input_error([] { material_table_from_json_text(arrays(300000), "mats.json", "materials"); },
                     {"mats.json: materials at line 1, byte 65", "got 300000 levels"});
  expect_input_error([] { material_table_from_json(deep_tree(1000000), "mats", "materials"); },
                     {"mats: materials", "got 1000000 levels"});

  const std::string outlines = tmp / "deep_outlines.json";
  std::ofstream(outlines) << "{\"grains\": " << arrays(300000) << "}";
  expect_input_error([&] { read_outlines(outlines); }, {outlines + ": JSON at line 1, byte 75", "got 300001 levels"});
}

// The workflow scripts' reader (workflows/json_read.py): the same bound, exit 2 and the same message.
TEST(JsonRead, ThePythonReaderRefusesTheSameDepthWithExit2) {
  if (std::system("/usr/bin/python3 -c 'import json' 2>/dev/null") != 0) GTEST_SKIP() << "no /usr/bin/python3";
  TempDir tmp("pilebed-json-py-");
  const std::string script = std::string(PILEBED_SOURCE_DIR) + "/workflows/json_read.py";
  const auto run = [&](const std::string& body) {
    const std::string file = tmp / "doc.json", out = tmp / "out.txt";
    std::ofstream(file) << body;
    const int rc = std::system(("/usr/bin/python3 '" + script + "' '" + file + "' > '" + out + "' 2>&1").c_str());
    return std::make_pair(WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, slurp(out));
  };
  const auto at = run("{\"a\": [\"[[[[\", " + arrays(kMaxJsonDepth - 2) + "]}");
  EXPECT_EQ(at.first, 0) << at.second;
  EXPECT_EQ(at.second, "dict\n");
  const auto over = run("{\"a\":" + arrays(kMaxJsonDepth) + "}");
  EXPECT_EQ(over.first, 2) << over.second;
  EXPECT_NE(over.second.find("doc.json: JSON at line 1, byte 69: expected arrays and objects nested at most 64 levels "
                             "deep, got 65 levels"),
            std::string::npos)
      << over.second;
  const auto deep = run(arrays(1000000));
  EXPECT_EQ(deep.first, 2) << deep.second;
  EXPECT_NE(deep.second.find("got 1000000 levels"), std::string::npos) << deep.second;
}
