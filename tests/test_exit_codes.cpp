// One exit-code policy for every executable (core/base/error.hpp, README): 0 done, 2 bad input or option,
// 3 stopped by a guard, 4 I/O, 70 internal. Each stage main is run here with a bad option and with a
// missing input; both are input errors, and neither leaves an output behind.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

namespace {

namespace fs = std::filesystem;

// How a stage run ended: its exit status (-1: killed by a signal) and its stderr, kept so that a failed
// expectation shows the stage's own message (or a sanitizer's report) as text.
struct Ran {
  int rc;
  std::string err;
};

std::ostream& operator<<(std::ostream& o, const Ran& r) { return o << "exit " << r.rc << ", stderr:\n" << r.err; }

bool operator==(const Ran& r, int rc) { return r.rc == rc; }

Ran run(const std::string& args) {
  const fs::path err = fs::temp_directory_path() / ("pilebed_exit_err_" + std::to_string(::getpid()) + ".txt");
  const std::string cmd = std::string(PILEBED_BINARY_DIR) + "/" + args + " >/dev/null 2>'" + err.string() + "'";
  const int rc = std::system(cmd.c_str());
  std::ifstream in(err);
  Ran r{WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>())};
  in.close();
  fs::remove(err);
  return r;
}

const char* const kAll[] = {"pilebed-fit", "pilebed-deposit", "pilebed-install", "pilebed-cure", "pilebed-load",
                            "pilebed-materials", "pilebed-query", "pilebed-bench", "pilebed-biaxial"};

TEST(ExitCodes, ABadOptionIsExit2ForEveryExecutable) {
  for (const char* exe : kAll) {
    if (!fs::exists(fs::path(PILEBED_BINARY_DIR) / exe)) GTEST_SKIP() << exe << " not built";
    EXPECT_EQ(run(std::string(exe) + " --no-such-option"), 2) << exe;
    EXPECT_EQ(run(std::string(exe) + " --help"), 0) << exe;
  }
}

