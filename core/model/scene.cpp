#include "core/engine/world.hpp"
#include "core/model/scene.hpp"

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <variant>
#include <vector>

#include "core/base/digest.hpp"
#include "core/base/error.hpp"
#include "core/model/json_read.hpp"

namespace pilebed {
namespace {

using nlohmann::json;

// Reads section `sec` of j into the fields listed in `fields`; anything else in
// the section is an error naming it.
struct Reader {
  const std::string& file;
  const json& root;

  template <typename T>
  void field(const json& sec, const std::string& secname, const char* key, T& out) const {
    if (!sec.contains(key)) return;
    const json& v = sec.at(key);
    const std::string where = secname.empty() ? std::string(key) : secname + "." + key;
    try {
      if constexpr (std::is_same_v<T, bool>) {
        if (!v.is_boolean()) throw InputError(file, where, "true or false", v.dump());
      } else if constexpr (std::is_arithmetic_v<T>) {
        if (!v.is_number()) throw InputError(file, where, "a number", v.dump());
      } else {
        if (!v.is_string()) throw InputError(file, where, "a string", v.dump());
      }
      out = v.get<T>();
    } catch (const json::exception&) {
      throw InputError(file, where, "a value of the right type", v.dump());
    }
  }
  void only(const json& sec, const std::string& secname, const std::vector<const char*>& keys) const {
    if (!sec.is_object()) throw InputError(file, secname.empty() ? "scene" : secname, "an object", sec.dump());
    for (auto it = sec.begin(); it != sec.end(); ++it) {
      bool ok = false;
      for (const char* k : keys) ok = ok || it.key() == k;
      if (!ok) {
        std::string list;
        for (const char* k : keys) list += std::string(list.empty() ? "" : ", ") + k;
        throw InputError(file, (secname.empty() ? "" : secname + ".") + it.key(), "one of the known keys (" + list + ")",
                         "an unknown key");
      }
    }
  }
  const json& section(const char* name) const {
    static const json empty = json::object();
    return root.contains(name) ? root.at(name) : empty;
  }
};

void positive(const std::string& file, const std::string& field, double v) {
  if (!(v > 0)) throw InputError(file, field, "a positive number", std::to_string(v));
}

void apply_override(json& j, const std::string& file, const std::string& ov) {
  const auto eq = ov.find('=');
  if (eq == std::string::npos || eq == 0)
    throw InputError(file, "override '" + ov + "'", "the form section.key=value");
  const std::string path = ov.substr(0, eq), text = ov.substr(eq + 1);
  std::stringstream ss(path);
  std::string part;
  std::vector<std::string> parts;
  while (std::getline(ss, part, '.')) parts.push_back(part);
  // Each part of the path is a level of objects; the scene as a whole is checked once every override is in.
  if (parts.size() > kMaxJsonDepth)
    throw InputError(file, "override of " + path.substr(0, 80), "a key path of at most " + std::to_string(kMaxJsonDepth) + " parts",
                     std::to_string(parts.size()) + " parts");
  json value;
  try {
    // Too deep is an error, not a bare word: parse_json's InputError is no json::exception.
    value = parse_json(text, file, "override of " + path.substr(0, 80));
  } catch (const json::exception&) {
    value = text;  // a bare word: a string
  }
  json* node = &j;
  for (std::size_t i = 0; i + 1 < parts.size(); ++i) {
    if (!node->contains(parts[i])) (*node)[parts[i]] = json::object();
    node = &(*node)[parts[i]];
    if (!node->is_object()) throw InputError(file, "override '" + ov + "'", "a path through objects");
  }
  (*node)[parts.back()] = value;
}

}  // namespace

namespace {

// The top-level fields: name, seed, gravity, skin, and the materials object kept as JSON (scene_material_table
// reads it).
void read_top(const Reader& r, const json& j, const std::string& file, Scene& s) {
  r.only(j, "", {"name", "seed", "gravity", "skin", "materials", "chamber", "particles", "deposit", "pile", "cure", "load", "numerics", "biaxial", "description"});
  r.field(j, "", "name", s.name);
  if (j.contains("seed")) {
    if (!j["seed"].is_number_unsigned() && !(j["seed"].is_number_integer() && j["seed"].get<long long>() >= 0))
      throw InputError(file, "seed", "a non-negative integer", j["seed"].dump());
    s.seed = j["seed"].get<std::uint64_t>();
  }
  r.field(j, "", "gravity", s.gravity);
  r.field(j, "", "skin", s.skin);
  if (j.contains("materials")) {
    if (!j["materials"].is_object()) throw InputError(file, "materials", "an object", j["materials"].dump());
    s.materials = j["materials"];
  }
}

// Each section's fields, declared once: the reader (its known keys, in this order in the messages) and
// the canonical JSON both walk these tables. A new scene key is one line here (and its range check
// below, and its row in results_schema/scene.md).
template <class S>
struct Field {
  const char* key;
  std::variant<double S::*, int S::*, bool S::*, std::string S::*> member;
};

const std::vector<Field<ChamberSpec>> kChamber = {
    {"width", &ChamberSpec::width},
    {"bearing_thickness", &ChamberSpec::bearing_thickness},
    {"surface_thickness", &ChamberSpec::surface_thickness},
    {"boundary_radius", &ChamberSpec::boundary_radius},
    {"wall_height", &ChamberSpec::wall_height},
};
const std::vector<Field<ParticleSpec>> kParticles = {
    {"size_min", &ParticleSpec::size_min},
    {"size_max", &ParticleSpec::size_max},
    {"mass_convention", &ParticleSpec::mass_convention},
};
const std::vector<Field<DepositSpec>> kDeposit = {
    {"dt", &DepositSpec::dt},
    {"lift_thickness", &DepositSpec::lift_thickness},
    {"settle_damping_ratio", &DepositSpec::settle_damping_ratio},
    {"max_unbalanced", &DepositSpec::max_unbalanced},
    {"max_mean_speed", &DepositSpec::max_mean_speed},
    {"max_time_per_lift", &DepositSpec::max_time_per_lift},
    {"final_settle_time", &DepositSpec::final_settle_time},
    {"placement_gap", &DepositSpec::placement_gap},
};
const std::vector<Field<PileSpec>> kPile = {
    {"layout", &PileSpec::layout},
    {"diameter", &PileSpec::diameter},
    {"wall_thickness", &PileSpec::wall_thickness},
    {"length", &PileSpec::length},
    {"gap", &PileSpec::gap},
    {"joints", &PileSpec::joints},
    {"joint_diameter", &PileSpec::joint_diameter},
    {"joint_thickness", &PileSpec::joint_thickness},
    {"install_depth", &PileSpec::install_depth},
    {"install_speed", &PileSpec::install_speed},
    {"dt", &PileSpec::dt},
    {"record_every", &PileSpec::record_every},
    {"wall_model", &PileSpec::wall_model},
    {"element_radius", &PileSpec::element_radius},
    {"element_pitch", &PileSpec::element_pitch},
    {"tip_elements", &PileSpec::tip_elements},
    {"joint_element_radius", &PileSpec::joint_element_radius},
    {"tip_align", &PileSpec::tip_align},
    {"joint_length", &PileSpec::joint_length},
    {"joint_elements", &PileSpec::joint_elements},
    {"ring_margin", &PileSpec::ring_margin},
    {"ring_window", &PileSpec::ring_window},
};
const std::vector<Field<CureSpec>> kCure = {
    {"time", &CureSpec::time},
    {"dt", &CureSpec::dt},
    {"plug", &CureSpec::plug},
    {"plug_height", &CureSpec::plug_height},
    {"record_every", &CureSpec::record_every},
};
const std::vector<Field<LoadSpec>> kLoad = {
    {"settlement", &LoadSpec::settlement},
    {"rate", &LoadSpec::rate},
    {"dt", &LoadSpec::dt},
    {"record_every", &LoadSpec::record_every},
};
const std::vector<Field<NumericsSpec>> kNumerics = {
    {"max_overlap_ratio", &NumericsSpec::max_overlap_ratio},
    {"allow_unstable_dt", &NumericsSpec::allow_unstable_dt},
    {"resort_every", &NumericsSpec::resort_every},
    {"freeze_far_field", &NumericsSpec::freeze_far_field},
};

const std::vector<Field<BiaxialSpec>> kBiaxial = {
    {"layer", &BiaxialSpec::layer},
    {"sigma3", &BiaxialSpec::sigma3},
    {"width_grains", &BiaxialSpec::width_grains},
    {"height_grains", &BiaxialSpec::height_grains},
    {"depth", &BiaxialSpec::depth},
    {"axial_strain", &BiaxialSpec::axial_strain},
    {"strain_rate", &BiaxialSpec::strain_rate},
    {"inertial_number", &BiaxialSpec::inertial_number},
    {"max_inertial_number", &BiaxialSpec::max_inertial_number},
    {"allow_fast", &BiaxialSpec::allow_fast},
    {"consolidation_time", &BiaxialSpec::consolidation_time},
    {"consolidation_speed", &BiaxialSpec::consolidation_speed},
    {"servo_fraction", &BiaxialSpec::servo_fraction},
    {"servo_every", &BiaxialSpec::servo_every},
    {"servo_integral_updates", &BiaxialSpec::servo_integral_updates},
    {"ramp_strain", &BiaxialSpec::ramp_strain},
    {"wall_friction", &BiaxialSpec::wall_friction},
    {"record_every", &BiaxialSpec::record_every},
    {"dt", &BiaxialSpec::dt},
};

template <class S>
void read_section(const Reader& r, const char* name, const std::vector<Field<S>>& fields, S& out) {
  const json& c = r.section(name);
  std::vector<const char*> keys;
  for (const Field<S>& f : fields) keys.push_back(f.key);
  r.only(c, name, keys);
  for (const Field<S>& f : fields) std::visit([&](auto m) { r.field(c, name, f.key, out.*m); }, f.member);
}

template <class S>
json write_section(const std::vector<Field<S>>& fields, const S& in) {
  json j = json::object();
  for (const Field<S>& f : fields) std::visit([&](auto m) { j[f.key] = in.*m; }, f.member);
  return j;
}

// Ranges: one message per bad field (the first in this order).
void check_ranges(const std::string& file, const Scene& s) {
  positive(file, "gravity", s.gravity);
  positive(file, "skin", s.skin);
  positive(file, "chamber.width", s.chamber.width);
  positive(file, "chamber.bearing_thickness", s.chamber.bearing_thickness);
  if (!(s.chamber.surface_thickness >= 0))
    throw InputError(file, "chamber.surface_thickness", "a number >= 0", std::to_string(s.chamber.surface_thickness));
  positive(file, "chamber.boundary_radius", s.chamber.boundary_radius);
  positive(file, "particles.size_min", s.particles.size_min);
  positive(file, "particles.size_max", s.particles.size_max);
  if (s.particles.size_max < s.particles.size_min)
    throw InputError(file, "particles.size_max", "at least particles.size_min");
  if (s.particles.mass_convention != "union" && s.particles.mass_convention != "element_sum")
    throw InputError(file, "particles.mass_convention", "\"union\" or \"element_sum\"", s.particles.mass_convention);
  for (auto [f, v] : {std::pair{"deposit.dt", s.deposit.dt}, {"deposit.lift_thickness", s.deposit.lift_thickness},
                      {"deposit.max_unbalanced", s.deposit.max_unbalanced}, {"deposit.max_mean_speed", s.deposit.max_mean_speed},
                      {"deposit.max_time_per_lift", s.deposit.max_time_per_lift},
                      {"deposit.placement_gap", s.deposit.placement_gap}, {"pile.diameter", s.pile.diameter},
                      {"pile.wall_thickness", s.pile.wall_thickness}, {"pile.length", s.pile.length},
                      {"pile.install_depth", s.pile.install_depth}, {"pile.install_speed", s.pile.install_speed},
                      {"pile.dt", s.pile.dt}, {"pile.record_every", s.pile.record_every}, {"cure.time", s.cure.time},
                      {"cure.dt", s.cure.dt}, {"cure.record_every", s.cure.record_every}, {"load.settlement", s.load.settlement},
                      {"load.rate", s.load.rate}, {"load.dt", s.load.dt}, {"load.record_every", s.load.record_every}})
    positive(file, f, v);
  if (!(s.deposit.settle_damping_ratio >= 0 && s.deposit.settle_damping_ratio < 1))
    throw InputError(file, "deposit.settle_damping_ratio", "a number in [0, 1)");
  if (layout_pipe_count(s.pile.layout) == 0) throw InputError(file, "pile.layout", kPileLayouts, s.pile.layout);
  if (s.pile.wall_thickness >= s.pile.diameter / 2) throw InputError(file, "pile.wall_thickness", "less than half the diameter");
  if (!(s.numerics.max_overlap_ratio > 0 && s.numerics.max_overlap_ratio <= 2))
    throw InputError(file, "numerics.max_overlap_ratio", "a number in (0, 2] (an overlap of the smaller radius)",
                     std::to_string(s.numerics.max_overlap_ratio));
  if (!(s.numerics.freeze_far_field >= 0))
    throw InputError(file, "numerics.freeze_far_field", "a distance >= 0 m from the pile row (0: off)",
                     std::to_string(s.numerics.freeze_far_field));
  if (s.numerics.resort_every < 0)
    throw InputError(file, "numerics.resort_every", "an integer >= 0 (neighbour rebuilds between re-sorts; 0: never)",
                     std::to_string(s.numerics.resort_every));
  if (!(s.pile.gap >= 0)) throw InputError(file, "pile.gap", "a number >= 0");
  if (!is_wall_model(s.pile.wall_model)) throw InputError(file, "pile.wall_model", kWallModels, s.pile.wall_model);
  positive(file, "pile.element_radius", s.pile.element_radius);
  positive(file, "pile.joint_element_radius", s.pile.joint_element_radius);
  positive(file, "pile.ring_window", s.pile.ring_window);
  if (!(s.pile.ring_margin >= 0)) throw InputError(file, "pile.ring_margin", "a number >= 0", std::to_string(s.pile.ring_margin));
  if (!(s.pile.element_pitch > 0 && s.pile.element_pitch <= 2 * s.pile.element_radius))
    throw InputError(file, "pile.element_pitch",
                     "a positive number at most 2 pile.element_radius (touching or overlapping elements: no gap for soil)",
                     std::to_string(s.pile.element_pitch));
  if (s.pile.tip_elements < 1) throw InputError(file, "pile.tip_elements", "an integer >= 1", std::to_string(s.pile.tip_elements));
  if (s.pile.joints && layout_pipe_count(s.pile.layout) >= 2) {
    positive(file, "pile.joint_diameter", s.pile.joint_diameter);
    positive(file, "pile.joint_thickness", s.pile.joint_thickness);
    if (s.pile.joint_diameter > s.pile.gap) throw InputError(file, "pile.joint_diameter", "at most pile.gap (the joint sits in the gap)");
  }
  if (s.cure.plug != "open" && s.cure.plug != "frozen") throw InputError(file, "cure.plug", "\"open\" or \"frozen\"", s.cure.plug);
  if (s.pile.tip_align != "centre" && s.pile.tip_align != "inner_face")
    throw InputError(file, "pile.tip_align", "\"centre\" or \"inner_face\"", s.pile.tip_align);
  if (s.pile.tip_align == "inner_face" && s.pile.wall_model != "capsule_tip")
    throw InputError(file, "pile.tip_align", "\"centre\" unless pile.wall_model is \"capsule_tip\" (a tip element wider "
                     "than the plate it can be flush with)", s.pile.tip_align);
  if (!(s.pile.joint_length >= 0 && s.pile.joint_length <= s.pile.length))
    throw InputError(file, "pile.joint_length", "a length in [0, pile.length] m (0: pile.length)", std::to_string(s.pile.joint_length));
  if (s.pile.joint_elements < 0 || s.pile.joint_elements == 1)
    throw InputError(file, "pile.joint_elements", "0 (by the pitch) or an integer >= 2", std::to_string(s.pile.joint_elements));
  if (s.pile.joint_elements > 0 && s.pile.wall_model != "elements")
    throw InputError(file, "pile.joint_elements", "0 unless pile.wall_model is \"elements\"", std::to_string(s.pile.joint_elements));
  if (!(s.cure.plug_height >= 0)) throw InputError(file, "cure.plug_height", "a number >= 0 (0: the whole plug)");
  const BiaxialSpec& b = s.biaxial;
  if (b.layer != "bearing" && b.layer != "surface") throw InputError(file, "biaxial.layer", "\"bearing\" or \"surface\"", b.layer);
  positive(file, "biaxial.sigma3", b.sigma3);
  for (auto [f, v] : {std::pair{"biaxial.width_grains", b.width_grains}, {"biaxial.height_grains", b.height_grains}})
    if (!(v >= 4)) throw InputError(file, f, "a number >= 4 (median grain sizes)", std::to_string(v));
  if (!(b.depth >= 0)) throw InputError(file, "biaxial.depth", "a depth >= 0 m below the surface (0: the pile tip)", std::to_string(b.depth));
  if (!(b.axial_strain > 0 && b.axial_strain < 0.5))
    throw InputError(file, "biaxial.axial_strain", "a strain in (0, 0.5)", std::to_string(b.axial_strain));
  if (!(b.strain_rate >= 0)) throw InputError(file, "biaxial.strain_rate", "a rate >= 0 1/s (0: from biaxial.inertial_number)", std::to_string(b.strain_rate));
  positive(file, "biaxial.inertial_number", b.inertial_number);
  positive(file, "biaxial.max_inertial_number", b.max_inertial_number);
  positive(file, "biaxial.consolidation_time", b.consolidation_time);
  if (!(b.consolidation_speed >= 1))
    throw InputError(file, "biaxial.consolidation_speed", "a number >= 1 (times the shearing speed limit)",
                     std::to_string(b.consolidation_speed));
  if (!(b.servo_fraction > 0 && b.servo_fraction <= 1))
    throw InputError(file, "biaxial.servo_fraction", "a number in (0, 1]", std::to_string(b.servo_fraction));
  if (!(b.servo_integral_updates >= 1))
    throw InputError(file, "biaxial.servo_integral_updates", "a number >= 1", std::to_string(b.servo_integral_updates));
  if (!(b.ramp_strain >= 0 && b.ramp_strain < b.axial_strain))
    throw InputError(file, "biaxial.ramp_strain", "a strain >= 0 and below biaxial.axial_strain", std::to_string(b.ramp_strain));
  if (b.servo_every < 1) throw InputError(file, "biaxial.servo_every", "an integer >= 1", std::to_string(b.servo_every));
  if (!(b.wall_friction >= 0)) throw InputError(file, "biaxial.wall_friction", "a number >= 0", std::to_string(b.wall_friction));
  positive(file, "biaxial.record_every", b.record_every);
  if (!(b.dt >= 0)) throw InputError(file, "biaxial.dt", "a step >= 0 s (0: the bed's deposition step)", std::to_string(b.dt));

}

Scene read_scene(const json& j0, const std::string& file, const std::vector<std::string>& overrides) {
  // Before the copy: copying, dumping and comparing a tree recurse once per level.
  check_json_depth(j0, file, "scene");
  json j = j0;
  if (!j.is_object()) throw InputError(file, "scene", "a JSON object");
  for (const std::string& ov : overrides) apply_override(j, file, ov);
  if (!overrides.empty()) check_json_depth(j, file, "scene with its overrides");
  Scene s;
  s.source = file;
  Reader r{file, j};
  read_top(r, j, file, s);
  read_section(r, "chamber", kChamber, s.chamber);
  read_section(r, "particles", kParticles, s.particles);
  read_section(r, "deposit", kDeposit, s.deposit);
  read_section(r, "pile", kPile, s.pile);
  read_section(r, "cure", kCure, s.cure);
  read_section(r, "load", kLoad, s.load);
  read_section(r, "numerics", kNumerics, s.numerics);
  read_section(r, "biaxial", kBiaxial, s.biaxial);
  check_ranges(file, s);

  s.canonical = to_json(s);
  const std::string text = s.canonical.dump();
  s.digest = digest_bytes(text.data(), text.size());
  return s;
}

}  // namespace

Scene scene_from_json(const json& j, const std::string& file, const std::vector<std::string>& overrides) {
  try {
    return read_scene(j, file, overrides);
  } catch (const json::exception& e) {
    // A value the checks above cannot even print: a string that is not UTF-8, say.
    throw InputError(file, "scene", "well-formed values (strings in UTF-8)", e.what());
  }
}

namespace {

json read_scene_file(const std::string& path, const std::string& named_by) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    if (named_by.empty()) throw InputError(path, "file", "a readable scene file (JSON)");
    throw InputError(named_by, "extends", "a base scene that can be read", "no readable file " + path);
  }
  std::stringstream buf;
  buf << in.rdbuf();
  try {
    return parse_json(buf.str(), path, "JSON");
  } catch (const json::parse_error& e) {
    throw InputError(path, "JSON at byte " + std::to_string(e.byte), "well-formed JSON", e.what());
  } catch (const json::exception& e) {
    throw InputError(path, "JSON", "numbers a double can hold", e.what());  // 1e999, say
  }
}

