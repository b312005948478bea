// Table 1 of the study against its eqs. 1–5 (materials.hpp, format_table1_comparison): which printed
// values the equations reproduce, and notes that work out the ones they do not.
#include <numbers>
#include <sstream>
#include <utility>

#include "core/base/format.hpp"
#include "core/model/materials.hpp"
#include "core/model/materials_parts.hpp"

namespace pilebed {

namespace {

using matparts::pad;
using matparts::value_text;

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

// One row per layer and quantity: derived, printed, difference, reproduced; then the summary lines.
void comparison_rows(std::ostringstream& o, const std::vector<Material>& derived, const std::vector<Material>& published) {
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
}

// Notes, with the numbers worked out from the same specs the derived rows use.
void table1_notes(std::ostringstream& o, const std::vector<Material>& published, const DerivationOptions& opt) {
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

  comparison_rows(o, derived, published);
  // The notes are about the study's four rows, so they are left out for any other pair of tables.
  if (published.size() != 4 || derived.size() != 4) return o.str();
  table1_notes(o, published, opt);
  return o.str();
}

}  // namespace pilebed
