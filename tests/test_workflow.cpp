// The tiny workflow end to end (workflows/pipeline.mk): make runs the whole DAG;
// the index holds the three cases, the report's numbers are the index's, the
// figures are real images; a run killed mid-stage and re-made, and a make -j2
// run, give the same numbers and outputs as an uninterrupted -j1 run, whose
// outputs' module digests are the golden ones (tests/golden.hpp).
#include <gtest/gtest.h>
#include <omp.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "files.hpp"
#include "golden.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif
#ifndef PILEBED_BINARY_DIR
#define PILEBED_BINARY_DIR "build"
#endif

namespace fs = std::filesystem;

namespace {

fs::path scratch() {
  static const fs::path p = [] {
    fs::path d = fs::temp_directory_path() / ("pilebed-workflow-" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
  }();
  return p;
}

std::string make_cmd(const fs::path& runs, const std::string& extra = "") {
  return "make --no-print-directory -C '" PILEBED_SOURCE_DIR "' -f workflows/pipeline.mk SCALE=tiny THREADS=1 CKPT_S=1 "
         "BUILD='" PILEBED_BINARY_DIR "' RUNS='" + runs.string() + "' " + extra + " > '" + (runs.string() + ".log") +
         "' 2>&1";
}

bool have_tools() {
  return fs::exists(fs::path(PILEBED_BINARY_DIR) / "pilebed-load") && std::system("command -v make >/dev/null") == 0 &&
         fs::exists("/usr/bin/python3");
}

// Rows of a query as text, for exact comparison between runs.
std::vector<std::string> query(const fs::path& db, const std::string& sql) {
  sqlite3* h = nullptr;
  std::vector<std::string> out;
  if (sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    sqlite3_close(h);
    return out;
  }
  sqlite3_stmt* st = nullptr;
  if (sqlite3_prepare_v2(h, sql.c_str(), -1, &st, nullptr) == SQLITE_OK) {
    while (sqlite3_step(st) == SQLITE_ROW) {
      std::string row;
      for (int i = 0; i < sqlite3_column_count(st); ++i) {
        const unsigned char* t = sqlite3_column_text(st, i);
        char buf[64];
        if (sqlite3_column_type(st, i) == SQLITE_FLOAT) {
          std::snprintf(buf, sizeof buf, "%.17g", sqlite3_column_double(st, i));
          row += buf;
        } else {
          row += t ? reinterpret_cast<const char*>(t) : "NULL";
        }
        row += "|";
      }
      out.push_back(row);
    }
  }
  sqlite3_finalize(st);
  sqlite3_close(h);
  return out;
}

// The numbers that must not depend on how the run was made: capacities by case and kind.
const char* kCapacities =
    "SELECT c.name, k.kind, k.pile_index, k.settlement_m, k.R_p, k.R_fi, k.W, k.R_s_direct, k.R_fe, k.R_t "
    "FROM capacities k JOIN runs r ON r.run_id = k.run_id JOIN cases c ON c.case_id = r.case_id "
    "WHERE r.status = 'ok' ORDER BY c.name, k.kind, k.pile_index";

// PNG: signature and IHDR size.
bool png_size(const fs::path& p, unsigned* w, unsigned* h) {
  std::ifstream f(p, std::ios::binary);
  unsigned char b[24];
  if (!f.read(reinterpret_cast<char*>(b), 24)) return false;
  const unsigned char sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (std::memcmp(b, sig, 8) != 0 || std::memcmp(b + 12, "IHDR", 4) != 0) return false;
  *w = (b[16] << 24) | (b[17] << 16) | (b[18] << 8) | b[19];
  *h = (b[20] << 24) | (b[21] << 16) | (b[22] << 8) | b[23];
  return true;
}

struct Reference {
  bool ok = false;
  std::vector<std::string> capacities;
  std::map<std::string, std::string> modules;  // each output's module digest (golden.hpp), by path
};

Reference& reference() {
  static Reference ref = [] {
    Reference r;
    const fs::path runs = scratch() / "a";
    if (std::system(make_cmd(runs).c_str()) != 0) return r;
    r.capacities = query(runs / "tiny" / "index.sqlite", kCapacities);
    r.modules = pilebed::testing::module_digests(runs / "tiny");
    r.ok = true;
    return r;
  }();
  return ref;
}

}  // namespace

void end_to_end() {
  const Reference& ref = reference();
  const fs::path r = scratch() / "a" / "tiny";
  ASSERT_TRUE(ref.ok) << "make failed; see " << (scratch() / "a.log");
  const fs::path db = r / "index.sqlite";
  // Three cases, each with an ok load run and both capacity kinds for the reported pile.
  EXPECT_EQ(query(db, "SELECT name FROM cases ORDER BY name"),
            (std::vector<std::string>{"single_open|", "three_closed|", "three_open|"}));
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM table2").at(0), "3|");
  EXPECT_EQ(ref.capacities.size() >= 6, true);
  // Every stage of every branch is in the index and succeeded.
  EXPECT_EQ(query(db, "SELECT COUNT(*) FROM runs WHERE status = 'ok'").at(0), "13|");  // fit, deposit, 2 installs, 3 cures, 3 loads, 3 biaxial tests
  // Physics the chain must show even at this scale: every stage's energy ledger closes within the
  // quasi-static yardstick (5%); the single open pile carries most of R_t on its tip; the frozen
  // plug carries more than the open plug.
  for (const std::string& row : query(db, "SELECT r.stage || ':' || r.run_id, l.err_rel FROM ledger l JOIN runs r ON r.run_id = l.run_id")) {
    const double err = std::stod(row.substr(row.find('|') + 1));
    EXPECT_LT(err, 0.05) << row;
  }
  const double rp_rt = std::stod(query(db, "SELECT R_p / R_t FROM case_capacities WHERE case_name = 'single_open'").at(0));
  EXPECT_GT(rp_rt, 0.5);
  EXPECT_LT(rp_rt, 1.0);
  const double rs_open = std::stod(query(db, "SELECT R_s FROM case_capacities WHERE case_name = 'three_open'").at(0));
  const double rs_closed = std::stod(query(db, "SELECT R_s FROM case_capacities WHERE case_name = 'three_closed'").at(0));
  EXPECT_GT(rs_closed, rs_open);
  // The report's Table 2 numbers are the index's (formatted as the report formats them).
  std::ifstream rep(r / "report.md");
  ASSERT_TRUE(rep.good());
  std::stringstream ss;
  ss << rep.rdbuf();
  const std::string text = ss.str();
  for (const std::string& row : query(db, "SELECT printf('%,d', CAST(ROUND(R_t / 1000.0) AS INTEGER)), printf('%.2f', R_t_ratio) FROM table2")) {
    const auto bar = row.find('|');
    const std::string rt = row.substr(0, bar), ratio = row.substr(bar + 1, row.size() - bar - 2);
    EXPECT_NE(text.find(rt + " (" + ratio + ")"), std::string::npos) << "report lacks " << rt << " (" << ratio << ")";
  }
  // Where the time went (pilebed-query costs): a row for every stepping run, with the index's milliseconds a step.
  const auto costs_at = text.find("## Where the time went");
  ASSERT_NE(costs_at, std::string::npos) << "report lacks its costs section";
  const std::string costs = text.substr(costs_at);
  const auto stepping = query(db, "SELECT run_id || ' | ' || printf('%.2f', 1000.0 * wall_time_s / steps) FROM runs WHERE status = 'ok' AND steps > 0");
  EXPECT_EQ(stepping.size(), 12u);  // deposit, 2 installs, 3 cures, 3 loads, 3 biaxial tests
  for (const std::string& row : stepping) {
    const auto bar = row.find(" | ");
    const std::string id = row.substr(0, bar), ms = row.substr(bar + 3, row.size() - bar - 4);
    const auto line = costs.find("\n| " + id + " | ");
    ASSERT_NE(line, std::string::npos) << "costs lack run " << id;
    EXPECT_NE(costs.substr(line, costs.find('\n', line + 1) - line).find(" | " + ms + " | "), std::string::npos)
        << "run " << id << ": " << ms << " ms a step";
  }
  // Figures: PNG and PDF of each, images of a sensible size.
  int pngs = 0;
  for (const auto& e : fs::directory_iterator(r / "figures")) {
    if (e.path().extension() != ".png") continue;
    unsigned w = 0, h = 0;
    ASSERT_TRUE(png_size(e.path(), &w, &h)) << e.path();
    EXPECT_GE(w, 400u) << e.path();
    EXPECT_GE(h, 250u) << e.path();
    EXPECT_TRUE(fs::exists(fs::path(e.path()).replace_extension(".pdf"))) << e.path();
    ++pngs;
  }
  EXPECT_GE(pngs, 6);
}

void killed_and_remade() {
  const Reference& ref = reference();
  ASSERT_TRUE(ref.ok);
  const fs::path runs = scratch() / "b";
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::execl("/bin/sh", "sh", "-c", make_cmd(runs).c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  // Wait for deposition to write its first rolling checkpoint (after a lift), then kill the stage:
  // re-made, it must resume from that checkpoint and end in the same bed.
  const fs::path partial = runs / "tiny" / "bed.partial.h5";
  bool killed = false;
  for (int i = 0; i < 6000 && !killed; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (fs::exists(partial)) killed = std::system(("pkill -KILL -f '[p]ilebed-deposit.*" + runs.string() + "'").c_str()) == 0;  // [p]: not the shell running pkill
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  EXPECT_TRUE(killed) << "the deposition stage was not caught running";
  EXPECT_FALSE(fs::exists(runs / "tiny" / "bed.h5")) << "killed, yet a final bed exists";
  ASSERT_EQ(std::system(make_cmd(runs).c_str()), 0) << "re-make failed; see " << runs << ".log";
  EXPECT_EQ(query(runs / "tiny" / "index.sqlite", kCapacities), ref.capacities);
  EXPECT_EQ(pilebed::testing::module_digests(runs / "tiny"), ref.modules);
}

// Two make jobs sharing the cores (THREADS=auto: each stage's thread count is its share of the cores, and
// changes as stages start and end): the capacities of the one-thread, one-job run, to the bit.
void parallel_make() {
  const Reference& ref = reference();
  ASSERT_TRUE(ref.ok);
  const fs::path runs = scratch() / "c";
  ASSERT_EQ(std::system(make_cmd(runs, "-j2 THREADS=auto").c_str()), 0) << "make -j2 failed; see " << runs << ".log";
  EXPECT_EQ(query(runs / "tiny" / "index.sqlite", kCapacities), ref.capacities);
  EXPECT_EQ(pilebed::testing::module_digests(runs / "tiny"), ref.modules);
  // The deposition ran alone (its shapes before it, the branches after): every core was its share.
  const int procs = omp_get_num_procs();
  const std::string dep = pilebed::testing::slurp((runs / "tiny" / "bed.log").string());
  EXPECT_NE(dep.find(", " + std::to_string(procs) + (procs == 1 ? " thread" : " threads") + " (1 stage sharing " +
                     std::to_string(procs) + (procs == 1 ? " core)" : " cores)")),
            std::string::npos)
      << dep.substr(0, dep.find('\n'));
  // Every stepping run recorded its mean thread count, between one and the cores.
  for (const std::string& row : query(runs / "tiny" / "index.sqlite",
                                      "SELECT r.stage, m.value FROM runs r LEFT JOIN metrics m ON m.run_id = r.run_id "
                                      "AND m.name = 'mean_threads' WHERE r.status = 'ok' AND r.steps > 0")) {
    const double mean = std::stod(row.substr(row.find('|') + 1));
    EXPECT_GE(mean, 1.0) << row;
    EXPECT_LE(mean, procs) << row;
  }
  // Every member left the pool.
  EXPECT_TRUE(fs::is_empty(runs / ".cores"));
  // No row lost: as many ok runs as the -j1 run.
  EXPECT_EQ(query(runs / "tiny" / "index.sqlite", "SELECT stage, COUNT(*) FROM runs WHERE status='ok' GROUP BY stage ORDER BY stage"),
            query(scratch() / "a" / "tiny" / "index.sqlite",
                  "SELECT stage, COUNT(*) FROM runs WHERE status='ok' GROUP BY stage ORDER BY stage"));
}

// One test, three makes in sequence (a reference run, a killed and re-made run,
// a -j2 run): CTest runs each test in its own process, so a shared reference
// would otherwise be made once per test.
TEST(WorkflowTiny, EndToEndThenKilledThenParallel) {
  if (!have_tools()) GTEST_SKIP() << "stage binaries, make or /usr/bin/python3 missing";
  {
    SCOPED_TRACE("end to end");
    end_to_end();
  }
  if (HasFatalFailure()) return;
  {
    // The golden references (tests/fixtures/golden.json): each stage output's module digest.
    SCOPED_TRACE("golden module digests");
    const Reference& ref = reference();
    EXPECT_GE(ref.modules.size(), 12u);  // shapes, bed, 2 installs, 3 cures, 3 loads, the biaxial tests
    pilebed::testing::check_golden("tiny_pipeline", ref.modules);
  }
  {
    SCOPED_TRACE("killed and re-made");
    killed_and_remade();
  }
  {
    SCOPED_TRACE("make -j2");
    parallel_make();
  }
  std::error_code ec;
  if (!HasFailure()) fs::remove_all(scratch(), ec);
}

// workflows/Snakefile runs what pipeline.mk runs: the same stage commands, case by case, for the same
// bed (dry runs of both; the thread count, which each tool chooses, left out). Both read the branches
// from workflows/cases.tsv, so this fails when a command of one of them changes alone.
namespace {

std::vector<std::string> stage_commands(const std::string& cmd) {
  std::vector<std::string> out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (!p) return out;
  char buf[8192];
  const std::string build = PILEBED_BINARY_DIR "/pilebed-";
  while (std::fgets(buf, sizeof buf, p)) {
    std::string line(buf);
    line.erase(0, line.find_first_not_of(" \t"));
    while (!line.empty() && (line.back() == '\n' || line.back() == ' ')) line.pop_back();
    if (line.rfind(build, 0) != 0 && line.rfind("/usr/bin/python3 workflows/", 0) != 0) continue;
    for (const std::string t : {"--threads $(workflows/tools/threads.sh 1)", "--threads 1"})
      if (const auto at = line.find(t); at != std::string::npos) line.replace(at, t.size(), "--threads N");
    // Collapse runs of spaces (make leaves two where an empty variable was).
    std::string squeezed;
    for (char c : line)
      if (!(c == ' ' && !squeezed.empty() && squeezed.back() == ' ')) squeezed += c;
    out.push_back(squeezed);
  }
  ::pclose(p);
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

TEST(WorkflowSnakefile, RunsTheCommandsOfPipelineMk) {
  if (!have_tools()) GTEST_SKIP() << "stage binaries, make or /usr/bin/python3 missing";
  if (std::system("command -v snakemake >/dev/null") != 0) GTEST_SKIP() << "snakemake missing";
  const fs::path runs = scratch() / "dry";
  const std::string common = "BUILD='" PILEBED_BINARY_DIR "' RUNS='" + runs.string() + "'";
  const auto mk = stage_commands("make -n --no-print-directory -C '" PILEBED_SOURCE_DIR
                                 "' -f workflows/pipeline.mk SCALE=tiny SEED=2 THREADS=1 CKPT_S=1 " + common +
                                 " 2>&1");
  const auto smk = stage_commands("cd '" PILEBED_SOURCE_DIR "' && snakemake -n -p --nolock -j1 --rerun-triggers mtime "
                                  "--snakefile workflows/Snakefile --config scale=tiny seed=2 ckpt_s=1 build='" PILEBED_BINARY_DIR
                                  "' runs='" + runs.string() + "' 2>&1");
  ASSERT_EQ(mk.size(), 15u) << "sand outlines, fit, deposit, 2 installs, 3 cures, 3 loads, 3 biaxial tests, report";
  EXPECT_EQ(smk, mk);
  // Snakemake had make write the stamps, so make finds them as its own would be.
  for (const char* s : {"shapes", "bed", "single_open/installed", "three/installed", "three_closed/cured",
                        "three_open/loaded"})
    EXPECT_TRUE(fs::exists(runs / "tiny" / "seed2" / (std::string(s) + ".stamp"))) << s;
  std::error_code ec;
  if (!HasFailure()) fs::remove_all(runs, ec);
}
