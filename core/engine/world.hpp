#pragma once
// The simulated world: every piece of state a step reads or writes, laid out for
// the hot loop, and complete enough that a checkpoint of these members resumes a
// run bit for bit (contact history, kinematic state, step, ledger, counters).
//
// Bodies own circular elements (soil clumps, fixed boundary circles, frozen plug
// particles) and/or wall segments (piles, joint pipes). Every body and element has
// a stable id (its creation index) and a slot (its index in the arrays, changed by
// spatial re-sorting); id_to_slot maps one to the other (HOOMD's tag/rtag).
//
// Invariants:
//  - bodies are stored in slot order; the elements of a body are contiguous and
//    in the body's local order (elem_begin .. elem_begin+elem_count);
//  - a contact's side `a` is always the element with the smaller stable id (or the
//    element, for element–segment and element–plane contacts), so re-sorting never
//    flips a contact's orientation and hence never changes a rounding;
//  - every floating-point sum whose order could depend on slots or threads is taken
//    in stable-id or key order instead (see engine.cpp: the element sums, the ledger).
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "core/engine/contact_params.hpp"

namespace pilebed {

enum class BodyKind : std::uint8_t {
  Dynamic = 0,    // integrated: soil clumps
  Fixed = 1,      // never moves: boundary circles
  Kinematic = 2,  // prescribed velocity: piles, joint pipes, frozen plug particles
};

// Where a soil–wall contact acts on a pipe wall (SPEC §4 sums resistances by role).
enum class WallFeature : std::uint8_t { Tip = 0, InnerFace = 1, OuterFace = 2, Other = 3 };

// Hot per-element record: what the contact loop reads, one cache line each.
// Velocities are those of the element centre; w is the owning body's spin.
struct alignas(64) ElemHot {
  double x, y;    // centre, m
  double vx, vy;  // centre velocity, m/s
  double w;       // body angular velocity, rad/s
  double r;       // radius, m
  std::int32_t mat;     // material index into the pair table
  std::int32_t driven;  // 1 if the owner is not Dynamic (fixed or kinematic): it does boundary work
};
static_assert(sizeof(ElemHot) == 64);

// Where along a capsule's centre line a→b the point (px, py) lies closest: the parameter u in [0, 1]
// (0 for a line of no length). The one projection the neighbour list, the forces and the contact
// geometry share (u = 1 or 0 exactly is the end: the tip test reads it).
inline double segment_param(double ax, double ay, double bx, double by, double px, double py) {
  const double ex = bx - ax, ey = by - ay;
  const double l2 = ex * ex + ey * ey;
  if (!(l2 > 0)) return 0;
  return std::clamp(((px - ax) * ex + (py - ay) * ey) / l2, 0.0, 1.0);
}


// A thick wall segment: a capsule of radius half_t around the centre line a→b,
// its ends (end_ax, end_ay) and (end_bx, end_by) given in the owning body's frame
// (piles do not rotate, so frame = translation), and kept in the world frame as
// world_a* and world_b*. Not to be confused with World::bx/by, a body's centroid.
// Contacts with the end cap at `b` are the wall's tip when tip_at_b is set; the
// two long sides are the inner and outer faces, the inner one lying to the left
// of a→b when inner_left is set. Modelling a whole wall as one capsule (not a
// chain of short segments) avoids the double contact at joints between segments.
struct Segment {
  std::int32_t id = 0;     // stable id
  std::int32_t body = 0;   // stable id of the owning (kinematic) body
  double end_ax = 0, end_ay = 0, end_bx = 0, end_by = 0;  // centre line ends, body frame, m
  double half_t = 0;       // half the wall thickness, m
  std::int32_t mat = 0;
  std::int32_t pile = -1;  // pile index the resistances are booked to (-1: none)
  bool tip_at_b = true;
  bool inner_left = true;
  WallFeature feature_override = WallFeature::Other;  // Other: the feature from the contact point (tip or face); stored as role_override
  // The centre line ends in the world frame, refreshed each step from the body, m.
  double world_ax = 0, world_ay = 0, world_bx = 0, world_by = 0;
};

// An infinite plane wall (line in 2D) through (px,py) with unit normal (nx,ny)
// pointing into the domain. Fixed. Used by the benchmark bed.
struct Plane {
  std::int32_t id = 0;
  double px = 0, py = 0, nx = 0, ny = 1;
  std::int32_t mat = 0;
};

// One candidate pair of the Verlet list, with its history and its books.
// `a` is an element slot; `b` an element slot, a segment index or a plane index
// depending on the range the contact lives in (World::n_cc/n_cs/n_cp ranges).
//
// In 2D the tangent of a contact is t = (-n_y, n_x), one direction, so the
// tangential spring is a signed scalar along t: "rotating the spring with the
// normal" is then exact and free (a 3D-style projection and rescale of a vector
// gives the same result at the cost of a sqrt and a division per contact).
struct Contact {
  std::int32_t a = 0, b = 0;
  double fs = 0;       // tangential spring force on a along t (history), N
  double d_visc = 0;   // cumulative viscous dissipation of this contact, J
  double d_fric = 0;   // cumulative friction dissipation, J
  double w_bnd = 0;    // cumulative work done on the system through this contact by a driven body, J
  // The viscous forces of the last evaluation (the one the next kick applies): normal, along the rate of
  // overlap growth, and tangential, along t (0 while sliding), N. The books take the work of a force over a
  // drift with the mean of its values at the drift's two ends (the trapezoid), which is what velocity Verlet
  // does to the kinetic energy; booked at one end, the dashpots' work is off by a first-order error
  // (workflows/validation/deposit_ledger/). The next evaluation books the other end with these.
  double vis_n = 0;
  double vis_t = 0;
};

// This step's force of a contact: kept apart from the history and the books so
// that the gather, which reads only these, streams 32 bytes a contact.
struct ContactForce {
  double fx = 0, fy = 0;  // total force on a from b, N
  double ta = 0, tb = 0;  // torque on a, on b, about their element centres, N·m
};

// An element's sum of its contact forces over one force pass: force x, force y, torque about the element's
// centre (the fourth double pads the record to one 32-byte load; its value means nothing). The force kernels
// add each contact into both of its elements as they go, in key order, which for every element is the order
// of its partners' ids (SPEC §8: the same bits on any thread count and slot order); the body pass reads the
// sums and clears them.
struct alignas(32) ElemForce {
  double fx = 0, fy = 0, t = 0, pad = 0;
  void add(double dfx, double dfy, double dt) {
    fx += dfx;
    fy += dfy;
    t += dt;
  }
};

// How the element–element contacts are split among the threads of a force pass, derived from the list and
// the thread count (not state). Contacts [begin[c], begin[c+1]) form chunk c. An element's sum belongs to the
// first chunk that meets it; a later chunk puts its contributions to that element aside (spill bit 1: side
// a, 2: side b), and they are added after the pass, chunk by chunk, in key order: the serial order exactly.
struct SpillEntry {
  std::int32_t elem;
  double f[4];
};
struct ScatterPlan {
  std::uint64_t list_serial = ~0ull;  // World::list_serial the plan was made for
  int chunks = 0;
  std::vector<std::int64_t> begin;  // chunks + 1
  std::vector<std::uint8_t> spill;  // per element–element contact
  std::vector<std::vector<SpillEntry>> aside;  // per chunk, this pass's contributions put aside
};

// A contact as a checkpoint stores it: by key, not by slot.
struct ContactRecord {
  std::uint64_t key = 0;
  double fs = 0, fx = 0, fy = 0, ta = 0, tb = 0, d_visc = 0, d_fric = 0, w_bnd = 0, vis_n = 0, vis_t = 0;
};

// Keys: the global id space puts elements first, then segments, then planes, so
// that a key (lo << 32 | hi) orders every contact the same way on every run.
inline constexpr std::uint32_t kSegmentIdBase = 0x80000000u;
inline constexpr std::uint32_t kPlaneIdBase = 0xC0000000u;
inline std::uint64_t contact_key(std::uint32_t lo, std::uint32_t hi) {
  return (static_cast<std::uint64_t>(lo) << 32) | hi;
}

// Energy ledger (SPEC §2, study Fig. 6). Cumulative terms run from the ledger's
// reference point (set when a stage starts); state terms are absolute.
struct Ledger {
  double e_pot = 0, e_kin = 0, e_strain = 0;     // current, J
  double e_pot0 = 0, e_kin0 = 0, e_strain0 = 0;  // at the reference point, J
  double d_visc = 0, d_fric = 0, w_bnd = 0;      // since the reference point, J
  double err_abs = 0, err_rel = 0;
};

// Where the wall time of the steps went, by phase (seconds since the World was made or read). Not
// state: no step reads it, checkpoints do not hold it, and it never changes a result.
struct StepTimes {
  double neighbour = 0;  // contact list rebuilds (binning, candidate pairs, history carried over, re-sort)
  double forces = 0;     // contact forces
  double integrate = 0;  // gather of the forces, kick and drift, walls following their bodies
  double guards = 0;     // NaN and energy checks (the ledger is evaluated there)
  double observe = 0;    // advance()'s on_forces hook (a stage's measurements inside the step)
  // What the skin trades (counts, not clocks): rebuilds of the contact list, steps, and the candidate
  // contacts summed over the steps (their mean is the force pass's work per step).
  double rebuilds = 0, steps = 0, candidate_steps = 0;
};

struct SimParams {
  double dt = 1e-5;              // s
  double gx = 0, gy = -9.81;     // m/s²
  double skin = 0.02;            // Verlet skin, m
  double dt_safety = 0.25;       // dt may not exceed this fraction of the critical step
  bool allow_unstable_dt = false;  // explicit override for stability studies
  double max_overlap_ratio = 0.5;  // overlap / smaller radius that stops the run (the soft boundary of the study carries
                                   // a few per cent statically under a deep bed; half a radius is an explosion)
  double max_energy_err = 0.5;     // relative ledger error that stops the run
  double energy_err_floor = 1e-3;  // J; below this scale the relative error is not judged
  int resort_every = 50;           // re-sort bodies spatially every N neighbour rebuilds (0: never)
  int guard_every = 100;           // steps between NaN and energy checks
};

class World {
 public:
  // ---- configuration -------------------------------------------------------
  SimParams params;
  std::vector<ContactParams> pair_table;  // n_mat × n_mat, row-major, symmetric
  int n_mat = 0;
  void set_materials(int n, std::vector<ContactParams> table);
  const ContactParams& pair(int ma, int mb) const { return pair_table[ma * n_mat + mb]; }

