// The JSON form of a material set (materials.hpp, top of the file): written in the explicit form, read in
// any of the three, unknown keys refused.
#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/model/json_read.hpp"
#include "core/model/materials.hpp"
#include "core/model/materials_parts.hpp"

namespace pilebed {

namespace {

using nlohmann::json;
using matparts::check_params;
using matparts::finite_positive;
using matparts::value_text;

json number_or_null(double v) { return std::isnan(v) ? json(nullptr) : json(v); }

struct Reader {
  const std::string& file;

  const json& object(const json& j, const std::string& path) const {
    if (!j.is_object()) throw InputError(file, path, "an object", j.type_name());
    return j;
  }
  void only(const json& obj, const std::string& path, std::initializer_list<const char*> keys) const {
    only(obj, path, std::vector<std::string>(keys.begin(), keys.end()));
  }
  void only(const json& obj, const std::string& path, const std::vector<std::string>& keys) const {
    for (auto it = obj.begin(); it != obj.end(); ++it) {
      bool known = false;
      for (const std::string& k : keys) known = known || it.key() == k;
      if (!known) {
        std::string list;
        for (const std::string& k : keys) list += (list.empty() ? "" : ", ") + k;
        throw InputError(file, path + "." + it.key(), "a known key (" + list + ")", "an unknown key");
      }
    }
  }
  // "law": absent for the linear law, else one of the registered names (contact_params.hpp).
  ContactLaw law(const json& obj, const std::string& path, ContactLaw fallback) const {
    if (!obj.contains("law")) return fallback;
    const std::string name = string(obj, path, "law");
    ContactLaw l;
    if (!law_from_name(name, &l)) {
      std::string list;
      for (const char* n : kContactLawNames) list += (list.empty() ? "\"" : ", \"") + std::string(n) + "\"";
      throw InputError(file, path + ".law", "a contact law (" + list + ")", "\"" + name + "\"");
    }
    return l;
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

// The contact fields law l reads (contact_params.hpp); mu_too false leaves out the friction coefficient
// (a material gives its angle instead).
std::vector<const ContactField*> law_fields(ContactLaw l, bool mu_too) {
  std::vector<const ContactField*> out;
  for (const ContactField& f : kContactFields)
    if ((f.laws & law_bit(l)) && (mu_too || f.member != &ContactParams::mu)) out.push_back(&f);
  return out;
}

Material read_material(const Reader& r, const json& j, const std::string& path) {
  r.object(j, path);
  const ContactLaw law = r.law(j, path, ContactLaw::linear);
  std::vector<std::string> keys{"name", "role", "density", "stiffness_density", "element_mass", "poisson", "spt_n",
                                "h", "friction_deg", "vp", "vsd", "vs", "law"};
  for (const ContactField* f : law_fields(law, false)) keys.push_back(f->name);
  r.only(j, path, keys);
  Material m;
  m.p.law = law;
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
  for (const ContactField* f : law_fields(law, false)) m.p.*f->member = r.number(j, path, f->name, true, false);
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
                        {"vs", number_or_null(m.vs)}});
    // The law only where it is not the linear one: a linear set reads as it did before laws were chosen.
    if (m.p.law != ContactLaw::linear) mats.back()["law"] = law_name(m.p.law);
    for (const ContactField* f : law_fields(m.p.law, false)) mats.back()[f->name] = m.p.*f->member;
  }
  json over = json::object();
  for (int a = 0; a < t.size(); ++a)
    for (int b = a; b < t.size(); ++b)
      if (t.is_overridden(a, b)) {
        const ContactParams& p = t.pair(a, b);
        // mu, not the angle: an override may come as mu, and atan/tan would not return the same bits.
        json o = json::object();
        if (p.law != ContactLaw::linear) o["law"] = law_name(p.law);
        for (const ContactField* f : law_fields(p.law, true)) o[f->name] = p.*f->member;
        over[t.material(a).name + "/" + t.material(b).name] = o;
      }
  json j{{"source", "explicit"}, {"materials", mats}};
  if (!over.empty()) j["overrides"] = over;
  return j;
}

MaterialTable material_table_from_json(const nlohmann::json& j, const std::string& file, const std::string& path) {
  check_json_depth(j, file, path);  // before any value is printed (a dump recurses once per level)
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
      ContactParams p = t.pair(a, b);
      // An override may change the pair's law; the fields of the law it ends with may be given, each
      // defaulting to the pair's value (0 for a field the pair's former law did not read).
      const ContactLaw law = r.law(v, kp, p.law);
      std::vector<std::string> keys{"law", "friction_deg"};
      for (const ContactField* f : law_fields(law, true)) keys.push_back(f->name);
      r.only(v, kp, keys);
      if (v.contains("mu") && v.contains("friction_deg"))
        throw InputError(file, kp, "one of mu, friction_deg", "both");
      if (law != p.law) {
        ContactParams q;
        q.law = law;
        for (const ContactField& f : kContactFields)
          if ((f.laws & law_bit(p.law)) && (f.laws & law_bit(law))) q.*f.member = p.*f.member;
        p = q;
      }
      for (const ContactField* f : law_fields(law, true)) p.*f->member = r.number(v, kp, f->name, false, false, p.*f->member);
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
    j = parse_json(text, file, path);
  } catch (const nlohmann::json::exception& e) {  // malformed, or a number out of range (1e999)
    throw InputError(file, path, "valid JSON", e.what());
  }
  return material_table_from_json(j, file, path);
}

}  // namespace pilebed
