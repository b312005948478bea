// pilebed-deposit: the consolidated two-layer bed (SPEC §1, §3), built by core/model/deposit.hpp.
//
//   pilebed-deposit [--shapes shapes.h5] --scene S --out bed.h5 [--index I] [--threads T] [--seed N] [--resume]
//
// Resume works at lift granularity: after every lift the whole World and the deposition state go to the
// rolling checkpoint <out stem>.partial.h5; --resume continues after the last completed lift and ends in
// the same bed, bit for bit, as an uninterrupted run (the draws are keyed on the particle index, so no
// generator state is needed). --checkpoint-every-s 0 together with --checkpoint-every-steps 0 turns the
// rolling checkpoint off; any other value means "after every lift".
//
// Everything that can be refused as input (scene, shapes, time step) is checked before the run log and
// the index row are opened, so bad input leaves no partial output and an untouched index (SPEC §7).
#include <CLI/CLI.hpp>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <sstream>

#include "core/model/deposit.hpp"
#include "core/io/shapes_io.hpp"
#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/base/progress.hpp"
#include "core/phases/run_loop.hpp"
#include "stages/common/stage_cli.hpp"

using namespace pilebed;

namespace {

// The rolling file must belong to this run: same scene, shapes and seed.
void check_rolling(const std::string& path, const Checkpoint& c, const Provenance& prov) {
  const std::string fix = "; delete it or run without --resume";
  const Provenance& p = c.provenance;
  if (p.scene_digest != prov.scene_digest)
    throw InputError(path, "/@scene_digest", "the scene of this run (" + prov.scene_digest + ")", p.scene_digest + fix);
  if (p.parent_digest != prov.parent_digest)
    throw InputError(path, "/@parent_digest", "the shapes of this run (" + prov.parent_digest + ")", p.parent_digest + fix);
  if (p.seed != prov.seed)
    throw InputError(path, "/@seed", "seed " + std::to_string(prov.seed), std::to_string(p.seed) + fix);
  if (!c.state.meta.is_object() || !c.state.meta.contains("deposit"))
    throw InputError(path, "/pilebed/stage/meta", "the deposition state of a rolling checkpoint", "none" + fix);
}

std::vector<Metric> bed_metrics(const BedReport& r) {
  std::vector<Metric> m;
  for (const LayerReport* L : {&r.bearing, &r.surface}) {
    const std::string p = L->layer + "_";
    m.push_back({p + "particles", static_cast<double>(L->particles), "-"});
    m.push_back({p + "elements", static_cast<double>(L->elements), "-"});
    m.push_back({p + "thickness", L->thickness_m, "m"});
    m.push_back({p + "porosity", L->porosity, "-"});
    if (std::isfinite(L->porosity_interior)) m.push_back({p + "porosity_interior", L->porosity_interior, "-"});
    m.push_back({p + "coordination", L->coordination, "-"});
    m.push_back({p + "coordination_mechanical", L->coordination_mechanical, "-"});
  }
  m.push_back({"particles", static_cast<double>(r.particles), "-"});
  m.push_back({"elements", static_cast<double>(r.elements), "-"});
  m.push_back({"trimmed", static_cast<double>(r.trimmed), "-"});
  m.push_back({"interface_y", r.interface_y_m, "m"});
  m.push_back({"surface_y", r.surface_mean_y_m, "m"});
  m.push_back({"unbalanced_final", r.final_measure.unbalanced, "-"});
  m.push_back({"mean_speed_final", r.final_measure.mean_speed, "m/s"});
  m.push_back({"simulated_time", r.time_s, "s"});
  return m;
}

// With --resume and a rolling checkpoint that belongs to this run: the world and deposition state to
// continue from (true); otherwise false, logged.
bool resume_from_rolling(StageRun& run, const StageOptions& opt, const std::string& rolling, const Provenance& prov,
                         DepositResume& from) {
  if (opt.resume && std::filesystem::exists(rolling)) {
    Checkpoint c = read_checkpoint(rolling, "deposit", /*allow_partial=*/true);
    check_rolling(rolling, c, prov);
    from.world = std::move(c.world);
    from.state = c.state.meta["deposit"];
    run.log("resuming from " + rolling);
    return true;
  }
  if (opt.resume) run.log("--resume: no rolling checkpoint " + rolling + ", starting from the beginning");
  return false;
}

// The run log's lines, and with rolling checkpoints on, one after every lift (its writing time added to
// checkpoint_s).
DepositHooks deposit_hooks(StageRun& run, const Provenance& prov, const std::string& rolling, bool rolling_on,
                           double& checkpoint_s) {
  DepositHooks hooks;
  hooks.log = [&run](const std::string& line) { run.log(line); };
  if (rolling_on) {
    hooks.lift_done = [&run, prov, rolling, &checkpoint_s](const World& w, const nlohmann::json& state) {
      Provenance rp = prov;
      rp.partial = true;
      rp.created.clear();
      StageState st;
      st.meta["deposit"] = state;
      const auto tc = std::chrono::steady_clock::now();
      write_checkpoint(rolling, w, rp, st);
      checkpoint_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - tc).count();
      run.log("rolling checkpoint after lift " + std::to_string(state.value("lifts_done", 0)) + " -> " + rolling);
    };
  }
  return hooks;
}