  // ---- bodies (slot order, SoA) ---------------------------------------------
  std::vector<double> bx, by, bth;    // centroid, angle (rad; accumulated)
  std::vector<double> bc, bs;         // cos/sin of the angle, advanced by exact small rotations
  std::vector<double> bvx, bvy, bw;   // velocity, spin
  std::vector<double> bfx, bfy, btq;  // gathered contact force and torque (no gravity)
  std::vector<double> bm, bI;         // mass (kg per m thickness), polar moment (kg·m²)
  std::vector<double> binvm, binvI;   // their inverses (0 for non-dynamic bodies): the kick multiplies
  std::vector<BodyKind> bkind;
  std::vector<std::int32_t> bid;      // stable id of each slot
  std::vector<std::int32_t> belem0, belemn;  // element slot range
  std::vector<std::int32_t> bpile;    // pile index for kinematic bodies, -1 otherwise
  std::vector<std::int32_t> body_slot;  // stable id -> slot

  // ---- elements (slot order) ------------------------------------------------
  std::vector<ElemHot> el;
  std::vector<double> el_offset_x, el_offset_y;  // offset from the body centroid, body frame (el[k].x/y: world position)
  std::vector<std::int32_t> eid;      // stable id of each slot
  std::vector<std::int32_t> ebody;    // body slot of each element slot
  std::vector<std::int32_t> elem_slot;  // stable id -> slot
  std::vector<double> xref, yref;     // centre at the last neighbour rebuild (skin test)

