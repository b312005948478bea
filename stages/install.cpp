// pilebed-install: places the pile layout (a row of open pipes with joint pipes, pile.layout) above
// the consolidated bed and drives it to pile.install_depth below the bed surface, recording the
// driving resistance by role against depth (SPEC §3, §4). Reads stage "deposit", writes stage "install".
//
//   pilebed-install --in bed.h5 --out installed.h5 [--scene S] [--set pile.layout=three] [--resume]
//
// The physics and the records are core/phases/piles.hpp (begin_install / end_install); this main finds what
// the bed does not say in so many words (surface height, pile material, study damping) and logs.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <optional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "core/io/checkpoint.hpp"
#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/base/progress.hpp"
#include "core/model/materials.hpp"
#include "core/model/deposit.hpp"
#include "core/phases/piles.hpp"
#include "stages/common/stage_cli.hpp"

namespace {

using namespace pilebed;
using nlohmann::json;

// The plug of each pile and the forces at depth, for the run log.
void log_at_depth(StageRun& run, const StageState& st, const std::vector<PileForces>& f) {
  for (const PlugRecord& q : st.meta.at("install").get<InstallMeta>().plug)
    run.log("plug of pile " + std::to_string(q.pile) + " (" + q.role + "): length " + fmt("%.3g", q.plug_length) +
            " m at depth " + fmt("%.3g", q.depth) + " m, PLR " + fmt("%.3f", q.plr) + ", IFR over the last diameter " +
            fmt("%.3f", q.ifr_last_D) + ": " + q.mode);
  for (const PileForces& x : f)
    run.log("at depth: pile " + std::to_string(x.pile) + " R_p " + fmt("%.4g", 1e-3 * x.r_p) + " kN/m, R_fi " +
            fmt("%.4g", 1e-3 * x.r_fi) + ", R_fo " + fmt("%.4g", 1e-3 * x.r_fo) + " (R_fe " + fmt("%.4g", 1e-3 * x.r_fe) +
            "), total " + fmt("%.4g", 1e-3 * x.total) + " kN/m; " + std::to_string(x.n_inside) + " particles inside");
}

// The index's metrics of the reported pile: depth, speed, the driving record's final and peak values,
// the plug.
std::vector<Metric> install_metrics(const World& w, const PileLayout& L, const StageState& st,
                                    const std::vector<PileForces>& f, double surface) {
  const std::string pre = "p" + std::to_string(L.pipes[L.reported].pile) + "_";
  double peak = 0;
  for (double v : st.series.at(pre + "total")) peak = std::max(peak, v);
  const PileForces& r = f[L.reported];
  const InstallMeta im = st.meta.at("install").get<InstallMeta>();
  const PlugRecord& plug = im.plug.at(static_cast<std::size_t>(L.reported));
  const std::string& mode = plug.mode;
  return {
      {"install_depth", surface - r.tip_y, "m"},
      {"install_speed", im.speed, "m/s"},
      {"driving_resistance_final", r.total, "N/m"},
      {"driving_resistance_peak", peak, "N/m"},
      {"R_p_final", r.r_p, "N/m"},
      {"plug_particles", static_cast<double>(r.n_inside), "-"},
      {"plug_length", r.plug_length, "m"},
      {"ifr_last_D", plug.ifr_last_D, "-"},
      {"plr", plug.plr, "-"},
      {"plugged", mode == "plugged" ? 1.0 : mode == "coring" ? 0.0 : 0.5, "-"},
      {"R_p_cap_final", r.r_p_cap, "N/m"},
      {"D_over_d50", L.diameter / median_particle_size(w), "-"},
  };
}

}  // namespace

int main(int argc, char** argv) {
  return pilebed::run_stage_main("install", [&]() -> int {
    CLI::App app{"Install the piles: place the layout of the scene's pile section (the row of pipes pile.layout "
                 "names: single, three, row<N>) just above the bed and drive it to pile.install_depth, recording "
                 "the driving resistance by role (tip, inner and outer faces) against depth.",
                 "pilebed-install"};
    StageOptions opt;
    add_stage_options(app, opt, true);
    if (const int rc = parse_stage_cli(app, argc, argv); rc >= 0) return rc;
    // Every check before the log and the index row are opened: bad input leaves no trace (SPEC §7).
    const Scene sc0 = opt.scene_path.empty() ? default_scene(opt.overrides) : load_scene(opt.scene_path, opt.overrides);
    Checkpoint in = read_checkpoint(opt.in, "deposit");
    World w = std::move(in.world);
    StageState st;
    st.meta = in.state.meta.is_object() ? in.state.meta : json::object();
    const json bed = st.meta.contains("bed") ? st.meta["bed"] : json::object();
    std::vector<std::string> notes;
    const int mat = resolve_pile_materials(w, sc0, bed, opt.in, notes);
    const Chamber ch = measure_chamber(w);
    const double measured = measure_surface(w, ch);
    const double surface = bed_surface_y(bed, opt.in);
    PileLayout L = make_layout(sc0.pile, ch, mat, sc0.source);
    check_install(L, sc0.pile, surface, sc0.source);

    StageRun run("install", opt);
    const Scene& sc = run.scene();
    for (const std::string& n : notes) run.log(n);
    run.log("chamber from the " + ch.source + ": x " + fmt("%.4g", ch.left) + " .. " + fmt("%.4g", ch.right) +
            " m, bottom " + fmt("%.4g", ch.bottom) + " m; surface " + fmt("%.4g", surface) +
            " m (meta bed.surface_y; measured mean top " + fmt("%.4g", measured) + ")");
    if (std::fabs(surface - measured) > sc.particles.size_max * 2)
      run.log("warning: the nominal surface differs from the measured mean top by " + fmt("%.3g", surface - measured) +
              " m");
    for (const Pipe& p : L.pipes)
      run.log(std::string("pipe ") + std::to_string(p.pile) + " (" + to_string(p.role) + "): axis x = " +
              fmt("%.4g", p.x) + " m, D " + fmt("%.4g", p.diameter) + " m, t " + fmt("%.4g", p.thickness) + " m, L " +
              fmt("%.4g", p.length) + " m");
    apply_numerics(w.params, sc);
    const Phase ph = begin_install(w, L, st, sc.pile, surface, sc.source);
    const InstallMeta im = st.meta.at("install").get<InstallMeta>();
    run.log("driving " + std::to_string(ph.steps) + " steps at " + fmt("%.6g", im.speed) + " m/s from tip " +
            fmt("%.4g", im.tip_y_start) + " m to " + fmt("%.4g", im.tip_y_target) + " m");
    RunOptions ro = run.run_options(ph.steps);
    attach(ph, ro);
    const RunResult rr = resume_or_start(w, st, run.provenance(), ro, opt.resume);
    run.ran(rr);
    const std::vector<PileForces> f = end_install(w, L, st);

    log_at_depth(run, st, f);
    std::vector<Metric> metrics = install_metrics(w, L, st, f, surface);
    for (Metric& m : phase_metrics(rr.times)) metrics.push_back(std::move(m));
    run.finish(w, st, rr.end_step - rr.start_step, metrics, {}, {ro.checkpoint_path});
    return kExitOk;
  });
}
