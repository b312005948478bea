#pragma once
// The pile stages' phases (install, cure, load): they live here, not in the stage mains, so that the tests
// run the very code the mains run.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "core/io/index.hpp"
#include "core/measure/pile_forces.hpp"
#include "core/model/pile_layout.hpp"
#include "core/model/scene.hpp"
#include "core/model/stage_state.hpp"
#include "core/phases/run_loop.hpp"

namespace pilebed {

// ---- stage phases ---------------------------------------------------------------------------------
//
// begin_* sets the world up for a phase (time step, velocities, ledger reference) and the stage state
// (meta, first record), and returns the number of steps and the hooks for run_steps / resume_or_start
// (attach() puts them into the run options): the record hook with its cadence (it acts only every
// record_every steps from record_start and on the last step, so the steps between run fused) and, for sums
// over every step, an on_forces hook (install's driving record). The hook keeps nothing of its own: the constants it captures are recomputed the same
// by a resumed process, and what changes lives in the World and the StageState (run_loop.hpp).
// end_* closes the phase and summarises it. Records are series "p<pile>_<quantity>" (R_p, R_p_left,
// R_p_right, R_p_inside, R_fi, W, R_plug, R_s, R_s_direct, R_fe, R_fo, R_t, R_ps, total; N/m), the phase's abscissa
// and "step" (the world step, to line them up with the run loop's ledger rows "ledger_*").

struct Phase {
  std::int64_t steps = 0;
  std::function<void(World&, StageState&)> after_step;
  std::int64_t record_every = 0, record_start = 0;
  std::function<void(const World&, StageState&)> on_forces;
};
// The phase's hooks and their cadence, into the run options (RunOptions::after_step, after_step_every,
// after_step_start, on_forces).
void attach(const Phase& ph, RunOptions& ro);

// Installation: places the layout with its tip just above the soil under it (clear_tip_level) and
// drives it to install_depth below surface_y at (about) install_speed: the speed is lowered by less
// than one step's worth so that a whole number of steps ends exactly at the depth. Records every
// record_every metres: "depth" (surface_y − tip), "tip_y" and the forces; per pipe "p<k>_plug_length",
// "p<k>_ifr" (Δ plug length / Δ depth since the previous row; 0 on the first), "p<k>_plr" (plug length /
// depth; 0 while the tip is not below the surface) and the averages over the row's penetration interval
// of the wall forces, "p<k>_R_p_avg", "p<k>_R_fi_avg", "p<k>_R_fo_avg", "p<k>_total_avg" (work done ÷
// penetration: at constant speed the mean over the interval's steps); the reported pipe's plug series
// also without prefix ("plug_length", "ifr", "plr"). meta["install"]["plug"] says, per pipe, the final plug
// length, IFR over the last diameter of driving, PLR and plug_mode(). Writes meta["piles"]
// (layout_to_json plus surface_y) and meta["install"]. InputError for a tip that would end within one
// diameter of the chamber bottom (pile.install_depth) or a pipe whose top would not stay one diameter
// above the surface (pile.length).
// The largest overlap a head-on impact of the tip at speed v gives a grain at rest: v·√(m/k_n) (undamped,
// the grain's whole mass; the kinematic wall does not slow down) over the radius of its smallest element,
// k_n the law of the pile material with that element's. `median` over the free bodies; `speed_at_limit`
// the speed at which the median reaches `limit`.
struct ImpactOverlap {
  double median = 0;
  double speed_at_limit = 0;
  std::size_t bodies = 0;
};
ImpactOverlap impact_overlap(const World& w, int pile_material, double v, double limit);

// Refuses (InputError on pile.install_speed, before any step) a speed at which the median grain's impact
// overlap exceeds w.params.max_overlap_ratio: half the grains the tip meets would trip the overlap guard
// at the first touch whatever dt (numerics.max_overlap_ratio raises the limit, knowingly).
Phase begin_install(World& w, PileLayout& layout, StageState& st, const PileSpec& spec, double surface_y,
                    const std::string& file = "scene");
// The checks of begin_install that need no World: a stage runs them before it opens its log and index row.
void check_install(const PileLayout& layout, const PileSpec& spec, double surface_y, const std::string& file = "scene");
// Stops the piles; final forces per pipe; meta["piles"]["tip_y_installed"].
std::vector<PileForces> end_install(World& w, const PileLayout& layout, StageState& st);

// Curing: with spec.plug == "frozen" the plug is frozen first (freeze_plug, meta["plug"]); then the piles
// are held at rest for spec.time, recording every record_every seconds ("time" since the hold began).
// freeze_far_field > 0: the far field frozen first (freeze_far_field(), st.meta["far_field"][stage]).
// The bodies a stage froze (0: none, or off), and the log line that says so ("" when off).
int far_field_frozen(const StageState& st, const std::string& stage);
std::string far_field_note(const StageState& st, const std::string& stage);
Phase begin_cure(World& w, const PileLayout& layout, StageState& st, const CureSpec& spec,
                 double freeze_far_field = 0);

struct CureSummary {
  std::vector<PileForces> final;  // per pipe, layout order
  int frozen = 0;                 // plug bodies frozen
  // Reported pile's tip force R_p over the last 10% of the hold: |R_p(T) − R_p(0.9 T)| / |R_p(T)| and
  // (max − min) / |mean|, each denominator at least 1e-3 of the peak |R_p| of the hold. Both small:
  // the transient has decayed (study Fig. 5).
  double tip_rel_change = 0, tip_rel_range = 0;
  // quasi_static() of the reported pile at the end. A plug still
  // rocking on the soil below fails it by its inertia; over the last 10% of the hold that inertia
  // averages out (the mean of m·a over a window is the change of momentum over the window), so the
  // same check on the means over those records says whether the balance holds on average.
  double quasi_static = 0, quasi_static_mean = 0;
};
CureSummary end_cure(const World& w, const PileLayout& layout, StageState& st);

// Loading: every pipe and plug pushed down a further spec.settlement at (about) spec.rate, recording every
// record_every metres ("settlement" of the reported pipe's tip since loading began). At the record of
// largest R_t of the reported pile the contact forces near the tips are stored ("snap_x1", "snap_y1",
// "snap_x2", "snap_y2": element centre to partner centre or wall contact point; "snap_f": |F|, N/m;
// "snap_fn": normal force; window in meta["load"]["snapshot"]). Body positions at the start are stored
// by stable id ("disp_x0", "disp_y0"); end_load adds the displacement ("disp_dx", "disp_dy").
Phase begin_load(World& w, const PileLayout& layout, StageState& st, const LoadSpec& spec,
                 double freeze_far_field = 0);

struct LoadPoint {
  std::size_t record = 0;
  double settlement = 0;  // m
  PileForces f;
};
struct LoadSummary {
  std::vector<LoadPoint> at_0_1D;  // per pipe: the first record at settlement >= 0.1 D (else the last)
  std::vector<LoadPoint> at_max;   // per pipe: the record of largest R_t
  std::vector<LoadPoint> final;    // per pipe: the last record
  bool reached_0_1D = true;        // false: loading stopped short of 0.1 D (at_0_1D = the last record)
  double quasi_static = 0;         // quasi_static() of the reported pile at 0.1 D
};
// Displacement field, stops the piles, summary (also into meta["load"]["summary"]).
LoadSummary end_load(World& w, const PileLayout& layout, StageState& st);

// Capacities for the index: the main pipes (roles single / left / centre / right), kinds at_0_1D and max.
// The R_fi column carries R_fi + R_plug (see the measurement notes), so that the index's generated
// R_s = R_fi + W equals R_s here bit for bit.
std::vector<Capacity> capacities(const LoadSummary& s, const PileLayout& layout);

// The forces of record i of the series written by the phases, for pile `pile`.
PileForces forces_at(const StageState& st, int pile, std::size_t i);

// A plain-text table of the loading summary (kN/m), for the log.
std::string format_load_table(const LoadSummary& s, const PileLayout& layout);

}  // namespace pilebed
