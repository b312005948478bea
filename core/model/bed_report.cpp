// The bed's reports as JSON and text (deposit.hpp: to_json, lift_report_from_json, format_bed_report), and
// what a pile stage reads back from a bed's report: the surface height, the pile material, the table.
#include <cmath>
#include <limits>
#include <sstream>

#include "core/base/error.hpp"
#include "core/model/deposit_steps.hpp"

namespace pilebed {
namespace {

using deposition::fmt;
using deposition::measure_line;

nlohmann::json measure_json(const SettleMeasure& m) {
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  return {{"unbalanced", num(m.unbalanced)},           {"mean_speed_m_s", num(m.mean_speed)},
          {"unbalanced_lift", num(m.unbalanced_lift)}, {"mean_speed_lift_m_s", num(m.mean_speed_lift)},
          {"mean_contact_force_N", num(m.mean_contact_force)}, {"force_contacts", m.force_contacts}};
}

double num_or_nan(const nlohmann::json& j, const char* key) {
  if (!j.contains(key) || j[key].is_null()) return std::numeric_limits<double>::quiet_NaN();
  return j[key].get<double>();
}

SettleMeasure measure_from_json(const nlohmann::json& j) {
  SettleMeasure m;
  m.unbalanced = num_or_nan(j, "unbalanced");
  m.mean_speed = num_or_nan(j, "mean_speed_m_s");
  m.unbalanced_lift = num_or_nan(j, "unbalanced_lift");
  m.mean_speed_lift = num_or_nan(j, "mean_speed_lift_m_s");
  m.mean_contact_force = num_or_nan(j, "mean_contact_force_N");
  m.force_contacts = j.value("force_contacts", std::int64_t{0});
  return m;
}

}  // namespace

nlohmann::json to_json(const LiftReport& r) {
  return {{"index", r.index},
          {"layer", r.layer},
          {"particles", r.particles},
          {"target_top_y_m", r.target_top_y_m},
          {"band_top_y_m", r.band_top_y_m},
          {"min_time_s", r.min_time_s},
          {"steps", r.steps},
          {"time_s", r.time_s},
          {"settled", measure_json(r.settled)},
          {"kinetic_damping_from_s", r.kinetic_damping_from_s},
          {"kinetic_damping_J", r.kinetic_damping_J},
          {"kinetic_damping_events", r.kinetic_damping_events},
          {"top_mean_y_m", r.top_mean_y_m}};
}

LiftReport lift_report_from_json(const nlohmann::json& j) {
  LiftReport r;
  r.index = j.at("index").get<int>();
  r.layer = j.at("layer").get<std::string>();
  r.particles = j.at("particles").get<std::int64_t>();
  r.target_top_y_m = j.at("target_top_y_m").get<double>();
  r.band_top_y_m = j.at("band_top_y_m").get<double>();
  r.min_time_s = j.at("min_time_s").get<double>();
  r.steps = j.at("steps").get<std::int64_t>();
  r.time_s = j.at("time_s").get<double>();
  r.settled = measure_from_json(j.at("settled"));
  r.kinetic_damping_from_s = j.value("kinetic_damping_from_s", 0.0);
  r.kinetic_damping_J = j.value("kinetic_damping_J", 0.0);
  r.kinetic_damping_events = j.value("kinetic_damping_events", std::int64_t{0});
  r.top_mean_y_m = j.at("top_mean_y_m").get<double>();
  return r;
}

namespace {
nlohmann::json layer_json(const LayerReport& L) {
  auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  return {{"layer", L.layer},
          {"material", L.material},
          {"material_id", L.material_id},
          {"density_kg_m3", L.density_kg_m3},
          {"particles", L.particles},
          {"elements", L.elements},
          {"mass_kg", L.mass_kg},
          {"particle_area_m2", L.particle_area_m2},
          {"bottom_y_m", num(L.bottom_y_m)},
          {"top_nominal_y_m", L.top_nominal_y_m},
          {"top_mean_y_m", num(L.top_mean_y_m)},
          {"top_min_y_m", num(L.top_min_y_m)},
          {"top_max_y_m", num(L.top_max_y_m)},
          {"thickness_nominal_m", L.thickness_nominal_m},
          {"thickness_m", num(L.thickness_m)},
          {"porosity", num(L.porosity)},
          {"porosity_interior", num(L.porosity_interior)},
          {"coordination", L.coordination},
          {"coordination_bodies", L.coordination_bodies},
          {"coordination_mechanical", L.coordination_mechanical},
          {"rattler_fraction", L.rattler_fraction},
          {"contacts_soil", L.contacts_soil},
          {"contacts_boundary", L.contacts_boundary}};
}
}  // namespace

nlohmann::json to_json(const BedReport& r) {
  nlohmann::json lifts = nlohmann::json::array();
  for (const LiftReport& l : r.lifts) lifts.push_back(to_json(l));
  return {
      {"chamber",
       {{"width_m", r.width_m},
        {"x_left_m", r.x_left_m},
        {"x_right_m", r.x_right_m},
        {"base_y_m", r.base_y_m},
        {"wall_top_y_m", r.wall_top_y_m},
        {"boundary_radius_m", r.boundary_radius_m},
        {"boundary_circles", r.boundary_circles}}},
      // Short aliases of the two heights a later stage positions against (nominal values, m).
      {"surface_y", r.surface_nominal_y_m},
      {"interface_y", r.interface_nominal_y_m},
      {"units", {{"surface_y", "m"}, {"interface_y", "m"}, {"*_m", "m"}, {"*_m2", "m^2 (per m thickness)"},
                 {"*_kg", "kg (per m thickness)"}, {"*_kg_m3", "kg/m^3"}, {"*_s", "s"}, {"*_m_s", "m/s"}, {"*_N", "N (per m thickness)"}}},
      {"interface_nominal_y_m", r.interface_nominal_y_m},
      {"interface_y_m", r.interface_y_m},
      {"surface_nominal_y_m", r.surface_nominal_y_m},
      {"surface_mean_y_m", r.surface_mean_y_m},
      {"surface_min_y_m", r.surface_min_y_m},
      {"surface_max_y_m", r.surface_max_y_m},
      {"material_ids",
       {{"bearing_layer", r.material_bearing},
        {"surface_layer", r.material_surface},
        {"boundary", r.material_boundary},
        {"pile", r.material_pile}}},
      {"mass_convention", r.mass_convention},
      {"templates", r.templates},
      {"size_min_m", r.size_min_m},
      {"size_max_m", r.size_max_m},
      {"particles", r.particles},
      {"elements", r.elements},
      {"trimmed", r.trimmed},
      {"contacts_soil_soil", r.contacts_soil_soil},
      {"contacts_soil_boundary", r.contacts_soil_boundary},
      {"bearing", layer_json(r.bearing)},
      {"surface", layer_json(r.surface)},
      {"criterion",
       {{"max_unbalanced", r.max_unbalanced},
        {"max_mean_speed_m_s", r.max_mean_speed_m_s},
        {"final", measure_json(r.final_measure)},
        {"settle_damping_ratio", r.settle_damping_ratio},
        {"representative_element_mass_bearing_kg", r.representative_mass_bearing_kg},
        {"representative_element_mass_surface_kg", r.representative_mass_surface_kg}}},
      {"lifts", lifts},
      {"steps", r.steps},
      {"time_s", r.time_s},
      {"dt_s", r.dt_s},
      {"dt_crit_s", r.dt_crit_s},
  };
}

std::string format_bed_report(const BedReport& r) {
  std::ostringstream o;
  o << "bed: " << r.particles << " particles (" << r.elements << " elements) in a " << fmt(r.width_m) << " m chamber, "
    << r.boundary_circles << " boundary circles; " << r.trimmed << " trimmed above y = " << fmt(r.surface_nominal_y_m)
    << " m\n";
  for (const LayerReport* L : {&r.bearing, &r.surface}) {
    o << "  " << L->layer << " (" << L->material << ", " << fmt(L->density_kg_m3) << " kg/m3): " << L->particles
      << " particles, thickness " << fmt(L->thickness_m) << " m (nominal " << fmt(L->thickness_nominal_m)
      << "), top " << fmt(L->top_mean_y_m) << " m [" << fmt(L->top_min_y_m) << ", " << fmt(L->top_max_y_m)
      << "], porosity " << fmt(L->porosity, 3) << " (interior "
      << (std::isfinite(L->porosity_interior) ? fmt(L->porosity_interior, 3) : std::string("n/a")) << "), coordination "
      << fmt(L->coordination, 3) << " (clumps " << fmt(L->coordination_bodies, 3) << ", mechanical "
      << fmt(L->coordination_mechanical, 3) << ", rattlers " << fmt(100 * L->rattler_fraction, 3) << "%)\n";
  }
  o << "  surface y: mean " << fmt(r.surface_mean_y_m) << " m, range [" << fmt(r.surface_min_y_m) << ", "
    << fmt(r.surface_max_y_m) << "] (nominal " << fmt(r.surface_nominal_y_m) << "); interface y " << fmt(r.interface_y_m)
    << " m (nominal " << fmt(r.interface_nominal_y_m) << ")\n";
  o << "  settled: " << measure_line(r.final_measure) << " (criterion < " << fmt(r.max_unbalanced) << ", < "
    << fmt(r.max_mean_speed_m_s) << " m/s)\n";
  o << "  " << (r.lifts.empty() ? 0 : r.lifts.size() - 1) << " lifts + final, " << r.steps << " steps, " << fmt(r.time_s) << " s simulated, dt "
    << fmt(r.dt_s) << " s (critical " << fmt(r.dt_crit_s) << " s)";
  return o.str();
}

double bed_surface_y(const nlohmann::json& bed, const std::string& file) {
  if (!bed.is_object() || !bed.contains("surface_y") || !bed["surface_y"].is_number())
    throw InputError(file, "/pilebed/stage/meta: bed.surface_y", "the bed's nominal surface height (m), written by pilebed-deposit");
  return bed["surface_y"].get<double>();
}

int bed_pile_material(const nlohmann::json& bed, const std::string& file) {
  if (!bed.is_object() || !bed.contains("material_ids") || !bed["material_ids"].is_object() ||
      !bed["material_ids"].contains("pile") || !bed["material_ids"]["pile"].is_number_integer())
    throw InputError(file, "/pilebed/stage/meta: bed.material_ids.pile",
                     "the material id of the pipe walls (an integer, -1 for none), written by pilebed-deposit");
  return bed["material_ids"]["pile"].get<int>();
}

int resolve_pile_materials(World& w, const Scene& sc, const nlohmann::json& bed, const std::string& file,
                           std::vector<std::string>& notes) {
  const int named = bed_pile_material(bed, file);
  const MaterialTable t = scene_material_table(sc);
  const bool same_size = t.size() == w.n_mat;
  bool same_springs = same_size, same_dashpots = same_size, same_walls = same_size;
  if (same_size)
    for (int a = 0; a < t.size(); ++a)
      for (int b = 0; b < t.size(); ++b) {
        const ContactParams& p = t.pair(a, b);
        const ContactParams& q = w.pair(a, b);
        const bool wall = t.material(a).role == MaterialRole::Wall || t.material(b).role == MaterialRole::Wall;
        const bool springs = p.kn == q.kn && p.ks == q.ks && p.mu == q.mu;
        if (wall) same_walls = same_walls && springs && p.cn == q.cn && p.cs == q.cs;
        else same_springs = same_springs && springs;
        same_dashpots = same_dashpots && p.cn == q.cn && p.cs == q.cs;
      }
  if (same_springs && (!same_dashpots || !same_walls)) {
    w.set_materials(t.size(), t.pair_array());
    if (!same_dashpots)
      notes.push_back("materials: the bed's dashpots differ from the scene's (settling damping?); the scene's are restored");
    if (!same_walls) notes.push_back("materials: the pairs with the pile material are the scene's (they differ from the bed's)");
  } else if (!same_springs) {
    notes.push_back("materials: warning: the bed's pair table (" + std::to_string(w.n_mat) +
                    " materials) is not the scene's (" + std::to_string(t.size()) + "); kept as it is");
  }
  if (named >= 0) {
    if (named >= w.n_mat)
      throw InputError(file, "/pilebed/stage/meta: bed.material_ids.pile",
                       "an index into the bed's " + std::to_string(w.n_mat) + " materials", std::to_string(named));
    return named;
  }
  if (!same_size)
    throw InputError(file, "/pilebed/stage/meta: bed.material_ids.pile",
                     "the material index of the pipe walls (the bed names none, and its pair table has " +
                         std::to_string(w.n_mat) + " materials where the scene has " + std::to_string(t.size()) + ")");
  return t.id("pile");
}

}  // namespace pilebed
