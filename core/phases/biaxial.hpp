#pragma once
// The virtual biaxial test's phase (pilebed-biaxial): isotropic consolidation to σ3, then axial compression at
// a constant strain rate with the side walls held at σ3, in one run of the run loop (one rolling file; the
// switch between the two is a step number, so a resumed run switches where the original did).
//
// The servo. Every servo_every = k steps each servo-controlled wall moves inwards at
//     v = α L (σ3 − σ) / (k_n N k dt),    |v| <= v_max,
// σ the stress the wall reads (its normal force over the length L it bounds), N its touching contacts and
// k_n their normal spring. Moving a wall by v k dt presses each of its N contacts that much deeper, so a
// wall on rigid grains would see its stress change by k_n N v k dt / L = α (σ3 − σ): each update removes the
// share α (biaxial.servo_fraction) of the error, and a proportional servo never overshoots for α <= 1
// because the grains give way (the stiffness k_n N is an upper bound). That bound is also why a proportional servo alone lags: the
// grains in series are far softer than k_n N, and a wall that must follow the sample's dilation at a speed
// v needs an error v k_n N k dt / (α L) to move at all (tens of per cent of σ3 at the default rates). So the
// servo is proportional-integral: the integral part adds G e / n_I each update (n_I =
// biaxial.servo_integral_updates) and carries the wall's steady speed, the proportional part takes out
// the error. On a random sample of 800 discs α = 0.5 with n_I = 50 left the interval means of σ3 up to 9%
// off, α = 0.5 with n_I = 4 (the defaults) within 0.94% (0.25% on average); α = 0.8 tracked a little
// closer but made a hexagonal lattice ring during consolidation (results_schema/biaxial.md). v_max =
// ε̇ max(W, H) keeps the walls as slow as the platens.
//
// Quasi-static: the inertial number I = ε̇ d50 √(ρ / p) (p = (σ1 + σ3)/2, the 2D mean stress) is largest at the
// start of shearing, p = σ3. The strain rate is derived from biaxial.inertial_number at σ3 unless given,
// and a rate whose I at σ3 exceeds biaxial.max_inertial_number is refused (InputError) unless
// biaxial.allow_fast. Over the test the inertial number, the unbalanced force ratio and the difference
// between the wall stresses and the contacts' (Love–Weber) average are recorded.
//
// Records (series, every biaxial.record_every of axial strain): "eps_a", "eps_v", "s1" and "s3" (the walls'
// σ_yy and σ_xx), "s1_contacts", "s3_contacts", "s_xy_contacts" (Love–Weber), each the mean over the record's
// interval of its values at every servo update (the sample's inertia, all that separates the two measures,
// averages out over an interval; the first record is the state at the start); "s1_now", "s3_now" (the walls'
// at the record's step), "q" (σ1 − σ3), "p", "porosity",
// "coordination", "unbalanced", "inertial_number", "servo_err" ((σ3 read − σ3)/σ3 of the side walls'
// mean), "stress_diff" (the larger of the relative differences wall − contacts in σ_xx and σ_yy), "step",
// "time"; during consolidation "cons_time", "cons_s_xx", "cons_s_yy", "cons_step".
#include <cstdint>
#include <string>

#include "core/measure/biaxial_measure.hpp"
#include "core/model/biaxial_sample.hpp"
#include "core/model/scene.hpp"
#include "core/model/stage_state.hpp"
#include "core/phases/pile_phases.hpp"

namespace pilebed {

struct BiaxialPlan {
  double dt = 0;                 // s
  double strain_rate = 0;        // 1/s
  double inertial_number = 0;    // at σ3, the start of shearing
  double v_max = 0;              // m/s, the servo's speed limit
  double kn = 0;                 // N/m, the wall contacts' normal spring
  std::int64_t consolidation_steps = 0, shear_steps = 0, record_every_steps = 0, servo_every = 0;
  std::int64_t consolidation_record_steps = 0;  // about 200 records of the consolidation
};

// The plan of a test: InputError naming `file` and the key for a strain rate the criterion refuses.
BiaxialPlan plan_biaxial(const World& w, const BiaxialWalls& walls, const BiaxialSpec& spec, double d50, double density,
                         double dt, const std::string& file);

// Sets the world up (dt, the walls' first servo velocities, the ledger's reference) and the stage state
// (meta["biaxial"]: the spec, the plan, the walls; the first records); returns the phase's steps and hooks.
Phase begin_biaxial(World& w, StageState& st, const BiaxialWalls& walls, const BiaxialSpec& spec, const BiaxialPlan& plan,
                    double d50, double density);

struct BiaxialSummary {
  BiaxialResult result;
  double porosity_before_shear = 0, coordination_before_shear = 0;
  double width0 = 0, height0 = 0;     // m, at the start of shearing
  double consolidation_err = 0;       // max over σ_xx, σ_yy of |σ − σ3| / σ3 at the start of shearing
  double servo_err_max = 0, servo_err_mean = 0;  // |servo_err| over the shear records
  double stress_diff_max = 0;         // stress_diff over the shear records
  double inertial_number_max = 0, unbalanced_mean = 0, unbalanced_max = 0;
  double eps_a_end = 0;
};
// Stops the walls, analyses the records (analyse_biaxial), writes meta["biaxial"]["result"].
BiaxialSummary end_biaxial(World& w, StageState& st, const BiaxialWalls& walls, const BiaxialSpec& spec);

// The summary as index metrics (names and units: results_schema/index.md, "Biaxial tests").
std::vector<Metric> biaxial_metrics(const BiaxialSummary& s, const BiaxialSpec& spec, const BiaxialPlan& plan, double d50,
                                    std::int64_t grains);

}  // namespace pilebed

namespace pilebed {
class Index;
struct Table;
// pilebed-query soil: one row per finished biaxial test (its bed, layer, sigma3 and answers); with `fit`, one
// row per bed and layer: the Mohr–Coulomb envelope through its tests' peak and critical-state circles
// (fit_mohr_coulomb) beside the mean of the tests' own φ_peak and φ_cv. Column meanings:
// results_schema/index.md, "Biaxial tests".
Table soil_table(const Index& index, bool fit);
}  // namespace pilebed
