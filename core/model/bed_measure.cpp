// Measuring a bed (deposit.hpp, measure_bed; deposit_steps.hpp, bed_state): column-top profiles,
// counts, coordination, heights and porosity, every sum over bodies in stable-id order and over contacts
// in key order.
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <utility>

#include "core/base/error.hpp"
#include "core/model/deposit_steps.hpp"

namespace pilebed {
namespace deposition {
namespace {

constexpr double kPi = std::numbers::pi;

// Highest point of the selected elements in each of n columns across [0, W]: the exact top of each disc's
// arc within the column (not just of its centre's column), so a column is never empty in a full bed.
template <class Select>
std::vector<double> column_profile(const World& w, double W, int ncol, Select select) {
  std::vector<double> top(static_cast<std::size_t>(ncol), -std::numeric_limits<double>::infinity());
  const double cw = W / ncol;
  for (std::size_t id = 0; id < w.elem_slot.size(); ++id) {
    const int k = w.elem_slot[id];
    if (!select(k)) continue;
    const ElemHot& e = w.el[k];
    const int c0 = std::clamp(static_cast<int>(std::floor((e.x - e.r) / cw)), 0, ncol - 1);
    const int c1 = std::clamp(static_cast<int>(std::floor((e.x + e.r) / cw)), 0, ncol - 1);
    for (int c = c0; c <= c1; ++c) {
      const double lo = c * cw, hi = (c + 1) * cw;
      const double dx = e.x < lo ? lo - e.x : (e.x > hi ? e.x - hi : 0.0);
      if (dx > e.r) continue;
      top[c] = std::max(top[c], e.y + std::sqrt(e.r * e.r - dx * dx));
    }
  }
  return top;
}

struct ProfileStats {
  double mean = 0, min = 0, max = 0;
  int filled = 0;
};
ProfileStats profile_stats(const std::vector<double>& t) {
  ProfileStats p;
  p.min = std::numeric_limits<double>::infinity();
  p.max = -p.min;
  double sum = 0;
  for (double v : t) {
    if (!std::isfinite(v)) continue;
    sum += v;
    p.min = std::min(p.min, v);
    p.max = std::max(p.max, v);
    ++p.filled;
  }
  p.mean = p.filled ? sum / p.filled : std::numeric_limits<double>::quiet_NaN();
  return p;
}

int n_columns(const Setup& s) { return std::max(1, static_cast<int>(std::floor(s.W / s.smax))); }

bool is_soil_elem(const World& w, int k) { return w.bkind[w.ebody[k]] == BodyKind::Dynamic; }

// Union area of a dynamic body's elements (two discs; one disc: its area).
double body_area(const World& w, int b) {
  const int k0 = w.belem0[b], n = w.belemn[b];
  if (n == 1) return kPi * w.el[k0].r * w.el[k0].r;
  return two_disc_union(Vec(w.el[k0].x, w.el[k0].y), w.el[k0].r, Vec(w.el[k0 + 1].x, w.el[k0 + 1].y), w.el[k0 + 1].r).area;
}

// ---- the steps of measure_bed --------------------------------------------------------------------------------
// What they share, by stable id: each body's layer, its element contacts carrying a force, its distinct
// touching neighbours, and (soil bodies) its union area.
struct BodyTally {
  std::vector<int> layer;    // 0 bearing, 1 surface, -1 boundary
  std::vector<int> ncont;
  std::vector<int> nneigh;
  std::vector<double> area;
};

LayerReport& layer_report(BedReport& r, int l) { return l == 0 ? r.bearing : r.surface; }

// The chamber, the nominal heights, the material ids and the particle sizes: what the scene and the
// table say, before anything is measured.
void chamber_fields(const Scene& scene, const MaterialTable& table, BedReport& r) {
  const ChamberSpec& ch = scene.chamber;
  const double W = ch.width, rb = ch.boundary_radius, base = rb;
  const double bed_h = ch.bearing_thickness + ch.surface_thickness;
  r.width_m = W;
  r.x_left_m = 0;
  r.x_right_m = W;
  r.base_y_m = base;
  r.wall_top_y_m = base + wall_height(scene);
  r.boundary_radius_m = rb;
  r.interface_nominal_y_m = base + ch.bearing_thickness;
  r.surface_nominal_y_m = base + bed_h;
  r.material_bearing = table.id("bearing_layer");
  r.material_surface = table.id("surface_layer");
  r.material_boundary = table.id("boundary");
  r.material_pile = -1;
  for (int m = 0; m < table.size(); ++m)
    if (table.material(m).name == "pile") r.material_pile = m;
  r.mass_convention = scene.particles.mass_convention;
  r.size_min_m = scene.particles.size_min;
  r.size_max_m = scene.particles.size_max;
}

// Each body's layer by the material of its first element (-1: a boundary circle, counted into r).
std::vector<int> body_layers(const World& w, const int mats[2], BedReport& r) {
  const std::size_t nb = w.body_slot.size();
  std::vector<int> layer(nb, -1);
  r.boundary_circles = 0;
  for (std::size_t id = 0; id < nb; ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] != BodyKind::Dynamic) {
      ++r.boundary_circles;
      continue;
    }
    const int mat = w.el[w.belem0[b]].mat;
    layer[id] = mat == mats[0] ? 0 : (mat == mats[1] ? 1 : -1);
    if (layer[id] < 0) throw Error("measure_bed: particle " + std::to_string(id) + " has material " + std::to_string(mat) +
                                   ", neither bearing_layer nor surface_layer");
  }
  return layer;
}

// Element contacts carrying a force, in key order: per body (ncont), per layer and in all (soil–soil,
// soil–boundary); then the distinct touching neighbours per body (nneigh).
void count_contacts(const World& w, BodyTally& t, BedReport& r) {
  const std::size_t nb = w.body_slot.size();
  t.ncont.assign(nb, 0);
  std::vector<std::pair<std::int64_t, std::int64_t>> pairs;
  r.contacts_soil_soil = r.contacts_soil_boundary = 0;
  for (int l = 0; l < 2; ++l) layer_report(r, l).contacts_soil = layer_report(r, l).contacts_boundary = 0;
  for (std::int32_t k : w.corder) {
    if (static_cast<std::size_t>(k) >= w.n_cc) continue;
    const ContactForce& f = w.cforce[k];
    if (f.fx == 0 && f.fy == 0) continue;
    const Contact& c = w.contacts[k];
    const std::int64_t ia = w.bid[w.ebody[c.a]], ib = w.bid[w.ebody[c.b]];
    const bool da = t.layer[ia] >= 0, db = t.layer[ib] >= 0;
    if (da) ++t.ncont[ia];
    if (db) ++t.ncont[ib];
    pairs.emplace_back(std::min(ia, ib), std::max(ia, ib));
    if (da && db) {
      ++r.contacts_soil_soil;
      ++layer_report(r, t.layer[ia]).contacts_soil;
      if (t.layer[ib] != t.layer[ia]) ++layer_report(r, t.layer[ib]).contacts_soil;
    } else {
      ++r.contacts_soil_boundary;
      ++layer_report(r, da ? t.layer[ia] : t.layer[ib]).contacts_boundary;
    }
  }
  std::sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
  t.nneigh.assign(nb, 0);
  for (auto [a, b] : pairs) {
    if (t.layer[a] >= 0) ++t.nneigh[a];
    if (t.layer[b] >= 0) ++t.nneigh[b];
  }
}

// Layer l's material, counts, mass, particle area (each body's into t.area) and coordination numbers.
void count_layer(const World& w, const MaterialTable& table, int l, int mat, BodyTally& t, LayerReport& L) {
  L.layer = l == 0 ? "bearing" : "surface";
  L.material = table.material(mat).name;
  L.material_id = mat;
  L.density_kg_m3 = table.material(mat).density;
  L.particles = L.elements = 0;
  L.mass_kg = L.particle_area_m2 = 0;
  std::int64_t zsum = 0, zb = 0, zm = 0, nm = 0, rattlers = 0;
  for (std::size_t id = 0; id < t.layer.size(); ++id) {
    if (t.layer[id] != l) continue;
    const int b = w.body_slot[id];
    ++L.particles;
    L.elements += w.belemn[b];
    L.mass_kg += w.bm[b];
    t.area[id] = body_area(w, b);
    L.particle_area_m2 += t.area[id];
    zsum += t.ncont[id];
    zb += t.nneigh[id];
    if (t.ncont[id] >= 2) {
      zm += t.ncont[id];
      ++nm;
    } else {
      ++rattlers;
    }
  }
  const double np = static_cast<double>(L.particles);
  L.coordination = L.particles ? zsum / np : 0.0;
  L.coordination_bodies = L.particles ? zb / np : 0.0;
  L.coordination_mechanical = nm ? static_cast<double>(zm) / nm : 0.0;
  L.rattler_fraction = L.particles ? rattlers / np : 0.0;
}

// Heights: each layer's own top profile; the surface layer sits on the bearing layer's profile.
void layer_heights(const World& w, const Scene& scene, int ncol, const int mats[2], BedReport& r) {
  const ChamberSpec& ch = scene.chamber;
  const double W = ch.width, base = ch.boundary_radius;
  auto layer_elem = [&](int l) { return [&, l](int k) { return is_soil_elem(w, k) && w.el[k].mat == mats[l]; }; };
  const ProfileStats pb = profile_stats(column_profile(w, W, ncol, layer_elem(0)));
  const ProfileStats pall = profile_stats(column_profile(w, W, ncol, [&](int k) { return is_soil_elem(w, k); }));
  r.bearing.bottom_y_m = base;
  r.bearing.top_nominal_y_m = r.interface_nominal_y_m;
  r.bearing.top_mean_y_m = pb.mean;
  r.bearing.top_min_y_m = pb.min;
  r.bearing.top_max_y_m = pb.max;
  r.interface_y_m = pb.mean;
  r.surface.bottom_y_m = pb.mean;
  r.surface.top_nominal_y_m = r.surface_nominal_y_m;
  if (r.surface.particles) {
    const ProfileStats ps = profile_stats(column_profile(w, W, ncol, layer_elem(1)));
    r.surface.top_mean_y_m = ps.mean;
    r.surface.top_min_y_m = ps.min;
    r.surface.top_max_y_m = ps.max;
  } else {
    r.surface.top_mean_y_m = r.surface.top_min_y_m = r.surface.top_max_y_m = pb.mean;
  }
  r.surface_mean_y_m = pall.mean;
  r.surface_min_y_m = pall.min;
  r.surface_max_y_m = pall.max;
  r.bearing.thickness_nominal_m = ch.bearing_thickness;
  r.surface.thickness_nominal_m = ch.surface_thickness;
}

// Particle area inside the window [x0, x1] × [y0, y1]: whole where a body's box lies inside, clipped
// exactly where it crosses the window's edge.
double area_in_window(const World& w, const BodyTally& t, double x0, double x1, double y0, double y1) {
  const std::vector<Vec> rect{Vec(x0, y0), Vec(x1, y0), Vec(x1, y1), Vec(x0, y1)};
  double filled = 0;
  for (std::size_t id = 0; id < t.layer.size(); ++id) {
    if (t.layer[id] < 0) continue;
    const int b = w.body_slot[id];
    double bx0 = 1e300, bx1 = -1e300, by0 = 1e300, by1 = -1e300;
    for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) {
      bx0 = std::min(bx0, w.el[k].x - w.el[k].r);
      bx1 = std::max(bx1, w.el[k].x + w.el[k].r);
      by0 = std::min(by0, w.el[k].y - w.el[k].r);
      by1 = std::max(by1, w.el[k].y + w.el[k].r);
    }
    if (bx1 <= x0 || bx0 >= x1 || by1 <= y0 || by0 >= y1) continue;
    if (bx0 >= x0 && bx1 <= x1 && by0 >= y0 && by1 <= y1) {
      filled += t.area[id];
      continue;
    }
    const int k0 = w.belem0[b];
    const Disc d0{Vec(w.el[k0].x, w.el[k0].y), w.el[k0].r};
    if (w.belemn[b] == 1) filled += polygon_disc_area(rect, d0);
    else filled += polygon_two_disc_area(rect, d0, Disc{Vec(w.el[k0 + 1].x, w.el[k0 + 1].y), w.el[k0 + 1].r});
  }
  return filled;
}

