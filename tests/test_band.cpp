// workflows/band.py on a tiny bed: a base variant with its three cases, a variant that changes the row only
// (its single pile, and the case it leaves out, taken from the base on the same bed), and one that changes only
// the cure (the base's installed row linked, not installed again); the band's table then judges every variant.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

namespace fs = std::filesystem;

namespace {

std::vector<std::map<std::string, std::string>> read_csv(const fs::path& p) {
  std::ifstream f(p);
  std::string line;
  std::vector<std::string> head;
  std::vector<std::map<std::string, std::string>> out;
  auto split = [](const std::string& l) {
    std::vector<std::string> v;
    std::string cur;
    bool quoted = false;
    for (char c : l) {
      if (c == '"') quoted = !quoted;
      else if (c == ',' && !quoted) {
        v.push_back(cur);
        cur.clear();
      } else if (c != '\r') cur += c;
    }
    v.push_back(cur);
    return v;
  };
  if (std::getline(f, line)) head = split(line);
  while (std::getline(f, line)) {
    const std::vector<std::string> v = split(line);
    std::map<std::string, std::string> row;
    for (std::size_t i = 0; i < head.size() && i < v.size(); ++i) row[head[i]] = v[i];
    out.push_back(row);
  }
  return out;
}

}  // namespace

TEST(WorkflowBand, VariantsOnOneBedWithTheirBase) {
  if (!fs::exists(fs::path(PILEBED_BINARY_DIR) / "pilebed-load") || !fs::exists("/usr/bin/python3"))
    GTEST_SKIP() << "stage binaries or /usr/bin/python3 missing";
  const fs::path runs = fs::temp_directory_path() / ("pilebed-band-" + std::to_string(::getpid()));
  fs::remove_all(runs);
  fs::create_directories(runs);
  std::ofstream(runs / "band.tsv")
      << "# a band of three\n"
      << "variant\tbase\tinstall\tcases\tsets\treading\n"
      << "el\t-\t-\tsingle_open three_open three_closed\tpile.wall_model=elements\tthe literal drawing\n"
      << "noj\tel\t-\tthree_open\tpile.wall_model=elements;pile.joints=false\tno joints\n"
      << "plug\tel\tel\tthree_closed\tpile.wall_model=elements;cure.plug_height=0.2\tthe plug near the tip\n";
  const std::string cmd = "cd '" PILEBED_SOURCE_DIR "' && OMP_WAIT_POLICY=passive /usr/bin/python3 workflows/band.py"
                          " --scale tiny --seeds 1 --threads 1 --band '" + (runs / "band.tsv").string() +
                          "' --build '" PILEBED_BINARY_DIR "' --runs '" + runs.string() + "' --out '" +
                          (runs / "out").string() + "' > '" + runs.string() + ".log' 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << "see " << runs << ".log";

  const fs::path sens = runs / "tiny" / "seed1" / "sens";
  // The cure-only variant's row is the base's installation, linked; nothing installed a second time.
  EXPECT_TRUE(fs::is_symlink(sens / "plug" / "three" / "installed.h5"));
  EXPECT_EQ(fs::canonical(sens / "plug" / "three" / "installed.h5"), fs::canonical(sens / "el" / "three" / "installed.h5"));
  EXPECT_FALSE(fs::exists(sens / "noj" / "loaded.h5"));  // no single pile of its own

  const auto rows = read_csv(runs / "out" / "band_rows.csv");
  std::map<std::string, std::map<std::string, std::string>> by;  // "variant/case" -> row
  for (const auto& r : rows) by[r.at("variant") + "/" + r.at("case")] = r;
  ASSERT_EQ(rows.size(), 5u);
  for (const char* k : {"el/single_open", "el/three_open", "el/three_closed", "noj/three_open", "plug/three_closed"})
    ASSERT_TRUE(by.count(k)) << k;
  const auto rps = [&](const std::string& k) { return std::stod(by[k]["R_p"]) + std::stod(by[k]["R_s"]); };
  // Ratios against the base's single pile on the same bed, from the rows' own forces.
  EXPECT_NEAR(std::stod(by["noj/three_open"]["group_ratio"]), rps("noj/three_open") / rps("el/single_open"), 1e-5);
  EXPECT_NEAR(std::stod(by["plug/three_closed"]["group_ratio"]), rps("plug/three_closed") / rps("el/single_open"), 1e-5);
  for (const auto& r : rows) EXPECT_TRUE(std::isfinite(std::stod(r.at("R_p_inside")))) << r.at("variant");

  // The band's table: five trends a variant, one bed (no interval: every verdict undecided); the no-joint
  // variant's tip share is the base's single pile's, its closed ratio the base's closed row's.
  const auto band = read_csv(runs / "out" / "band.csv");
  ASSERT_EQ(band.size(), 15u);
  std::map<std::string, std::map<std::string, std::string>> t;
  for (const auto& r : band) t[r.at("variant") + "/" + r.at("trend")] = r;
  for (const auto& r : band) EXPECT_EQ(r.at("verdict"), "undecided") << r.at("variant") << " " << r.at("trend");
  const double share = std::stod(by["el/single_open"]["R_p"]) / rps("el/single_open");
  EXPECT_NEAR(std::stod(t["noj/tip_share"]["mean"]), share, 1e-5);
  EXPECT_NEAR(std::stod(t["noj/closed_ratio"]["mean"]), std::stod(by["el/three_closed"]["group_ratio"]), 1e-5);
  EXPECT_NEAR(std::stod(t["noj/open_ratio"]["mean"]), std::stod(by["noj/three_open"]["group_ratio"]), 1e-5);
  EXPECT_NEAR(std::stod(t["plug/closed_below_open"]["mean"]),
              std::stod(by["el/three_open"]["group_ratio"]) - std::stod(by["plug/three_closed"]["group_ratio"]), 1e-5);
  std::ifstream md(runs / "out" / "band.md");
  const std::string text((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("| plug | el | `pile.wall_model=elements;cure.plug_height=0.2` | the plug near the tip |"),
            std::string::npos) << text;

  // Run again: every case is there, nothing runs, the same rows.
  ASSERT_EQ(std::system(cmd.c_str()), 0) << "see " << runs << ".log";
  EXPECT_EQ(read_csv(runs / "out" / "band_rows.csv").size(), 5u);

  // A base that names no earlier variant is refused before anything runs, naming the file, line and field.
  std::ofstream(runs / "bad.tsv") << "variant\tbase\tinstall\tcases\tsets\treading\n"
                                  << "noj\tel\t-\tthree_open\tpile.joints=false\tno joints\n";
  const std::string bad = "cd '" PILEBED_SOURCE_DIR "' && /usr/bin/python3 workflows/band.py --scale tiny --band '" +
                          (runs / "bad.tsv").string() + "' --out '" + (runs / "bad").string() + "' > '" +
                          runs.string() + ".err' 2>&1";
  EXPECT_NE(std::system(bad.c_str()), 0);
  std::ifstream err(runs.string() + ".err");
  const std::string msg((std::istreambuf_iterator<char>(err)), std::istreambuf_iterator<char>());
  EXPECT_NE(msg.find("bad.tsv: line 2: base: expected '-' or an earlier variant, got 'el'"), std::string::npos) << msg;
  std::error_code ec;
  fs::remove_all(runs, ec);
  fs::remove(runs.string() + ".log", ec);
  fs::remove(runs.string() + ".err", ec);
}
