// pilebed-biaxial: a virtual biaxial test of one layer of a deposited bed. Cuts a rectangular sample of
// the layer where the piles meet it (biaxial.layer, biaxial.depth; the bed's own fabric and density), puts it
// between four rigid walls, consolidates it isotropically to biaxial.sigma3 and compresses it axially at a
// constant strain rate to biaxial.axial_strain with the side walls servo-controlled to sigma3. Records the
// stresses from the walls and from the contacts, the strains, and the soil's φ_peak, φ_cv, ψ, E50 (index
// metrics; pilebed-query soil fits the Mohr–Coulomb envelope over a bed's tests). Reads stage "deposit",
// writes stage "biaxial".
//
//   pilebed-biaxial --in bed.h5 --out soil/bearing_100kPa.h5 [--set biaxial.sigma3=100e3] [--resume]
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/io/checkpoint.hpp"
#include "core/measure/pile_forces.hpp"
#include "core/model/biaxial_sample.hpp"
#include "core/model/deposit.hpp"
#include "core/model/materials.hpp"
#include "core/phases/biaxial.hpp"
#include "stages/common/stage_cli.hpp"

int main(int argc, char** argv) {
  using namespace pilebed;
  using nlohmann::json;
  return run_stage_main("biaxial", [&]() -> int {
    CLI::App app{"A virtual biaxial test of one layer of a deposited bed: a sample cut at the pile-tip depth, "
                 "consolidated to biaxial.sigma3 and compressed at a constant strain rate between servo-controlled "
                 "side walls; records the stress-strain curves and the layer's friction and dilatancy angles.",
                 "pilebed-biaxial"};
    StageOptions opt;
    add_stage_options(app, opt, true);
    if (const int rc = parse_stage_cli(app, argc, argv); rc >= 0) return rc;
    // Every check before the log and the index row open: bad input leaves no trace.
    const Scene sc0 = opt.scene_path.empty() ? default_scene(opt.overrides) : load_scene(opt.scene_path, opt.overrides);
    const std::string scene_file = opt.scene_path.empty() ? std::string("scene") : opt.scene_path;
    Checkpoint in = read_checkpoint(opt.in, "deposit");
    World bed = std::move(in.world);
    const json bed_meta = in.state.meta.is_object() && in.state.meta.contains("bed") ? in.state.meta["bed"] : json::object();
    std::vector<std::string> notes;
    resolve_pile_materials(bed, sc0, bed_meta, opt.in, notes);
    const double d50 = median_particle_size(bed);
    BiaxialSample sample = cut_biaxial_sample(bed, bed_meta, sc0, d50, opt.in, scene_file);
    // The layer's own pair is the scene's: a calibration (workflows/calibrate.py) tests the bed's fabric with
    // another interparticle friction. Only where the scene's table is the bed's size (the same materials).
    if (const MaterialTable t = scene_material_table(sc0); t.size() + 1 == sample.world.n_mat) {
      const int m = sample.material;
      const ContactParams was = sample.world.pair(m, m), now = t.pair(m, m);
      if (was.mu != now.mu || was.kn != now.kn || was.ks != now.ks) {
        std::vector<ContactParams> table = sample.world.pair_table;
        table[static_cast<std::size_t>(m * sample.world.n_mat + m)] = now;
        sample.world.set_materials(sample.world.n_mat, table);
        notes.push_back("materials: the " + sample.layer + " layer's grain pair is the scene's (mu " + fmt("%.4g", now.mu) +
                        ", k_n " + fmt("%.4g", now.kn) + " N/m) where the bed's was mu " + fmt("%.4g", was.mu) + ", k_n " +
                        fmt("%.4g", was.kn) + " N/m: the bed's fabric tested with the scene's grains");
      }
    }
    const double dt = sc0.biaxial.dt > 0 ? sc0.biaxial.dt
                                        : (bed_meta.contains("dt_s") && bed_meta["dt_s"].is_number() ? bed_meta["dt_s"].get<double>()
                                                                                                      : sc0.deposit.dt);
    const BiaxialPlan plan =
        plan_biaxial(sample.world, sample.walls, sc0.biaxial, d50, sample.density, dt, scene_file);

    StageRun run("biaxial", opt);
    const Scene& sc = run.scene();
    const BiaxialSpec& spec = sc.biaxial;
    for (const std::string& n : notes) run.log(n);
    World& w = sample.world;
    StageState st;
    st.meta["bed"] = bed_meta;
    st.meta["biaxial"] = {{"sample", to_json(sample)}, {"spec", sc.canonical["biaxial"]}};
    apply_numerics(w.params, sc);
    w.params.gx = w.params.gy = 0;
    run.log("sample: " + std::to_string(sample.grains) + " clumps of the " + sample.layer + " layer in x " +
            fmt("%.4g", sample.window_x0) + " .. " + fmt("%.4g", sample.window_x1) + " m, y " + fmt("%.4g", sample.window_y0) +
            " .. " + fmt("%.4g", sample.window_y1) + " m (layer " + fmt("%.4g", sample.layer_y0) + " .. " +
            fmt("%.4g", sample.layer_y1) + " m; d50 " + fmt("%.4g", d50) + " m, grain density " + fmt("%.4g", sample.density) +
            " kg/m3)");
    const Phase ph = begin_biaxial(w, st, sample.walls, spec, plan, d50, sample.density);
    run.log("sigma3 " + fmt("%.4g", spec.sigma3) + " Pa: consolidation " + std::to_string(plan.consolidation_steps) +
            " steps, then " + std::to_string(plan.shear_steps) + " steps of shear at " + fmt("%.4g", plan.strain_rate) +
            " 1/s to " + fmt("%.3g", spec.axial_strain) + " axial strain (inertial number at sigma3 " +
            fmt("%.3g", plan.inertial_number) + ", at most " + fmt("%.3g", spec.max_inertial_number) + "); dt " +
            fmt("%.3g", plan.dt) + " s; servo: a share " + fmt("%.3g", spec.servo_fraction) + " of the error every " +
            std::to_string(plan.servo_every) + " steps, k_n " + fmt("%.4g", plan.kn) + " N/m, at most " +
            fmt("%.3g", plan.v_max) + " m/s");
    RunOptions ro = run.run_options(ph.steps);
    attach(ph, ro);
    const RunResult rr = resume_or_start(w, st, run.provenance(), ro, opt.resume);
    run.ran(rr);
    const BiaxialSummary s = end_biaxial(w, st, sample.walls, spec);
    const BiaxialResult& r = s.result;
    run.log("before shearing: porosity " + fmt("%.4f", s.porosity_before_shear) + ", coordination " +
            fmt("%.3f", s.coordination_before_shear) + ", " + fmt("%.4g", s.width0) + " m x " + fmt("%.4g", s.height0) +
            " m, wall stresses " + fmt("%.3g", 100 * s.consolidation_err) + "% off sigma3");
    run.log("phi_peak " + fmt("%.2f", r.phi_peak_deg) + " deg at axial strain " + fmt("%.4f", r.eps_a_at_peak) +
            " (q " + fmt("%.4g", r.q_peak) + " Pa), phi_cv " + fmt("%.2f", r.phi_cv_deg) + " deg, psi max " +
            fmt("%.2f", r.psi_max_deg) + " deg (at the peak " + fmt("%.2f", r.psi_at_peak_deg) + "), E50 " +
            fmt("%.4g", 1e-6 * r.e50) + " MPa");
    run.log("quasi-static: inertial number at most " + fmt("%.3g", s.inertial_number_max) + ", unbalanced force ratio " +
            fmt("%.3g", s.unbalanced_mean) + " mean (" + fmt("%.3g", s.unbalanced_max) + " max); servo error " +
            fmt("%.3g", 100 * s.servo_err_mean) + "% mean, " + fmt("%.3g", 100 * s.servo_err_max) +
            "% max; walls against contacts (Love-Weber) " + fmt("%.3g", 100 * s.stress_diff_max) + "% at most");
    std::vector<Metric> metrics = biaxial_metrics(s, spec, plan, d50, sample.grains);
    for (Metric& m : phase_metrics(rr.times)) metrics.push_back(std::move(m));
    run.finish(w, st, rr.end_step - rr.start_step, metrics, {}, {ro.checkpoint_path});
    return kExitOk;
  });
}
