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
    j = parse_json(text, file, path);
  } catch (const nlohmann::json::exception& e) {  // malformed, or a number out of range (1e999)
    throw InputError(file, path, "valid JSON", e.what());
  }
  return material_table_from_json(j, file, path);
}

}  // namespace pilebed
