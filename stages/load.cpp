// pilebed-load: pushes the cured piles (with their joint pipes and frozen plugs) down a further
// load.settlement at load.rate and decomposes the tip resistance as the study does (eqs. 6, 7):
// load–settlement record, values at 0.1 D and maxima, the contact forces at the largest R_t (Fig. 9),
// the displacement field of the loading (Fig. 10), and the capacities into the index. Reads stage
// "cure", writes "load".
//
//   pilebed-load --in cured.h5 --out loaded.h5 --index I --case C [--resume]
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
// The load-test average of 1.0 m piles that the study compares its DEM pressures with, N/m².
constexpr double kStudyQt = 7000e3;

}  // namespace

int main(int argc, char** argv) {
  using namespace pilebed;
  return run_stage_main("load", [&]() -> int {
    CLI::App app{"Load the cured piles: push every pile, joint pipe and frozen plug down load.settlement at "
                 "load.rate, decompose the tip resistance (R_p, R_fi, W, R_s, R_fe, R_t) and record the capacities.",
                 "pilebed-load"};
    StageOptions opt;
    add_stage_options(app, opt, true);
    if (const int rc = parse_stage_cli(app, argc, argv); rc >= 0) return rc;
    // The input is checked before the log and the index row are opened: bad input leaves no trace.
    PileInput in = read_pile_input(opt.in, "cure");
    World& w = in.world;
    StageState& st = in.state;
    const PileLayout& L = in.layout;
    StageRun run("load", opt);
    const Scene& sc = run.scene();

    apply_numerics(w.params, sc);
    const Phase ph = begin_load(w, L, st, sc.load, sc.numerics.freeze_far_field);
    if (const std::string note = far_field_note(st, "load"); !note.empty()) run.log(note);
    run.log("loading " + std::to_string(ph.steps) + " steps at " + fmt("%.6g", st.meta["load"]["rate"].get<double>()) +
            " m/s to a settlement of " + fmt("%.4g", sc.load.settlement) + " m");
    RunOptions ro = run.run_options(ph.steps);
    attach(ph, ro);
    const RunResult rr = resume_or_start(w, st, run.provenance(), ro, opt.resume);
    run.ran(rr);
    const LoadSummary s = end_load(w, L, st);

    run.log("tip resistance (kN/m):\n" + format_load_table(s, L));
    if (!s.reached_0_1D)
      run.log("warning: loading stopped at " + fmt("%.4g", s.final[L.reported].settlement) +
              " m, short of 0.1 D; the 0.1 D capacity is the last record");
    const PileForces& r = s.at_0_1D[L.reported].f;
    const PileForces& m = s.at_max[L.reported].f;
    const double D = L.pipes[L.reported].diameter;
    const double qu = r.r_t / (D * 1.0), qm = m.r_t / (D * 1.0);
    const double d_over_d50 = D / median_particle_size(w);
    run.log("reported pile " + std::to_string(L.pipes[L.reported].pile) + ": R_p/R_t " + fmt("%.3f", r.r_p / r.r_t) +
            " at 0.1 D (" + fmt("%.3f", m.r_p / m.r_t) + " at max R_t); q_u " + fmt("%.5g", 1e-3 * qu) + " kN/m2 = " +
            fmt("%.3g", qu / kStudyQt) + " x the study's q_t 7000 kN/m2; quasi-static check (R_s_direct - R_s - R_p_inside)/(R_s + R_p_inside) " +
            fmt("%.3g", 100 * s.quasi_static) + "%");
    run.log("wall model " + L.wall_model + ": R_p_cap/R_t " + fmt("%.3f", r.r_p_cap / r.r_t) + " (cap only) at 0.1 D; ring share " +
            "beneath the tip " + fmt("%.3f", r.ring_share()) + " (window " + fmt("%.3g", L.ring_window) + " m); D/d50 " +
            fmt("%.3g", d_over_d50));
    std::vector<Metric> metrics = {
        {"far_field_frozen", static_cast<double>(far_field_frozen(st, "load")), "-"},
        {"R_p_over_R_t", r.r_p / r.r_t, "-"},
        {"R_p_over_R_t_max", m.r_p / m.r_t, "-"},
        {"q_u", 1e-3 * qu, "kN/m2"},
        {"q_u_max", 1e-3 * qm, "kN/m2"},
        {"q_u_over_q_t", qu / kStudyQt, "-"},
        {"q_u_max_over_q_t", qm / kStudyQt, "-"},
        {"quasi_static_err", s.quasi_static, "-"},
        {"R_s_direct_minus_R_s", r.r_s_direct - r.r_s, "N/m"},
        {"R_p_inside", r.r_p_inside, "N/m"},
        {"R_plug", r.r_plug, "N/m"},
        {"settlement_at_max", s.at_max[L.reported].settlement, "m"},
        {"reached_0.1D", s.reached_0_1D ? 1.0 : 0.0, "-"},
        {"R_p_cap", r.r_p_cap, "N/m"},
        {"R_p_cap_over_R_t", r.r_p_cap / r.r_t, "-"},
        {"ring_share", r.ring_share(), "-"},
        {"ring", r.ring, "N/m"},
        {"core", r.core, "N/m"},
        {"ring_share_max", m.ring_share(), "-"},
        {"D_over_d50", d_over_d50, "-"},
    };
    for (Metric& m : phase_metrics(rr.times)) metrics.push_back(std::move(m));
    run.finish(w, st, rr.end_step - rr.start_step, metrics, capacities(s, L), {ro.checkpoint_path});
    return kExitOk;
  });
}