// Where a base scale's name is looked up: $PILEBED_SCALES, else the scales of the source tree this was built from.
std::string scales_dir() {
  if (const char* e = std::getenv("PILEBED_SCALES"); e && *e) return e;
#ifdef PILEBED_SCALES_DIR
  return PILEBED_SCALES_DIR;
#else
  return "workflows/scales";
#endif
}

bool is_scale_name(const std::string& s) {
  if (s.empty()) return false;
  for (char c : s)
    if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '-')) return false;
  return true;
}

// An object's keys over a base's: objects merge key by key, any other value replaces the base's.
void merge_over(json& base, const json& over) {
  for (auto it = over.begin(); it != over.end(); ++it) {
    auto b = base.find(it.key());
    if (it->is_object() && b != base.end() && b->is_object()) merge_over(*b, *it);
    else base[it.key()] = *it;
  }
}

// "extends": the scene a file changes, a base scale's name (workflows/scales/<name>.json) or a path relative to
// the file; the file's keys are merged over the base's, which may extend another. The result has no "extends"
// (the digest is of the resolved scene, so a file that spells out the same scene has the same digest).
json resolve_extends(json j, const std::string& file, std::set<std::string>& chain) {
  if (!j.is_object() || !j.contains("extends")) return j;
  const json& e = j.at("extends");
  if (!e.is_string() || e.get<std::string>().empty())
    throw InputError(file, "extends", "a base scale's name (e.g. \"paper\") or a path to a scene file", e.dump());
  const std::string name = e.get<std::string>();
  namespace fs = std::filesystem;
  const fs::path base = is_scale_name(name) ? fs::path(scales_dir()) / (name + ".json")
                                            : fs::path(name).is_absolute() ? fs::path(name)
                                                                           : fs::path(file).parent_path() / name;
  std::error_code ec;
  const std::string key = fs::weakly_canonical(base, ec).string();
  if (!chain.insert(ec ? base.string() : key).second)
    throw InputError(file, "extends", "a chain of base scenes without a loop", "\"" + name + "\" again");
  if (chain.size() > 16) throw InputError(file, "extends", "at most 16 base scenes in a chain", "more");
  if (!fs::is_regular_file(base, ec))
    throw InputError(file, "extends",
                     is_scale_name(name) ? "a base scale's name: a scene " + name + ".json in " + scales_dir()
                                         : "a path to a scene file (relative to this file's folder)",
                     "\"" + name + "\": no file " + base.string());
  json resolved = resolve_extends(read_scene_file(base.string(), file), base.string(), chain);
  if (!resolved.is_object()) throw InputError(base.string(), "scene", "a JSON object");
  j.erase("extends");
  merge_over(resolved, j);
  return resolved;
}

}  // namespace