// Each layer's thickness and porosity, whole and in its interior window: one particle size in from the
// walls, the floor, the interface and the surface.
void layer_porosity(const World& w, const Scene& scene, const BodyTally& t, BedReport& r) {
  const double W = scene.chamber.width, base = scene.chamber.boundary_radius;
  const double smax = scene.particles.size_max;
  const double pb_mean = r.interface_y_m, pall_min = r.surface_min_y_m;
  const double win[2][2] = {{base + smax, pb_mean - smax}, {pb_mean + smax, pall_min - smax}};
  for (int l = 0; l < 2; ++l) {
    LayerReport& L = layer_report(r, l);
    L.thickness_m = L.top_mean_y_m - L.bottom_y_m;
    L.porosity = L.thickness_m > 0 ? 1 - L.particle_area_m2 / (W * L.thickness_m) : std::numeric_limits<double>::quiet_NaN();
    const double x0 = smax, x1 = W - smax, y0 = win[l][0], y1 = win[l][1];
    L.porosity_interior = std::numeric_limits<double>::quiet_NaN();
    if (y1 - y0 < smax || x1 <= x0) continue;
    const double filled = area_in_window(w, t, x0, x1, y0, y1);
    L.porosity_interior = 1 - filled / ((x1 - x0) * (y1 - y0));
  }
}

}  // namespace

