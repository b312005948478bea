#pragma once
// Materials of the study and the material-pair table the contact loop reads (SPEC §2 "Materials from
// SPT N", study eqs. 1–5 and Table 1).
//
// Two ways to get the study's four materials (bearing layer, surface layer, boundary, pile):
//   - AsPublished: Table 1 verbatim. The default, because reproducing the study means using the numbers
//     it ran with, including the ones its own formulas do not give back (see format_table1_comparison).
//   - Derived: computed from N, ν, ρ and h with eqs. 1–5 (eq. 4 with the corrected sign).
//
// Units: SI, 2D, per metre of out-of-plane thickness. Springs N/m, dashpots N·s/m, velocities m/s.
//
// JSON form of a material set (what a scene embeds under "materials"; unknown keys are refused so that a
// typo never silently falls back to a default):
//
//   "materials": {
//     "source": "as_published" | "derived" | "explicit",    required
//     "cv": 0.8,                 derived only, optional: c_v of eq. 1
//     "damping_factor": 2.0,     derived only, optional: the 2 of eq. 5, c = factor·h·√(k m)
//     "materials": [ {...} ],    explicit only, required: full records, see below
//     "overrides": {             optional, any source
//       "surface_layer/pile": { "kn": 1e8, "friction_deg": 15 }
//     }
//   }
//
// An override is keyed "<name a>/<name b>" (order free, the pair is symmetric); each of kn, ks, cn, cs
// and one of mu | friction_deg may be given, the rest keep the default-rule value of that pair.
// A full material record ("explicit"):
//   { "name", "role": "soil"|"boundary"|"wall", "density", "stiffness_density", "element_mass",
//     "poisson", "spt_n", "h", "friction_deg", "vp", "vsd", "vs", "kn", "ks", "cn", "cs" }
// where spt_n, h, vp, vsd, vs may be null (not applicable, "–" in Table 1). mu is always tan(friction_deg).
// The contact law: "law" in a record or an override, "linear" (the default, the keys above) or another
// registered law (core/engine/contact_params.hpp) with its own keys instead of kn and cn: "hertz" reads
// "E" (the effective modulus E*, Pa) and "en" (the normal restitution), beside ks, cs and the friction.
// Two materials of one role must share a law (no default rule combines two); an override may change a
// pair's law, its fields then defaulting to the pair's where both laws read them.
// material_table_to_json writes the explicit form; reading it back gives the same table bit for bit.
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "core/engine/contact_params.hpp"

namespace pilebed {

// "Not applicable" in a material record (Table 1's "–"), e.g. the SPT N of the pile.
inline constexpr double kNotApplicable = std::numeric_limits<double>::quiet_NaN();

// One SPT-derived layer, the inputs of eqs. 1–5.
struct SoilSpec {
  std::string name;
  double density = 0;       // element density ρ_e, kg/m³: what the bed's element masses are made of
  double element_mass = 0;  // m of eq. 5, kg
  double poisson = 0;       // dynamic Poisson's ratio ν, -
  double spt_n = 0;         // SPT blow count N, -
  double h = 0;             // damping constant of eq. 5, - (1 = critical)
  double friction_deg = 0;  // interparticle friction angle φ, degrees
  // ρ of eq. 3. Kept apart from the element density because the study's surface layer uses an element
  // density of 8000 (its 2000 quadrupled to stand for 20 m of overburden) while its springs follow
  // ρ ≈ 2000. Unset: the springs use the element density.
  std::optional<double> stiffness_density;
};

struct DerivationOptions {
  double cv = 0.8;              // strain correction of eq. 1, V_SD = c_v V_s
  double damping_factor = 2.0;  // eq. 5 as printed: c = 2 h √(k m). Table 1 itself equals 1·h·√(k m).
};

enum class MaterialRole { Soil, Boundary, Wall };  // Wall: piles, joint pipes, any kinematic wall
enum class MaterialSource { AsPublished, Derived };

struct Material {
  std::string name;
  MaterialRole role = MaterialRole::Soil;
  double density = 0;            // element density, kg/m³
  double stiffness_density = 0;  // ρ used for the springs, kg/m³ (reporting)
  double element_mass = 0;       // kg
  double poisson = 0;            // -
  double spt_n = kNotApplicable;
  double h = kNotApplicable;
  double friction_deg = 0;
  // Velocities behind the springs, reporting only. vs is eq. 2 (80 N^(1/3)); vsd = c_v·vs is what
  // Table 1 prints under the heading V_s.
  double vp = kNotApplicable, vsd = kNotApplicable, vs = kNotApplicable;
  ContactParams p;  // the material against itself
};

// Eq. 2's range, 1 <= N <= 50, as the validator enforces it.
inline constexpr double kSptNMin = 1.0, kSptNMax = 50.0;

// tan φ. The one place degrees become a Coulomb coefficient, so that a value written and read back
// (friction_deg in JSON) produces the same bits.
double friction_coefficient(double friction_deg);

// Eqs. 1–5 for one layer. Throws InputError naming "<context>: <name>.<field>" and the allowed range
// for N outside [1, 50], ν outside (0, 0.5), non-positive densities or mass, h < 0, φ outside [0, 90),
// c_v <= 0 or a negative damping factor.
Material derive_material(const SoilSpec& spec, MaterialRole role = MaterialRole::Soil,
                         const DerivationOptions& opt = {}, const std::string& context = "materials");

// Study Table 1, rows in the order bearing_layer, surface_layer, boundary, pile.
std::vector<Material> table1_as_published();
// The SoilSpecs of the two layers as the derived variant uses them (ρ = 2640 for the bearing layer's
// springs, ρ = 2000 for the surface layer's; see SoilSpec::stiffness_density).
std::vector<SoilSpec> table1_soil_specs();
// The same four rows from eqs. 1–5: the layers derived, the boundary = bearing layer with springs ÷10,
// dashpots ×10 and φ = 5°, the pile = bearing-layer springs and dashpots with φ = 23°.
std::vector<Material> table1_derived(const DerivationOptions& opt = {});
std::vector<Material> table1(MaterialSource source, const DerivationOptions& opt = {});

const char* to_string(MaterialSource s);  // "as_published" | "derived"
const char* to_string(MaterialRole r);    // "soil" | "boundary" | "wall"
MaterialSource parse_material_source(std::string_view s, const std::string& file = "materials",
                                     const std::string& field = "materials.source");
MaterialRole parse_material_role(std::string_view s, const std::string& file = "materials",
                                 const std::string& field = "role");

// N materials and the dense N×N table of their pair parameters. pair() is what the contact loop calls,
// so it is an inline index into a flat array; everything else is cold.
//
// Default rule (SPEC §2): a boundary governs against anything (it is there to absorb whatever reaches
// the chamber wall, a pile driven to the floor included), a wall governs against soil; between two
// different materials of the same role: springs in series k = k1 k2/(k1 + k2), mean dashpots, the
// smaller friction angle; a material against itself: its own values. set_pair() overrides any pair.
class MaterialTable {
 public:
  MaterialTable() = default;
  explicit MaterialTable(std::vector<Material> materials);

