#pragma once
// Piles: the layout of open pipes in the 2D section, their placement as kinematic bodies, the
// frozen plug, the tip-resistance decomposition of SPEC §4 (study eqs. 6, 7) and the three stage
// phases that use them (install, cure, load). The phases live here, not in the stage mains, so that
// the tests run the very code the mains run (the tests link the core library only).
//
// Geometry. A pipe of outer diameter D and wall thickness t is, in the section through its axis, two
// walls whose centre lines are D − t apart. A pipe is one kinematic body whose reference point is on
// its axis at the tip level: the tip level of a pipe is always the y of its body, the axis its x.
// A wall is drawn one of two ways (pile.wall_model, a scene choice; both stay available):
//
//  - "capsule": ONE capsule of radius t/2 (world.hpp: one capsule per wall avoids double contacts at
//    segment joints) whose centre line runs from the pipe top down to t/2 above the tip, so that the
//    lowest point of the wall — the bottom of the end cap — is exactly at the tip level. Roles come
//    from the contact feature (engine.cpp contact_geometry): the cap at the bottom end is the tip, the
//    long sides are the inner and outer faces.
//  - "elements": the study's drawing ("1,281 segment elements representing the piles and joint pipes"):
//    a row of circular elements of radius r, pitch p apart, centred on the wall's centre line, the
//    lowest one's bottom at the tip level. The lowest tip_elements of each wall are its tip (the study's
//    "tip elements"), every contact on them counted; R_p_cap keeps the capsule's definition (contacts
//    below the lowest element's centre) for comparison. A contact on any other element is on the inner
//    face when the soil element's centre lies on the axis side of the wall's centre line, else on the
//    outer face. The inner faces are then r (not t/2) from the centre lines: the soil inside is
//    between x_axis ± ((D − t)/2 − r).
//
//     x_axis - D/2        x_axis + D/2
//        |<--- D --->|                  left wall: centre line x = x_axis - (D - t)/2, inner side +x
//        ||         ||                  right wall: centre line x = x_axis + (D - t)/2, inner side -x
//        ||  plug   ||  inner faces at x_axis ± ((D - t)/2 - half width of the drawn wall)
//        ()         ()  <- tip caps or tip elements; their lowest points at y = tip level
//
// Units: SI, per metre of out-of-plane thickness; every resistance is a force in N/m, upward
// (resisting the pile's downward motion) positive.
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/checkpoint.hpp"
#include "core/index.hpp"
#include "core/scene.hpp"
#include "core/world.hpp"

