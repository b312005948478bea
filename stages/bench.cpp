// pilebed-bench: element-steps per second on the shared benchmark bed, beside
// the LAMMPS baseline run in the same command (machines are shared and noisy:
// only the ratio means something, and only between runs seconds apart: the
// runs are interleaved, each ratio taken within a repeat, their median printed).
#include <omp.h>

#include <CLI/CLI.hpp>

#include "stages/common/stage_cli.hpp"
#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <numeric>
#include <regex>

#include "core/engine/bench_bed.hpp"
#include "core/engine/engine.hpp"
#include "core/engine/pair_forces.hpp"
#include "core/base/error.hpp"
#include "pilebed/version.hpp"

using namespace pilebed;

namespace {

struct Run {
  double seconds = 0;
  long rebuilds = 0;
  std::size_t elements = 0, bodies = 0, contacts = 0;
  StepTimes times;     // where the wall time went, by phase
  std::string state;   // digest of the final state: the same bits on every thread count, run after run
};

Run run_once(const std::string& bed, const BenchBedOptions& opt, long steps, int threads) {
  omp_set_num_threads(threads);
  World w = load_bench_bed(bed, opt);
  prepare(w);
  w.times = StepTimes{};
  const auto t0 = std::chrono::steady_clock::now();
  advance(w, steps);
  Run r;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.rebuilds = static_cast<long>(w.n_rebuilds);
  r.elements = w.n_elements();
  r.bodies = w.n_bodies();
  r.contacts = w.contacts.size();
  r.times = w.times;
  r.state = bench_state_digest(w);
  return r;
}

double run_lammps(const std::string& script, long steps, int ranks) {
  const std::string cmd = "bash '" + script + "' " + std::to_string(steps) + " " + std::to_string(ranks) + " 2>&1";
  std::unique_ptr<FILE, int (*)(FILE*)> p(popen(cmd.c_str(), "r"), pclose);
  if (!p) return -1;
  std::string out;
  std::array<char, 512> buf{};
  while (fgets(buf.data(), buf.size(), p.get())) out += buf.data();
  std::smatch m;
  static const std::regex re("element_steps_per_s=([0-9.eE+-]+)");
  if (std::regex_search(out, m, re)) return std::stod(m[1]);
  std::cerr << "pilebed-bench: the LAMMPS baseline printed no rate:\n" << out;
  return -1;
}

// What is timed: the bed, its options, the steps and the repeats per thread count.
struct Setting {
  std::string bed;
  BenchBedOptions opt;
  long steps = 0;
  int repeats = 1;
};

// The median of xs and where it sits: (median, min, max).
std::array<double, 3> spread(std::vector<double> xs) {
  std::sort(xs.begin(), xs.end());
  return {xs[xs.size() / 2], xs.front(), xs.back()};
}

// Element-steps per second of each run.
std::vector<double> rates_of(const Setting& s, const std::vector<Run>& runs) {
  std::vector<double> r;
  for (const Run& x : runs) r.push_back(static_cast<double>(x.elements) * s.steps / x.seconds);
  return r;
}

// One thread count's runs: prints its line (median, min, max, final state) and the phase split of the median
// run; returns the final state (throws when a repeat ends in another state).
std::string report_threads(const Setting& s, int t, const std::vector<Run>& runs) {
  const std::vector<double> r = rates_of(s, runs);
  for (const Run& x : runs) {
    if (x.state != runs.front().state)
      throw Error("repeat " + std::to_string(&x - runs.data()) + " on " + std::to_string(t) +
                  " thread(s) ended in another state (" + x.state + ", the first " + runs.front().state +
                  "): the engine is not deterministic");
  }
  std::vector<std::size_t> order(r.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t i, std::size_t j) { return r[i] < r[j]; });
  const std::size_t mid = order[order.size() / 2];
  const Run& m = runs[mid];
  std::printf("pilebed %s threads=%d kernel=%s steps=%ld elements=%zu bodies=%zu contacts=%zu rebuilds=%ld "
              "element_steps_per_s=%.4g (min %.4g, max %.4g over %zu) state=%s\n",
              s.opt.clumps ? "clumps" : "discs", t, vector_kernel_enabled() ? "avx2" : "scalar", s.steps, m.elements,
              m.bodies, m.contacts, m.rebuilds, r[mid], r[order.front()], r[order.back()], runs.size(), m.state.c_str());
  const StepTimes& T = m.times;
  const double tot = T.neighbour + T.forces + T.integrate + T.guards;
  if (tot > 0)
    std::printf("  phases (median run): forces %.0f%%, gather + kick + drift %.0f%%, neighbour list %.0f%%, guards %.0f%%\n",
                100 * T.forces / tot, 100 * T.integrate / tot, 100 * T.neighbour / tot, 100 * T.guards / tot);
  std::fflush(stdout);
  return m.state;
}

