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

int run(const std::string& args) {
  const std::string cmd = std::string(PILEBED_BINARY_DIR) + "/" + args + " >/dev/null 2>&1";
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

const char* const kAll[] = {"pilebed-fit", "pilebed-deposit", "pilebed-install", "pilebed-cure", "pilebed-load",
                            "pilebed-materials", "pilebed-query", "pilebed-bench"};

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