  // Appends a material and fills its row and column by the default rule; returns its id.
  // Throws InputError for a duplicate name or invalid contact parameters.
  int add(Material m);

  int size() const { return static_cast<int>(materials_.size()); }
  const std::vector<Material>& materials() const { return materials_; }
  const Material& material(int id) const { return materials_.at(static_cast<std::size_t>(id)); }
  // Throws InputError listing the known names.
  int id(std::string_view name) const;
  const Material& material(std::string_view name) const { return material(id(name)); }

  const ContactParams& pair(int a, int b) const {
    return pairs_[static_cast<std::size_t>(a) * materials_.size() + static_cast<std::size_t>(b)];
  }
  // The dense row-major N×N array behind pair(), e.g. for World::set_materials(t.size(), t.pair_array()).
  const std::vector<ContactParams>& pair_array() const { return pairs_; }
  // Sets (a, b) and (b, a). Throws InputError for an unknown id/name or invalid parameters.
  void set_pair(int a, int b, const ContactParams& p);
  void set_pair(std::string_view a, std::string_view b, const ContactParams& p);
  bool is_overridden(int a, int b) const;

  static ContactParams default_pair(const Material& a, const Material& b);

 private:
  void check_id(int id) const;
  std::vector<Material> materials_;
  std::vector<ContactParams> pairs_;  // row-major N×N, symmetric
  std::vector<char> overridden_;      // N×N, symmetric
};

// The study's four materials as a table, for the given source.
MaterialTable make_table1(MaterialSource source, const DerivationOptions& opt = {});

// Plain-text table: per layer the derived V_p, V_SD, k_n, k_s, c_n, c_s beside Table 1 and the
// difference in %, then notes on what is and is not reproduced. A derived value "reproduces" the
// published one when rounding it to the printed significant digits gives the printed number.
std::string format_table1_comparison(const DerivationOptions& opt = {});
std::string format_table1_comparison(const std::vector<Material>& derived,
                                     const std::vector<Material>& published, const DerivationOptions& opt);
// Plain-text listing of every pair of a table (upper triangle), overrides marked.
std::string format_pair_table(const MaterialTable& t);

// JSON, in the form described at the top of this file. `file` names the source in error messages and
// `path` is the JSON path of the object ("materials" inside a scene).
nlohmann::json material_table_to_json(const MaterialTable& t);
MaterialTable material_table_from_json(const nlohmann::json& j, const std::string& file = "materials",
                                       const std::string& path = "materials");
// Parses text first; a syntax error is an InputError on field "<path>" with the parser's message.
MaterialTable material_table_from_json_text(const std::string& text, const std::string& file = "materials",
                                            const std::string& path = "materials");

}  // namespace pilebed
