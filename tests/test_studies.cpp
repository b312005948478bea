// Speed against accuracy (make studies): the index's study_variants view against numbers worked out by hand
// on a hand-built index, the tag through a merge, and the tiny scale's studies end to end
// (workflows/studies.py): one row per variant, the speed-only knobs bit-identical to their reference, the
// refused and stopped variants saying why, and every variant branching from the shared checkpoint instead
// of redoing it.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/io/index.hpp"
#include "files.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif
#ifndef PILEBED_BINARY_DIR
#define PILEBED_BINARY_DIR "build"
#endif

namespace fs = std::filesystem;
using namespace pilebed;

namespace {

std::string cell(const Table& t, std::size_t row, const std::string& col) {
  for (std::size_t c = 0; c < t.columns.size(); ++c)
    if (t.columns[c] == col) return t.rows.at(row).at(c).text.value_or("NULL");
  ADD_FAILURE() << "no column " << col;
  return "";
}
double number(const Table& t, std::size_t row, const std::string& col) { return std::stod(cell(t, row, col)); }

// One finished run: stage, case (empty: none), parent, wall time, steps, seed 7.
std::int64_t add_run(Index& ix, const std::string& stage, const std::string& case_name, std::optional<std::int64_t> parent,
                     double wall, std::int64_t steps, bool ok = true, const std::string& digest = "") {
  RunRecord r;
  r.stage = stage;
  if (!case_name.empty()) r.case_record = CaseRecord{case_name, "hand", ""};
  r.parent_run_id = parent;
  r.seed = 7;
  r.input_digest = parent ? "in" + std::to_string(*parent) : "";
  const std::int64_t id = ix.begin_run(r);
  RunFinish f;
  f.wall_time_s = wall;
  f.steps = steps;
  f.output_digest = ok ? (digest.empty() ? "out" + std::to_string(id) : digest) : "";
  if (!ok) f.message = "stopped at the guard";
  ix.finish_run(id, ok ? RunStatus::ok : RunStatus::failed, f);
  return id;
}

void add_capacity(Index& ix, std::int64_t run, double r_p, double r_fi, double w) {
  Capacity c;
  c.reported = true;
  c.role = PipeRole::Single;
  c.settlement_m = 0.1;
  c.r_p = r_p;
  c.r_fi = r_fi;
  c.w = w;
  ix.add_capacities(run, {c});
}

// A base bed, install and cure, then a load_rate study of three variants from the cured piles
// (0.1: the reference, 0.2, 0.4) and one (0.8) whose load stopped; the 0.2 variant's load run twice
// (the first attempt failed): only the newest attempt counts.
void write_study(Index& ix) {
  const auto bed = add_run(ix, "deposit", "", std::nullopt, 100, 1000);
  const auto inst = add_run(ix, "install", "single_open", bed, 50, 500);
  const auto cure = add_run(ix, "cure", "single_open", inst, 20, 200);
  struct V {
    double rate, r_p, r_fi, w, wall, err;
    std::int64_t steps;
  };
  const V vs[] = {{0.1, 800, 150, 50, 40, 0.01, 4000},   // R_p + R_s = 1000
                  {0.2, 780, 150, 50, 20, 0.02, 2000},   // 980: -2% against the reference
                  {0.4, 700, 150, 50, 10, 0.06, 1000}};  // 900: -10%, energy error 6%
  for (const V& v : vs) {
    StudyTag tag{"load_rate", "v" + std::to_string(v.rate).substr(0, 3), v.rate, v.rate == 0.1};
    if (v.rate == 0.2) {
      const auto failed = add_run(ix, "load", "single_open", cure, 5, 300, false);
      ix.add_study_run(failed, tag);
    }
    const auto load = add_run(ix, "load", "single_open", cure, v.wall, v.steps);
    ix.add_study_run(load, tag);
    add_capacity(ix, load, v.r_p, v.r_fi, v.w);
    ix.add_metrics(load, {{"world_elements", 500, "-"}, {"energy_err_rel", -v.err, "-"}});
  }
  const auto stopped = add_run(ix, "load", "single_open", cure, 3, 100, false);
  ix.add_study_run(stopped, StudyTag{"load_rate", "v0.8", 0.8, false});
}

}  // namespace

