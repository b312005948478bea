// Materials from SPT N (materials.hpp): the study's eqs. 1–5, the rows of its Table 1 (as published and
// derived), and the names of material sources and roles.
#include "core/model/materials.hpp"

#include <numbers>

#include "core/base/error.hpp"
#include "core/model/materials_parts.hpp"

namespace pilebed {

namespace {

using matparts::finite_positive;
using matparts::value_text;

std::string field_of(const std::string& name, const char* field) {
  return name.empty() ? std::string(field) : name + "." + field;
}

}  // namespace

double friction_coefficient(double friction_deg) { return std::tan(friction_deg * std::numbers::pi / 180.0); }

// ---------------------------------------------------------------------------------------------------
// Eqs. 1–5
// ---------------------------------------------------------------------------------------------------

Material derive_material(const SoilSpec& s, MaterialRole role, const DerivationOptions& opt,
                         const std::string& context) {
  auto bad = [&](const char* field, const std::string& expected, double got) {
    throw InputError(context, field_of(s.name, field), expected, value_text(got));
  };
  if (!finite_positive(s.density)) bad("density", "a density > 0 kg/m^3", s.density);
  const double rho_k = s.stiffness_density.value_or(s.density);
  if (!finite_positive(rho_k)) bad("stiffness_density", "a density > 0 kg/m^3", rho_k);
  if (!finite_positive(s.element_mass)) bad("element_mass", "a mass > 0 kg", s.element_mass);
  // ν = 0.5 is incompressible (V_p infinite); ν <= 0 is outside what eq. 4 was fitted for and would make
  // V_p/V_SD <= √2.
  if (!(s.poisson > 0 && s.poisson < 0.5)) bad("poisson", "0 < nu < 0.5", s.poisson);
  if (!(s.spt_n >= kSptNMin && s.spt_n <= kSptNMax))
    bad("spt_n", "1 <= N <= 50 (range of V_s = 80 N^(1/3), study eq. 2)", s.spt_n);
  if (!(std::isfinite(s.h) && s.h >= 0)) bad("h", "a damping constant h >= 0", s.h);
  if (!(s.friction_deg >= 0 && s.friction_deg < 90)) bad("friction_deg", "0 <= phi < 90 degrees", s.friction_deg);
  // Options belong to no layer: their field is named alone.
  if (!finite_positive(opt.cv)) throw InputError(context, "cv", "c_v > 0", value_text(opt.cv));
  if (!(std::isfinite(opt.damping_factor) && opt.damping_factor >= 0))
    throw InputError(context, "damping_factor", "a damping factor >= 0", value_text(opt.damping_factor));

  Material m;
  m.name = s.name;
  m.role = role;
  m.density = s.density;
  m.stiffness_density = rho_k;
  m.element_mass = s.element_mass;
  m.poisson = s.poisson;
  m.spt_n = s.spt_n;
  m.h = s.h;
  m.friction_deg = s.friction_deg;
  m.vs = 80.0 * std::cbrt(s.spt_n);  // eq. 2, m/s
  m.vsd = opt.cv * m.vs;              // eq. 1
  // Eq. 4 as printed, √(2(1−ν)/(1+2ν)), is below 1 for every ν > 0 (V_p < V_s is impossible in an
  // elastic solid) and gives 192 / 105 m/s for Table 1's rows. The elastic relation
  // V_p/V_s = √(2(1−ν)/(1−2ν)) gives the tabulated 578 / 457 m/s, so the sign is a misprint.
  m.vp = m.vsd * std::sqrt(2.0 * (1.0 - s.poisson) / (1.0 - 2.0 * s.poisson));
  // Eq. 3 (Hakuno): ρV² is a modulus in Pa; per metre of thickness the contact spring π ρ V²/4 is in N/m
  // and independent of the element size.
  const double quarter_pi = std::numbers::pi / 4.0;
  m.p.kn = quarter_pi * rho_k * m.vp * m.vp;
  m.p.ks = quarter_pi * rho_k * m.vsd * m.vsd;
  // Eq. 5: c = 2 h √(k m), with h the fraction of critical damping of one element on one spring.
  m.p.cn = opt.damping_factor * s.h * std::sqrt(m.p.kn * s.element_mass);
  m.p.cs = opt.damping_factor * s.h * std::sqrt(m.p.ks * s.element_mass);
  m.p.mu = friction_coefficient(s.friction_deg);
  return m;
}

// ---------------------------------------------------------------------------------------------------
// Table 1
// ---------------------------------------------------------------------------------------------------

std::vector<Material> table1_as_published() {
  auto row = [](std::string name, MaterialRole role, double rho, double rho_k, double m, double nu, double n,
                double h, double vp, double vsd, double kn, double ks, double cn, double cs, double phi) {
    Material r;
    r.name = std::move(name);
    r.role = role;
    r.density = rho;
    r.stiffness_density = rho_k;
    r.element_mass = m;
    r.poisson = nu;
    r.spt_n = n;
    r.h = h;
    r.friction_deg = phi;
    r.vp = vp;
    r.vsd = vsd;  // Table 1's "V_s" column (see vsd in Material)
    r.p = ContactParams{kn, ks, cn, cs, friction_coefficient(phi)};
    return r;
  };
  const double na = kNotApplicable;
  // stiffness_density is not printed in Table 1: it is the ρ the printed springs imply (SPEC §2), i.e.
  // 2640 for the bearing layer and, through it, boundary and pile, and ≈ 2000 for the surface layer.
  return {
      row("bearing_layer", MaterialRole::Soil, 2640, 2640, 82.9, 0.40, 50, 0.002, 578, 236, 6.9e8, 1.2e8, 4.8e2,
          2.0e2, 23),
      row("surface_layer", MaterialRole::Soil, 8000, 2000, 251.2, 0.45, 10, 0.002, 457, 138, 3.3e8, 3.0e7, 3.8e2,
          1.1e2, 20),
      row("boundary", MaterialRole::Boundary, 2640, 2640, 82.9, 0.40, na, na, na, na, 6.9e7, 1.2e7, 4.8e3, 2.0e3, 5),
      row("pile", MaterialRole::Wall, 7870, 2640, 247.1, 0.30, na, 0.002, 578, 236, 6.9e8, 1.2e8, 4.8e2, 2.0e2, 23),
  };
}

std::vector<SoilSpec> table1_soil_specs() {
  return {
      SoilSpec{"bearing_layer", 2640, 82.9, 0.40, 50, 0.002, 23, 2640.0},
      // Element density 8000 (masses, overburden), springs from ρ = 2000 as the published springs imply.
      SoilSpec{"surface_layer", 8000, 251.2, 0.45, 10, 0.002, 20, 2000.0},
  };
}

std::vector<Material> table1_derived(const DerivationOptions& opt) {
  const auto specs = table1_soil_specs();
  Material bearing = derive_material(specs[0], MaterialRole::Soil, opt);
  Material surface = derive_material(specs[1], MaterialRole::Soil, opt);

  // Boundary (study §2.4): bearing-layer material with springs one order down and dashpots one order up
  // "to simulate boundary absorption"; φ = 5° from Table 1. N, h and the velocities are "–" there.
  Material boundary = bearing;
  boundary.name = "boundary";
  boundary.role = MaterialRole::Boundary;
  boundary.spt_n = boundary.h = boundary.vp = boundary.vsd = boundary.vs = kNotApplicable;
  boundary.p.kn /= 10;
  boundary.p.ks /= 10;
  boundary.p.cn *= 10;
  boundary.p.cs *= 10;
  boundary.friction_deg = 5;
  boundary.p.mu = friction_coefficient(5);

  // Pile: "much stiffer, used the same parameters as the bearing layer to avoid numerical artifacts".
  // Its own density, mass and ν (steel) are kept for reporting and enter no spring or dashpot.
  Material pile = bearing;
  pile.name = "pile";
  pile.role = MaterialRole::Wall;
  pile.density = 7870;
  pile.element_mass = 247.1;
  pile.poisson = 0.30;
  pile.spt_n = kNotApplicable;
  pile.vs = kNotApplicable;
  pile.friction_deg = 23;
  pile.p.mu = friction_coefficient(23);

  return {bearing, surface, boundary, pile};
}

std::vector<Material> table1(MaterialSource source, const DerivationOptions& opt) {
  return source == MaterialSource::AsPublished ? table1_as_published() : table1_derived(opt);
}

MaterialTable make_table1(MaterialSource source, const DerivationOptions& opt) {
  return MaterialTable(table1(source, opt));
}

const char* to_string(MaterialSource s) { return s == MaterialSource::AsPublished ? "as_published" : "derived"; }

const char* to_string(MaterialRole r) {
  switch (r) {
    case MaterialRole::Soil: return "soil";
    case MaterialRole::Boundary: return "boundary";
    case MaterialRole::Wall: return "wall";
  }
  return "?";
}

MaterialSource parse_material_source(std::string_view s, const std::string& file, const std::string& field) {
  if (s == "as_published") return MaterialSource::AsPublished;
  if (s == "derived") return MaterialSource::Derived;
  throw InputError(file, field, "\"as_published\" or \"derived\"", "\"" + std::string(s) + "\"");
}

MaterialRole parse_material_role(std::string_view s, const std::string& file, const std::string& field) {
  if (s == "soil") return MaterialRole::Soil;
  if (s == "boundary") return MaterialRole::Boundary;
  if (s == "wall") return MaterialRole::Wall;
  throw InputError(file, field, "\"soil\", \"boundary\" or \"wall\"", "\"" + std::string(s) + "\"");
}

}  // namespace pilebed
