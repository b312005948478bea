#include "core/model/materials.hpp"

#include <algorithm>
#include <cstdio>
#include <numbers>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/base/format.hpp"

namespace pilebed {

namespace {

std::string value_text(double v) {
  if (std::isnan(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}


std::string field_of(const std::string& name, const char* field) {
  return name.empty() ? std::string(field) : name + "." + field;
}

bool finite_positive(double v) { return std::isfinite(v) && v > 0; }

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

// ---------------------------------------------------------------------------------------------------
// MaterialTable
// ---------------------------------------------------------------------------------------------------

namespace {

void check_params(const ContactParams& p, const std::string& file, const std::string& prefix) {
  auto bad = [&](const char* f, const char* expected, double got) {
    throw InputError(file, prefix + "." + f, expected, value_text(got));
  };
  // kn > 0: a zero normal spring lets elements pass through each other and makes the critical step
  // infinite; ks = 0 (frictionless spring) is allowed.
  if (!finite_positive(p.kn)) bad("kn", "a normal spring > 0 N/m", p.kn);
  if (!(std::isfinite(p.ks) && p.ks >= 0)) bad("ks", "a tangential spring >= 0 N/m", p.ks);
  if (!(std::isfinite(p.cn) && p.cn >= 0)) bad("cn", "a normal dashpot >= 0 N*s/m", p.cn);
  if (!(std::isfinite(p.cs) && p.cs >= 0)) bad("cs", "a tangential dashpot >= 0 N*s/m", p.cs);
  if (!(std::isfinite(p.mu) && p.mu >= 0)) bad("mu", "a friction coefficient >= 0", p.mu);
}

int role_rank(MaterialRole r) {
  switch (r) {
    case MaterialRole::Soil: return 0;
    case MaterialRole::Wall: return 1;
    case MaterialRole::Boundary: return 2;
  }
  return 0;
}

double series(double a, double b) { return a + b > 0 ? a * b / (a + b) : 0.0; }

}  // namespace

MaterialTable::MaterialTable(std::vector<Material> materials) {
  for (auto& m : materials) add(std::move(m));
}

int MaterialTable::add(Material m) {
  if (m.name.empty()) throw InputError("material table", "name", "a non-empty material name", "\"\"");
  if (std::any_of(materials_.begin(), materials_.end(), [&](const Material& o) { return o.name == m.name; }))
    throw InputError("material table", m.name, "a material name used once", "a duplicate");
  check_params(m.p, "material table", m.name);
  if (!(m.friction_deg >= 0 && m.friction_deg < 90))
    throw InputError("material table", m.name + ".friction_deg", "0 <= phi < 90 degrees", value_text(m.friction_deg));
  // One source of truth for friction: the angle. A record whose mu disagrees would not survive a JSON
  // round trip (the JSON form stores the angle only).
  if (m.p.mu != friction_coefficient(m.friction_deg))
    throw InputError("material table", m.name + ".mu", "tan(friction_deg) = " + value_text(friction_coefficient(m.friction_deg)),
                     value_text(m.p.mu));

  const std::size_t n = materials_.size(), n1 = n + 1;
  std::vector<ContactParams> pairs(n1 * n1);
  std::vector<char> over(n1 * n1, 0);
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = 0; j < n; ++j) {
      pairs[i * n1 + j] = pairs_[i * n + j];
      over[i * n1 + j] = overridden_[i * n + j];
    }
  for (std::size_t i = 0; i < n; ++i) pairs[i * n1 + n] = pairs[n * n1 + i] = default_pair(materials_[i], m);
  pairs[n * n1 + n] = m.p;
  materials_.push_back(std::move(m));
  pairs_ = std::move(pairs);
  overridden_ = std::move(over);
  return static_cast<int>(n);
}

int MaterialTable::id(std::string_view name) const {
  for (std::size_t i = 0; i < materials_.size(); ++i)
    if (materials_[i].name == name) return static_cast<int>(i);
  std::string known;
  for (const auto& m : materials_) known += (known.empty() ? "" : ", ") + m.name;
  throw InputError("material table", "material name", "one of: " + (known.empty() ? "(none)" : known),
                   "\"" + std::string(name) + "\"");
}

void MaterialTable::check_id(int id) const {
  if (id < 0 || id >= size())
    throw InputError("material table", "material id", "0 <= id < " + std::to_string(size()), std::to_string(id));
}

void MaterialTable::set_pair(int a, int b, const ContactParams& p) {
  check_id(a);
  check_id(b);
  check_params(p, "material table", "pair " + materials_[a].name + "/" + materials_[b].name);
  const std::size_t n = materials_.size(), ua = static_cast<std::size_t>(a), ub = static_cast<std::size_t>(b);
  pairs_[ua * n + ub] = pairs_[ub * n + ua] = p;
  overridden_[ua * n + ub] = overridden_[ub * n + ua] = 1;
}

void MaterialTable::set_pair(std::string_view a, std::string_view b, const ContactParams& p) {
  set_pair(id(a), id(b), p);
}

bool MaterialTable::is_overridden(int a, int b) const {
  check_id(a);
  check_id(b);
  return overridden_[static_cast<std::size_t>(a) * materials_.size() + static_cast<std::size_t>(b)] != 0;
}

ContactParams MaterialTable::default_pair(const Material& a, const Material& b) {
  if (a.name == b.name) return a.p;
  const int ra = role_rank(a.role), rb = role_rank(b.role);
  if (ra != rb) return ra > rb ? a.p : b.p;
  // Two different materials of one role (in practice two soil layers). Series springs: the contact
  // is the two elements' compliances one after the other. Mean dashpots and min friction follow SPEC.
  // Note: this gives k/2 for two layers of equal stiffness, while a layer against itself keeps k.
  ContactParams p;
  p.kn = series(a.p.kn, b.p.kn);
  p.ks = series(a.p.ks, b.p.ks);
  p.cn = 0.5 * (a.p.cn + b.p.cn);
  p.cs = 0.5 * (a.p.cs + b.p.cs);
  // tan is increasing on [0, 90°), so the smaller angle is the smaller coefficient.
  p.mu = std::min(a.p.mu, b.p.mu);
  return p;
}

// ---------------------------------------------------------------------------------------------------
// Comparison with Table 1
// ---------------------------------------------------------------------------------------------------

namespace {

// The published value rounded to `digits` significant figures; a derived value reproduces it when it
// rounds to the same number. Table 1 prints velocities to 3 and springs/dashpots to 2 figures, so a
// relative difference up to ~5% can still be a reproduction (1.15e8 prints as 1.2e8).
bool rounds_to(double derived, double published, int digits) {
  if (!(std::isfinite(derived) && std::isfinite(published)) || derived <= 0) return false;
  const double e = std::floor(std::log10(derived));
  const double scale = std::pow(10.0, digits - 1 - e);
  const double r = std::round(derived * scale) / scale;
  return std::fabs(r - published) <= 1e-9 * std::fabs(published);
}

std::string cell(double v, const char* f) { return std::isnan(v) ? std::string("-") : fmt(f, v); }

std::string pad(const std::string& s, std::size_t w, bool right) {
  if (s.size() >= w) return s;
  return right ? std::string(w - s.size(), ' ') + s : s + std::string(w - s.size(), ' ');
}

}  // namespace

std::string format_table1_comparison(const DerivationOptions& opt) {
  return format_table1_comparison(table1_derived(opt), table1_as_published(), opt);
}

std::string format_table1_comparison(const std::vector<Material>& derived, const std::vector<Material>& published,
                                     const DerivationOptions& opt) {
  std::ostringstream o;
  o << "Table 1 of the study against its eqs. 1-5 (c_v = " << fmt("%.2f", opt.cv) << ", eq. 4 with (1 - 2 nu), "
    << "eq. 5 as c = " << fmt("%.3g", opt.damping_factor) << " h sqrt(k m))\n";
  o << "'yes': the derived value rounded to Table 1's printed figures gives the printed number.\n\n";

  struct Q {
    const char* name;
    const char* unit;
    double Material::*field;       // velocity fields
    double ContactParams::*param;  // or contact parameters
    int digits;
    const char* f;
  };
  const Q qs[] = {
      {"V_p", "m/s", &Material::vp, nullptr, 3, "%.1f"},
      {"V_SD", "m/s", &Material::vsd, nullptr, 3, "%.1f"},
      {"k_n", "N/m", nullptr, &ContactParams::kn, 2, "%.3e"},
      {"k_s", "N/m", nullptr, &ContactParams::ks, 2, "%.3e"},
      {"c_n", "N*s/m", nullptr, &ContactParams::cn, 2, "%.3e"},
      {"c_s", "N*s/m", nullptr, &ContactParams::cs, 2, "%.3e"},
  };
  const std::size_t w[] = {15, 6, 7, 11, 10, 9, 11};
  const char* head[] = {"layer", "qty", "unit", "derived", "Table 1", "diff %", "reproduced"};
  for (int i = 0; i < 7; ++i) o << (i < 6 ? pad(head[i], w[i], i >= 3) + "  " : std::string(head[i]) + "\n");
  std::size_t total = 0;
  for (auto x : w) total += x + 2;
  o << std::string(total - 2, '-') << "\n";

  // Per layer, the quantities that are / are not reproduced, for the summary lines.
  std::vector<std::pair<std::string, std::string>> reproduced, not_reproduced;
  for (std::size_t r = 0; r < derived.size() && r < published.size(); ++r) {
    const Material& d = derived[r];
    const Material& p = published[r];
    bool first = true;
    for (const Q& q : qs) {
      const double dv = q.field ? d.*(q.field) : d.p.*(q.param);
      const double pv = q.field ? p.*(q.field) : p.p.*(q.param);
      if (std::isnan(dv) && std::isnan(pv)) continue;  // "–" in Table 1 and nothing derived
      const bool both = !std::isnan(dv) && !std::isnan(pv);
      const bool ok = both && rounds_to(dv, pv, q.digits);
      const std::string pub = std::isnan(pv) ? "-" : fmt(q.digits == 3 ? "%.0f" : "%.1e", pv);
      const std::string diff = both ? fmt("%+.1f", 100.0 * (dv - pv) / pv) : "";
      const std::string cells[] = {first ? d.name : "", q.name, q.unit, cell(dv, q.f), pub, diff,
                                   both ? (ok ? "yes" : "NO") : ""};
      for (int i = 0; i < 7; ++i) o << (i < 6 ? pad(cells[i], w[i], i >= 3) + "  " : cells[i] + "\n");
      if (both) {
        auto& list = ok ? reproduced : not_reproduced;
        if (list.empty() || list.back().first != d.name) list.emplace_back(d.name, "");
        list.back().second += (list.back().second.empty() ? "" : " ") + std::string(q.name);
      }
      first = false;
    }
  }

  auto join = [](const std::vector<std::pair<std::string, std::string>>& v) {
    std::string s;
    for (const auto& [layer, names] : v) s += (s.empty() ? "" : "; ") + layer + " " + names;
    return s.empty() ? std::string("(none)") : s;
  };
  o << "\nReproduced: " << join(reproduced) << "\nNot reproduced: " << join(not_reproduced) << "\n";

  // Notes, with the numbers worked out from the same specs the derived rows use. They are about the
  // study's four rows, so they are left out for any other pair of tables.
  if (published.size() != 4 || derived.size() != 4) return o.str();
  const auto specs = table1_soil_specs();
  const SoilSpec& b = specs[0];
  const SoilSpec& s = specs[1];
  const double quarter_pi = std::numbers::pi / 4.0;
  auto vsd_of = [&](double n) { return opt.cv * 80.0 * std::cbrt(n); };
  auto vp_printed = [&](double n, double nu) { return vsd_of(n) * std::sqrt(2 * (1 - nu) / (1 + 2 * nu)); };
  auto vp_elastic = [&](double n, double nu) { return vsd_of(n) * std::sqrt(2 * (1 - nu) / (1 - 2 * nu)); };
  const Material pb = published[0], ps = published[1];
  const Material db = derive_material(b, MaterialRole::Soil, opt);
  const Material ds = derive_material(s, MaterialRole::Soil, opt);
  const double hb = b.h, hs = s.h;

  o << "\nNotes\n";
  o << "1. Eq. 4 is printed as sqrt(2(1-nu)/(1+2nu)); that gives V_p = " << fmt("%.1f", vp_printed(b.spt_n, b.poisson))
    << " / " << fmt("%.1f", vp_printed(s.spt_n, s.poisson)) << " m/s (bearing / surface),\n"
    << "   below V_SD, which no elastic solid allows. With (1-2nu): " << fmt("%.1f", vp_elastic(b.spt_n, b.poisson)) << " / "
    << fmt("%.1f", vp_elastic(s.spt_n, s.poisson)) << " m/s against the printed\n   578 / 457. The (1-2nu) form is used.\n";
  o << "2. The column headed V_s holds V_SD = c_v 80 N^(1/3): bearing 80 * 50^(1/3) = "
    << fmt("%.1f", 80 * std::cbrt(b.spt_n)) << ", times " << fmt("%.1f", opt.cv) << " = "
    << fmt("%.1f", vsd_of(b.spt_n)) << " (printed 236);\n   surface " << fmt("%.1f", 80 * std::cbrt(s.spt_n))
    << " -> " << fmt("%.1f", vsd_of(s.spt_n)) << " (printed 138).\n";
  o << "3. Table 1 gives nu = 0.40 to the bearing and 0.45 to the surface layer; the text says the reverse, which\n"
    << "   would give V_p = " << fmt("%.1f", vp_elastic(b.spt_n, s.poisson)) << " / "
    << fmt("%.1f", vp_elastic(s.spt_n, b.poisson)) << " m/s. The table reproduces its own velocities and is followed.\n";
  o << "4. Springs: the bearing layer's follow from rho = " << value_text(b.stiffness_density.value_or(b.density))
    << ". The surface layer's printed springs imply\n   rho = "
    << fmt("%.0f", ps.p.kn / (quarter_pi * ds.vp * ds.vp)) << " (from k_n) / "
    << fmt("%.0f", ps.p.ks / (quarter_pi * ds.vsd * ds.vsd)) << " (from k_s), not the element density "
    << value_text(s.density) << " (the 2000 quadrupled for 20 m of\n   overburden), which would give k_n = "
    << fmt("%.2e", quarter_pi * s.density * ds.vp * ds.vp) << ", k_s = " << fmt("%.2e", quarter_pi * s.density * ds.vsd * ds.vsd)
    << ".\n   The derived set uses rho = " << value_text(s.stiffness_density.value_or(s.density))
    << " for the surface springs and " << value_text(s.density) << " for its element masses.\n";
  o << "5. Dashpots: the bearing layer's printed 4.8e2 / 2.0e2 equal h sqrt(k m) = "
    << fmt("%.1f", hb * std::sqrt(db.p.kn * b.element_mass)) << " / " << fmt("%.1f", hb * std::sqrt(db.p.ks * b.element_mass))
    << " with m = " << value_text(b.element_mass) << ",\n   i.e. eq. 5 without its factor 2 (or h = 0.001). Eq. 5 as printed, 2 h sqrt(k m), gives "
    << fmt("%.1f", 2 * hb * std::sqrt(db.p.kn * b.element_mass)) << " / "
    << fmt("%.1f", 2 * hb * std::sqrt(db.p.ks * b.element_mass)) << ".\n   The derived rows use factor "
    << fmt("%.3g", opt.damping_factor) << " (DerivationOptions::damping_factor = 1 reproduces the table).\n";
  o << "6. The surface layer's printed 3.8e2 / 1.1e2 match no combination of the printed k, m and h:\n"
    << "   h sqrt(k m) with m = " << value_text(s.element_mass) << " gives " << fmt("%.1f", hs * std::sqrt(ps.p.kn * s.element_mass))
    << " / " << fmt("%.1f", hs * std::sqrt(ps.p.ks * s.element_mass)) << ", 2 h sqrt(k m) "
    << fmt("%.1f", 2 * hs * std::sqrt(ps.p.kn * s.element_mass)) << " / "
    << fmt("%.1f", 2 * hs * std::sqrt(ps.p.ks * s.element_mass)) << "; the masses they imply with\n"
    << "   c = h sqrt(k m) are " << fmt("%.1f", std::pow(ps.p.cn / hs, 2) / ps.p.kn) << " kg (c_n) and "
    << fmt("%.1f", std::pow(ps.p.cs / hs, 2) / ps.p.ks) << " kg (c_s), which disagree with each other and with "
    << value_text(s.element_mass) << " kg.\n";
  o << "7. Boundary: Table 1 is the bearing layer with springs /10 and dashpots x10 (study 2.4), phi = 5 deg.\n"
    << "   Pile: the bearing layer's springs and dashpots, phi = 23 deg; its rho = 7870, m = 247.1, nu = 0.30 enter\n"
    << "   no spring or dashpot.\n";
  auto diameter_mm = [](double m, double rho) { return 2000.0 * std::sqrt(m / (rho * std::numbers::pi)); };
  o << "8. Every element mass in Table 1 is that of a disc of about 200 mm (rho pi d^2/4 x 1 m):\n   bearing "
    << fmt("%.0f", diameter_mm(pb.element_mass, pb.density)) << " mm, surface "
    << fmt("%.0f", diameter_mm(ps.element_mass, ps.density)) << " mm, boundary "
    << fmt("%.0f", diameter_mm(published[2].element_mass, published[2].density)) << " mm, pile "
    << fmt("%.0f", diameter_mm(published[3].element_mass, published[3].density)) << " mm (the largest particle size;\n"
    << "   the study's 2.4 also says 200 mm boundary elements, its 2.3 says 250 mm).\n";
  return o.str();
}

std::string format_pair_table(const MaterialTable& t) {
  std::ostringstream o;
  o << pad("pair", 30, false) << "  " << pad("k_n N/m", 10, true) << "  " << pad("k_s N/m", 10, true) << "  "
    << pad("c_n N*s/m", 10, true) << "  " << pad("c_s N*s/m", 10, true) << "  " << pad("mu", 7, true) << "  "
    << pad("phi deg", 7, true) << "\n";
  for (int a = 0; a < t.size(); ++a)
    for (int b = a; b < t.size(); ++b) {
      const ContactParams& p = t.pair(a, b);
      o << pad(t.material(a).name + " / " + t.material(b).name, 30, false) << "  " << pad(fmt("%.3e", p.kn), 10, true)
        << "  " << pad(fmt("%.3e", p.ks), 10, true) << "  " << pad(fmt("%.3e", p.cn), 10, true) << "  "
        << pad(fmt("%.3e", p.cs), 10, true) << "  " << pad(fmt("%.4f", p.mu), 7, true) << "  "
        << pad(fmt("%.2f", std::atan(p.mu) * 180.0 / std::numbers::pi), 7, true)
        << (t.is_overridden(a, b) ? "  override" : "") << "\n";
    }
  return o.str();
}

// ---------------------------------------------------------------------------------------------------
// JSON
// ---------------------------------------------------------------------------------------------------

namespace {

using nlohmann::json;

json number_or_null(double v) { return std::isnan(v) ? json(nullptr) : json(v); }

struct Reader {
  const std::string& file;

  const json& object(const json& j, const std::string& path) const {
    if (!j.is_object()) throw InputError(file, path, "an object", j.type_name());
    return j;
  }
  void only(const json& obj, const std::string& path, std::initializer_list<const char*> keys) const {
    for (auto it = obj.begin(); it != obj.end(); ++it) {
      bool known = false;
      for (const char* k : keys) known = known || it.key() == k;
      if (!known) {
        std::string list;
        for (const char* k : keys) list += (list.empty() ? "" : ", ") + std::string(k);
        throw InputError(file, path + "." + it.key(), "a known key (" + list + ")", "an unknown key");
      }
    }
  }
  // Missing and not nullable: error. Null and nullable: NaN. Missing and optional: fallback.
  double number(const json& obj, const std::string& path, const char* key, bool required, bool nullable,
                double fallback = kNotApplicable) const {
    auto it = obj.find(key);
    const std::string f = path + "." + key;
    if (it == obj.end()) {
      if (required) throw InputError(file, f, nullable ? "a number or null" : "a number", "missing field");
      return fallback;
    }
    if (it->is_null() && nullable) return kNotApplicable;
    if (!it->is_number()) throw InputError(file, f, nullable ? "a number or null" : "a number", it->type_name());
    return it->get<double>();
  }
  std::string string(const json& obj, const std::string& path, const char* key) const {
    auto it = obj.find(key);
    const std::string f = path + "." + key;
    if (it == obj.end()) throw InputError(file, f, "a string", "missing field");
    if (!it->is_string()) throw InputError(file, f, "a string", it->type_name());
    return it->get<std::string>();
  }
};

Material read_material(const Reader& r, const json& j, const std::string& path) {
  r.object(j, path);
  r.only(j, path,
         {"name", "role", "density", "stiffness_density", "element_mass", "poisson", "spt_n", "h", "friction_deg",
          "vp", "vsd", "vs", "kn", "ks", "cn", "cs"});
  Material m;
  m.name = r.string(j, path, "name");
  if (m.name.empty() || m.name.find('/') != std::string::npos)
    throw InputError(r.file, path + ".name", "a non-empty name without '/'", "\"" + m.name + "\"");
  m.role = parse_material_role(r.string(j, path, "role"), r.file, path + ".role");
  auto positive = [&](const char* key, const char* what) {
    const double v = r.number(j, path, key, true, false);
    if (!finite_positive(v)) throw InputError(r.file, path + "." + key, what, value_text(v));
    return v;
  };
  m.density = positive("density", "a density > 0 kg/m^3");
  m.stiffness_density = positive("stiffness_density", "a density > 0 kg/m^3");
  m.element_mass = positive("element_mass", "a mass > 0 kg");
  m.poisson = r.number(j, path, "poisson", true, false);
  m.spt_n = r.number(j, path, "spt_n", false, true);
  m.h = r.number(j, path, "h", false, true);
  m.friction_deg = r.number(j, path, "friction_deg", true, false);
  if (!(m.friction_deg >= 0 && m.friction_deg < 90))
    throw InputError(r.file, path + ".friction_deg", "0 <= phi < 90 degrees", value_text(m.friction_deg));
  m.vp = r.number(j, path, "vp", false, true);
  m.vsd = r.number(j, path, "vsd", false, true);
  m.vs = r.number(j, path, "vs", false, true);
  m.p.kn = r.number(j, path, "kn", true, false);
  m.p.ks = r.number(j, path, "ks", true, false);
  m.p.cn = r.number(j, path, "cn", true, false);
  m.p.cs = r.number(j, path, "cs", true, false);
  m.p.mu = friction_coefficient(m.friction_deg);
  check_params(m.p, r.file, path);
  return m;
}

int find_name(const MaterialTable& t, const std::string& name) {
  for (int i = 0; i < t.size(); ++i)
    if (t.material(i).name == name) return i;
  return -1;
}

}  // namespace

nlohmann::json material_table_to_json(const MaterialTable& t) {
  json mats = json::array();
  for (const Material& m : t.materials()) {
    mats.push_back(json{{"name", m.name},
                        {"role", to_string(m.role)},
                        {"density", m.density},
                        {"stiffness_density", m.stiffness_density},
                        {"element_mass", m.element_mass},
                        {"poisson", m.poisson},
                        {"spt_n", number_or_null(m.spt_n)},
                        {"h", number_or_null(m.h)},
                        {"friction_deg", m.friction_deg},
                        {"vp", number_or_null(m.vp)},
                        {"vsd", number_or_null(m.vsd)},
                        {"vs", number_or_null(m.vs)},
                        {"kn", m.p.kn},
                        {"ks", m.p.ks},
                        {"cn", m.p.cn},
                        {"cs", m.p.cs}});
  }
  json over = json::object();
  for (int a = 0; a < t.size(); ++a)
    for (int b = a; b < t.size(); ++b)
      if (t.is_overridden(a, b)) {
        const ContactParams& p = t.pair(a, b);
        // mu, not the angle: an override may come as mu, and atan/tan would not return the same bits.
        over[t.material(a).name + "/" + t.material(b).name] =
            json{{"kn", p.kn}, {"ks", p.ks}, {"cn", p.cn}, {"cs", p.cs}, {"mu", p.mu}};
      }
  json j{{"source", "explicit"}, {"materials", mats}};
  if (!over.empty()) j["overrides"] = over;
  return j;
}

MaterialTable material_table_from_json(const nlohmann::json& j, const std::string& file, const std::string& path) {
  const Reader r{file};
  r.object(j, path);
  const std::string source = r.string(j, path, "source");
  MaterialTable t;
  if (source == "as_published") {
    r.only(j, path, {"source", "overrides"});
    t = make_table1(MaterialSource::AsPublished);
  } else if (source == "derived") {
    r.only(j, path, {"source", "cv", "damping_factor", "overrides"});
    DerivationOptions opt;
    opt.cv = r.number(j, path, "cv", false, false, opt.cv);
    opt.damping_factor = r.number(j, path, "damping_factor", false, false, opt.damping_factor);
    // Checked here so that the message names the JSON field rather than a layer.
    if (!finite_positive(opt.cv)) throw InputError(file, path + ".cv", "c_v > 0", value_text(opt.cv));
    if (!(std::isfinite(opt.damping_factor) && opt.damping_factor >= 0))
      throw InputError(file, path + ".damping_factor", "a damping factor >= 0", value_text(opt.damping_factor));
    t = make_table1(MaterialSource::Derived, opt);
  } else if (source == "explicit") {
    r.only(j, path, {"source", "materials", "overrides"});
    auto it = j.find("materials");
    if (it == j.end()) throw InputError(file, path + ".materials", "an array of material records", "missing field");
    if (!it->is_array()) throw InputError(file, path + ".materials", "an array of material records", it->type_name());
    for (std::size_t i = 0; i < it->size(); ++i) {
      const std::string mp = path + ".materials[" + std::to_string(i) + "]";
      Material m = read_material(r, (*it)[i], mp);
      if (find_name(t, m.name) >= 0) throw InputError(file, mp + ".name", "a name used once", "\"" + m.name + "\"");
      t.add(std::move(m));
    }
  } else {
    throw InputError(file, path + ".source", "\"as_published\", \"derived\" or \"explicit\"", "\"" + source + "\"");
  }

  if (auto it = j.find("overrides"); it != j.end()) {
    const std::string op = path + ".overrides";
    r.object(*it, op);
    for (auto o = it->begin(); o != it->end(); ++o) {
      const std::string& key = o.key();
      const std::string kp = op + "." + key;
      const auto slash = key.find('/');
      if (slash == std::string::npos || key.find('/', slash + 1) != std::string::npos)
        throw InputError(file, kp, "a key \"<material>/<material>\"", "\"" + key + "\"");
      const std::string na = key.substr(0, slash), nb = key.substr(slash + 1);
      const int a = find_name(t, na), b = find_name(t, nb);
      for (const auto& [id, name] : {std::pair{a, na}, std::pair{b, nb}})
        if (id < 0) {
          std::string known;
          for (const Material& m : t.materials()) known += (known.empty() ? "" : ", ") + m.name;
          throw InputError(file, kp, "material names from: " + known, "\"" + name + "\"");
        }
      const json& v = r.object(o.value(), kp);
      r.only(v, kp, {"kn", "ks", "cn", "cs", "mu", "friction_deg"});
      if (v.contains("mu") && v.contains("friction_deg"))
        throw InputError(file, kp, "one of mu, friction_deg", "both");
      ContactParams p = t.pair(a, b);
      p.kn = r.number(v, kp, "kn", false, false, p.kn);
      p.ks = r.number(v, kp, "ks", false, false, p.ks);
      p.cn = r.number(v, kp, "cn", false, false, p.cn);
      p.cs = r.number(v, kp, "cs", false, false, p.cs);
      p.mu = r.number(v, kp, "mu", false, false, p.mu);
      if (v.contains("friction_deg")) {
        const double phi = r.number(v, kp, "friction_deg", true, false);
        if (!(phi >= 0 && phi < 90)) throw InputError(file, kp + ".friction_deg", "0 <= phi < 90 degrees", value_text(phi));
        p.mu = friction_coefficient(phi);
      }
      check_params(p, file, kp);
      t.set_pair(a, b, p);
    }
  }
  return t;
}

MaterialTable material_table_from_json_text(const std::string& text, const std::string& file, const std::string& path) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {  // malformed, or a number out of range (1e999)
    throw InputError(file, path, "valid JSON", e.what());
  }
  return material_table_from_json(j, file, path);
}

}  // namespace pilebed
