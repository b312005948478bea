#include "core/model/biaxial_sample.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "core/base/error.hpp"
#include "core/base/format.hpp"

namespace pilebed {
namespace {

using nlohmann::json;

double bed_number(const json& bed, const std::string& file, const std::string& key) {
  const json* node = &bed;
  std::size_t from = 0;
  while (true) {
    const std::size_t dot = key.find('.', from);
    const std::string part = key.substr(from, dot == std::string::npos ? std::string::npos : dot - from);
    if (!node->is_object() || !node->contains(part))
      throw InputError(file, "/pilebed/stage/meta: bed." + key, "a number (a bed written by pilebed-deposit)", "none");
    node = &(*node)[part];
    if (dot == std::string::npos) break;
    from = dot + 1;
  }
  if (!node->is_number())
    throw InputError(file, "/pilebed/stage/meta: bed." + key, "a number", node->dump());
  return node->get<double>();
}

// A kinematic wall: a body at the capsule's midpoint owning one capsule from (ax, ay) to (bx, by) relative
// to it. Returns the segment index.
int add_wall(World& w, double cx, double cy, double ax, double ay, double bx, double by, double radius, int mat,
             int& body) {
  body = w.add_body(BodyKind::Kinematic, cx, cy, 0.0, 0.0, 0.0, {}, {}, {}, {});
  Segment s;
  s.body = body;
  s.end_ax = ax;
  s.end_ay = ay;
  s.end_bx = bx;
  s.end_by = by;
  s.half_t = radius;
  s.mat = mat;
  s.pile = -1;
  s.feature_override = WallFeature::Other;
  // In the world frame now (the engine refreshes them every step; the plan measures the box before one).
  s.world_ax = cx + ax;
  s.world_ay = cy + ay;
  s.world_bx = cx + bx;
  s.world_by = cy + by;
  return w.add_segment(s);
}

}  // namespace

BiaxialSample cut_biaxial_sample(const World& bed_world, const json& bed, const Scene& scene, double d50,
                                 const std::string& bed_file, const std::string& scene_file) {
  const BiaxialSpec& spec = scene.biaxial;
  BiaxialSample out;
  out.layer = spec.layer;
  const std::string lkey = spec.layer == "bearing" ? "bearing" : "surface";
  const std::string mkey = spec.layer == "bearing" ? "material_ids.bearing_layer" : "material_ids.surface_layer";
  out.material = static_cast<int>(bed_number(bed, bed_file, mkey));
  if (out.material < 0 || out.material >= bed_world.n_mat)
    throw InputError(bed_file, "/pilebed/stage/meta: bed." + mkey,
                     "the material of the " + lkey + " layer in the bed's " + std::to_string(bed_world.n_mat) + " materials",
                     std::to_string(out.material));
  if (bed_number(bed, bed_file, lkey + ".particles") < 1)
    throw InputError(bed_file, "/pilebed/stage/meta: bed." + lkey + ".particles", "a bed with a " + lkey + " layer", "0 particles");
  out.density = bed_number(bed, bed_file, lkey + ".density_kg_m3");
  const double x_left = bed_number(bed, bed_file, "chamber.x_left_m"), x_right = bed_number(bed, bed_file, "chamber.x_right_m");
  const double surface = bed_number(bed, bed_file, "surface_y");
  if (spec.layer == "bearing") {
    out.layer_y0 = bed_number(bed, bed_file, "bearing.bottom_y_m");
    out.layer_y1 = bed_number(bed, bed_file, "interface_y_m");
  } else {
    out.layer_y0 = bed_number(bed, bed_file, "interface_y_m");
    out.layer_y1 = bed_number(bed, bed_file, "surface_min_y_m");
  }
  out.d50 = d50;
  const double d = out.d50;
  const double W = spec.width_grains * d, H = spec.height_grains * d;
  // One grain size inside the layer and the chamber: the fabric next to a boundary or the other layer is
  // not the layer's.
  const double y_lo = out.layer_y0 + d, y_hi = out.layer_y1 - d;
  const double room_y = y_hi - y_lo, room_x = (x_right - x_left) - 2 * d;
  if (!(H <= room_y))
    throw InputError(scene_file, "biaxial.height_grains",
                     "a sample that fits the " + lkey + " layer: at most " + fmt("%.4g", std::max(0.0, room_y) / d) +
                         " median grain sizes (" + fmt("%.4g", d) + " m) in its " + fmt("%.4g", out.layer_y1 - out.layer_y0) +
                         " m less a grain size at each side",
                     fmt("%.4g", spec.height_grains));
  if (!(W <= room_x))
    throw InputError(scene_file, "biaxial.width_grains",
                     "a sample that fits the chamber: at most " + fmt("%.4g", room_x / d) + " median grain sizes",
                     fmt("%.4g", spec.width_grains));
  const double depth = spec.depth > 0 ? spec.depth : scene.pile.install_depth;
  const double yc_want = surface - depth;
  if (spec.depth > 0 && !(yc_want > out.layer_y0 && yc_want < out.layer_y1))
    throw InputError(scene_file, "biaxial.depth",
                     "a depth within the " + lkey + " layer (" + fmt("%.4g", surface - out.layer_y1) + " to " +
                         fmt("%.4g", surface - out.layer_y0) + " m below the surface)",
                     fmt("%.4g", spec.depth));
  const double yc = std::clamp(yc_want, y_lo + 0.5 * H, y_hi - 0.5 * H);
  const double xc = 0.5 * (x_left + x_right);
  out.window_x0 = xc - 0.5 * W;
  out.window_x1 = xc + 0.5 * W;
  out.window_y0 = yc - 0.5 * H;
  out.window_y1 = yc + 0.5 * H;

  World& w = out.world;
  w.params = bed_world.params;
  w.params.gx = 0;
  w.params.gy = 0;
  w.set_materials(bed_world.n_mat, bed_world.pair_table);
  // The clumps, in stable-id order (the sample's ids follow the bed's order).
  double rmin = std::numeric_limits<double>::infinity();
  for (std::size_t id = 0; id < bed_world.body_slot.size(); ++id) {
    const int s = bed_world.body_slot[id];
    if (bed_world.bkind[s] != BodyKind::Dynamic || bed_world.belemn[s] == 0) continue;
    if (bed_world.el[bed_world.belem0[s]].mat != out.material) continue;
    if (!(bed_world.bx[s] >= out.window_x0 && bed_world.bx[s] < out.window_x1 && bed_world.by[s] >= out.window_y0 &&
          bed_world.by[s] < out.window_y1))
      continue;
    std::vector<double> ox, oy, rr;
    std::vector<int> mm;
    for (int k = bed_world.belem0[s]; k < bed_world.belem0[s] + bed_world.belemn[s]; ++k) {
      ox.push_back(bed_world.el_offset_x[k]);
      oy.push_back(bed_world.el_offset_y[k]);
      rr.push_back(bed_world.el[k].r);
      mm.push_back(bed_world.el[k].mat);
      rmin = std::min(rmin, bed_world.el[k].r);
    }
    const int nid = w.add_body(BodyKind::Dynamic, bed_world.bx[s], bed_world.by[s], bed_world.bth[s], bed_world.bm[s],
                               bed_world.bI[s], ox, oy, rr, mm);
    const int ns = w.body_slot[nid];
    w.bc[ns] = bed_world.bc[s];
    w.bs[ns] = bed_world.bs[s];
    ++out.grains;
  }
  if (out.grains < 16)
    throw InputError(scene_file, "biaxial.width_grains", "a window holding at least 16 clumps of the " + lkey + " layer",
                     std::to_string(out.grains) + " clumps");

  const int wm = add_wall_material(w, out.material, spec.wall_friction);
  out.walls = enclose_sample(w, wm, 0.5 * rmin);
  return out;
}

int add_wall_material(World& w, int like, double mu) {
  const int n0 = w.n_mat, n = n0 + 1;
  std::vector<ContactParams> table(static_cast<std::size_t>(n * n));
  for (int a = 0; a < n0; ++a)
    for (int b = 0; b < n0; ++b) table[static_cast<std::size_t>(a * n + b)] = w.pair(a, b);
  for (int a = 0; a < n; ++a) {
    ContactParams p = w.pair(a < n0 ? a : like, like);
    p.mu = mu;
    table[static_cast<std::size_t>(a * n + n0)] = p;
    table[static_cast<std::size_t>(n0 * n + a)] = p;
  }
  w.set_materials(n, table);
  return n0;
}

BiaxialWalls enclose_sample(World& w, int wall_material, double radius) {
  w.sync_elements();  // the elements' world positions, from their bodies
  double ex0 = std::numeric_limits<double>::infinity(), ex1 = -ex0, ey0 = ex0, ey1 = -ex0;
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) {
      const ElemHot& e = w.el[k];
      ex0 = std::min(ex0, e.x - e.r);
      ex1 = std::max(ex1, e.x + e.r);
      ey0 = std::min(ey0, e.y - e.r);
      ey1 = std::max(ey1, e.y + e.r);
    }
  }
  if (!(ex1 > ex0)) throw Error("biaxial sample: no grains to enclose");
  BiaxialWalls out;
  out.radius = radius;
  out.material = wall_material;
  const double r = radius, wx = ex1 - ex0, wy = ey1 - ey0, mx = 0.25 * wx + 2 * r, my = 0.25 * wy + 2 * r;
  const double cx = 0.5 * (ex0 + ex1), cy = 0.5 * (ey0 + ey1);
  auto& B = out.body;
  auto& S = out.seg;
  S[kWallBottom] = add_wall(w, cx, ey0 - r, -0.5 * wx - mx, 0, 0.5 * wx + mx, 0, r, wall_material, B[kWallBottom]);
  S[kWallTop] = add_wall(w, cx, ey1 + r, -0.5 * wx - mx, 0, 0.5 * wx + mx, 0, r, wall_material, B[kWallTop]);
  S[kWallLeft] = add_wall(w, ex0 - r, cy, 0, -0.5 * wy - my, 0, 0.5 * wy + my, r, wall_material, B[kWallLeft]);
  S[kWallRight] = add_wall(w, ex1 + r, cy, 0, -0.5 * wy - my, 0, 0.5 * wy + my, r, wall_material, B[kWallRight]);
  w.sync_elements();
  return out;
}

json to_json(const BiaxialSample& s) {
  return {{"layer", s.layer},
          {"material", s.material},
          {"d50_m", s.d50},
          {"density_kg_m3", s.density},
          {"window_m", {s.window_x0, s.window_x1, s.window_y0, s.window_y1}},
          {"layer_bounds_m", {s.layer_y0, s.layer_y1}},
          {"grains", s.grains},
          {"walls",
           {{"body", s.walls.body}, {"segment", s.walls.seg}, {"radius_m", s.walls.radius}, {"material", s.walls.material}}}};
}

BiaxialWalls biaxial_walls_from_json(const json& j, const std::string& file) {
  try {
    BiaxialWalls w;
    const json& v = j.at("walls");
    w.body = v.at("body").get<std::array<int, 4>>();
    w.seg = v.at("segment").get<std::array<int, 4>>();
    w.radius = v.at("radius_m").get<double>();
    w.material = v.at("material").get<int>();
    return w;
  } catch (const json::exception& e) {
    throw InputError(file, "/pilebed/stage/meta: biaxial.sample.walls", "the walls of a biaxial sample", e.what());
  }
}

}  // namespace pilebed
