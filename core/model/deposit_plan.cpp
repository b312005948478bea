// The plan of a deposition (deposit_steps.hpp): every check of the scene and templates, and what the
// lifts need before the first body is placed — materials, chamber geometry, the settling pair table, the
// critical step, the heights of the lifts.
#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/base/error.hpp"
#include "core/engine/contact_law.hpp"
#include "core/engine/engine.hpp"
#include "core/model/deposit.hpp"
#include "core/model/deposit_steps.hpp"

namespace pilebed {
namespace deposition {
namespace {

constexpr double kPi = std::numbers::pi;

std::vector<TemplateInfo> template_info(const std::vector<TwoDiscTemplate>& t, bool element_sum) {
  std::vector<TemplateInfo> out;
  out.reserve(t.size());
  for (const TwoDiscTemplate& q : t) {
    TemplateInfo i;
    i.c = q.offset;
    i.r = q.radius;
    const UnionMass u = two_disc_union(i.c[0], i.r[0], i.c[1], i.r[1]);
    i.union_area = u.area;
    i.mass = element_sum ? element_sum_mass(i.c[0], i.r[0], i.c[1], i.r[1]) : u;
    for (int k = 0; k < 2; ++k) i.bound = std::max(i.bound, (i.c[k] - i.mass.centroid).norm() + i.r[k]);
    out.push_back(i);
  }
  return out;
}

// c = 2 h √(k m) on every pair with a soil side, m the representative element mass of the lighter soil
// side: using the lighter one never gives the lightest elements a damping ratio above the one asked for
// by more than the spread of element masses within a layer, and the damping ratio is what limits the
// stable step of a damped contact. The scene's value is kept where it is larger (the boundary's dashpots
// are ×10 to absorb waves, and settling must not undo that).
std::vector<ContactParams> settle_table(const MaterialTable& t, double h, const std::vector<double>& m_rep) {
  const int n = t.size();
  std::vector<ContactParams> out = t.pair_array();
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b) {
      const double ma = m_rep[a], mb = m_rep[b];
      double m = 0;
      if (ma > 0 && mb > 0) m = std::min(ma, mb);
      else m = std::max(ma, mb);
      if (!(m > 0)) continue;
      ContactParams& p = out[static_cast<std::size_t>(a) * n + b];
      // The linear law's dashpots; a law that sets its damping by a parameter of its own keeps it.
      if (p.law != ContactLaw::linear) continue;
      p.cn = std::max(p.cn, 2 * h * std::sqrt(p.kn * m));
      p.cs = std::max(p.cs, 2 * h * std::sqrt(p.ks * m));
    }
  return out;
}

// What scene_from_json does not check because only deposition knows it matters.
void check_deposit_values(const Scene& scene, const std::string& f) {
  const ChamberSpec& ch = scene.chamber;
  const ParticleSpec& pp = scene.particles;
  const DepositSpec& dp = scene.deposit;
  if (!(pp.size_min > 0)) throw InputError(f, "particles.size_min", "a positive size in m", fmt(pp.size_min));
  if (!(pp.size_max >= pp.size_min))
    throw InputError(f, "particles.size_max", "at least particles.size_min (" + fmt(pp.size_min) + " m)", fmt(pp.size_max));
  if (!(pp.size_max <= ch.width / 4))
    throw InputError(f, "particles.size_max", "at most a quarter of chamber.width (" + fmt(ch.width / 4) + " m)",
                     fmt(pp.size_max));
  if (!(dp.final_settle_time >= 0))
    throw InputError(f, "deposit.final_settle_time", "a time >= 0 in s", fmt(dp.final_settle_time));
  if (!(ch.wall_height >= 0)) throw InputError(f, "chamber.wall_height", "a height >= 0 in m (0: automatic)", fmt(ch.wall_height));
  if (!(dp.lift_thickness >= pp.size_max))
    throw InputError(f, "deposit.lift_thickness", "at least particles.size_max (" + fmt(pp.size_max) + " m)",
                     fmt(dp.lift_thickness));
}

// The scene's table and the ids of the two soil layers and the boundary (both layers of role soil).
void resolve_materials(Setup& s, const Scene& scene) {
  const std::string& f = s.file;
  s.table = scene_material_table(scene);
  try {
    s.m_bearing = s.table.id("bearing_layer");
    s.m_surface = s.table.id("surface_layer");
    s.m_boundary = s.table.id("boundary");
  } catch (const InputError& e) {
    throw InputError(f, "materials", "the materials bearing_layer, surface_layer and boundary", e.what());
  }
  for (int m : {s.m_bearing, s.m_surface})
    if (s.table.material(m).role != MaterialRole::Soil)
      throw InputError(f, "materials", "material " + s.table.material(m).name + " with role soil",
                       to_string(s.table.material(m).role));
}

// Heights of the base, interface, surface and wall top (deposit.hpp draws them), the size range and the
// gap between placed particles.
void plan_chamber(Setup& s, const Scene& scene) {
  const ChamberSpec& ch = scene.chamber;
  const ParticleSpec& pp = scene.particles;
  s.W = ch.width;
  s.rb = ch.boundary_radius;
  s.base = s.rb;
  s.y_interface = s.base + ch.bearing_thickness;
  s.y_surface = s.y_interface + ch.surface_thickness;
  const double bed_h = ch.bearing_thickness + ch.surface_thickness;
  const double wall_h = wall_height(scene);
  if (wall_h < bed_h + pp.size_max)
    throw InputError(s.file, "chamber.wall_height",
                     "at least the bed height plus a particle (" + fmt(bed_h + pp.size_max) + " m)", fmt(wall_h));
  s.wall_top = s.base + wall_h;
  s.smin = pp.size_min;
  s.smax = pp.size_max;
  s.overfill = pp.size_max;
  // Gap between placed particles (and above the bed): deposit.placement_gap, more than the skin, so that a
  // falling lift has no contact candidates until it lands (the Verlet list then costs nothing during the fall).
  s.gap = std::max(scene.deposit.placement_gap, 0.05 * pp.size_min);
}

// The templates at unit size, the mean particle area, the representative element mass of each layer
// and the settling pair table built from it.
void plan_masses(Setup& s, const Scene& scene, const std::vector<TwoDiscTemplate>& templates) {
  s.tmpl = template_info(templates, scene.particles.mass_convention == "element_sum");
  double a_mean = 0, e_mean = 0;
  for (const TemplateInfo& t : s.tmpl) {
    a_mean += t.union_area;
    e_mean += 0.5 * kPi * (t.r[0] * t.r[0] + t.r[1] * t.r[1]);
  }
  a_mean /= static_cast<double>(s.tmpl.size());
  e_mean /= static_cast<double>(s.tmpl.size());
  // E[s²] of a size uniform on [a, b].
  const double es2 = (s.smin * s.smin + s.smin * s.smax + s.smax * s.smax) / 3;
  s.mean_area = es2 * a_mean;

  // Representative element mass: the mean element of the layer (mean over templates and both elements of
  // ρ π r², at the mean of size²).
  s.m_rep.assign(static_cast<std::size_t>(s.table.size()), 0.0);
  for (int m : {s.m_bearing, s.m_surface}) s.m_rep[m] = s.table.material(m).density * es2 * e_mean;
  s.settle = settle_table(s.table, scene.deposit.settle_damping_ratio, s.m_rep);
}

// The lightest body any lift can draw (every template at size_min in either soil) against the stiffest
// contact of the settling table: the engine's critical step for it (critical_dt), and the lightest mass
// per soil material.
struct Lightest {
  double kmax = 0, om_max = 0;
  std::vector<double> m_light;  // per material; 0 where not soil
};

Lightest lightest_bodies(const Setup& s) {
  Lightest l;
  // The largest element any lift can draw bounds a stiffness that grows with the overlap (contact_law.hpp).
  double r_max = 0;
  for (const TemplateInfo& t : s.tmpl) r_max = std::max(r_max, s.smax * t.bound);
  for (const ContactParams& p : s.settle)
    l.kmax = std::max(l.kmax, contact_stiffness_bound(p, r_max, SimParams{}.max_overlap_ratio));
  l.m_light.assign(static_cast<std::size_t>(s.table.size()), 0.0);
  for (int m : {s.m_bearing, s.m_surface}) {
    l.m_light[m] = 1e300;
    for (const TemplateInfo& t : s.tmpl) {
      const double rho = s.table.material(m).density, sz = s.smin;
      const double mass = rho * sz * sz * t.mass.area, inertia = rho * sz * sz * sz * sz * t.mass.polar_moment;
      const double reach = sz * t.bound;
      l.om_max = std::max(l.om_max, std::sqrt(2 * l.kmax * (1 / mass + reach * reach / inertia)));
      l.m_light[m] = std::min(l.m_light[m], mass);
    }
  }
  return l;
}

// Damping ratio of the settling table on the lightest pair it can meet: reduced mass m/2 between two
// light soil bodies (the lighter material's), m against a fixed or kinematic body.
double settling_damping_ratio(const Setup& s, const std::vector<double>& m_light) {
  double zeta = 0;
  for (int a = 0; a < s.table.size(); ++a)
    for (int b = 0; b < s.table.size(); ++b) {
      if (!(s.m_rep[a] > 0 || s.m_rep[b] > 0)) continue;
      const ContactParams& p = s.settle[static_cast<std::size_t>(a) * s.table.size() + b];
      if (p.law != ContactLaw::linear) continue;  // the linear law's damping ratio (settle_table)
      const double mu = (s.m_rep[a] > 0 && s.m_rep[b] > 0) ? std::min(m_light[a], m_light[b]) / 2
                                                            : std::max(m_light[a], m_light[b]);
      zeta = std::max({zeta, p.cn / (2 * std::sqrt(p.kn * mu)), p.cs / (2 * std::sqrt(p.ks * mu))});
    }
  return zeta;
}

// Critical step, as the engine computes it (critical_dt), for the lightest body any lift can draw.
// Checked here, before any work, so that a bad deposit.dt is refused as input naming the field (the
// engine would refuse it only after the first lift is built). With settling damping, a damped contact
// is stable only for dt < (2/ω)(√(1+ζ²) − ζ); that bound gets a factor-2 margin and is checked beside
// the engine's safety fraction.
void check_time_step(Setup& s, const DepositSpec& dp) {
  const Lightest l = lightest_bodies(s);
  s.dt_crit = 2 / l.om_max;
  const double zeta = settling_damping_ratio(s, l.m_light);
  const double m_lightest = std::min(l.m_light[s.m_bearing], l.m_light[s.m_surface]);
  const double damped = 0.5 * (std::sqrt(1 + zeta * zeta) - zeta);
  SimParams sp;
  const double limit = std::min(sp.dt_safety, damped) * s.dt_crit;
  if (dp.dt > limit)
    throw InputError(s.file, "deposit.dt",
                     "at most " + fmt(limit) + " s (critical step " + fmt(s.dt_crit) + " s of the lightest particle, " +
                         fmt(m_lightest) + " kg at size_min, stiffest contact " + fmt(l.kmax) + " N/m; safety " +
                         fmt(sp.dt_safety) + ", damped-contact bound " + fmt(damped) + " at damping ratio " + fmt(zeta) +
                         ")",
                     fmt(dp.dt) + " s");
}

// How often the criterion is checked, and the lifts' target heights.
void plan_lifts(Setup& s, const ChamberSpec& ch, const DepositSpec& dp) {
  // Check the criterion every ~2 ms of simulated time, but no more often than every 100 steps: often
  // enough to stop within a few ms of settling and to catch each kinetic-energy maximum of the bed's
  // vibration (periods of 0.1 s and more), rarely enough that measuring (one pass over bodies and
  // contacts) costs about 1% of stepping.
  s.chunk = std::max<std::int64_t>(100, std::llround(2e-3 / dp.dt));

  // Lifts of (at most) deposit.lift_thickness each, equal within a layer; targets are absolute heights,
  // so the error of one lift is corrected by the next instead of accumulating.
  const double L = dp.lift_thickness;
  const int nb = std::max(1, static_cast<int>(std::ceil(ch.bearing_thickness / L - 1e-9)));
  for (int k = 1; k <= nb; ++k) s.lifts.push_back({0, s.base + ch.bearing_thickness * k / nb});
  if (ch.surface_thickness > 0) {
    const int ns = std::max(1, static_cast<int>(std::ceil(ch.surface_thickness / L - 1e-9)));
    for (int k = 1; k <= ns; ++k) s.lifts.push_back({1, s.y_interface + ch.surface_thickness * k / ns});
  }
  // The last lift overfills by one particle size, so that the trim has a full surface to cut.
  s.lifts.back().target += s.overfill;
}

}  // namespace

// chamber.wall_height, or by default 1.25 × the bed height (and at least two particle sizes above it, for
// thin test beds): the side walls must hold the overfilled bed, not the placement band above it, which
// falls straight down.
double wall_height(const Scene& sc) {
  const double bed_h = sc.chamber.bearing_thickness + sc.chamber.surface_thickness;
  return sc.chamber.wall_height > 0 ? sc.chamber.wall_height : std::max(1.25 * bed_h, bed_h + 2 * sc.particles.size_max);
}

// The checks run in this order, so that of several bad values the same one is always named first.
Setup make_setup(const Scene& scene, const std::vector<TwoDiscTemplate>& templates) {
  Setup s;
  s.scene = &scene;
  s.file = scene.source.empty() ? std::string("scene") : scene.source;
  check_templates(templates, "templates");
  check_deposit_values(scene, s.file);
  resolve_materials(s, scene);
  plan_chamber(s, scene);
  plan_masses(s, scene, templates);
  check_time_step(s, scene.deposit);
  plan_lifts(s, scene.chamber, scene.deposit);
  return s;
}

}  // namespace deposition