TEST(ExitCodes, AMissingInputIsExit2AndWritesNothing) {
  const fs::path dir = fs::temp_directory_path() / ("pilebed_exit_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string out = (dir / "out.h5").string(), missing = (dir / "missing.h5").string();
  const std::string cases[] = {
      "pilebed-deposit --shapes " + missing + " --out " + out,
      "pilebed-install --in " + missing + " --out " + out,
      "pilebed-cure --in " + missing + " --out " + out,
      "pilebed-load --in " + missing + " --out " + out,
      "pilebed-biaxial --in " + missing + " --out " + out,
      "pilebed-biaxial --in " + missing + " --out " + out + " --set biaxial.sigma3=-1",
      "pilebed-fit --outlines " + (dir / "missing.csv").string() + " --out " + out,
  };
  for (const std::string& c : cases) {
    EXPECT_EQ(run(c), 2) << c;
    EXPECT_FALSE(fs::exists(out)) << c;
  }
  fs::remove_all(dir);
}

// A pile.layout that names no row: exit 2 from the scene check, before the input is read, naming the scene
// file and the field; nothing written.
TEST(ExitCodes, AnUnknownPileLayoutIsExit2NamingTheFileAndField) {
  if (!fs::exists(fs::path(PILEBED_BINARY_DIR) / "pilebed-install")) GTEST_SKIP() << "pilebed-install not built";
  const fs::path dir = fs::temp_directory_path() / ("pilebed_layout_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string scene = (fs::path(PILEBED_SOURCE_DIR) / "workflows" / "scales" / "tiny.json").string();
  const std::string out = (dir / "out.h5").string(), err = (dir / "err.txt").string();
  const std::string c = "pilebed-install --scene " + scene + " --set pile.layout=four --in " + (dir / "bed.h5").string() +
                        " --out " + out;
  const int rc = std::system((std::string(PILEBED_BINARY_DIR) + "/" + c + " >/dev/null 2>" + err).c_str());
  EXPECT_EQ(WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, 2) << c;
  std::ifstream in(err);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find(scene + ": pile.layout: expected"), std::string::npos) << text;
  EXPECT_NE(text.find("four"), std::string::npos) << text;
  EXPECT_FALSE(fs::exists(out)) << c;
  fs::remove_all(dir);
}

// Nesting past the stack's reach (the scene file of the issue: one key holding arrays 300,000 deep, which
// ended in exit 139): exit 2 naming the file and the depth, for a scene file, a --set value and an outline
// file; nothing written.
TEST(ExitCodes, DeeplyNestedJsonIsExit2NamingTheFileAndTheDepth) {
  const fs::path dir = fs::temp_directory_path() / ("pilebed_deep_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string out = (dir / "out.h5").string(), scene = (dir / "deep.json").string(),
                    outlines = (dir / "outlines.json").string();
  const std::string deep(300000, '[');
  std::ofstream(scene) << "{\"description\": " << deep << "1" << std::string(300000, ']') << "}";
  std::ofstream(outlines) << "{\"grains\": " << deep << "1" << std::string(300000, ']') << "}";
  struct Case {
    std::string cmd, file, levels;
  };
  // A --set value within one argument's length (128 KiB on Linux): 30,000 levels.
  const std::string tiny = (fs::path(PILEBED_SOURCE_DIR) / "workflows" / "scales" / "tiny.json").string();
  const Case cases[] = {
      {"pilebed-deposit --scene " + scene + " --out " + out, scene, "got 300001 levels"},
      {"pilebed-install --scene " + tiny + " --set 'description=" + std::string(30000, '[') + std::string(30000, ']') +
           "' --in " + (dir / "bed.h5").string() + " --out " + out,
       tiny, "got 30000 levels"},
      {"pilebed-fit --outlines " + outlines + " --out " + out, outlines, "got 300001 levels"},
  };
  for (const Case& c : cases) {
    if (!fs::exists(fs::path(PILEBED_BINARY_DIR) / c.cmd.substr(0, c.cmd.find(' ')))) continue;
    const Ran r = run(c.cmd);
    const std::string shown = c.cmd.substr(0, 120);
    EXPECT_EQ(r, 2) << shown;
    EXPECT_NE(r.err.find(c.file + ": "), std::string::npos) << shown << "\n" << r;
    EXPECT_NE(r.err.find("nested at most 64 levels deep"), std::string::npos) << shown << "\n" << r;
    EXPECT_NE(r.err.find(c.levels), std::string::npos) << shown << "\n" << r;
    EXPECT_FALSE(fs::exists(out)) << shown;
  }
  fs::remove_all(dir);
}

// A file that is not HDF5 at all, and one cut short: input errors (exit 2) at read time, nothing written.
TEST(ExitCodes, ADamagedInputIsExit2AndWritesNothing) {
  const fs::path dir = fs::temp_directory_path() / ("pilebed_damaged_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string out = (dir / "out.h5").string(), junk = (dir / "junk.h5").string(), cut = (dir / "cut.h5").string();
  {
    std::ofstream(junk) << "this is not an HDF5 file\n";
    std::ofstream f(cut, std::ios::binary);
    const char sig[8] = {'\x89', 'H', 'D', 'F', '\r', '\n', '\x1a', '\n'};  // the HDF5 signature, then nothing
    f.write(sig, sizeof sig);
  }
  for (const std::string& in : {junk, cut})
    for (const char* stage : {"pilebed-install", "pilebed-cure", "pilebed-load"}) {
      const std::string c = std::string(stage) + " --in " + in + " --out " + out;
      EXPECT_EQ(run(c), 2) << c;
      EXPECT_FALSE(fs::exists(out)) << c;
    }
  const std::string d = "pilebed-deposit --shapes " + junk + " --out " + out;
  EXPECT_EQ(run(d), 2) << d;
  EXPECT_FALSE(fs::exists(out)) << d;
  fs::remove_all(dir);
}

}  // namespace
