// The records' verdicts and the numbers the READMEs quote from them: the rule of workflows/verdict.py
// against hand-computed intervals, and workflows/tools/record_numbers.py against the record's CSV files,
// on the real READMEs and on copies with one number or one verdict changed.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <sys/wait.h>
#include <unistd.h>

namespace fs = std::filesystem;

namespace {

bool have_python() { return fs::exists("/usr/bin/python3"); }

int run(const std::string& cmd) {
  const int st = std::system(cmd.c_str());
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

std::string slurp(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

// A copy of a README with the first occurrence of `from` replaced by `to`.
fs::path edited(const fs::path& src, const std::string& from, const std::string& to, const std::string& name) {
  std::string s = slurp(src);
  const auto at = s.find(from);
  EXPECT_NE(at, std::string::npos) << from << " not in " << src;
  if (at != std::string::npos) s.replace(at, from.size(), to);
  const fs::path out = fs::temp_directory_path() / ("pilebed_records_" + std::to_string(::getpid()) + "_" + name);
  std::ofstream(out) << s;
  return out;
}

// A Python snippet written to a temporary file and run by /usr/bin/python3: its exit status.
int run_python(const std::string& py, const std::string& name) {
  const fs::path script = fs::temp_directory_path() / ("pilebed_" + name + "_" + std::to_string(::getpid()) + ".py");
  std::ofstream(script) << py;
  const int rc = run("/usr/bin/python3 '" + script.string() + "'");
  fs::remove(script);
  return rc;
}

const std::string kCheck = "/usr/bin/python3 '" PILEBED_SOURCE_DIR "/workflows/tools/record_numbers.py' ";

}  // namespace

// Over {1, 2, 3}: mean 2, s = 1, t(0.975, 2) = 4.302652729911275, half-width 4.3027 / √3 = 2.4841.
TEST(Verdict, TheRuleOnHandComputedIntervals) {
  if (!have_python()) GTEST_SKIP() << "no /usr/bin/python3";
  const std::string py = R"(
import math, sys
sys.path.insert(0, ')" PILEBED_SOURCE_DIR R"(/workflows')
import verdict as v
iv, w = v.value([1, 2, 3], 4.4)
assert abs(iv.half - 4.302652729911275 / math.sqrt(3)) < 1e-12, iv
assert w == 'consistent', w
assert v.value([1, 2, 3], 4.5)[1] == 'contradicted'
assert v.value([1, 2, 3], (4.45, 9.0))[1] == 'consistent'     # a range meeting the interval
assert v.value([1, 2, 3], (4.49, 9.0))[1] == 'contradicted'   # disjoint from it
assert v.difference([1, 2, 3], +1)[1] == 'undecided'          # [-0.484, 4.484]
assert v.difference([2, 3, 4], +1)[1] == 'reproduced'         # [0.516, 5.484]
assert v.difference([2, 3, 4], -1)[1] == 'contradicted'
assert v.difference([-2, -3, -4], -1)[1] == 'reproduced'
assert v.value([0.81], 0.81)[1] == 'undecided'                # one bed: no interval
assert v.beds_to_decide([1, 2, 3]) == 4     # n = 3: 4.303 / sqrt(3) = 2.48 > 2; n = 4: 3.182 / 2 = 1.59 < 2
assert v.beds_to_decide([1, 1, 1]) == 2 and v.beds_to_decide([1, -1]) is None
beds = [{'single_open': {'R_p': 9, 'R_s': 1, 'ratio': 1}, 'three_open': {'R_p': 7, 'R_s': 1, 'ratio': r},
         'three_closed': {'R_p': 5, 'R_s': 2, 'ratio': r - 0.2}} for r in (0.78, 0.80, 0.82)]
t = {x['key']: x for x in v.trends(beds)}
assert t['tip_share']['verdict'] == 'consistent', t['tip_share']       # 0.9 on every bed meets 0.85-0.90
assert t['open_ratio']['verdict'] == 'consistent', t['open_ratio']     # [0.750, 0.850] holds 0.81
assert t['closed_ratio']['verdict'] == 'contradicted', t['closed_ratio']  # [0.550, 0.650] misses 0.68
assert t['closed_below_open']['verdict'] == 'reproduced'               # +0.2 on every bed
assert t['closed_shaft_above']['verdict'] == 'reproduced'              # R_s 2 against 1 on every bed
print('ok')
)";
  EXPECT_EQ(run_python(py, "verdict"), 0);
}

TEST(Records, TheReadmesQuoteTheirRecords) {
  if (!have_python()) GTEST_SKIP() << "no /usr/bin/python3";
  EXPECT_EQ(run(kCheck), 0);
}

TEST(Records, ANumberOrAVerdictThatDiffersIsFound) {
  if (!have_python()) GTEST_SKIP() << "no /usr/bin/python3";
  const fs::path readme = fs::path(PILEBED_SOURCE_DIR) / "README.md";
  const fs::path n = edited(readme, "| 0.46 ± 0.11 |", "| 0.47 ± 0.11 |", "number.md");
  EXPECT_EQ(run(kCheck + "'" + n.string() + "' 2>/dev/null"), 1);
  const fs::path v = edited(readme, "| 0.81 | 0.46 [0.17, 0.74] | contradicted |", "| 0.81 | 0.46 [0.17, 0.74] | consistent |",
                            "verdict.md");
  EXPECT_EQ(run(kCheck + "'" + v.string() + "' 2>/dev/null"), 1);
  const fs::path s = edited(readme, "| R_p + R_s, study | 28,412 |", "| R_p + R_s, study | 28,421 |", "study.md");
  EXPECT_EQ(run(kCheck + "'" + s.string() + "' 2>/dev/null"), 1);
  for (const fs::path& p : {n, v, s}) fs::remove(p);
}

// workflows/bearing.py against the tabulated factors (Vesić 1973, Table 4: N_q and N_γ at 30° and 40°) and
// Brinch Hansen's depth factor at φ = 30°, D_f/B = 7 worked by hand: 1 + 2 · 0.57735 · 0.25 · arctan 7 = 1.41249.
TEST(Bearing, TheStripFactorsAgainstTheirTables) {
  if (!have_python()) GTEST_SKIP() << "no /usr/bin/python3";
  const std::string py = R"(
import sys
sys.path.insert(0, ')" PILEBED_SOURCE_DIR R"(/workflows')
import bearing as b
for phi, nq, ng in ((30, 18.40, 22.40), (40, 64.20, 109.41), (20, 6.40, 5.39)):
    assert abs(b.n_q(phi) - nq) < 0.01, (phi, b.n_q(phi))
    assert abs(b.n_gamma(phi) - ng) < 0.01, (phi, b.n_gamma(phi))
assert abs(b.d_q(30, 7.0, 1.0) - 1.41249) < 1e-5, b.d_q(30, 7.0, 1.0)
assert abs(b.d_q(30, 0.5, 1.0) - (1 + 2 * 0.5773503 * 0.25 * 0.5)) < 1e-6   # k = D_f/B below 1
c = b.strip_capacity(30, 375e3, 19e3, 1.0, 7.0)
assert abs(c['Q'] - (375e3 * 18.4011 * 1.41249 + 0.5 * 19e3 * 22.4025)) < 0.002 * c['Q'], c
assert abs(b.phi_for(c['Q'], 375e3, 19e3, 1.0, 7.0) - 30) < 1e-6
print('ok')
)";
  EXPECT_EQ(run_python(py, "bearing"), 0);
}
