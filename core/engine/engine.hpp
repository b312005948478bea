#pragma once
// The time step, as a short list of named phases (STYLE.md #1):
//
//   kick_drift   v += ½dt·a, x += dt·v   (dynamic); x += dt·v (kinematic)
//   sync         element and wall world state from the bodies; skin test
//   rebuild      (when the skin is used up) re-sort, cell grid, Verlet list, history by key
//   forces       every contact independently, in parallel (contact_law.hpp), each added into its two
//                elements' sums in key order (every element's partners by id: fixed-order sums)
//   gather       per body, its elements' sums in local order
//   kick         v += ½dt·a
//   guards       NaN/Inf, explosive overlap, energy blow-up
//
// Velocity Verlet: the dashpots see the half-step velocity, as in LAMMPS.
#include <cstdint>
#include <functional>
#include <string>

#include "core/engine/world.hpp"

namespace pilebed {

// Critical time step of the stiffest contact on the lightest body, rotation
// included: ω² = 2·k_max·(1/m + ρ²/I) with ρ the largest distance from a body's
// centroid to its element surfaces; dt_crit = 2/ω (the factor 2 in ω² is the
// reduced mass of two equal bodies in contact).
struct CriticalStep {
  double dt_crit = 0;       // s
  std::int64_t body = -1;   // stable id of the body that sets it
  double k_max = 0;         // N/m
};
CriticalStep critical_dt(const World& w);

// Refuses w.params.dt above dt_safety·dt_crit (unless allow_unstable_dt), with
// both numbers in the message; builds the contact list and initial forces.
void prepare(World& w);

// Advances n steps. after_step, if given, runs after every step, at the step boundary (so the passes of
// consecutive steps are not fused). on_forces, if given, runs in every step once the step's contact forces
// are known, before they are gathered: positions, the contact list and the forces are those of the step's
// end (w.step is still the step's start; velocities are half a kick behind, so a hook that reads them
// belongs in after_step), and the passes stay fused. Its time is booked in w.times.observe.
void advance(World& w, std::int64_t nsteps, const std::function<void(const World&)>& after_step = {},
             const std::function<void(const World&)>& on_forces = {});

// One step (prepare() must have run); on_forces as in advance().
void step_once(World& w, const std::function<void(const World&)>& on_forces = {});

// Evaluates the ledger at the current state (sums in stable-id / key order).
const Ledger& evaluate_ledger(World& w);
// Makes the current state the ledger's reference point (cumulative terms restart).
void reset_ledger(World& w);

// Neighbour list (neighbor.cpp).
void rebuild_contacts(World& w, bool allow_resort = true);
void resort_bodies(World& w);
// Re-creates the contact list that was current when the state was saved (from
// the reference positions) and attaches the saved history by key.
void restore_contacts(World& w, const std::vector<ContactRecord>& records);

// Brute-force contact set (every pair tested), for tests: keys of touching pairs.
std::vector<std::uint64_t> brute_force_touching(const World& w);
// Keys of currently touching pairs according to the fast path.
std::vector<std::uint64_t> touching_keys(const World& w);

// Geometry of a contact at the current state, for measurements and output.
struct ContactGeometry {
  bool touching = false;
  double px = 0, py = 0;  // contact point, m
  double nx = 0, ny = 0;  // unit normal from a towards b
  double overlap = 0;     // m
  WallFeature feature = WallFeature::Other;  // element–segment contacts: which feature of the wall
};
ContactGeometry contact_geometry(const World& w, std::size_t k);

// Stable id of the body owning element slot a of contact k; -1 for none.
inline std::int64_t body_id_of_element(const World& w, std::int32_t elem_slot) {
  return w.bid[w.ebody[elem_slot]];
}

}  // namespace pilebed