Scene load_scene(const std::string& path, const std::vector<std::string>& overrides) {
  json j = read_scene_file(path, "");
  if (j.is_object() && j.contains("extends")) {
    check_json_depth(j, path, "scene");  // before the merge copies it
    std::error_code ec;
    const std::string self = std::filesystem::weakly_canonical(path, ec).string();
    std::set<std::string> chain{ec ? path : self};
    j = resolve_extends(std::move(j), path, chain);
  }
  return scene_from_json(j, path, overrides);
}

bool is_wall_model(const std::string& s) { return s == "capsule" || s == "elements" || s == "capsule_tip"; }

void apply_numerics(SimParams& p, const Scene& s) {
  p.max_overlap_ratio = s.numerics.max_overlap_ratio;
  p.allow_unstable_dt = s.numerics.allow_unstable_dt;
  p.resort_every = s.numerics.resort_every;
  p.skin = s.skin;
}

int layout_pipe_count(const std::string& layout) {
  if (layout == "single") return 1;
  if (layout == "three") return 3;
  // "row<N>": one or two digits after "row", the first not 0, so that each row has one spelling (and one
  // scene digest). Two digits at most: kMaxRowPipes.
  static_assert(kMaxRowPipes == 99);
  if (layout.size() < 4 || layout.size() > 5 || layout.compare(0, 3, "row") != 0 || layout[3] == '0') return 0;
  int n = 0;
  for (std::size_t i = 3; i < layout.size(); ++i) {
    if (layout[i] < '0' || layout[i] > '9') return 0;
    n = 10 * n + (layout[i] - '0');
  }
  return n;
}

Scene default_scene(const std::vector<std::string>& overrides) { return scene_from_json(json::object(), "defaults", overrides); }

json to_json(const Scene& s) {
  return json{
      {"name", s.name},
      {"seed", s.seed},
      {"gravity", s.gravity},
      {"skin", s.skin},
      {"materials", s.materials},
      {"chamber", write_section(kChamber, s.chamber)},
      {"particles", write_section(kParticles, s.particles)},
      {"deposit", write_section(kDeposit, s.deposit)},
      {"pile", write_section(kPile, s.pile)},
      {"cure", write_section(kCure, s.cure)},
      {"load", write_section(kLoad, s.load)},
      {"numerics", write_section(kNumerics, s.numerics)},
      {"biaxial", write_section(kBiaxial, s.biaxial)},
  };
}

}  // namespace pilebed