  // ---- walls -----------------------------------------------------------------
  std::vector<Segment> segs;          // in id order (never re-sorted: few)
  std::vector<Plane> planes;

  // ---- contacts --------------------------------------------------------------
  // [0,n_cc) element–element, [n_cc,n_cc+n_cs) element–segment, rest element–plane; each range in key order.
  std::vector<Contact> contacts;
  std::vector<ContactForce> cforce;   // parallel to contacts
  std::size_t n_cc = 0, n_cs = 0, n_cp = 0;
  std::vector<std::uint64_t> ckey;    // key of each contact
  std::vector<std::int32_t> corder;   // contact indices in key order (the three ranges merged)
  // Per element–element contact, what the vector kernel would otherwise look up in both element lines: the
  // pair-table index (mat_a · n_mat + mat_b) and whether side a (kClassDrivenA) and side b (kClassDrivenB)
  // are driven. Made with the list (a change of kind or material invalidates it).
  std::vector<std::uint32_t> cclass;
  static constexpr std::uint32_t kClassDrivenA = 1u << 30, kClassDrivenB = 1u << 31, kClassPair = (1u << 30) - 1;
  std::uint64_t list_serial = 0;      // counts the lists installed (a ScatterPlan's validity)
  std::vector<ElemForce> esum;        // per element slot: the force pass's sums (zero between passes)
  ScatterPlan scatter;                // derived from the list and the thread count
  double seg_ref_disp = 0;            // bound on wall displacement since the last rebuild, m
  std::vector<double> seg_refx, seg_refy;  // wall body translation at the last rebuild (by segment)