MaterialTable scene_material_table(const Scene& scene) {
  if (scene.materials.is_object() && scene.materials.empty()) return make_table1(MaterialSource::AsPublished);
  return material_table_from_json(scene.materials, scene.source.empty() ? "scene" : scene.source, "materials");
}

void check_templates(const std::vector<TwoDiscTemplate>& t, const std::string& source) {
  using deposition::fmt;
  if (t.empty()) throw InputError(source, "templates", "at least one two-disc template", "none");
  for (std::size_t k = 0; k < t.size(); ++k) {
    const std::string f = "templates[" + std::to_string(k) + "]";
    for (int e = 0; e < 2; ++e) {
      if (!(std::isfinite(t[k].radius[e]) && t[k].radius[e] > 0))
        throw InputError(source, f + ".radius[" + std::to_string(e) + "]", "a finite radius > 0", fmt(t[k].radius[e], 17));
      if (!(std::isfinite(t[k].offset[e].x()) && std::isfinite(t[k].offset[e].y())))
        throw InputError(source, f + ".offset[" + std::to_string(e) + "]", "finite coordinates");
    }
    const double ext = two_disc_extent(Disc{t[k].offset[0], t[k].radius[0]}, Disc{t[k].offset[1], t[k].radius[1]});
    // The template's size is its longest extent, 1 by construction; a looser file would silently rescale
    // every particle size.
    if (!(std::fabs(ext - 1) <= 1e-6))
      throw InputError(source, f, "a template of longest extent 1 (the size convention of shape_fit.hpp)", fmt(ext, 17));
  }
}

void validate_deposit(const Scene& scene, const std::vector<TwoDiscTemplate>& templates) {
  (void)deposition::make_setup(scene, templates);
}

}  // namespace pilebed
