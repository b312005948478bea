#pragma once
// Pile layouts (model): the open pipes of the 2D section, their placement as kinematic bodies and the
// frozen plug. The measurements are core/measure/pile_forces.hpp, the stage phases
// core/phases/pile_phases.hpp.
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
//  - "capsule_tip": the two drawings joined, one reading of "segment elements" with Table 1's 200 mm
//    pile element: each wall is a capsule of radius t/2 (as "capsule") down to the centre of the
//    highest of its tip_elements elements of radius r (as "elements", the lowest bottom at the tip
//    level), so the shaft is the thin plate and only the tip is wide. The capsule's end cap lies
//    inside that element (t/2 < r), so the tip is the elements' contacts, as with "elements"; a
//    contact on a capsule is on the inner or outer face by its feature, as with "capsule". The inside
//    is the shaft's, between x_axis ± (D/2 − t): soil above the tip elements is in the plug.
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
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/engine/world.hpp"
#include "core/model/scene.hpp"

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

// A main pipe's place in its row (make_layout: the only pipe is single; in a row the reported pipe is
// centre, the ends left and right, any pipe between them other), or a joint pipe.
enum class PipeRole : std::uint8_t { Single, Left, Centre, Right, Joint, Other };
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
  // With capsule_shaft: how far the tip elements' centres sit outward of the wall's centre line, m
  // (pile.tip_align "inner_face": r − t/2, their inner edge flush with the plate's inner face; else 0).
  double tip_shift = 0;
  // Filled by add_piles: stable ids of the body and of the left and right wall segments (capsule), or
  // of the tip element of each wall, whose n_wall elements have consecutive ids going up (elements;
  // with capsule_shaft both: n_wall = tip_elements elements and a capsule per wall).
  int body = -1, seg_left = -1, seg_right = -1;
  int elem_left = -1, elem_right = -1, n_wall = 0;
  bool joint() const { return role == PipeRole::Joint; }
  // Centre line of each wall from the axis, the drawn wall's half width, the inside's half width.
  double wall_offset() const { return 0.5 * (diameter - thickness); }
  // The widest drawn part of a wall (its tip, the lowest point): half its width.
  double wall_half_width() const { return elements ? elem_radius : 0.5 * thickness; }
  double inner_half_width() const {
    return elements && !capsule_shaft ? wall_offset() - elem_radius : 0.5 * diameter - thickness;
  }
  bool has_segments() const { return !elements || capsule_shaft; }
};

struct PileLayout {
  std::string kind = "single";  // pile.layout as given: "single", "three", "row<N>"
  double diameter = 1.0, wall_thickness = 0.022, length = 12.0;  // main pipes, m
  double gap = 0.30;             // clear gap between neighbouring main pipes, m
  bool joints = false;
  std::string wall_model = "capsule";  // "capsule" | "elements" | "capsule_tip" (pile.wall_model)
  double ring_margin = 0.10, ring_window = 0.25;  // m, the window of the ring/core measure (PileSpec)
  int material = -1;             // material index of the pipe walls ("pile")
  std::size_t reported = 0;      // index into pipes of the reported pile (the middle pipe; even rows: left of the two)
  Chamber chamber;
  std::vector<Pipe> pipes;       // N main pipes left to right (piles 0..N-1), then joints (N..2N-2)
};

// The smallest clear distance between the outermost outer face and a chamber side, in main-pipe
// diameters. Closer walls would see the chamber wall in their failure zone; 2 D is the common DEM
// calibration-chamber rule (the study's 20 m chamber leaves 9.5 D beside a single pile).
inline constexpr double kMinSideClearanceD = 2.0;

// From the scene's pile section: the row of N main pipes that pile.layout names (layout_pipe_count:
// "single" N = 1, "three" N = 3, "row<N>"), centred in the chamber, axes D + gap apart, all tips at one
// level, same length; main pipes are piles 0..N-1 left to right. With pile.joints and N >= 2, a joint pipe
// centred in each of the N - 1 gaps: piles N..2N-2 left to right. The reported pile is the middle pipe, of
// an even row the left of the two middle ones (N = 4: pile 1); roles as PipeRole says. `file` names the
// scene in errors. InputError on field "pile.layout" for a value that names no row, and for a row that does
// not keep min_clearance_D · D from both sides (the message gives the limit and what the row needs), on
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

// ---- far field ----------------------------------------------------------------------------------

// What freeze_far_field froze: how many bodies, and the box they are measured from.
struct FarFieldResult {
  int frozen = 0;
  double x0 = 0, x1 = 0, y0 = 0;  // the row's box: outer faces of the outermost pipes, from the lowest tip up
};

// Freezes the far field (numerics.freeze_far_field, cure and load): every free soil body whose elements
// all lie farther than `distance` from the pile row's box (x between the outer faces of the outermost
// pipes, y from the lowest tip up) becomes a fixed body, as a boundary circle is: no velocity, never
// integrated, and the engine computes no contact between two such bodies (their elements are driven).
// Contacts with the free soil stay and act as on a boundary. Bodies already fixed or driven are left.
// distance > 0; the contact list and forces are invalidated when anything was frozen (a distance that
// freezes nothing leaves the world's bits as they were). Off (not called) when the scene's distance is 0.
FarFieldResult freeze_far_field(World& w, const PileLayout& layout, double distance);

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

// ---- the live geometry of a pipe (shared by the layout, the measurements and the phases) ---------

// A pipe's body gives the axis and the tip level: inside between xl and xr, from tip to top.
struct PipeGeo {
  int slot = -1;
  double tip = 0, top = 0, xl = 0, xr = 0, d = 0;
  double axis = 0, off = 0;  // axis x; wall centre lines at axis ± off
};


// Error if the pipe has not been placed.
PipeGeo pipe_geo(const World& w, const Pipe& p);

// Pile index -> position in layout.pipes (-1: not a pile of this layout), and its lookup.
std::vector<int> pipe_of_pile(const PileLayout& layout);
int lookup(const std::vector<int>& pipe_of_pile, int pile);

inline bool inside_pipe(const PipeGeo& g, double x, double y, double ymax) {
  return x > g.xl && x < g.xr && y > g.tip && y <= ymax;
}

// The pipe (position in layout.pipes) whose body has stable id `id`, -1 for none: a pile layout has
// a handful of pipes, so a scan.
inline int pipe_of_body(const PileLayout& L, int id) {
  for (std::size_t i = 0; i < L.pipes.size(); ++i)
    if (L.pipes[i].body == id) return static_cast<int>(i);
  return -1;
}

// Element centre from its body's state: valid before the first sync too (add_body leaves the hot
// copies at the origin), and the same expression the engine uses, so the same bits.
inline void elem_xy(const World& w, int k, double& x, double& y) {
  const int b = w.ebody[k];
  x = w.bx[b] + (w.bc[b] * w.el_offset_x[k] - w.bs[b] * w.el_offset_y[k]);
  y = w.by[b] + (w.bs[b] * w.el_offset_x[k] + w.bc[b] * w.el_offset_y[k]);
}


}  // namespace pilebed