TEST(StudyVariants, EachRowAgainstNumbersWorkedOutByHand) {
  pilebed::testing::TempDir dir("pilebed-studies-view-");
  Index ix(dir / "index.sqlite");
  write_study(ix);
  const Table t = ix.query("SELECT * FROM study_variants ORDER BY value");
  ASSERT_EQ(t.rows.size(), 4u);
  // Cost: the variant's own runs, the newest attempt of each stage and case (not the failed first one).
  EXPECT_EQ(cell(t, 1, "variant"), "v0.2");
  EXPECT_EQ(cell(t, 1, "runs"), "1");
  EXPECT_EQ(cell(t, 1, "failed_runs"), "0");
  EXPECT_DOUBLE_EQ(number(t, 1, "wall_time_s"), 20);
  EXPECT_DOUBLE_EQ(number(t, 0, "element_steps_per_s"), 4000.0 * 500 / 40);
  // Answer: R_p + R_s of the reported pile, and R_p over it.
  EXPECT_DOUBLE_EQ(number(t, 0, "R_t"), 1000);
  EXPECT_DOUBLE_EQ(number(t, 2, "R_p_over_R_t"), 700.0 / 900);
  EXPECT_DOUBLE_EQ(number(t, 2, "energy_err_rel"), 0.06);
  // Against the reference (0.1) and against halving and doubling: 0.2 has both neighbours (0.1: +2.04%,
  // 0.4: -8.16% of its 980), 0.4 only its half (0.2: +8.9% of 900).
  EXPECT_DOUBLE_EQ(number(t, 0, "dR_t_vs_reference"), 0);
  EXPECT_NEAR(number(t, 1, "dR_t_vs_reference"), -0.02, 1e-15);
  EXPECT_NEAR(number(t, 2, "dR_t_vs_reference"), -0.10, 1e-15);
  EXPECT_NEAR(number(t, 1, "dR_t_half_double"), 80.0 / 980, 1e-15);
  EXPECT_NEAR(number(t, 2, "dR_t_half_double"), 80.0 / 900, 1e-15);
  EXPECT_NEAR(number(t, 0, "dR_t_half_double"), 20.0 / 1000, 1e-15);
  // Quasi-static: the reference (its double within 3%), not 0.2 (its double 8% away), not 0.4.
  EXPECT_EQ(cell(t, 0, "quasi_static"), "1");
  EXPECT_EQ(cell(t, 1, "quasi_static"), "0");
  EXPECT_EQ(cell(t, 2, "quasi_static"), "0");
  // The stopped variant: no answer, and why.
  EXPECT_EQ(cell(t, 3, "R_t"), "NULL");
  EXPECT_EQ(cell(t, 3, "failed_runs"), "1");
  EXPECT_EQ(cell(t, 3, "failure"), "load: stopped at the guard");
  EXPECT_EQ(cell(t, 3, "quasi_static"), "NULL");
}

TEST(StudyVariants, TagsAreCheckedAndTravelThroughAMerge) {
  pilebed::testing::TempDir dir("pilebed-studies-merge-");
  {
    Index rec(dir / "job.sqlite", Index::Mode::record);
    write_study(rec);
    EXPECT_THROW(rec.add_study_run(1, StudyTag{"Load Rate", "v1", 1.0, false}), InputError);
    EXPECT_THROW(rec.add_study_run(1, StudyTag{"load_rate", "v 1", 1.0, false}), InputError);
  }
  Index ix(dir / "index.sqlite");
  ix.merge_records({dir / "job.sqlite"});
  const Table t = ix.query("SELECT variant, R_t, reference FROM study_variants ORDER BY value");
  ASSERT_EQ(t.rows.size(), 4u);
  EXPECT_DOUBLE_EQ(number(t, 1, "R_t"), 980);
  EXPECT_EQ(cell(t, 0, "reference"), "1");
}

