// pilebed-cure: holds the installed piles at rest for cure.time (the study's "stabilization period"),
// recording the vertical force on the tip elements per pile (study Fig. 5), optionally after freezing
// the soil plug into the pipes (closed end, cure.plug = frozen). Reads stage "install", writes "cure".
//
//   pilebed-cure --in installed.h5 --out cured.h5 [--set cure.plug=frozen] [--resume]
#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "core/io/checkpoint.hpp"
#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/base/progress.hpp"
#include "core/phases/piles.hpp"
#include "stages/common/stage_cli.hpp"

namespace {
}  // namespace

int main(int argc, char** argv) {
  using namespace pilebed;
  return run_stage_main("cure", [&]() -> int {
    CLI::App app{"Cure the installed piles: optionally freeze the soil plug into the pipes (cure.plug=frozen), then "
                 "hold the piles at rest for cure.time, recording the tip forces and their convergence.",
                 "pilebed-cure"};
    StageOptions opt;
    add_stage_options(app, opt, true);
    if (const int rc = parse_stage_cli(app, argc, argv); rc >= 0) return rc;
    // The input is checked before the log and the index row are opened: bad input leaves no trace.
    PileInput in = read_pile_input(opt.in, "install");
    World& w = in.world;
    StageState& st = in.state;
    const PileLayout& L = in.layout;
    StageRun run("cure", opt);
    const Scene& sc = run.scene();

    apply_numerics(w.params, sc);
    const Phase ph = begin_cure(w, L, st, sc.cure, sc.numerics.freeze_far_field);
    if (const std::string note = far_field_note(st, "cure"); !note.empty()) run.log(note);
    const int frozen = st.meta.at("plug").get<PlugMeta>().total;
    run.log("plug: " + sc.cure.plug + (frozen ? ", " + std::to_string(frozen) + " particles frozen into the pipes" : "") +
            "; holding " + std::to_string(ph.steps) + " steps (" + fmt("%.4g", st.meta["cure"]["time"].get<double>()) +
            " s)");
    RunOptions ro = run.run_options(ph.steps);
    attach(ph, ro);
    const RunResult rr = resume_or_start(w, st, run.provenance(), ro, opt.resume);
    run.ran(rr);
    const CureSummary s = end_cure(w, L, st);

    for (const PileForces& x : s.final)
      run.log("end of hold: pile " + std::to_string(x.pile) + " tip " + fmt("%.4g", 1e-3 * x.r_p) + " kN/m (left " +
              fmt("%.4g", 1e-3 * x.r_p_left) + ", right " + fmt("%.4g", 1e-3 * x.r_p_right) + "), R_fi " +
              fmt("%.4g", 1e-3 * x.r_fi) + ", W " + fmt("%.4g", 1e-3 * x.w) + ", R_plug " + fmt("%.4g", 1e-3 * x.r_plug) +
              ", R_s " + fmt("%.4g", 1e-3 * x.r_s) + ", R_s_direct " + fmt("%.4g", 1e-3 * x.r_s_direct) +
              " kN/m (tip force from the soil inside " + fmt("%.4g", 1e-3 * x.r_p_inside) + ")");
    run.log("convergence of the reported pile's tip force over the last 10% of the hold: change " +
            fmt("%.3g", 100 * s.tip_rel_change) + "%, range " + fmt("%.3g", 100 * s.tip_rel_range) +
            "%; quasi-static check (R_s_direct - R_s - R_p_inside)/(R_s + R_p_inside) = " + fmt("%.3g", 100 * s.quasi_static) +
            "% at the end, " + fmt("%.3g", 100 * s.quasi_static_mean) + "% on the means of the last 10%");
    const PileForces& r = s.final[L.reported];
    std::vector<Metric> metrics = {
        {"tip_force_rel_change_last10pct", s.tip_rel_change, "-"},
        {"tip_force_rel_range_last10pct", s.tip_rel_range, "-"},
        {"quasi_static_err", s.quasi_static, "-"},
        {"quasi_static_err_mean_last10pct", s.quasi_static_mean, "-"},
        {"frozen_particles", static_cast<double>(s.frozen), "-"},
        {"far_field_frozen", static_cast<double>(far_field_frozen(st, "cure")), "-"},
        {"R_p_end", r.r_p, "N/m"},
        {"R_s_end", r.r_s, "N/m"},
        {"R_s_direct_end", r.r_s_direct, "N/m"},
    };
    for (Metric& m : phase_metrics(rr.times)) metrics.push_back(std::move(m));
    run.finish(w, st, rr.end_step - rr.start_step, metrics, {}, {ro.checkpoint_path});
    return kExitOk;
  });
}