namespace pilebed {

// ---- layout -------------------------------------------------------------------------------------

// The inside of the chamber: the faces of the fixed boundary that the soil touches.
struct Chamber {
  double left = 0, right = 0, bottom = 0;  // m
  std::string source;                      // "boundary circles", "planes" or "soil extent"
  double width() const { return right - left; }
  double centre() const { return 0.5 * (left + right); }
};

// Derived from the World itself: the fixed circles (innermost faces of the leftmost and rightmost
// columns, top of the lowest row), else the plane walls, else the extent of the soil.
Chamber measure_chamber(const World& w);

// Mean height of the soil surface: the chamber width cut into columns of about two largest particle
// sizes, the highest element top in each column, averaged. m.
double measure_surface(const World& w, const Chamber& c);

enum class PipeRole : std::uint8_t { Single, Left, Centre, Right, Joint };
const char* to_string(PipeRole r);

struct Pipe {
  int pile = 0;            // index the resistances are booked to (Segment::pile, World::bpile)
  PipeRole role = PipeRole::Single;
  double x = 0;            // axis, m
  double diameter = 0;     // outer, m
  double thickness = 0;    // wall, m
  double length = 0;       // m
  bool elements = false;   // wall drawn as a row of elements (else one capsule per wall)
  double elem_radius = 0;  // m (elements)
  double elem_pitch = 0;   // m (elements)
  int tip_elements = 1;    // lowest elements of each wall that are its tip (elements)
  bool capsule_shaft = false;  // with elements: only the tip elements, the shaft a capsule per wall
  // Filled by add_piles: stable ids of the body and of the left and right wall segments (capsule), or
  // of the tip element of each wall, whose n_wall elements have consecutive ids going up (elements).
  int body = -1, seg_left = -1, seg_right = -1;
  int elem_left = -1, elem_right = -1, n_wall = 0;
  bool joint() const { return role == PipeRole::Joint; }
  // Centre line of each wall from the axis, the drawn wall's half width, the inside's half width.
  double wall_offset() const { return 0.5 * (diameter - thickness); }
  double wall_half_width() const { return elements ? elem_radius : 0.5 * thickness; }
  double inner_half_width() const {
    return elements && !capsule_shaft ? wall_offset() - elem_radius : 0.5 * diameter - thickness;
  }
  bool has_segments() const { return !elements || capsule_shaft; }
};

struct PileLayout {
  std::string kind = "single";  // "single" | "three"
  double diameter = 1.0, wall_thickness = 0.022, length = 12.0;  // main pipes, m
  double gap = 0.30;             // clear gap between neighbouring main pipes, m
  bool joints = false;
  std::string wall_model = "capsule";  // "capsule" | "elements" (pile.wall_model)
  double ring_margin = 0.10, ring_window = 0.25;  // m, the window of the ring/core measure (PileSpec)
  int material = -1;             // material index of the pipe walls ("pile")
  std::size_t reported = 0;      // index into pipes of the reported pile (single, or the centre pile)
  Chamber chamber;
  std::vector<Pipe> pipes;       // main pipes left to right (piles 0, 1, 2), then joints (3, 4)
};

// The smallest clear distance between the outermost outer face and a chamber side, in main-pipe
// diameters. Closer walls would see the chamber wall in their failure zone; 2 D is the common DEM
// calibration-chamber rule (the study's 20 m chamber leaves 9.5 D beside a single pile).
inline constexpr double kMinSideClearanceD = 2.0;

// From the scene's pile section: the single pipe at the chamber centre, or the three-pile row (pipes
// D + gap apart, joint pipes centred in each gap, all tips at one level, same length). `file` names
// the scene in errors. InputError on field "pile.layout" for a row that does not keep
// min_clearance_D · D from both sides (the message gives the limit and what the row needs), on
// "pile.joint_thickness" for a joint pipe with no inside, on "pile.element_radius" for elements that leave
// a pipe no inside.
PileLayout make_layout(const PileSpec& spec, const Chamber& chamber, int pile_material,
                       const std::string& file = "scene", double min_clearance_D = kMinSideClearanceD);

// Lowest tip level at which no wall of the layout overlaps a free soil element, plus a clearance of
// 1% of the diameter: an element can touch a wall only if it reaches above the wall's lowest point
// and lies within r + t/2 of its centre line horizontally, so the highest top among those is exact.
double clear_tip_level(const World& w, const PileLayout& layout);

// One kinematic body per pipe, with its two walls (material layout.material, tip at the bottom end,
// inner side towards the axis; capsules or rows of elements as the pipe says), tip at tip_y. Fills the ids in layout.pipes. The caller chooses
// tip_y (clear_tip_level: no initial overlap) and the velocity (set_pile_velocity).
void add_piles(World& w, PileLayout& layout, double tip_y);

// Sets the velocity of every body that moves with the piles: the pipes and their frozen plugs
// (kinematic bodies whose bpile is a pile of the layout). The spin is 0.
void set_pile_velocity(World& w, const PileLayout& layout, double vx, double vy);

// The tip level of pipe i now (its body's y), and its inner faces (x of the two faces).
double tip_level(const World& w, const Pipe& p);

// meta["piles"]: everything later stages need to rebuild the layout (body and segment ids included).
nlohmann::json layout_to_json(const PileLayout& layout);
// Checks the JSON and that the ids name kinematic bodies owning the right segments. InputError
// names `file` and the field under `where` (e.g. "/pilebed/stage/meta: piles").
PileLayout layout_from_json(const nlohmann::json& j, const World& w, const std::string& file,
                            const std::string& where = "/pilebed/stage/meta: piles");

// ---- measurement --------------------------------------------------------------------------------
//
// For pipe i with tip level y_t, inner faces x_l < x_r and top y_t + L:
//   S   = dynamic (free) soil bodies whose centroid lies strictly between the inner faces and in
//         y_t < y <= y_t + L: the soil inside the pipe above the tip level;
//   P   = the frozen plug of the pipe (kinematic bodies with elements and bpile = the pipe's pile);
//   A   = S ∪ P, the "above" side of the tip plane.
//
//   R_p        = −Σ f_y over wall contacts of role Tip (f = force on the soil element; the wall gets −f)
//   R_p_cap    = the part of R_p below the lowest point's centre of curvature (the capsule's end cap, the
//                lower half of the lowest element): the same as R_p for capsules
//   R_p_inside = the part of R_p from bodies of S (soil inside leaning on the inner side of a tip cap)
//   R_fi       = −Σ f_y over role InnerFace              (free soil only: plugs never touch walls)
//   R_fo       = −Σ f_y over role OuterFace, whole length
//   R_fe       = the part of R_fo whose contact point lies at most one diameter above the tip
//   W          = Σ_{b∈S} m_b |g|                          (free soil only)
//   R_plug     = Σ f_y on P from free soil, over all P's contacts (its base and its top)
//   R_s        = (R_fi + R_plug) + W
//   R_s_direct = Σ f_y on the A side of the element–element contacts between A and a body outside A
//                whose centroid is at or below y_t: the force the soil below carries across the tip
//                plane into the soil (and plug) above, upward positive.
//   R_t = (R_p + R_s) + R_fe, R_ps = R_p + R_s (the study's Table 2), total = R_p + R_fi + R_fo + R_plug
//   (every vertical soil force on the pipe and its plug: the driving resistance).
//   ring, core = the mean upward force carried across the horizontal lines of the window
//                [y_t − ring_window, y_t] by soil–soil contacts (free soil, fixed circles and plug; never a
//                wall contact): a contact whose branch (centre to centre) spans a height h of the window
//                adds (f_y on its upper element) · h / ring_window, to the ring when its contact point is
//                at |x − axis| in [D/2 − t − ring_margin, D/2 + ring_margin], to the core when nearer
//                the axis. ring / (ring + core) is the share of the load beneath the tip carried under the
//                wall, whatever the wall's drawing (the ring/core split of 2D DEM studies of open piles).
//   plug_length = height of the soil column inside above the tip: the mean, over columns about two
//                largest particle sizes wide across the inside (at least one), of the highest element top
//                of the bodies of S, minus y_t; 0 with S empty.
//
// Why R_s_direct checks R_s. Open pipe (P empty): S rests in static equilibrium under gravity (W, down),
// the inner faces (they push S down by R_fi, as S pushes them up by R_fi), the inner sides of the tip
// caps (R_p_inside, likewise) and the cut across the tip plane, so the cut carries
// R_s_direct = R_fi + W + R_p_inside = R_s + R_p_inside. Frozen plug: the free soil above the plug rests
// on it, F_top = R_fi + W + R_p_inside, and R_plug = F_base − F_top, so R_s = R_fi + R_plug + W and
// R_s_direct = F_base = R_s + R_p_inside again (the plug is held by the pile, not in equilibrium on its
// own, which is why A includes it). What is left of R_s_direct − (R_s + R_p_inside) is the inertia of S
// (and any contact of P with soil outside the pipe above the tip level): the quasi-static check,
// quasi_static(). R_p_inside stays in R_p: the caps are the tip, whichever side a particle leans on,
// and R_t counts every force once either way.
//
// Membership is by body centroid with half-open intervals, so every body is on exactly one side of
// the plane: a body whose centroid is exactly at y_t is below; a contact between two bodies on the
// same side never counts, wherever its contact point lies; a clump straddling the plane is wholly on
// the side of its centroid (the rigid clump's internal force cannot be measured, so the cut bends
// around it, and the balance above stays exact). Contacts with fixed circles count like soil below.
//
// Frozen plug: the plug is part of the pile, so its contacts with free soil are pile resistance. They
// are booked to R_s (the plug's base) through R_plug; W and R_fi are free soil only. In the index, whose
// R_s column is generated as R_fi + W, the R_fi column carries R_fi + R_plug (capacities()).
//
// Sums run in contact-key order (w.corder) and bodies in stable-id order: the same bits on any
// thread count and after any re-sort.
struct PileForces {
  int pile = 0;
  double tip_y = 0;                 // m
  double r_p = 0;                   // N/m
  double r_p_left = 0, r_p_right = 0;  // the two tip caps (study Fig. 5 tracks them)
  double r_p_inside = 0;               // part of r_p from soil inside the pipe above the tip level
  double r_fi = 0, w = 0, r_plug = 0, r_s = 0, r_s_direct = 0;
  double r_fe = 0, r_fo = 0;
  double r_t = 0, r_ps = 0, total = 0;
  double r_p_cap = 0;               // N/m
  double ring = 0, core = 0;        // N/m
  double plug_length = 0;           // m
  int n_inside = 0;                 // bodies in S
  double ring_share() const { return ring + core != 0 ? ring / (ring + core) : 0.0; }
};

// All pipes of the layout, in layout order, in one pass over the contacts.
std::vector<PileForces> measure_all(const World& w, const PileLayout& layout);
// One pipe, by pile index. Error if the layout has no such pile.
PileForces measure(const World& w, const PileLayout& layout, int pile);

// The quasi-static check: (R_s_direct − (R_s + R_p_inside)) / |R_s + R_p_inside|, 0 in statics.
double quasi_static(const PileForces& f);

// The vertical soil forces on the walls of each pipe (layout order): R_p, R_fi, R_fo as measure_all books
// them, for the driving record's averages (computed every step, so cheap: the walls' contacts only, kept
// in key order in `cache`, which is rebuilt when the contact list is). N/m.
struct WallForces {
  double r_p = 0, r_fi = 0, r_fo = 0;
};
struct WallContactCache {
  std::int64_t rebuilds = -1;
  std::size_t n_contacts = 0;
  std::vector<std::int32_t> contacts;  // wall contacts of the layout, key order
};
std::vector<WallForces> wall_forces(const World& w, const PileLayout& layout, WallContactCache& cache);

// Median longest extent of the free soil bodies (two-disc clumps: centre distance + both radii), m.
double median_particle_size(const World& w);

// How an open pile drove (Paikowsky & Whitman's reading of the incremental filling ratio): "plugged" for
// IFR <= 0.2, "coring" for IFR >= 0.8, else "partially plugged".
const char* plug_mode(double ifr);

// The plug measures of a driving record, rows of depth (m, increasing) and plug length (m):
// ifr_at: incremental filling ratio of row i, Δ plug length / Δ depth from row i − 1 (0 for row 0 or a
// row without penetration); plr_at: plug length ratio of row i, plug length / depth (0 while the depth
// is not positive); ifr_over_last: Δ plug length / Δ depth over the last `span` metres of penetration
// (from the last row back to the first row at least span shallower, else row 0).
double ifr_at(const std::vector<double>& depth, const std::vector<double>& plug, std::size_t i);
double plr_at(const std::vector<double>& depth, const std::vector<double>& plug, std::size_t i);
double ifr_over_last(const std::vector<double>& depth, const std::vector<double>& plug, double span);

// ---- frozen plug --------------------------------------------------------------------------------

struct FreezeResult {
  std::vector<std::vector<int>> bodies;  // per pipe (layout order): stable ids frozen
  int total = 0;
};

// The free soil bodies inside each pipe (centroid strictly between the inner faces, tip level < y <=
// tip level + height; height 0: up to the pipe top, the whole trapped plug) become kinematic bodies
// of that pile: same velocity, no spin, bpile = the pile, elements driven. The contact list is
// invalidated, so the next rebuild drops pile–plug and plug–plug contacts (engine: driven pairs do not
// touch) and retires their books. Their potential and kinetic energy leave the ledger's dynamic sums,
// so the caller prepares the world and resets the ledger before stepping (begin_cure does).
FreezeResult freeze_plug(World& w, const PileLayout& layout, double height);

// ---- stage phases ---------------------------------------------------------------------------------
//
// begin_* sets the world up for a phase (time step, velocities, ledger reference) and the stage state
// (meta, first record), and returns the number of steps and the after_step hook for run_steps /
// resume_or_start. The hook keeps nothing of its own: the constants it captures are recomputed the same
// by a resumed process, and what changes lives in the World and the StageState (run_loop.hpp).
// end_* closes the phase and summarises it. Records are series "p<pile>_<quantity>" (R_p, R_p_left,
// R_p_right, R_p_inside, R_fi, W, R_plug, R_s, R_s_direct, R_fe, R_fo, R_t, R_ps, total; N/m), the phase's abscissa
// and "step" (the world step, to line them up with the run loop's ledger rows "ledger_*").

struct Phase {
  std::int64_t steps = 0;
  std::function<void(World&, StageState&)> after_step;
};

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
Phase begin_install(World& w, PileLayout& layout, StageState& st, const PileSpec& spec, double surface_y,
                    const std::string& file = "scene");
// The checks of begin_install that need no World: a stage runs them before it opens its log and index row.
void check_install(const PileLayout& layout, const PileSpec& spec, double surface_y, const std::string& file = "scene");
// Stops the piles; final forces per pipe; meta["piles"]["tip_y_installed"].
std::vector<PileForces> end_install(World& w, const PileLayout& layout, StageState& st);

// Curing: with spec.plug == "frozen" the plug is frozen first (freeze_plug, meta["plug"]); then the piles
// are held at rest for spec.time, recording every record_every seconds ("time" since the hold began).
Phase begin_cure(World& w, const PileLayout& layout, StageState& st, const CureSpec& spec);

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
Phase begin_load(World& w, const PileLayout& layout, StageState& st, const LoadSpec& spec);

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
