// pilebed-fit: grain outlines -> two-disc templates + fit quality (shapes.h5), the first stage of
// the pipeline (SPEC §1). Thin main (STYLE.md #10): options -> outlines -> fit -> table + file.
//
// This stage has no World and no scene, so it takes from stages/common only what applies: the error
// policy (run_stage_main) and the run log (RunLog, the one StageRun writes). StageRun is not used: its constructor loads a scene
// (whose parameters would land in the index as if they had shaped the fit) and its finish() writes a
// World checkpoint. The index row is written here through core/io/index.hpp instead.
#include <omp.h>

#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "core/io/checkpoint.hpp"
#include "core/base/core_share.hpp"
#include "core/base/error.hpp"
#include "core/io/h5.hpp"
#include "core/io/index.hpp"
#include "core/model/outline.hpp"
#include "core/model/shape_fit.hpp"
#include "core/io/shapes_io.hpp"
#include "pilebed/version.hpp"
#include "stages/common/stage_cli.hpp"

namespace pilebed {
namespace {

struct Options {
  std::string outlines;            // --outlines
  std::optional<int> generate;     // --generate N
  std::string out;                 // --out
  std::string index;               // --index
  std::string record;              // --record (a per-job record for pilebed-merge)
  std::string log;                 // --log
  std::uint64_t seed = FitOptions{}.seed;
  std::uint64_t generator_seed = OutlineGenSpec{}.seed;
  int restarts = FitOptions{}.restarts;
  int threads = 0;
  std::string share_cores;         // --share-cores
  bool wait = false;               // --wait for another run of the same --out
};

constexpr int kDefaultGrains = 50;

// Grain k is fitted with seed mix_seed(seed, k), the keying of fit_shapes: the fit of a grain does not
// depend on the thread that runs it, on the order grains finish, or on which other grains are in
// the file, so the output is the same bits for any thread count (and equal to fit_shapes').
// fit_shapes itself is serial; grains are independent and cost 10-100 ms each, so one grain per task
// with dynamic scheduling balances well.
std::vector<ShapeFit> fit_parallel(const std::vector<Outline>& outlines, const FitOptions& opt) {
  const long n = static_cast<long>(outlines.size());
  std::vector<ShapeFit> fits(outlines.size());
  // An exception may not leave an OpenMP region; keep each grain's and rethrow the first in grain
  // order, so the message does not depend on scheduling either.
  std::vector<std::exception_ptr> err(outlines.size());
#pragma omp parallel for schedule(dynamic, 1)
  for (long k = 0; k < n; ++k) {
    try {
      FitOptions o = opt;
      o.seed = mix_seed(opt.seed, static_cast<std::uint64_t>(k));
      fits[k] = fit_shape(outlines[k], o);
    } catch (...) {
      err[k] = std::current_exception();
    }
  }
  for (const std::exception_ptr& e : err)
    if (e) std::rethrow_exception(e);
  return fits;
}

struct Means {
  FitQuality q;
  double evaluations = 0;
  double iou_min = 1;
  std::size_t worst = 0;
};

Means means(const std::vector<ShapeFit>& fits) {
  Means m;
  const double n = static_cast<double>(fits.size());
  for (std::size_t k = 0; k < fits.size(); ++k) {
    const FitQuality& q = fits[k].quality;
    m.q.iou += q.iou / n;
    m.q.iou_one_disc += q.iou_one_disc / n;
    m.q.area_error += q.area_error / n;
    m.q.centroid_offset += q.centroid_offset / n;
    m.q.polar_moment_error += q.polar_moment_error / n;
    m.q.radius_ratio += q.radius_ratio / n;
    m.q.spacing_ratio += q.spacing_ratio / n;
    m.q.element_sum_excess += q.element_sum_excess / n;
    m.evaluations += static_cast<double>(fits[k].evaluations) / n;
    if (q.iou < m.iou_min) m.iou_min = q.iou, m.worst = k;
  }
  return m;
}

void print_table(const std::vector<Outline>& outlines, const std::vector<ShapeFit>& fits, const Means& m) {
  std::printf("%4s  %-16s %5s  %7s %7s  %8s %8s %8s  %6s %6s  %7s %7s\n", "k", "grain", "verts", "iou2", "iou1",
              "dA/A", "|dg|/R", "dJ/J", "r2/r1", "d/rsum", "sum_exc", "evals");
  auto row = [](const FitQuality& q) {
    std::printf("%7.4f %7.4f  %+8.4f %8.4f %+8.4f  %6.3f %6.3f  %7.4f", q.iou, q.iou_one_disc, q.area_error,
                q.centroid_offset, q.polar_moment_error, q.radius_ratio, q.spacing_ratio, q.element_sum_excess);
  };
  for (std::size_t k = 0; k < fits.size(); ++k) {
    std::printf("%4zu  %-16s %5zu  ", k, fits[k].id.c_str(), outlines[k].pts.size());
    row(fits[k].quality);
    std::printf(" %7ld\n", fits[k].evaluations);
  }
  std::printf("%4s  %-16s %5s  ", "", "mean", "");
  row(m.q);
  std::printf(" %7.0f\n", m.evaluations);
  std::printf("mean two-disc IoU %.4f (min %.4f, grain %s), one-disc IoU %.4f, element-sum area excess %.3f\n",
              m.q.iou, m.iou_min, fits[m.worst].id.c_str(), m.q.iou_one_disc, m.q.element_sum_excess);
  std::fflush(stdout);
}

// The outlines to fit, read (and their digest taken) or generated, before anything else is opened.
ShapeSet read_inputs(const Options& cli, const FitOptions& fopt, const OutlineGenSpec& gen, const std::string& source) {
  const bool generated = cli.outlines.empty();
  ShapeSet set;
  set.source = source;
  set.options = fopt;
  if (generated) {
    set.generator = gen;
    set.outlines = generate_outlines(gen);
  } else {
    set.outlines = read_outlines(cli.outlines);
    // The digest names the bytes just read; the file is not expected to change under a running stage.
    set.source_digest = digest_file(cli.outlines);
  }
  if (set.outlines.empty()) throw InputError(source, "grains", "at least one grain outline", "none");
  return set;
}

// The index row of the run (parameters of the fitter, and of the generator for generated outlines);
// returns its run id.
std::int64_t begin_index_row(Index& index, const Options& cli, const ShapeSet& set, const FitOptions& fopt,
                             const OutlineGenSpec& gen, int threads) {
  const bool generated = cli.outlines.empty();
  const std::string& source = set.source;
  RunRecord r;
  r.stage = to_string(Stage::fit);
  r.input_digest = set.source_digest;
  r.output_path = cli.out;
  r.output_file = output_file_of(cli.out);
  r.threads = threads;
  r.program_version = kProgramVersion;
  r.git_revision = kGitRevision;
  r.seed = static_cast<std::int64_t>(cli.seed);
  Index::Transaction tx(index);
  const std::int64_t run_id = index.begin_run(r);
  std::vector<Parameter> params{
      {"fit.source", source, ""},
      {"fit.restarts", std::to_string(fopt.restarts), ""},
      {"fit.population", std::to_string(fopt.population), ""},
      {"fit.max_generations", std::to_string(fopt.max_generations), ""},
      {"fit.polish_rounds", std::to_string(fopt.polish_rounds), ""},
      {"fit.polish_iterations", std::to_string(fopt.polish_iterations), ""},
  };
  if (generated) {
    params.push_back({"generator.count", std::to_string(gen.count), ""});
    params.push_back({"generator.seed", std::to_string(gen.seed), ""});
  }
  index.add_parameters(run_id, params);
  tx.commit();
  return run_id;
}

// The run recorded as ok with its metrics, then the staged file renamed into place.
void finish_index_row(Index& index, std::int64_t run_id, const Options& cli, const ShapeSet& set, const Means& m,
                      double fit_s, double wall, const std::string& staged) {
  Index::Transaction tx(index);
  const FitQuality& q = m.q;
  index.add_metrics(run_id, {{"grains", static_cast<double>(set.fits.size()), "-"},
                             {"mean_iou", q.iou, "-"},
                             {"min_iou", m.iou_min, "-"},
                             {"mean_iou_one_disc", q.iou_one_disc, "-"},
                             {"mean_area_error", q.area_error, "-"},
                             {"mean_centroid_offset", q.centroid_offset, "-"},
                             {"mean_polar_moment_error", q.polar_moment_error, "-"},
                             {"mean_radius_ratio", q.radius_ratio, "-"},
                             {"mean_spacing_ratio", q.spacing_ratio, "-"},
                             {"mean_element_sum_excess", q.element_sum_excess, "-"},
                             {"mean_evaluations", m.evaluations, "-"},
                             {"fit_time", fit_s, "s"},
                             {"wall_time", wall, "s"}});
  RunFinish fin;
  fin.output_digest = digest_file(staged);
  fin.output_path = cli.out;
  fin.wall_time_s = wall;
  index.finish_run(run_id, RunStatus::ok, fin);
  tx.commit();
  if (std::rename(staged.c_str(), cli.out.c_str()) != 0)
    throw Error(cli.out + ": cannot rename the finished file into place: " + std::strerror(errno));
}

int run(const Options& cli) {
  const double t0 = now_seconds();
  if (cli.threads > 0) omp_set_num_threads(cli.threads);
  // A fit takes its share once, at its start: it lasts seconds, so it never waits for a recount.
  if (!cli.share_cores.empty()) core_share::join(cli.share_cores, cli.threads);
  struct LeaveAtEnd {
    ~LeaveAtEnd() { core_share::leave(); }
  } leave_at_end;
  // Refuse an unwritable output before any work: no wasted fits, no partial files.
  h5::check_output_path(cli.out);
  // One writer per output (the lock is let go when run() returns, after the rename).
  bool removed_finishing = false;
  const std::unique_ptr<OutputLock> lock = lock_output("fit", cli.out, cli.wait, &removed_finishing);
  std::string logpath = cli.log;
  if (logpath.empty()) logpath = std::filesystem::path(cli.out).replace_extension(".log").string();
  RunLog log(logpath, "fit", t0, /*append=*/false);
  if (removed_finishing) log("removed ." + std::filesystem::path(cli.out).filename().string() +
                             ".finishing, left by an interrupted run");

  FitOptions fopt;
  fopt.seed = cli.seed;
  fopt.restarts = cli.restarts;
  OutlineGenSpec gen;
  gen.seed = cli.generator_seed;
  gen.count = cli.generate.value_or(kDefaultGrains);
  const bool generated = cli.outlines.empty();
  const std::string source = generated ? std::string("generator") : cli.outlines;
  const int threads = omp_get_max_threads();

  // Inputs are read and checked before the index is opened: bad input leaves the index untouched
  // (SPEC §7). A run that fails after that is recorded as failed.
  ShapeSet set = read_inputs(cli, fopt, gen, source);
  std::unique_ptr<Index> index;
  std::int64_t run_id = 0;
  if (!cli.index.empty() || !cli.record.empty()) {
    index = cli.record.empty() ? std::make_unique<Index>(cli.index, Index::Mode::read_write)
                               : std::make_unique<Index>(cli.record, Index::Mode::record);
    run_id = begin_index_row(*index, cli, set, fopt, gen, threads);
  }

  try {
    log("start: source " + source +
        (generated ? " (generator seed " + std::to_string(gen.seed) + ")" : " (" + set.source_digest + ")") + ", " +
        std::to_string(set.outlines.size()) + " grains, fit seed " + std::to_string(fopt.seed) + ", restarts " +
        std::to_string(fopt.restarts) + ", " + core_share::describe());
    const double t_fit = now_seconds();
    set.fits = fit_parallel(set.outlines, fopt);
    const double fit_s = now_seconds() - t_fit;
    const Means m = means(set.fits);
    print_table(set.outlines, set.fits, m);
    char buf[256];
    std::snprintf(buf, sizeof buf, "fitted %zu grains in %.2f s on %d thread%s (%.0f objective evaluations per grain)",
                  set.fits.size(), fit_s, threads, threads == 1 ? "" : "s", m.evaluations);
    log(buf);

    set.provenance = make_provenance("fit", "", "", fopt.seed);
    // With an index, the file appears under its name only once the run is ok there (as a simulation
    // stage's output does): a fit killed in between leaves no shapes file that make would not redo.
    const std::filesystem::path out_path(cli.out);
    const std::string staged =
        index ? (out_path.parent_path() / ("." + out_path.filename().string() + ".finishing")).string() : cli.out;
    write_shapes(staged, set);
    const double wall = now_seconds() - t0;

    if (index) finish_index_row(*index, run_id, cli, set, m, fit_s, wall, staged);
    std::snprintf(buf, sizeof buf, "done: %zu grains in %.1f s -> %s", set.fits.size(), wall, cli.out.c_str());
    log(buf);
    return kExitOk;
  } catch (const std::exception& e) {
    log(std::string("failed: ") + e.what());
    if (index) {
      try {
        RunFinish fin;
        fin.message = e.what();
        fin.wall_time_s = now_seconds() - t0;
        index->finish_run(run_id, RunStatus::failed, fin);
      } catch (...) {
        // The original error is the one to report; a failure to record it must not replace it.
      }
    }
    throw;
  }
}

}  // namespace
}  // namespace pilebed