// Soil state of the bed: the mean top, the highest point, the particle area.
BedState bed_state(const World& w, const Setup& s) {
  BedState b;
  b.top_mean = s.base;
  b.top_max = s.base;
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int sl = w.body_slot[id];
    if (w.bkind[sl] != BodyKind::Dynamic) continue;
    ++b.particles;
    b.area += body_area(w, sl);
    for (int k = w.belem0[sl]; k < w.belem0[sl] + w.belemn[sl]; ++k) b.top_max = std::max(b.top_max, w.el[k].y + w.el[k].r);
  }
  if (b.particles) b.top_mean = profile_stats(column_profile(w, s.W, n_columns(s), [&](int k) { return is_soil_elem(w, k); })).mean;
  return b;
}

}  // namespace deposition

void measure_bed(const World& w, const Scene& scene, const MaterialTable& table, BedReport& r) {
  using namespace deposition;
  chamber_fields(scene, table, r);
  const int ncol = std::max(1, static_cast<int>(std::floor(scene.chamber.width / scene.particles.size_max)));
  const int mats[2] = {r.material_bearing, r.material_surface};
  BodyTally t;
  t.layer = body_layers(w, mats, r);
  count_contacts(w, t, r);
  r.particles = r.elements = 0;
  t.area.assign(t.layer.size(), 0.0);
  for (int l = 0; l < 2; ++l) {
    LayerReport& L = layer_report(r, l);
    count_layer(w, table, l, mats[l], t, L);
    r.particles += L.particles;
    r.elements += L.elements;
  }
  layer_heights(w, scene, ncol, mats, r);
  layer_porosity(w, scene, t, r);
}

}  // namespace pilebed