// Where the LAMMPS baseline can run: its script, or empty (with the reason printed).
std::string lammps_script_or_none(const Setting& s, std::string script) {
  if (std::system("command -v lmp >/dev/null 2>&1") != 0) {
    std::printf("lammps: not installed (apt-get install -y lammps); no ratio\n");
    return "";
  }
  if (script.empty()) script = (std::filesystem::path(s.bed).parent_path() / "lammps_baseline.sh").string();
  if (!std::filesystem::exists(script)) {
    std::printf("lammps: baseline script %s not found; no ratio\n", script.c_str());
    return "";
  }
  return script;
}

// The runs of one command, interleaved: repeat by repeat, each thread count, each followed by LAMMPS on as
// many processes. The machine's speed drifts by tens of percent over minutes; a ratio of two runs seconds
// apart shares most of that drift, where one of medians taken minutes apart does not. So the ratios printed
// are the medians of the ratios of the runs paired within a repeat (their min and max beside them).
struct Series {
  std::vector<std::vector<Run>> runs;         // [thread count][repeat]
  std::vector<std::vector<double>> lammps;    // [thread count][repeat], empty without the baseline
};
Series run_interleaved(const Setting& s, const std::vector<int>& threads, const std::string& script) {
  Series out;
  out.runs.resize(threads.size());
  out.lammps.resize(threads.size());
  for (int k = 0; k < s.repeats; ++k)
    for (std::size_t i = 0; i < threads.size(); ++i) {
      out.runs[i].push_back(run_once(s.bed, s.opt, s.steps, threads[i]));
      if (!script.empty()) {
        const double x = run_lammps(script, s.steps, threads[i]);
        if (x <= 0) throw Error("the LAMMPS baseline (" + script + ") printed no rate");
        out.lammps[i].push_back(x);
      }
    }
  return out;
}

