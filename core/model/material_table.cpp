// The material-pair table (materials.hpp, MaterialTable): the default rule between two materials, the
// overrides, the checks of every pair's parameters, and a plain-text listing of the pairs.
#include <algorithm>
#include <numbers>
#include <sstream>

#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/model/materials.hpp"
#include "core/model/materials_parts.hpp"

namespace pilebed {

using matparts::check_params;
using matparts::pad;
using matparts::value_text;

void matparts::check_params(const ContactParams& p, const std::string& file, const std::string& prefix) {
  // The fields of the pair's law (contact_params.hpp), each as its row says. A normal spring must be > 0: a
  // zero one lets elements pass through each other and makes the critical step infinite; ks = 0
  // (frictionless spring) is allowed.
  for (const ContactField& f : kContactFields)
    if ((f.laws & law_bit(p.law)) && !field_value_ok(f, p.*f.member))
      throw InputError(file, prefix + "." + f.name, f.expected, value_text(p.*f.member));
}

namespace {

int role_rank(MaterialRole r) {
  switch (r) {
    case MaterialRole::Soil: return 0;
    case MaterialRole::Wall: return 1;
    case MaterialRole::Boundary: return 2;
  }
  return 0;
}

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
  // Two different materials of one role (in practice two soil layers), each field of their law as its row
  // of kContactFields says. Series springs: the contact is the two elements' compliances one after the
  // other. Mean dashpots and min friction follow SPEC (tan is increasing on [0, 90°), so the smaller angle is
  // the smaller coefficient). Note: this gives k/2 for two layers of equal stiffness, while a layer against
  // itself keeps k.
  if (a.p.law != b.p.law)
    throw InputError("material table", "pair " + a.name + "/" + b.name,
                     "one contact law for two materials of one role (no rule combines " + std::string(law_name(a.p.law)) +
                         " and " + law_name(b.p.law) + ")",
                     std::string(law_name(a.p.law)) + " and " + law_name(b.p.law));
  ContactParams p;
  p.law = a.p.law;
  for (const ContactField& f : kContactFields)
    if (f.laws & law_bit(p.law)) p.*f.member = combine_field(f, a.p.*f.member, b.p.*f.member);
  return p;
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
        << (t.is_overridden(a, b) ? "  override" : "");
      // A law other than the linear one: its name and the fields it reads that the columns do not show.
      if (p.law != ContactLaw::linear) {
        o << "  " << law_name(p.law);
        for (const ContactField& f : kContactFields)
          if ((f.laws & law_bit(p.law)) && !(f.laws & law_bit(ContactLaw::linear)))
            o << " " << f.name << " " << fmt("%.4g", p.*f.member);
      }
      o << "\n";
    }
  return o.str();
}

}  // namespace pilebed