  // ---- counters and books ----------------------------------------------------
  std::int64_t step = 0;
  double time = 0;
  Ledger ledger;
  double retired_visc = 0, retired_fric = 0, retired_w = 0;  // books of contacts that left the list
  double ledger_ref_visc = 0, ledger_ref_fric = 0, ledger_ref_w = 0;  // totals at the ledger's reference point
  std::int64_t n_rebuilds = 0;
  StepTimes times;            // wall-clock accounting only (see StepTimes)
  bool list_valid = false;    // contact list matches the current body set and kinds
  bool forces_valid = false;  // bfx/bfy/btq hold the forces of the current state
  bool ledger_set = false;    // the ledger has a reference point (set by reset_ledger)

  // ---- building ---------------------------------------------------------------
  // Adds a body; returns its stable id. Offsets are in the body frame relative to
  // the centroid (the caller computes the mass properties: union or element sum).
  int add_body(BodyKind kind, double x, double y, double theta, double mass, double inertia,
               const std::vector<double>& ox, const std::vector<double>& oy,
               const std::vector<double>& radius, const std::vector<int>& material);
  int add_segment(const Segment& s);  // s.body must be an existing body's stable id
  int add_plane(const Plane& p);

  std::size_t n_bodies() const { return bx.size(); }
  std::size_t n_elements() const { return el.size(); }

  // ---- whole-state operations ----------------------------------------------------
  // Refresh element and segment world state from the bodies (after any edit).
  void sync_elements();
  // Checkpoint boundary: contacts with history by key, and their restoration.
  std::vector<ContactRecord> contact_records() const;
  void restore_contacts(const std::vector<ContactRecord>& records);
};

}  // namespace pilebed
