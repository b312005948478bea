#pragma once
// Deposition (SPEC §1, §3): the consolidated two-layer bed that every later
// stage starts from, built by random dropping in lifts and settled to a stated
// equilibrium criterion.
//
// Geometry of the chamber (all heights absolute, y up, the same frame the
// later stages use):
//   - fixed boundary circles of radius r_b (material "boundary"), touching
//     their neighbours: a bottom row with centres on y = 0 from x = -r_b to
//     x = W + r_b, and two side columns with centres on x = -r_b and
//     x = W + r_b from y = 0 up to the wall top. The clear width is therefore
//     exactly chamber.width = W (faces at x = 0 and x = W);
//   - the bed base is y_base = r_b (the tops of the floor circles); the
//     nominal interface lies at y_base + bearing_thickness and the nominal
//     surface at y_base + bearing_thickness + surface_thickness;
//   - the side walls rise to y_base + wall_height (chamber.wall_height, 0:
//     1.25 × the bed height).
//
// One lift: particles placed without overlap in a band above the current bed,
// dropped under gravity and settled. Bearing-layer lifts (material
// "bearing_layer") fill up to the nominal interface, then surface-layer lifts
// ("surface_layer") up to the nominal surface plus one particle size; the
// particles whose centroid lies above the nominal surface are removed and the
// bed is settled once more for at least deposit.final_settle_time.
//
// Settling: contact dashpots at damping ratio deposit.settle_damping_ratio
// (a temporary pair table; the scene's table is back in place when the bed is
// returned), plus kinetic damping once a lift has landed (all dynamic bodies
// stopped whenever the bed's kinetic energy has passed a maximum; deposit_settle.cpp,
// settle(), says why dashpots alone leave the whole-bed vibration ringing for
// tens of seconds). Settled means SettleMeasure below the scene's limits.
//
// Determinism: every draw is a function of (seed, particle index, stream)
// (keyed, no generator state), every sum over bodies runs in stable-id order
// and every sum over contacts in key order, and the engine gives the same
// bits on any thread count. A run resumed from the state handed to
// DepositHooks::lift_done after lift k ends in exactly the bed an
// uninterrupted run reaches.
#include <cstdint>
#include <functional>
#include <limits>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/model/materials.hpp"
#include "core/model/scene.hpp"
#include "core/model/shape_fit.hpp"
#include "core/engine/world.hpp"