// The tiny scale's studies, end to end, as `make studies STUDY_SCALE=tiny` runs them.
TEST(WorkflowStudies, TinyScaleEveryKnob) {
  if (!fs::exists(fs::path(PILEBED_BINARY_DIR) / "pilebed-query") || !fs::exists("/usr/bin/python3"))
    GTEST_SKIP() << "stage binaries or /usr/bin/python3 missing";
  const fs::path runs = fs::temp_directory_path() / ("pilebed-studies-" + std::to_string(::getpid()));
  fs::remove_all(runs);
  const std::string cmd = "cd '" PILEBED_SOURCE_DIR "' && OMP_WAIT_POLICY=passive /usr/bin/python3 workflows/studies.py "
                          "--scale tiny --build '" PILEBED_BINARY_DIR "' --runs '" + runs.string() + "' > '" +
                          runs.string() + ".log' 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << "see " << runs << ".log";
  Index ix((runs / "tiny" / "index.sqlite").string(), Index::Mode::read_only);

  // One row per variant of every study (workflows/studies.py's table), the knob's name first.
  const std::map<std::string, int> expected = {{"replicate", 4}, {"install_speed", 4}, {"cure_time", 5},
                                               {"load_rate", 4},  {"dt", 5},           {"particle_scale", 3},
                                               {"chamber_width", 3}, {"skin", 4},      {"resort_every", 4},
                                               {"far_field", 5}};
  const Table counts = ix.query("SELECT study, count(*) AS n FROM study_variants GROUP BY study ORDER BY study");
  std::map<std::string, int> got;
  for (std::size_t i = 0; i < counts.rows.size(); ++i) got[cell(counts, i, "study")] = std::stoi(cell(counts, i, "n"));
  EXPECT_EQ(got, expected);
  const Table studies = ix.query("SELECT * FROM study_variants");
  EXPECT_EQ(studies.columns.front(), "study");

  // Speed-only knobs: the skin and the re-sort cadence change the order of work, never the answer.
  const Table same = ix.query(
      "SELECT study, variant, dR_t_vs_reference, wall_time_s FROM study_variants WHERE study IN ('skin', 'resort_every')");
  ASSERT_EQ(same.rows.size(), 8u);
  for (std::size_t i = 0; i < same.rows.size(); ++i)
    EXPECT_EQ(number(same, i, "dR_t_vs_reference"), 0.0) << cell(same, i, "study") << " " << cell(same, i, "variant");

  // The study's own driving speeds: 350 m/s refused before a step (the impact overlap), 35 m/s stopped
  // by the overlap guard on the way; both rows say so and give no capacity.
  const Table fast = ix.query("SELECT variant, failure, R_t FROM study_variants WHERE study = 'install_speed' ORDER BY value");
  ASSERT_EQ(fast.rows.size(), 4u);
  EXPECT_NE(cell(fast, 3, "failure").find("pile.install_speed"), std::string::npos) << cell(fast, 3, "failure");
  EXPECT_NE(cell(fast, 2, "failure").find("overlap"), std::string::npos) << cell(fast, 2, "failure");
  EXPECT_EQ(cell(fast, 3, "R_t"), "NULL");
  EXPECT_NE(cell(fast, 0, "R_t"), "NULL");

  // Branching, not redoing: a load-rate variant loads the base case's cured piles (its parent is the base
  // cure run, which no study owns), a curing variant cures the base installation; the only beds deposited
  // after the base one are those of the knobs that change the bed (3 particle scales, 3 widths).
  EXPECT_EQ(ix.query("SELECT r.run_id FROM study_runs s JOIN runs r ON r.run_id = s.run_id JOIN runs p ON"
                     " p.run_id = r.parent_run_id WHERE s.study = 'load_rate' AND p.stage = 'cure' AND"
                     " p.run_id NOT IN (SELECT run_id FROM study_runs)")
                .rows.size(),
            4u);
  EXPECT_EQ(ix.query("SELECT r.run_id FROM study_runs s JOIN runs r ON r.run_id = s.run_id WHERE s.study = 'load_rate'"
                     " AND r.stage <> 'load'")
                .rows.size(),
            0u);
  EXPECT_EQ(ix.query("SELECT r.run_id FROM study_runs s JOIN runs r ON r.run_id = s.run_id JOIN runs p ON"
                     " p.run_id = r.parent_run_id WHERE s.study = 'cure_time' AND r.stage = 'cure' AND"
                     " p.stage = 'install' AND p.run_id NOT IN (SELECT run_id FROM study_runs)")
                .rows.size(),
            5u);
  EXPECT_EQ(std::stoi(cell(ix.query("SELECT count(*) AS n FROM runs WHERE stage = 'deposit'"), 0, "n")), 7);

  // The far field frozen: more bodies (or as many) the nearer the freeze comes to the row (metric far_field_frozen of
  // the cure runs), none with it off, and the same base state for every variant (each cures the base
  // installation).
  const Table ff = ix.query(
      "SELECT s.value, m.value AS frozen FROM study_runs s JOIN runs r ON r.run_id = s.run_id JOIN metrics m ON"
      " m.run_id = r.run_id AND m.name = 'far_field_frozen' WHERE s.study = 'far_field' AND r.stage = 'cure'"
      " ORDER BY s.value");
  ASSERT_EQ(ff.rows.size(), 5u);
  EXPECT_EQ(number(ff, 0, "frozen"), 0.0);
  for (std::size_t i = 2; i < 5; ++i) EXPECT_LE(number(ff, i, "frozen"), number(ff, i - 1, "frozen")) << i;
  EXPECT_GT(number(ff, 1, "frozen"), number(ff, 3, "frozen"));
  // Where a distance freezes nothing (8 D: beyond the tiny chamber), the answer is the reference's to the
  // bit: the freeze costs nothing it does not save.
  const Table ff8 = ix.query("SELECT v.dR_t_vs_reference, m.value AS frozen FROM study_variants v JOIN study_runs s ON"
                             " s.study = v.study AND s.variant = v.variant JOIN metrics m ON m.run_id = s.run_id AND"
                             " m.name = 'far_field_frozen' WHERE v.study = 'far_field' AND v.value = 8");
  ASSERT_EQ(ff8.rows.size(), 2u);  // its cure and its load
  EXPECT_EQ(number(ff8, 0, "frozen") + number(ff8, 1, "frozen"), 0.0);
  EXPECT_EQ(number(ff8, 0, "dR_t_vs_reference"), 0.0);

  // The dt study spans 0.05 to 1 of the largest step the guard accepts, and the largest runs.
  const Table dt = ix.query("SELECT value, steps, failed_runs FROM study_variants WHERE study = 'dt' ORDER BY value");
  ASSERT_EQ(dt.rows.size(), 5u);
  EXPECT_EQ(cell(dt, 4, "failed_runs"), "0");
  EXPECT_NEAR(number(dt, 0, "steps") / number(dt, 4, "steps"), 20.0, 0.1);

  // The report: a table and a figure per knob, and the recommendations.
  const std::string md = pilebed::testing::slurp((runs / "tiny" / "studies" / "studies.md").string());
  for (const auto& [name, n] : expected) {
    EXPECT_NE(md.find("## " + name), std::string::npos) << name;
    const fs::path png = runs / "tiny" / "studies" / "figures" / ("study_" + name + ".png");
    EXPECT_GT(fs::exists(png) ? fs::file_size(png) : 0, 1000u) << png;
  }
  EXPECT_NE(md.find("## Recommended settings"), std::string::npos);
  EXPECT_NE(md.find("## The resolution of one bed"), std::string::npos);
  fs::remove_all(runs);
}