void print_lammps(const Setting& s, const std::vector<int>& threads, const Series& S) {
  for (std::size_t i = 0; i < threads.size(); ++i) {
    const int t = threads[i];
    const auto l = spread(S.lammps[i]);
    std::printf("lammps discs ranks=%d steps=%ld element_steps_per_s=%.4g (min %.4g, max %.4g over %zu)\n", t, s.steps,
                l[0], l[1], l[2], S.lammps[i].size());
    const std::vector<double> mine = rates_of(s, S.runs[i]);
    std::vector<double> paired;
    for (std::size_t k = 0; k < S.lammps[i].size(); ++k) paired.push_back(mine[k] / S.lammps[i][k]);
    const auto q = spread(paired);
    std::printf("ratio pilebed/lammps at %d %s: %.3f (min %.3f, max %.3f: each run over the LAMMPS run right after it, "
                "over %zu; medians pilebed %s %.4g, lammps discs %.4g element_steps_per_s%s)\n",
                t, t == 1 ? "process" : "processes", q[0], q[1], q[2], paired.size(), s.opt.clumps ? "clumps" : "discs",
                spread(mine)[0], l[0], s.opt.clumps ? "; per element, against LAMMPS's disc bed" : "");
  }
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"pilebed-bench: time the engine on the shared benchmark bed"};
  Setting s;
  s.bed = "../shared/bench/bed47k.csv";
  s.steps = 2000;
  std::vector<int> threads{1};
  bool compare = false, scalar_too = false;
  std::string lammps_script;
  app.add_option("--bed", s.bed, "bed CSV (x,y,r,vx,vy,omega)")->capture_default_str();
  app.add_option("--steps", s.steps, "steps to time")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_option("--threads", threads, "thread counts to time (e.g. 1 2)")->capture_default_str();
  app.add_option("--repeats", s.repeats, "runs per setting, repeat by repeat across the thread counts (and LAMMPS); medians printed")->capture_default_str()->check(CLI::PositiveNumber);
  app.add_flag("--clumps", s.opt.clumps, "pair touching discs into ≈23,500 two-disc clumps");
  app.add_flag("--compare-lammps", compare, "also run the LAMMPS baseline (if lmp is installed) right after each run, and print the median of the paired ratios");
  app.add_flag("--scalar-too", scalar_too,
               "also time the first thread count with the scalar kernels (forces and body pass), check the same bits and print the ratio");
  app.add_option("--lammps-script", lammps_script, "baseline script (default: lammps_baseline.sh beside the bed)");
  app.set_version_flag("--version", std::string(kProgramVersion) + " (" + kGitRevision + ")");
  if (const int rc = pilebed::parse_stage_cli(app, argc, argv); rc >= 0) return rc;
  try {
    const std::string script = compare ? lammps_script_or_none(s, lammps_script) : "";
    const Series S = run_interleaved(s, threads, script);
    std::string state0;
    for (std::size_t i = 0; i < threads.size(); ++i) {
      const std::string state = report_threads(s, threads[i], S.runs[i]);
      if (state0.empty()) state0 = state;
      if (state != state0)
        throw Error(std::to_string(threads[i]) + " thread(s) ended in another state (" + state + ") than " +
                    std::to_string(threads.front()) + " (" + state0 + "): the bits depend on the thread count");
    }
    if (threads.size() > 1) {
      std::printf("bits: the same final state on every thread count (%s)\n", state0.c_str());
      const std::vector<double> one = rates_of(s, S.runs.front()), last = rates_of(s, S.runs.back());
      std::vector<double> sp;
      for (int k = 0; k < s.repeats; ++k) sp.push_back(last[k] / one[k]);
      const auto q = spread(sp);
      std::printf("speedup %d->%d threads: %.3f (min %.3f, max %.3f: the runs of one repeat paired, over %d)\n",
                  threads.front(), threads.back(), q[0], q[1], q[2], s.repeats);
    }
    if (scalar_too && vector_kernel_enabled()) {
      set_vector_kernel(false);
      std::vector<Run> sr;
      for (int k = 0; k < s.repeats; ++k) sr.push_back(run_once(s.bed, s.opt, s.steps, threads.front()));
      const std::string state = report_threads(s, threads.front(), sr);
      set_vector_kernel(true);
      if (state != state0)
        throw Error("the scalar kernel ended in another state (" + state + ") than the vector kernel (" + state0 +
                    "): the kernels differ in their bits");
      std::printf("kernel avx2/scalar at %d thread(s): %.3f (the same final state, %s)\n", threads.front(),
                  spread(rates_of(s, S.runs.front()))[0] / spread(rates_of(s, sr))[0], state.c_str());
    } else if (scalar_too) {
      std::printf("kernel: this CPU has no AVX2, only the scalar kernel runs\n");
    }
    if (!script.empty()) print_lammps(s, threads, S);
  } catch (const Error& e) {
    std::cerr << "pilebed-bench: " << e.what() << "\n";
    return kExitInput;
  }
  return kExitOk;
}