// Where the time went: the engine's step phases, the rolling checkpoints, the rest (placing grains,
// settling checks) as other.
PhaseTimes deposit_times(const World& w, double checkpoint_s, double total_s) {
  PhaseTimes times;
  engine_times(w.times, StepTimes{}, times);
  times.checkpoint = checkpoint_s;
  times.total = total_s;
  return times;
}

}  // namespace

int main(int argc, char** argv) {
  return run_stage_main("deposit", [&]() -> int {
    CLI::App app{"pilebed-deposit: deposit the consolidated two-layer bed (random dropping in lifts, settled)"};
    StageOptions opt;
    std::string shapes;
    add_stage_options(app, opt, /*needs_input=*/false);
    app.add_option("--shapes", shapes,
                   "two-disc templates (shapes.h5 from pilebed-fit); default: the built-in outline generator, 50 "
                   "grains fitted here");
    if (const int rc = parse_stage_cli(app, argc, argv); rc >= 0) return rc;

    // Input first, before any output exists.
    const Scene scene = opt.scene_path.empty() ? default_scene(opt.overrides) : load_scene(opt.scene_path, opt.overrides);
    if (!shapes.empty() && !std::filesystem::is_regular_file(shapes))
      throw InputError(shapes, "--shapes", "an existing shapes file (the output of pilebed-fit)");
    const std::vector<TwoDiscTemplate> templates = deposit_templates(shapes);
    validate_deposit(scene, templates);

    // The bed's parent, for the lineage and the index, is the shapes file.
    opt.in = shapes;
    StageRun run("deposit", opt);
    run.log("templates: " + std::to_string(templates.size()) + " from " +
            (shapes.empty() ? std::string("the built-in outline generator") : shapes));
    const Provenance prov = run.provenance();
    const std::string rolling = rolling_path_for(opt.out);
    const bool rolling_on = opt.checkpoint_seconds > 0 || opt.checkpoint_steps > 0;

    DepositResume from;
    const bool resumed = resume_from_rolling(run, opt, rolling, prov, from);
    double checkpoint_s = 0;
    const DepositHooks hooks = deposit_hooks(run, prov, rolling, rolling_on, checkpoint_s);

    BedReport report;
    const auto t0 = std::chrono::steady_clock::now();
    World w = deposit_bed(run.scene(), templates, run.seed(), &report, hooks, resumed ? &from : nullptr);
    const PhaseTimes times =
        deposit_times(w, checkpoint_s, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    run.log("where the time went: " + describe(times) + "; peak resident memory " + fmt("%.0f", peak_resident_mib()) +
            " MiB");

    std::istringstream lines(format_bed_report(report));
    for (std::string line; std::getline(lines, line);) run.log(line);

    StageState st;
    st.meta["bed"] = to_json(report);
    st.meta["shapes"] = {{"path", shapes}, {"source", shapes.empty() ? "generator" : "file"},
                         {"templates", templates.size()}};
    std::vector<Metric> metrics = bed_metrics(report);
    for (Metric& m : phase_metrics(times)) metrics.push_back(std::move(m));
    run.finish(w, st, w.step, metrics, {}, {rolling});
    return kExitOk;
  });
}