// Several beds: the same study on two tiny beds, pooled. Each bed's change of R_t against its own reference
// (read here from that bed's index) gives the pooled mean and the 95% Student interval (t = 12.706 for two
// beds), worked out here again from the two indexes and compared with the pooled table.
TEST(WorkflowStudies, PooledOverTwoBedsFromEachBedsIndex) {
  if (!fs::exists(fs::path(PILEBED_BINARY_DIR) / "pilebed-query") || !fs::exists("/usr/bin/python3"))
    GTEST_SKIP() << "stage binaries or /usr/bin/python3 missing";
  const fs::path runs = fs::temp_directory_path() / ("pilebed-pooled-" + std::to_string(::getpid()));
  fs::remove_all(runs);
  const std::string cmd = "cd '" PILEBED_SOURCE_DIR "' && OMP_WAIT_POLICY=passive /usr/bin/python3 workflows/studies.py "
                          "--scale tiny --seeds 1 2 --studies load_rate --build '" PILEBED_BINARY_DIR "' --runs '" +
                          runs.string() + "' > '" + runs.string() + ".log' 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << "see " << runs << ".log";

  // Each bed's rows, by variant.
  std::map<std::string, std::vector<double>> d, rt;
  for (const char* seed : {"seed1", "seed2"}) {
    Index ix((runs / "tiny" / seed / "index.sqlite").string(), Index::Mode::read_only);
    const Table t = ix.query("SELECT variant, R_t, dR_t_vs_reference FROM study_variants WHERE study = 'load_rate'");
    ASSERT_EQ(t.rows.size(), 4u) << seed;
    for (std::size_t i = 0; i < t.rows.size(); ++i) {
      d[cell(t, i, "variant")].push_back(number(t, i, "dR_t_vs_reference"));
      rt[cell(t, i, "variant")].push_back(number(t, i, "R_t"));
    }
  }
  // Two beds, not one bed twice.
  EXPECT_NE(rt["v0.1"][0], rt["v0.1"][1]);

  // The pooled table, row by row.
  std::ifstream in(runs / "tiny" / "studies_pooled" / "studies.csv");
  ASSERT_TRUE(in) << "no pooled table";
  std::string line;
  std::getline(in, line);
  std::vector<std::string> cols;
  for (std::stringstream ss(line); std::getline(ss, line, ',');) cols.push_back(line);
  auto col = [&](const std::string& n) {
    const auto it = std::find(cols.begin(), cols.end(), n);
    EXPECT_NE(it, cols.end()) << n;
    return static_cast<std::size_t>(it - cols.begin());
  };
  int rows = 0;
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    for (std::stringstream ss(line); std::getline(ss, line, ',');) f.push_back(line);
    ASSERT_EQ(f.size(), cols.size());
    ++rows;
    const std::string v = f[col("variant")];
    ASSERT_EQ(d[v].size(), 2u) << v;
    EXPECT_EQ(f[col("beds")], "2") << v;
    const double mean = 0.5 * (d[v][0] + d[v][1]);
    const double sd = std::fabs(d[v][0] - d[v][1]) / std::sqrt(2.0);
    const double half = 12.706204736174707 * sd / std::sqrt(2.0);
    EXPECT_NEAR(std::stod(f[col("dR_t_mean")]), mean, 1e-12) << v;
    EXPECT_NEAR(std::stod(f[col("dR_t_ci_lo")]), mean - half, 1e-9) << v;
    EXPECT_NEAR(std::stod(f[col("dR_t_ci_hi")]), mean + half, 1e-9) << v;
    EXPECT_NEAR(std::stod(f[col("R_t_mean")]), 0.5 * (rt[v][0] + rt[v][1]), 1e-6 * rt[v][0]) << v;
  }
  EXPECT_EQ(rows, 4);
  std::error_code ec;
  fs::remove_all(runs, ec);
}