int main(int argc, char** argv) {
  using namespace pilebed;
  Options cli;
  CLI::App app{"Fit two-disc templates to grain outlines (SPEC §1): read outlines (CSV grain,x,y or JSON) or draw "
               "them from the built-in generator, fit each grain by maximising the IoU of two discs with the "
               "outline, print the fit quality, and write shapes.h5 (results_schema/shapes.md).",
               "pilebed-fit"};
  auto* o_outlines = app.add_option("--outlines", cli.outlines, "grain outlines, FILE.csv or FILE.json")
;
  auto* o_generate =
      app.add_option("--generate", cli.generate,
                     "fit N outlines from the built-in generator (the default, with " + std::to_string(kDefaultGrains) +
                         " grains)")
          ->check(CLI::PositiveNumber);
  o_outlines->excludes(o_generate);
  app.add_option("--out", cli.out, "output shapes file (.h5), written atomically")->required();
  app.add_option("--seed", cli.seed, "fit seed; grain k uses mix_seed(seed, k)")->capture_default_str();
  auto* o_gseed = app.add_option("--generator-seed", cli.generator_seed, "seed of the outline generator")
                      ->capture_default_str();
  o_outlines->excludes(o_gseed);
  app.add_option("--restarts", cli.restarts, "independent differential-evolution populations per grain")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  auto* o_index = app.add_option("--index", cli.index, "SQLite index to record this run in");
  app.add_option("--record", cli.record, "record this run in a file of its own instead, for pilebed-merge")
      ->excludes(o_index);
  app.add_option("--log", cli.log, "run log (default: <out without .h5>.log)");
  app.add_option("--threads", cli.threads, "OpenMP threads (results do not depend on it; 0: OpenMP's default); with --share-cores, the most this fit takes")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--share-cores", cli.share_cores,
                 "share the machine's cores with the other stages that name this folder (results do not depend on it)");
  app.add_flag("--wait", cli.wait,
               "another run writing the same --out: wait for it to end, then run (without: refused at once, exit 2, "
               "naming it)");
  app.set_version_flag("--version", std::string(kProgramVersion) + " (" + kGitRevision + ")");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version arrive here too, with exit code 0.
    return app.exit(e) == 0 ? kExitOk : kExitInput;
  }
  return run_stage_main("fit", [&] { return run(cli); });
}