namespace pilebed {

// The equilibrium criterion, as measured at one step boundary (every few hundred steps; a lift is
// accepted when the criterion has held at every check for 20 ms, at least three checks, and no sooner
// than the free fall of its placement band).
//   unbalanced = mean over dynamic bodies of |F_contact + m g|
//                / mean over force-carrying contacts of |F_contact|
//   mean_speed = mean over dynamic bodies of |v| (centroid), m/s
// The *_lift values take the means over the particles of the current lift
// only (the denominator stays the whole bed's mean contact force): a lift of
// a few thousand particles on a deep bed would otherwise count as settled
// while it is still falling, its weight diluted by the bed below.
struct SettleMeasure {
  double unbalanced = std::numeric_limits<double>::infinity();
  double mean_speed = std::numeric_limits<double>::infinity();
  double unbalanced_lift = std::numeric_limits<double>::infinity();
  double mean_speed_lift = std::numeric_limits<double>::infinity();
  double mean_contact_force = 0;   // N (per m thickness)
  std::int64_t force_contacts = 0;  // contacts carrying a force
};

// One lift, or the final settle after trimming (layer "final").
struct LiftReport {
  int index = 0;
  std::string layer;                // "bearing" | "surface" | "final"
  std::int64_t particles = 0;       // added in this lift (final: removed by the trim)
  double target_top_y_m = 0;        // height the lift was sized to reach
  double band_top_y_m = 0;          // top of the placement band
  double min_time_s = 0;            // settle not accepted before this (free fall of the band, or final_settle_time)
  std::int64_t steps = 0;
  double time_s = 0;                // simulated time of this lift
  SettleMeasure settled;            // the criterion values when it was accepted
  // Kinetic damping (see deposit_settle.cpp, settle): active from this time on (the band's free fall; 0 for the
  // final settle); the energy it took out (booked as viscous dissipation) and how often it acted.
  double kinetic_damping_from_s = 0;
  double kinetic_damping_J = 0;
  std::int64_t kinetic_damping_events = 0;
  double top_mean_y_m = 0;          // measured bed top after the lift
};

struct LayerReport {
  std::string layer;                // "bearing" | "surface"
  std::string material;             // material name in the table
  int material_id = -1;
  double density_kg_m3 = 0;         // element density
  std::int64_t particles = 0, elements = 0;
  double mass_kg = 0;               // per m thickness
  double particle_area_m2 = 0;      // union area of the layer's clumps
  double bottom_y_m = 0;            // measured: y_base (bearing) or the bearing top (surface)
  double top_nominal_y_m = 0;
  double top_mean_y_m = 0, top_min_y_m = 0, top_max_y_m = 0;  // column profile of the layer's own particles
  double thickness_nominal_m = 0;
  double thickness_m = 0;           // top_mean - bottom
  // 1 - particle area / (W × thickness): the layer as a whole, its rough top
  // included (the column-top profile sits about a third of a particle above
  // the mean surface, so this reads a little high on thin layers).
  double porosity = 0;
  // 1 - particle area / window area in a window one particle size inside the
  // layer (walls, floor, interface, surface excluded), every clump clipped
  // exactly to the window; NaN when the layer is too thin for a window
  // taller than one particle size.
  double porosity_interior = std::numeric_limits<double>::quiet_NaN();
  // Coordination: element contacts carrying a force, per particle of this
  // layer. A soil–soil contact counts once at each of its two particles (so
  // a contact with the other layer counts here once), a soil–boundary contact
  // once at its particle. Two element contacts between the same two clumps
  // count twice: each constrains the clump pair. coordination_bodies counts
  // distinct touching neighbours (clumps or boundary circles) instead;
  // coordination_mechanical excludes rattlers (particles with fewer than two
  // contacts) from both numerator and denominator.
  double coordination = 0;
  double coordination_bodies = 0;
  double coordination_mechanical = 0;
  double rattler_fraction = 0;
  std::int64_t contacts_soil = 0;      // soil–soil element contacts with at least one side in this layer
  std::int64_t contacts_boundary = 0;  // soil–boundary contacts of this layer's particles
};

struct BedReport {
  // chamber
  double width_m = 0;               // clear width; faces at x = 0 and x = W
  double x_left_m = 0, x_right_m = 0;
  double base_y_m = 0;              // tops of the floor circles
  double wall_top_y_m = 0;
  double boundary_radius_m = 0;
  std::int64_t boundary_circles = 0;
  // heights
  double interface_nominal_y_m = 0, interface_y_m = 0;  // measured: bearing top profile mean
  double surface_nominal_y_m = 0;
  double surface_mean_y_m = 0, surface_min_y_m = 0, surface_max_y_m = 0;
  // material ids in the bed's pair table
  int material_bearing = -1, material_surface = -1, material_boundary = -1, material_pile = -1;
  std::string mass_convention;
  std::int64_t templates = 0;
  double size_min_m = 0, size_max_m = 0;
  LayerReport bearing, surface;
  std::int64_t particles = 0, elements = 0;  // soil, in the final bed
  std::int64_t trimmed = 0;
  std::int64_t contacts_soil_soil = 0, contacts_soil_boundary = 0;
  // criterion
  double max_unbalanced = 0, max_mean_speed_m_s = 0;
  SettleMeasure final_measure;
  double settle_damping_ratio = 0;
  double representative_mass_bearing_kg = 0, representative_mass_surface_kg = 0;
  std::vector<LiftReport> lifts;
  std::int64_t steps = 0;
  double time_s = 0, dt_s = 0, dt_crit_s = 0;
};

nlohmann::json to_json(const BedReport& r);
nlohmann::json to_json(const LiftReport& r);
LiftReport lift_report_from_json(const nlohmann::json& j);
// Several lines, for the run log.
std::string format_bed_report(const BedReport& r);

// The settle criterion of the current state; `lift_first_id` is the stable
// id of the first body of the current lift (bodies from there on are "the
// lift"; pass the body count for none). Sums in stable-id / key order.
SettleMeasure measure_settle(const World& w, std::int64_t lift_first_id);

// Measures a finished bed (porosity, coordination, heights, counts) into the
// chamber, layer and count fields of a report. `table` is the bed's material
// table; the lifts, criterion and timing fields are left as they are.
void measure_bed(const World& w, const Scene& scene, const MaterialTable& table, BedReport& r);

// The scene's material table: material_table_from_json(scene.materials), or
// Table 1 as published when the scene gives an empty "materials" object
// (material_table_from_json itself requires a "source" and refuses {}).
MaterialTable scene_material_table(const Scene& scene);

// Every template checked: finite offsets, positive radii, longest extent 1 (InputError naming the
// source and template). deposit_templates (core/io/shapes_io.hpp) reads them from a shapes file.
void check_templates(const std::vector<TwoDiscTemplate>& t, const std::string& source);

// Every check deposit_bed makes before it starts (scene values, materials, templates, the critical
// step), without building anything: a stage calls it before it opens its log and index row, so that bad
// input leaves no trace.
void validate_deposit(const Scene& scene, const std::vector<TwoDiscTemplate>& templates);

struct DepositHooks {
  // Progress lines (each lift's start and end, and a line every ~0.25 s of
  // simulated time while settling).
  std::function<void(const std::string&)> log;
  // After every completed lift, with the World and the state from which a
  // resumed run continues (pass both back in DepositResume).
  std::function<void(const World&, const nlohmann::json& state)> lift_done;
};

struct DepositResume {
  World world;
  nlohmann::json state;
};

// Builds and settles the bed. The returned World carries the scene's pair
// table (the settling table is temporary), its forces evaluated with that
// table, the ledger referenced at the start of deposition and evaluated at the
// end; steps and time count from 0. Throws InputError for scene or template
// values it cannot build from (naming scene.source and the field),
// SimulationError for a lift that is not settled within
// deposit.max_time_per_lift or a particle that leaves the chamber.
World deposit_bed(const Scene& scene, const std::vector<TwoDiscTemplate>& templates, std::uint64_t seed,
                  BedReport* report, const DepositHooks& hooks, const DepositResume* resume = nullptr);
World deposit_bed(const Scene& scene, const std::vector<TwoDiscTemplate>& templates, std::uint64_t seed,
                  BedReport* report = nullptr, const std::function<void(const std::string&)>& log = {});

// What a pile stage reads from a bed's meta["bed"] (to_json(BedReport)): the nominal surface height,
// key "surface_y" (m), and the material id of the pipe walls, key "material_ids.pile" (−1: the bed's table
// has no material of that name). InputError naming `file` and "/pilebed/stage/meta: bed.<key>" otherwise.
double bed_surface_y(const nlohmann::json& bed, const std::string& file);
int bed_pile_material(const nlohmann::json& bed, const std::string& file);

// The material table of the pile stages, set into w, and the pipe walls' material id. Deposition may settle
// the bed with extra damping (deposit.settle_damping_ratio); the pile tests run with the scene's own
// dashpots. The pile enters the world at installation, so every pair with a wall material (pile–soil
// friction, say) is the scene's; the pairs without one must have the bed's springs and friction for the
// scene's table to be taken, else the bed's is kept and a warning noted. Lines for the run log go to
// `notes`. InputError naming `file` for a pile id the bed's table does not have, or none named by a bed
// whose table is not the scene's size.
int resolve_pile_materials(World& w, const Scene& scene, const nlohmann::json& bed, const std::string& file,
                           std::vector<std::string>& notes);

}  // namespace pilebed