// A study branched from a sensitivity variant's cases (--base-variant), as the study scale needs: the
// variant is run by workflows/sensitivity.py on a tiny bed, then the load-rate study branches from its cured
// pile. The variant at the scale's own rate repeats the variant's loading, so its world must have the bits of
// the variant's loaded pile; the studies write to their own copy of the variant's index, which keeps no study rows.
TEST(WorkflowStudies, BranchedFromASensitivityVariantsCases) {
  if (!fs::exists(fs::path(PILEBED_BINARY_DIR) / "pilebed-query") || !fs::exists("/usr/bin/python3"))
    GTEST_SKIP() << "stage binaries or /usr/bin/python3 missing";
  const fs::path runs = fs::temp_directory_path() / ("pilebed-basevariant-" + std::to_string(::getpid()));
  fs::remove_all(runs);
  const std::string common = " --scale tiny --build '" PILEBED_BINARY_DIR "' --runs '" + runs.string() + "'";
  const std::string log = " >> '" + runs.string() + ".log' 2>&1";
  const std::string sens = "cd '" PILEBED_SOURCE_DIR "' && OMP_WAIT_POLICY=passive /usr/bin/python3 workflows/sensitivity.py"
                           " --seeds 1 --variant ct 'pile.wall_model=capsule_tip' --threads 1 --out '" +
                           (runs / "sens").string() + "'" + common + log;
  ASSERT_EQ(std::system(sens.c_str()), 0) << "see " << runs << ".log";
  // The variant's table, one row for its one bed, renamed into place (no part file left beside it).
  {
    std::ifstream csv(runs / "sens" / "sensitivity.csv");
    std::string line;
    int lines = 0;
    while (std::getline(csv, line)) ++lines;
    EXPECT_EQ(lines, 2);
    EXPECT_FALSE(fs::exists(runs / "sens" / "sensitivity.csv.part"));
    EXPECT_FALSE(fs::exists(runs / "sens" / "sensitivity.md.part"));
  }
  // A bed run elsewhere joins the table through its row (--rows-from): a second bed with R_t 3 kN/m above
  // this one's gives the mean and sample spread of the two, R + 1.5 and 3/sqrt(2) = 2.1 kN/m, computed here.
  {
    std::ifstream csv(runs / "sens" / "sensitivity.csv");
    std::string header, row;
    std::getline(csv, header);
    std::getline(csv, row);
    auto split = [](const std::string& line) {
      std::vector<std::string> out;
      std::stringstream ss(line.substr(0, line.find('\r')));  // the csv module ends rows with CR LF
      for (std::string f; std::getline(ss, f, ',');) out.push_back(f);
      return out;
    };
    const std::vector<std::string> names = split(header);
    std::vector<std::string> f = split(row);
    ASSERT_EQ(f.size(), names.size()) << row;
    const auto col = [&](const std::string& n) {
      return static_cast<std::size_t>(std::find(names.begin(), names.end(), n) - names.begin());
    };
    for (const char* n : {"seed", "R_t", "overrides"}) ASSERT_LT(col(n), names.size()) << n << " in " << header;
    const double rt = std::stod(f[col("R_t")]);
    auto line = [&](const std::string& seed, const std::string& overrides) {
      std::vector<std::string> g = f;
      g[col("seed")] = seed;
      g[col("R_t")] = std::to_string(rt + 3000.0);
      g[col("overrides")] = overrides;
      std::string out;
      for (std::size_t i = 0; i < g.size(); ++i) out += (i ? "," : "") + g[i];
      return out;
    };
    std::ofstream(runs / "bed2.csv") << header << "\n" << line("2", f[col("overrides")]) << "\n";
    std::ofstream(runs / "other.csv") << header << "\n" << line("2", "pile.wall_model=capsule") << "\n";
    auto again = [&](const std::string& rows) {
      return "cd '" PILEBED_SOURCE_DIR "' && OMP_WAIT_POLICY=passive /usr/bin/python3 workflows/sensitivity.py"
             " --seeds 1 --variant ct 'pile.wall_model=capsule_tip' --threads 1 --out '" +
             (runs / "merged").string() + "' --rows-from '" + (runs / rows).string() + "'" + common;
    };
    ASSERT_EQ(std::system((again("bed2.csv") + log).c_str()), 0) << "see " << runs << ".log";
    std::ifstream md(runs / "merged" / "sensitivity.md");
    std::string text((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
    char want[64];
    std::snprintf(want, sizeof want, "%.0f ± %.0f |", 1e-3 * rt + 1.5, 3.0 / std::sqrt(2.0));
    EXPECT_NE(text.find("| ct | single_open | 2 |"), std::string::npos) << text;
    EXPECT_NE(text.find(want), std::string::npos) << "expected R_t " << want << " in\n" << text;
    EXPECT_NE(text.find("seeds 1, 2"), std::string::npos) << text;
    // A row of another variant's overrides is refused, naming the file and the field.
    const std::string refused = again("other.csv") + " > '" + runs.string() + ".err' 2>&1";
    EXPECT_NE(std::system(refused.c_str()), 0);
    std::ifstream err(runs.string() + ".err");
    std::string msg((std::istreambuf_iterator<char>(err)), std::istreambuf_iterator<char>());
    EXPECT_NE(msg.find("other.csv: line 2: overrides: expected 'pile.wall_model=capsule_tip'"), std::string::npos) << msg;
    std::error_code ec;
    fs::remove(runs.string() + ".err", ec);
  }
  const std::string st = "cd '" PILEBED_SOURCE_DIR "' && OMP_WAIT_POLICY=passive /usr/bin/python3 workflows/studies.py"
                         " --seed 1 --base-variant ct 'pile.wall_model=capsule_tip' --studies load_rate" + common + log;
  ASSERT_EQ(std::system(st.c_str()), 0) << "see " << runs << ".log";

  const fs::path variant = runs / "tiny" / "seed1" / "sens" / "ct";
  std::ifstream sc(PILEBED_SOURCE_DIR "/workflows/scales/tiny.json");
  const double rate = nlohmann::json::parse(sc)["load"]["rate"].get<double>();
  Index ix((variant / "studies" / "index.sqlite").string(), Index::Mode::read_only);
  const Table t = ix.query("SELECT variant, value, R_t FROM study_variants WHERE study = 'load_rate' ORDER BY value");
  ASSERT_EQ(t.rows.size(), 4u);
  std::string same;
  for (std::size_t i = 0; i < t.rows.size(); ++i)
    if (number(t, i, "value") == rate) same = cell(t, i, "variant");
  ASSERT_FALSE(same.empty()) << "no variant at the scale's rate " << rate;

  // The world of the repeated loading against the variant's own loaded pile, object by object.
  auto world = [](const fs::path& file) {
    std::map<std::string, std::string> out;
    for (const auto& [obj, digest] : pilebed::testing::content_digests(file.string(), "/pilebed"))
      if (obj.rfind("/pilebed/stage", 0) != 0) out[obj] = digest;
    return out;
  };
  const auto base = world(variant / "loaded.h5");
  EXPECT_GT(base.size(), 20u);
  EXPECT_EQ(world(variant / "studies" / "load_rate" / same / "single_open" / "loaded.h5"), base);
  // ... and one at another rate is another state.
  const std::string other = cell(t, 0, "variant") == same ? cell(t, 1, "variant") : cell(t, 0, "variant");
  EXPECT_NE(world(variant / "studies" / "load_rate" / other / "single_open" / "loaded.h5"), base);

  // The variant's own index holds its three runs and none of the studies'.
  Index orig((variant / "index.sqlite").string(), Index::Mode::read_only);
  EXPECT_EQ(cell(orig.query("SELECT count(*) AS n FROM runs"), 0, "n"), "3");
  EXPECT_EQ(cell(orig.query("SELECT count(*) AS n FROM study_runs"), 0, "n"), "0");
  EXPECT_EQ(cell(ix.query("SELECT count(*) AS n FROM study_runs"), 0, "n"), "4");
  std::error_code ec;
  fs::remove_all(runs, ec);
  fs::remove(runs.string() + ".log", ec);
}
