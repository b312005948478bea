// A scene that "extends" another (core/model/scene.cpp, results_schema/scene.md): its keys merged over the base's,
// the digest that of the resolved scene; the shipped scales' digests as they were before scenes could extend.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "core/base/error.hpp"
#include "core/model/scene.hpp"
#include "files.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif

using pilebed::testing::TempDir;

namespace {

std::string scale(const std::string& name) { return std::string(PILEBED_SOURCE_DIR) + "/workflows/scales/" + name + ".json"; }

void write(const std::string& path, const std::string& text) { std::ofstream(path) << text; }

std::string error_of(const std::string& path) {
  try {
    pilebed::load_scene(path);
  } catch (const pilebed::InputError& e) {
    return std::string(e.what());
  }
  return "(no error)";
}

}  // namespace

// A scene that extends nothing is read as before "extends" was: its digest is that of the file's JSON read
// without the file loader (the tree handed to scene_from_json as it is). At the change, the shipped scales'
// digests measured with the loader before and after it were equal (tiny xxh64:dc478cb5c98f8def, demo
// xxh64:cd298db46e0f223e, paper xxh64:f5124a5c612b0423, fine xxh64:5f63611dae7617cf); a change of the scene's
// defaults changes them for both.
TEST(SceneExtends, TheShippedScalesKeepTheirDigests) {
  for (const char* name : {"tiny", "demo", "paper", "fine"}) {
    const std::string path = scale(name);
    const nlohmann::json j = nlohmann::json::parse(pilebed::testing::slurp(path));
    ASSERT_FALSE(j.contains("extends")) << path;
    EXPECT_EQ(pilebed::load_scene(path).digest, pilebed::scene_from_json(j, path).digest) << path;
    EXPECT_EQ(pilebed::load_scene(path).canonical, pilebed::scene_from_json(j, path).canonical) << path;
  }
}

TEST(SceneExtends, ABaseWithNothingChangedIsTheBase) {
  TempDir tmp("pilebed-extends-");
  write(tmp / "same.json", "{\"extends\": \"" + scale("tiny") + "\"}");
  const pilebed::Scene base = pilebed::load_scene(scale("tiny")), same = pilebed::load_scene(tmp / "same.json");
  EXPECT_EQ(same.digest, base.digest);
  EXPECT_EQ(same.canonical, base.canonical);
}

TEST(SceneExtends, OnlyWhatChangesIsGivenAndTheDigestIsOfTheResolvedScene) {
  TempDir tmp("pilebed-extends-");
  ::setenv("PILEBED_SCALES", (std::string(PILEBED_SOURCE_DIR) + "/workflows/scales").c_str(), 1);
  write(tmp / "wide.json", R"({"extends": "tiny", "pile": {"diameter": 0.6, "gap": 0.3}})");
  const pilebed::Scene s = pilebed::load_scene(tmp / "wide.json");
  // The same scene as tiny with two overrides, by every value and by digest.
  const pilebed::Scene o = pilebed::load_scene(scale("tiny"), {"pile.diameter=0.6", "pile.gap=0.3"});
  EXPECT_EQ(s.digest, o.digest);
  EXPECT_NE(s.digest, pilebed::load_scene(scale("tiny")).digest);
  EXPECT_EQ(s.pile.diameter, 0.6);
  EXPECT_EQ(s.pile.gap, 0.3);
  EXPECT_EQ(s.pile.wall_thickness, 0.022);  // tiny's
  EXPECT_EQ(s.pile.install_depth, 2.5);     // tiny's, not the default
  EXPECT_EQ(s.name, "tiny");
  // A chain, relative paths from each file's folder; the nearest file wins.
  std::filesystem::create_directories(tmp.p / "sub");
  write((tmp.p / "sub" / "top.json").string(), R"({"extends": "../wide.json", "name": "top", "pile": {"gap": 0.45}})");
  const pilebed::Scene t = pilebed::load_scene((tmp.p / "sub" / "top.json").string());
  EXPECT_EQ(t.name, "top");
  EXPECT_EQ(t.pile.gap, 0.45);
  EXPECT_EQ(t.pile.diameter, 0.6);
  // A base scale's name is looked up in $PILEBED_SCALES.
  write(tmp / "mybase.json", R"({"name": "mybase", "pile": {"diameter": 0.5}})");
  ::setenv("PILEBED_SCALES", tmp.p.c_str(), 1);
  write(tmp / "child.json", R"({"extends": "mybase", "pile": {"gap": 0.2}})");
  const pilebed::Scene c = pilebed::load_scene(tmp / "child.json");
  EXPECT_EQ(c.pile.diameter, 0.5);
  EXPECT_EQ(c.pile.gap, 0.2);
  ::unsetenv("PILEBED_SCALES");
}

TEST(SceneExtends, ABadBaseIsAnErrorNamingTheFileAndTheField) {
  TempDir tmp("pilebed-extends-");
  write(tmp / "a.json", R"({"extends": "no_such_scale"})");
  EXPECT_NE(error_of(tmp / "a.json").find(tmp / "a.json" + std::string(": extends: expected a base scale's name: a scene no_such_scale.json in ")),
            std::string::npos)
      << error_of(tmp / "a.json");
  write(tmp / "a.json", R"({"extends": "b.json"})");
  write(tmp / "b.json", R"({"extends": "a.json"})");
  EXPECT_NE(error_of(tmp / "a.json").find(": extends: expected a chain of base scenes without a loop"), std::string::npos)
      << error_of(tmp / "a.json");
  write(tmp / "a.json", R"({"extends": 7})");
  EXPECT_NE(error_of(tmp / "a.json").find("a.json: extends: expected a base scale's name"), std::string::npos)
      << error_of(tmp / "a.json");
  write(tmp / "a.json", R"({"extends": "c.json", "pile": {"diameter": 0.6}})");
  write(tmp / "c.json", R"({"pile": {"diametre": 0.6}})");
  EXPECT_NE(error_of(tmp / "a.json").find("pile.diametre"), std::string::npos) << error_of(tmp / "a.json");
}
