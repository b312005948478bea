#pragma once
// The scene: every input of a pipeline run that is not a file (SPEC §3), read
// from JSON with command-line overrides. Defaults are the study scale (`paper`);
// workflows/scales/*.json override what a scale changes. Every stage reads the
// same scene file and uses its own section, so one digest (of the canonical
// JSON after overrides) names the inputs of a whole branch.
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace pilebed {

struct SimParams;

struct ChamberSpec {
  double width = 20.0;              // m (not printed in the study; 20 m gives its particle count)
  double bearing_thickness = 15.0;  // m, layer 2 (N = 50)
  double surface_thickness = 5.0;   // m, layer 1 (N = 10)
  double boundary_radius = 0.125;   // m, fixed circles along bottom and sides (study: 250 mm diameter)
  double wall_height = 0;           // m, height of the side boundary; 0: 1.25 × bed height
};

struct ParticleSpec {
  double size_min = 0.10;  // m, longest extent of a clump
  double size_max = 0.20;  // m
  // "union": mass, centroid and polar moment of the union of the two discs;
  // "element_sum": plain sum over the elements (the study's convention, it seems).
  std::string mass_convention = "union";
};

struct DepositSpec {
  double dt = 1e-5;                  // s
  double lift_thickness = 2.5;       // m of settled bed added per lift
  double settle_damping_ratio = 0.3; // contact damping ratio h used while depositing (statics do not depend on it)
  double max_unbalanced = 1e-2;      // settled: mean |net force| / mean |contact force| below this ...
  double max_mean_speed = 1e-3;      // ... and mean particle speed below this, m/s
  double max_time_per_lift = 5.0;    // s of simulated time before a lift is declared unsettled (error)
  double final_settle_time = 0.5;    // s, at least, after trimming the surface
  // Gap between placed particles and above the bed, m: more than the skin, so that a falling lift has no
  // contact candidates until it lands (0.021: 1.05 × the 0.02 m skin every bed so far was placed with; the
  // placement, hence the bed, depends on it, and no longer on the skin).
  double placement_gap = 0.021;
};

struct PileSpec {
  // The row of main pipes (layout_pipe_count): "single" (one pipe), "three" (three), "row<N>" (N, e.g. "row5").
  std::string layout = "single";
  double diameter = 1.0;             // m, outer
  double wall_thickness = 0.022;     // m
  double length = 12.0;              // m
  double gap = 0.30;                 // m, clear gap between neighbouring pipes of a row
  bool joints = true;                // joint pipes centred in each gap (rows of two pipes or more)
  double joint_diameter = 0.165;     // m
  double joint_thickness = 0.011;    // m
  double install_depth = 7.0;        // m below the bed surface, tip
  double install_speed = 3.5;        // m/s
  double dt = 1e-5;                  // s
  double record_every = 0.05;        // m of penetration between driving-record rows
  // How a wall is drawn (SPEC §2; results_schema/scene.md): "capsule", the steel plate itself (one capsule
  // of radius t/2 per wall), or "elements", the study's drawing: a row of circular elements along the wall's
  // centre line, element_radius and element_pitch apart; its lowest tip_elements are the tip. Defaults: a
  // 200 mm disc (Table 1's pile element mass, 247.1 kg at 7,870 kg/m³, is ρπ(0.1 m)²) every 64 mm (the
  // single pile's two tip elements are numbered 187 apart: 187 elements per 12 m wall).
  std::string wall_model = "elements";
  double element_radius = 0.10;      // m
  double element_pitch = 0.064;      // m, centre to centre along the wall
  int tip_elements = 1;              // lowest elements of each wall counted as its tip
  double joint_element_radius = 0.05;  // m; the joint's pitch is element_pitch scaled by the radius ratio
  // Choices the study's text leaves open, measured as a band (workflows/band.tsv; results_schema/scene.md):
  // tip_align "centre" puts the tip elements on the wall's centre line; "inner_face" (capsule_tip only)
  // moves them outward until their inner edge is flush with the plate's inner face (no inner ledge).
  // joint_length: a joint pipe that long, its tip at the row's tip level (0: pile.length); joint_elements:
  // that many elements per joint wall spread over its length (0: as many as joint pitch allows; more than
  // one, "elements" only; a pitch above two radii leaves gaps between them).
  std::string tip_align = "centre";
  double joint_length = 0;           // m
  int joint_elements = 0;
  // The load sharing beneath each tip, measured on soil–soil contacts (not on the wall): in a window
  // ring_window deep below the tip, the "ring" is |x − axis| in [D/2 − t − ring_margin, D/2 + ring_margin]
  // (beneath the wall, either drawing's footprint inside it), the "core" the soil nearer the axis.
  double ring_margin = 0.10;         // m
  double ring_window = 0.25;         // m
};

struct CureSpec {
  double time = 3.0;          // s held static
  double dt = 1e-5;           // s
  std::string plug = "open";  // "open" | "frozen"
  double plug_height = 0;     // m above the tip frozen into the pile; 0: the whole trapped plug
  double record_every = 1e-3; // s between tip-force samples
};

struct LoadSpec {
  double settlement = 0.1;    // m pushed further (0.1 D at D = 1 m)
  double rate = 0.3;          // m/s
  double dt = 1e-5;           // s
  double record_every = 1e-3; // m of settlement between records
};

// Numerical limits of every stage (SimParams): the guard's overlap limit and the time-step override.
// An impact's largest overlap is v·√(m/k_n) whatever the step (a contact-law matter, not dt), so the
// overlap limit, not dt, decides which driving speeds a bed can take: raise it only knowingly (the
// soft-contact model is far from a grain's stiffness beyond a fraction of its radius).
struct NumericsSpec {
  double max_overlap_ratio = 0.5;  // overlap / smaller radius that stops a run (SimParams::max_overlap_ratio)
  bool allow_unstable_dt = false;  // accept dt above dt_safety x the critical step (stability studies)
  int resort_every = 50;           // re-sort bodies spatially every N neighbour rebuilds (0: never); speed only
  double freeze_far_field = 0;     // m: cure and load freeze the soil beyond this distance from the row (0: off)
};

// The virtual biaxial test (pilebed-biaxial, core/phases/biaxial.hpp): a rectangular sample cut from one layer
// of a deposited bed, between four rigid frictionless walls; the platens strain-controlled, the side walls
// servo-controlled to the confining stress.
struct BiaxialSpec {
  std::string layer = "bearing";     // "bearing" | "surface": the bed layer the sample is cut from
  double sigma3 = 100e3;             // Pa, confining stress (per unit thickness: N/m per m of wall)
  double width_grains = 30;          // sample width in median grain sizes (the clump's longest extent)
  double height_grains = 60;         // sample height in median grain sizes
  double depth = 0;                  // m below the bed surface of the sample's centre; 0: the pile tip (pile.install_depth)
  double axial_strain = 0.15;        // axial strain at which shearing ends, -
  double strain_rate = 0;            // 1/s, axial; 0: derived from inertial_number at sigma3
  double inertial_number = 5e-4;     // the inertial number the derived strain rate gives at sigma3
  double max_inertial_number = 1e-3; // quasi-static criterion: a strain rate above it is refused ...
  bool allow_fast = false;           // ... unless this is set (rate studies only)
  double consolidation_time = 2.0;   // s of isotropic consolidation to sigma3 before shearing
  double consolidation_speed = 10;   // the walls' speed limit while consolidating, in shearing's (biaxial.hpp)
  double servo_fraction = 0.5;       // share of the stress error a servo update removes on rigid grains (biaxial.hpp)
  int servo_every = 10;              // steps between servo updates
  double servo_integral_updates = 4; // the servo's integral time, in updates (biaxial.hpp)
  double ramp_strain = 0.002;        // axial strain over which the platens come up to speed
  double wall_friction = 0;          // wall–grain Coulomb coefficient (0: frictionless platens)
  double record_every = 0.001;       // axial strain between records
  double dt = 0;                     // s; 0: the bed's deposition step
};

struct Scene {
  std::string name = "paper";
  std::uint64_t seed = 1;
  double gravity = 9.81;   // m/s²
  // m, Verlet skin: measured, not guessed (workflows/validation/bench/skin_paper.txt: on the study scale 0.01 and
  // 0.005 cost 12–31% less than 0.02 in installation and curing; trajectories identical to the bit)
  double skin = 0.01;
  nlohmann::json materials = nlohmann::json::object();  // see material_table_from_json (core/model/materials.hpp)
  ChamberSpec chamber;
  ParticleSpec particles;
  DepositSpec deposit;
  PileSpec pile;
  CureSpec cure;
  LoadSpec load;
  NumericsSpec numerics;
  BiaxialSpec biaxial;

  nlohmann::json canonical;  // the scene as read, overrides applied, defaults filled in
  std::string digest;        // of canonical.dump()
  std::string source;        // file it came from ("" for defaults)
};

// The values pile.wall_model takes (one list for the scene reader and the layouts read back), and
// whether `s` is one of them.
bool is_wall_model(const std::string& s);
inline constexpr const char* kWallModels = "\"capsule\", \"elements\" or \"capsule_tip\"";

// The scene's numerical settings into the world's parameters (every stage, before it steps): the limits
// of `numerics`, its re-sort cadence and the Verlet skin. The last two change the speed, not the answer: the
// bodies' bits are the same (only touching pairs carry force, and the sums skip no touching pair), the
// ledger's books differ by round-off (contacts retire at other rebuilds).
void apply_numerics(SimParams& p, const Scene& s);

// Reads a scene file (JSON; unknown keys are errors, so typos do not pass
// silently) and applies overrides "section.key=value" (value parsed as JSON,
// or taken as a string if it is not JSON). InputError names file and field.
Scene load_scene(const std::string& path, const std::vector<std::string>& overrides = {});
// Defaults plus overrides, no file.
Scene default_scene(const std::vector<std::string>& overrides = {});
// From JSON text (for tests); `name` labels errors.
Scene scene_from_json(const nlohmann::json& j, const std::string& name, const std::vector<std::string>& overrides = {});

nlohmann::json to_json(const Scene& s);

// pile.layout names a row of main pipes: "single" is one pipe, "three" three, "row<N>" N (a decimal N from 1
// to kMaxRowPipes without a leading zero: "row5"; "row1" and "row3" are the same rows as "single" and
// "three"). The number of main pipes, 0 for any other value. A value, not a closed list of names: a case of
// workflows/cases.tsv asks for a row in its one layout column.
inline constexpr int kMaxRowPipes = 99;
int layout_pipe_count(const std::string& layout);
inline constexpr const char* kPileLayouts =
    "\"single\", \"three\" or \"row<N>\" with N from 1 to 99 main pipes (e.g. \"row5\")";

}  // namespace pilebed
