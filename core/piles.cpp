#include "core/piles.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>

#include "core/engine.hpp"
#include "core/error.hpp"

namespace pilebed {
namespace {

using nlohmann::json;

std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

// Element centre from its body's state: valid before the first sync too (add_body leaves the hot
// copies at the origin), and the same expression the engine uses, so the same bits.
inline void elem_xy(const World& w, int k, double& x, double& y) {
  const int b = w.ebody[k];
  x = w.bx[b] + (w.bc[b] * w.elx[k] - w.bs[b] * w.ely[k]);
  y = w.by[b] + (w.bs[b] * w.elx[k] + w.bc[b] * w.ely[k]);
}

// The live geometry of a pipe: its body gives the axis and the tip level.
struct PipeGeo {
  int slot = -1;
  double tip = 0, top = 0, xl = 0, xr = 0, d = 0;
  double axis = 0, off = 0;  // axis x; wall centre lines at axis ± off
}; 

PipeGeo pipe_geo(const World& w, const Pipe& p) {
  PipeGeo g;
  if (p.body < 0 || static_cast<std::size_t>(p.body) >= w.n_bodies())
    throw Error("pile " + std::to_string(p.pile) + ": not placed (no body)");
  g.slot = w.body_slot[p.body];
  g.tip = w.by[g.slot];
  g.top = g.tip + p.length;
  const double half_in = p.inner_half_width();
  g.xl = w.bx[g.slot] - half_in;
  g.xr = w.bx[g.slot] + half_in;
  g.d = p.diameter;
  g.axis = w.bx[g.slot];
  g.off = p.wall_offset();
  return g;
}


// Pile index -> position in layout.pipes (-1: not a pile of this layout).
std::vector<int> pipe_of_pile(const PileLayout& L) {
  int maxp = -1;
  for (const Pipe& p : L.pipes) maxp = std::max(maxp, p.pile);
  std::vector<int> m(static_cast<std::size_t>(maxp + 1), -1);
  for (std::size_t i = 0; i < L.pipes.size(); ++i) m[L.pipes[i].pile] = static_cast<int>(i);
  return m;
}

int lookup(const std::vector<int>& m, int pile) {
  return pile >= 0 && static_cast<std::size_t>(pile) < m.size() ? m[pile] : -1;
}

inline bool inside_pipe(const PipeGeo& g, double x, double y, double ymax) {
  return x > g.xl && x < g.xr && y > g.tip && y <= ymax;
}

// The pipe (position in layout.pipes) whose body has stable id `id`, -1 for none: a pile layout has
// a handful of pipes, so a scan.
inline int pipe_of_body(const PileLayout& L, int id) {
  for (std::size_t i = 0; i < L.pipes.size(); ++i)
    if (L.pipes[i].body == id) return static_cast<int>(i);
  return -1;
}

// A touching soil–wall contact of the layout, classified (SPEC §4 roles; piles.hpp, geometry).
struct WallHit {
  int pipe = -1;  // position in layout.pipes; -1: not a touching wall contact of the layout
  WallRole role = WallRole::Other;
  bool cap = false;  // below the lowest point's centre of curvature (R_p_cap)
  int side = 0;      // 0: left wall, 1: right wall
  int soil = -1;     // element slot of the soil side
  double up = 0;     // vertical force of the soil on the wall, N/m
  double py = 0;     // contact point height, m
};

WallHit wall_hit(const World& w, const PileLayout& L, const std::vector<int>& pm, const std::vector<PipeGeo>& geo,
                 std::size_t kk) {
  WallHit h;
  const ContactForce& f = w.cforce[kk];
  if (f.fx == 0 && f.fy == 0) return h;
  const Contact& c = w.contacts[kk];
  if (kk < w.n_cc) {
    const int ia = pipe_of_body(L, w.bid[w.ebody[c.a]]), ib = pipe_of_body(L, w.bid[w.ebody[c.b]]);
    if ((ia < 0) == (ib < 0)) return h;  // soil–soil (a wall element never touches another driven one)
    const ContactGeometry cg = contact_geometry(w, kk);
    if (!cg.touching) return h;
    const int i = ia >= 0 ? ia : ib;
    const int e = ia >= 0 ? c.a : c.b;
    const Pipe& p = L.pipes[i];
    const int id = w.eid[e];
    const bool left = id >= p.elem_left && id < p.elem_left + p.n_wall;
    const int index = left ? id - p.elem_left : id - p.elem_right;
    h.pipe = i;
    h.side = left ? 0 : 1;
    h.soil = ia >= 0 ? c.b : c.a;
    h.up = ia >= 0 ? f.fy : -f.fy;  // f acts on a: on the wall when the wall is side a
    h.py = cg.py;
    if (index < p.tip_elements) {
      h.role = WallRole::Tip;
      h.cap = cg.py < geo[i].tip + p.elem_radius;
    } else {
      const double xw = geo[i].axis + (left ? -geo[i].off : geo[i].off);
      h.role = (w.el[h.soil].x - xw) * (geo[i].axis - xw) > 0 ? WallRole::InnerFace : WallRole::OuterFace;
    }
    return h;
  }
  if (kk >= w.n_cc + w.n_cs) return h;
  const Segment& sg = w.segs[c.b];
  const int i = lookup(pm, sg.pile);
  if (i < 0) return h;
  const ContactGeometry cg = contact_geometry(w, kk);
  if (!cg.touching) return h;
  h.pipe = i;
  h.role = cg.role;
  h.cap = cg.role == WallRole::Tip;
  h.side = sg.id == L.pipes[i].seg_left ? 0 : 1;
  h.soil = c.a;
  h.up = -f.fy;  // the soil's force on the wall
  h.py = cg.py;
  return h;
}

}  // namespace

// ---- layout -------------------------------------------------------------------------------------

const char* to_string(PipeRole r) {
  switch (r) {
    case PipeRole::Single: return "single";
    case PipeRole::Left: return "left";
    case PipeRole::Centre: return "centre";
    case PipeRole::Right: return "right";
    case PipeRole::Joint: return "joint";
  }
  return "?";
}

namespace {
PipeRole pipe_role_from(const std::string& s, const std::string& file, const std::string& where) {
  for (PipeRole r : {PipeRole::Single, PipeRole::Left, PipeRole::Centre, PipeRole::Right, PipeRole::Joint})
    if (s == to_string(r)) return r;
  throw InputError(file, where, "one of single, left, centre, right, joint", s);
}
}  // namespace

Chamber measure_chamber(const World& w) {
  Chamber c;
  const double inf = std::numeric_limits<double>::infinity();
  double minx = inf, maxx = -inf, miny = inf, rl = 0, rr = 0, rb = 0;
  bool any = false;
  for (std::size_t id = 0; id < w.n_bodies(); ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] != BodyKind::Fixed) continue;
    for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) {
      double x, y;
      elem_xy(w, k, x, y);
      const double r = w.el[k].r;
      any = true;
      if (x < minx) { minx = x; rl = r; }
      if (x > maxx) { maxx = x; rr = r; }
      if (y < miny) { miny = y; rb = r; }
    }
  }
  if (any && maxx - rr > minx + rl) {
    c.left = minx + rl; c.right = maxx - rr; c.bottom = miny + rb;
    c.source = "boundary circles";
    return c;
  }
  bool l = false, r = false, b = false;
  for (const Plane& p : w.planes) {
    if (p.nx > 0.999) { c.left = l ? std::max(c.left, p.px) : p.px; l = true; }
    else if (p.nx < -0.999) { c.right = r ? std::min(c.right, p.px) : p.px; r = true; }
    else if (p.ny > 0.999) { c.bottom = b ? std::max(c.bottom, p.py) : p.py; b = true; }
  }
  double sminx = inf, smaxx = -inf, sminy = inf;
  for (std::size_t k = 0; k < w.n_elements(); ++k) {
    if (w.bkind[w.ebody[k]] != BodyKind::Dynamic) continue;
    double x, y;
    elem_xy(w, static_cast<int>(k), x, y);
    sminx = std::min(sminx, x - w.el[k].r);
    smaxx = std::max(smaxx, x + w.el[k].r);
    sminy = std::min(sminy, y - w.el[k].r);
  }
  if (!l) c.left = sminx;
  if (!r) c.right = smaxx;
  if (!b) c.bottom = sminy;
  c.source = (l && r) ? "planes" : "soil extent";
  if (!(c.right > c.left) || !std::isfinite(c.left) || !std::isfinite(c.right))
    throw Error("chamber: neither boundary circles, plane walls nor soil from which to measure the chamber");
  return c;
}

double measure_surface(const World& w, const Chamber& c) {
  double rmax = 0;
  for (std::size_t k = 0; k < w.n_elements(); ++k)
    if (w.bkind[w.ebody[k]] == BodyKind::Dynamic) rmax = std::max(rmax, w.el[k].r);
  if (!(rmax > 0)) return c.bottom;
  // Columns about two particle sizes wide: narrow enough to follow the surface, wide enough that
  // each holds a particle at the top (a column that catches only a gap would bias the mean low).
  const int n = std::max(1, static_cast<int>(std::floor(c.width() / (4 * rmax))));
  std::vector<double> top(n, -std::numeric_limits<double>::infinity());
  for (std::size_t k = 0; k < w.n_elements(); ++k) {
    if (w.bkind[w.ebody[k]] != BodyKind::Dynamic) continue;
    double x, y;
    elem_xy(w, static_cast<int>(k), x, y);
    const int i = std::clamp(static_cast<int>(std::floor((x - c.left) / c.width() * n)), 0, n - 1);
    top[i] = std::max(top[i], y + w.el[k].r);
  }
  double s = 0;
  int m = 0;
  for (double t : top)
    if (std::isfinite(t)) { s += t; ++m; }
  return m ? s / m : c.bottom;
}

PileLayout make_layout(const PileSpec& s, const Chamber& ch, int mat, const std::string& file, double k) {
  if (mat < 0) throw InputError(file, "materials", "a material for the pipe walls (\"pile\")");
  if (!(s.diameter > 0)) throw InputError(file, "pile.diameter", "a positive number", num(s.diameter));
  if (!(s.wall_thickness > 0 && 2 * s.wall_thickness < s.diameter))
    throw InputError(file, "pile.wall_thickness", "a positive number less than half the diameter", num(s.wall_thickness));
  PileLayout L;
  L.kind = s.layout;
  L.diameter = s.diameter;
  L.wall_thickness = s.wall_thickness;
  L.length = s.length;
  L.gap = s.gap;
  L.material = mat;
  L.chamber = ch;
  const double xc = ch.centre(), D = s.diameter, t = s.wall_thickness;
  if (s.layout == "single") {
    L.pipes.push_back(Pipe{0, PipeRole::Single, xc, D, t, s.length});
    L.reported = 0;
  } else if (s.layout == "three") {
    const double sp = D + s.gap;  // axis to axis
    L.pipes.push_back(Pipe{0, PipeRole::Left, xc - sp, D, t, s.length});
    L.pipes.push_back(Pipe{1, PipeRole::Centre, xc, D, t, s.length});
    L.pipes.push_back(Pipe{2, PipeRole::Right, xc + sp, D, t, s.length});
    L.reported = 1;
    if (s.joints) {
      if (!(s.joint_diameter > 0 && s.joint_diameter <= s.gap))
        throw InputError(file, "pile.joint_diameter", "a positive number at most pile.gap", num(s.joint_diameter));
      if (!(s.joint_thickness > 0 && 2 * s.joint_thickness < s.joint_diameter))
        throw InputError(file, "pile.joint_thickness", "a positive number less than half pile.joint_diameter",
                         num(s.joint_thickness));
      L.joints = true;
      L.pipes.push_back(Pipe{3, PipeRole::Joint, xc - 0.5 * sp, s.joint_diameter, s.joint_thickness, s.length});
      L.pipes.push_back(Pipe{4, PipeRole::Joint, xc + 0.5 * sp, s.joint_diameter, s.joint_thickness, s.length});
    }
  } else {
    throw InputError(file, "pile.layout", "\"single\" or \"three\"", s.layout);
  }
  if (s.wall_model != "capsule" && s.wall_model != "elements" && s.wall_model != "capsule_tip")
    throw InputError(file, "pile.wall_model", "\"capsule\", \"elements\" or \"capsule_tip\"", s.wall_model);
  L.wall_model = s.wall_model;
  L.ring_margin = s.ring_margin;
  L.ring_window = s.ring_window;
  if (s.wall_model == "elements" || s.wall_model == "capsule_tip") {
    if (!(s.element_radius > 0 && s.element_pitch > 0 && s.element_pitch <= 2 * s.element_radius))
      throw InputError(file, "pile.element_pitch", "a positive number at most 2 pile.element_radius", num(s.element_pitch));
    for (Pipe& p : L.pipes) {
      p.elements = true;
      p.capsule_shaft = s.wall_model == "capsule_tip";
      p.elem_radius = p.joint() ? s.joint_element_radius : s.element_radius;
      p.elem_pitch = p.joint() ? s.element_pitch * (s.joint_element_radius / s.element_radius) : s.element_pitch;
      p.tip_elements = s.tip_elements;
      const char* field = p.joint() ? "pile.joint_element_radius" : "pile.element_radius";
      if (!(p.elem_radius > 0 && p.inner_half_width() > 0))
        throw InputError(file, field,
                         "a radius that leaves the pipe an inside: less than (diameter - thickness) / 2 = " +
                             num(p.wall_offset()) + " m",
                         num(p.elem_radius));
      if (!(2 * p.elem_radius < p.length))
        throw InputError(file, field, "a radius less than half the pipe length", num(p.elem_radius));
    }
  }
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const Pipe& p : L.pipes) {
    lo = std::min(lo, p.x - 0.5 * p.diameter);
    hi = std::max(hi, p.x + 0.5 * p.diameter);
  }
  const double need = k * D;
  if (lo - ch.left < need || ch.right - hi < need)
    throw InputError(file, "pile.layout",
                     "outer faces at least " + num(k) + " D = " + num(need) + " m from each chamber side, i.e. an inside "
                     "width of at least " + num(hi - lo + 2 * need) + " m for the " + s.layout + " layout (" +
                     num(hi - lo) + " m of pipes)",
                     "an inside width of " + num(ch.width()) + " m (" + ch.source + ", x = " + num(ch.left) + " to " +
                     num(ch.right) + ") leaving " + num(lo - ch.left) + " and " + num(ch.right - hi) +
                     " m; widen chamber.width or reduce pile.diameter / pile.gap");
  return L;
}

double clear_tip_level(const World& w, const PileLayout& L) {
  const double ninf = -std::numeric_limits<double>::infinity();
  double top = ninf, any_top = ninf;
  for (std::size_t k = 0; k < w.n_elements(); ++k) {
    if (w.bkind[w.ebody[k]] != BodyKind::Dynamic) continue;
    double x, y;
    elem_xy(w, static_cast<int>(k), x, y);
    const double r = w.el[k].r;
    any_top = std::max(any_top, y + r);
    for (const Pipe& p : L.pipes) {
      const double off = p.wall_offset(), reach = r + p.wall_half_width();
      if (std::fabs(x - (p.x - off)) < reach || std::fabs(x - (p.x + off)) < reach) top = std::max(top, y + r);
    }
  }
  if (top == ninf) top = any_top == ninf ? L.chamber.bottom : any_top;
  return top + 0.01 * L.diameter;
}

void add_piles(World& w, PileLayout& L, double tip_y) {
  if (L.material < 0 || L.material >= w.n_mat)
    throw Error("add_piles: pile material " + std::to_string(L.material) + " is not in the pair table (" +
                std::to_string(w.n_mat) + " materials)");
  for (Pipe& p : L.pipes) {
    if (p.elements) {
      // Two rows of elements on the wall centre lines, the lowest bottoms at the tip level, as many as
      // fit below the pipe top; the left wall's ids first, each wall's from its tip up.
      const double off = p.wall_offset(), r = p.elem_radius;
      const int n = p.capsule_shaft ? p.tip_elements
                                    : 1 + static_cast<int>(std::floor((p.length - 2 * r) / p.elem_pitch + 1e-9));
      std::vector<double> ox, oy, rr(2 * static_cast<std::size_t>(n), r);
      std::vector<int> mm(2 * static_cast<std::size_t>(n), L.material);
      for (int side = 0; side < 2; ++side)
        for (int i = 0; i < n; ++i) {
          ox.push_back(side == 0 ? -off : off);
          oy.push_back(r + i * p.elem_pitch);
        }
      const int first = static_cast<int>(w.n_elements());
      // A kinematic body: its mass plays no part in the motion or the ledger, so none is given.
      p.body = w.add_body(BodyKind::Kinematic, p.x, tip_y, 0.0, 0.0, 0.0, ox, oy, rr, mm);
      w.bpile[w.body_slot[p.body]] = p.pile;
      p.n_wall = n;
      p.elem_left = first;
      p.elem_right = first + n;
      if (!p.capsule_shaft) continue;
    } else {
      // A kinematic body: its mass plays no part in the motion or the ledger, so none is given.
      p.body = w.add_body(BodyKind::Kinematic, p.x, tip_y, 0.0, 0.0, 0.0, {}, {}, {}, {});
      w.bpile[w.body_slot[p.body]] = p.pile;
    }
    const double off = 0.5 * (p.diameter - p.thickness), ht = 0.5 * p.thickness;
    const double bottom = p.capsule_shaft ? p.elem_radius + (p.tip_elements - 1) * p.elem_pitch : ht;
    for (int side = 0; side < 2; ++side) {
      Segment s;
      s.body = p.body;
      s.ax = side == 0 ? -off : off;
      s.bx = s.ax;
      s.ay = p.length - ht;  // top end: the cap's highest point at the pipe top
      s.by = bottom;         // bottom end: the cap's lowest point at the tip level (body y)
      s.half_t = ht;
      s.mat = L.material;
      s.pile = p.pile;
      s.tip_at_b = true;
      // a→b points down (0, −1); "left of a→b" is then +x: the inner side of the left wall.
      s.inner_left = side == 0;
      s.wax = p.x + s.ax; s.way = tip_y + s.ay; s.wbx = p.x + s.bx; s.wby = tip_y + s.by;
      const int id = w.add_segment(s);
      (side == 0 ? p.seg_left : p.seg_right) = id;
    }
  }
}

void set_pile_velocity(World& w, const PileLayout& L, double vx, double vy) {
  const std::vector<int> m = pipe_of_pile(L);
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    if (w.bkind[b] != BodyKind::Kinematic || lookup(m, w.bpile[b]) < 0) continue;
    w.bvx[b] = vx;
    w.bvy[b] = vy;
    w.bw[b] = 0;
  }
}

double tip_level(const World& w, const Pipe& p) { return pipe_geo(w, p).tip; }

json layout_to_json(const PileLayout& L) {
  json pipes = json::array();
  for (const Pipe& p : L.pipes)
    pipes.push_back({{"pile", p.pile}, {"role", to_string(p.role)}, {"x", p.x}, {"diameter", p.diameter},
                     {"thickness", p.thickness}, {"length", p.length}, {"body", p.body},
                     {"seg_left", p.seg_left}, {"seg_right", p.seg_right}, {"elements", p.elements},
                     {"elem_radius", p.elem_radius}, {"elem_pitch", p.elem_pitch}, {"tip_elements", p.tip_elements},
                     {"elem_left", p.elem_left}, {"elem_right", p.elem_right}, {"n_wall", p.n_wall},
                     {"capsule_shaft", p.capsule_shaft}});
  return json{{"kind", L.kind},
              {"diameter", L.diameter},
              {"wall_thickness", L.wall_thickness},
              {"length", L.length},
              {"gap", L.gap},
              {"joints", L.joints},
              {"wall_model", L.wall_model},
              {"ring_margin", L.ring_margin},
              {"ring_window", L.ring_window},
              {"material", L.material},
              {"reported", L.reported},
              {"chamber", {{"left", L.chamber.left}, {"right", L.chamber.right}, {"bottom", L.chamber.bottom},
                           {"source", L.chamber.source}}},
              {"pipes", pipes}};
}

namespace {
struct JsonReader {
  const std::string& file;
  std::string where;
  double number(const json& j, const char* key, const std::string& at) const {
    if (!j.is_object() || !j.contains(key) || !j[key].is_number())
      throw InputError(file, where + at + key, "a number");
    return j[key].get<double>();
  }
  long long integer(const json& j, const char* key, const std::string& at) const {
    if (!j.is_object() || !j.contains(key) || !j[key].is_number_integer())
      throw InputError(file, where + at + key, "an integer");
    return j[key].get<long long>();
  }
  std::string text(const json& j, const char* key, const std::string& at) const {
    if (!j.is_object() || !j.contains(key) || !j[key].is_string()) throw InputError(file, where + at + key, "a string");
    return j[key].get<std::string>();
  }
};
}  // namespace

PileLayout layout_from_json(const json& j, const World& w, const std::string& file, const std::string& where) {
  const JsonReader r{file, where};
  if (!j.is_object()) throw InputError(file, where, "the pile layout written by pilebed-install (an object)");
  PileLayout L;
  L.kind = r.text(j, "kind", ".");
  L.diameter = r.number(j, "diameter", ".");
  L.wall_thickness = r.number(j, "wall_thickness", ".");
  L.length = r.number(j, "length", ".");
  L.gap = r.number(j, "gap", ".");
  if (!j.contains("joints") || !j["joints"].is_boolean()) throw InputError(file, where + ".joints", "true or false");
  L.joints = j["joints"].get<bool>();
  // Layouts written before the element wall model have capsule walls and no ring window keys.
  if (j.contains("wall_model")) {
    L.wall_model = r.text(j, "wall_model", ".");
    if (L.wall_model != "capsule" && L.wall_model != "elements" && L.wall_model != "capsule_tip")
      throw InputError(file, where + ".wall_model", "\"capsule\" or \"elements\"", L.wall_model);
    L.ring_margin = r.number(j, "ring_margin", ".");
    L.ring_window = r.number(j, "ring_window", ".");
    if (!(L.ring_window > 0 && L.ring_margin >= 0))
      throw InputError(file, where + ".ring_window", "ring_window > 0 and ring_margin >= 0");
  }
  L.material = static_cast<int>(r.integer(j, "material", "."));
  const long long rep = r.integer(j, "reported", ".");
  if (!j.contains("chamber")) throw InputError(file, where + ".chamber", "an object");
  L.chamber.left = r.number(j["chamber"], "left", ".chamber.");
  L.chamber.right = r.number(j["chamber"], "right", ".chamber.");
  L.chamber.bottom = r.number(j["chamber"], "bottom", ".chamber.");
  L.chamber.source = r.text(j["chamber"], "source", ".chamber.");
  if (!j.contains("pipes") || !j["pipes"].is_array() || j["pipes"].empty())
    throw InputError(file, where + ".pipes", "a non-empty array");
  for (std::size_t i = 0; i < j["pipes"].size(); ++i) {
    const json& q = j["pipes"][i];
    const std::string at = ".pipes[" + std::to_string(i) + "].";
    Pipe p;
    p.pile = static_cast<int>(r.integer(q, "pile", at));
    p.role = pipe_role_from(r.text(q, "role", at), file, where + at + "role");
    p.x = r.number(q, "x", at);
    p.diameter = r.number(q, "diameter", at);
    p.thickness = r.number(q, "thickness", at);
    p.length = r.number(q, "length", at);
    p.body = static_cast<int>(r.integer(q, "body", at));
    p.seg_left = static_cast<int>(r.integer(q, "seg_left", at));
    p.seg_right = static_cast<int>(r.integer(q, "seg_right", at));
    if (q.contains("elements")) {
      if (!q["elements"].is_boolean()) throw InputError(file, where + at + "elements", "true or false");
      p.elements = q["elements"].get<bool>();
      p.elem_radius = r.number(q, "elem_radius", at);
      p.elem_pitch = r.number(q, "elem_pitch", at);
      p.tip_elements = static_cast<int>(r.integer(q, "tip_elements", at));
      p.elem_left = static_cast<int>(r.integer(q, "elem_left", at));
      p.elem_right = static_cast<int>(r.integer(q, "elem_right", at));
      p.n_wall = static_cast<int>(r.integer(q, "n_wall", at));
      if (q.contains("capsule_shaft")) {
        if (!q["capsule_shaft"].is_boolean()) throw InputError(file, where + at + "capsule_shaft", "true or false");
        p.capsule_shaft = q["capsule_shaft"].get<bool>();
      }
    }
    if (p.pile < 0) throw InputError(file, where + at + "pile", "an index >= 0", std::to_string(p.pile));
    if (!(p.diameter > 2 * p.thickness && p.thickness > 0 && p.length > 0))
      throw InputError(file, where + at + "diameter", "a pipe with 0 < 2 thickness < diameter and length > 0");
    if (p.body < 0 || static_cast<std::size_t>(p.body) >= w.n_bodies() ||
        w.bkind[w.body_slot[p.body]] != BodyKind::Kinematic || w.bpile[w.body_slot[p.body]] != p.pile)
      throw InputError(file, where + at + "body", "the stable id of a kinematic body of pile " + std::to_string(p.pile),
                       std::to_string(p.body));
    if (p.elements) {
      // Both walls' elements: consecutive ids owned by the pipe's body, n_wall each.
      const int b = w.body_slot[p.body];
      const long long first = p.elem_left, n = p.n_wall;
      bool ok = n >= 1 && p.elem_right == first + n && p.elem_radius > 0 && p.elem_pitch > 0 && p.tip_elements >= 1 &&
                first >= 0 && first + 2 * n <= static_cast<long long>(w.n_elements()) && w.belemn[b] == 2 * n;
      for (long long id = first; ok && id < first + 2 * n; ++id) ok = w.ebody[w.elem_slot[id]] == b;
      if (!ok)
        throw InputError(file, where + at + "elem_left/elem_right/n_wall",
                         "the consecutive element ids of the two walls of body " + std::to_string(p.body));
    }
    if (p.has_segments()) {
      for (int sid : {p.seg_left, p.seg_right})
        if (sid < 0 || static_cast<std::size_t>(sid) >= w.segs.size() || w.segs[sid].body != p.body ||
            w.segs[sid].pile != p.pile)
          throw InputError(file, where + at + "seg_left/seg_right", "ids of the walls of body " + std::to_string(p.body),
                           std::to_string(sid));
    }
    for (const Pipe& o : L.pipes)
      if (o.pile == p.pile) throw InputError(file, where + at + "pile", "pile indices that differ", std::to_string(p.pile));
    L.pipes.push_back(p);
  }
  if (rep < 0 || static_cast<std::size_t>(rep) >= L.pipes.size())
    throw InputError(file, where + ".reported", "an index into pipes", std::to_string(rep));
  L.reported = static_cast<std::size_t>(rep);
  if (L.material < 0 || L.material >= w.n_mat)
    throw InputError(file, where + ".material", "a material of the pair table", std::to_string(L.material));
  return L;
}

// ---- measurement --------------------------------------------------------------------------------

namespace {

// Books a classified wall contact into the pipe's forces (the roles of SPEC §4).
inline void book_wall(const World& w, const PileLayout& L, const std::vector<PipeGeo>& geo,
                      const std::vector<int>& above, const WallHit& h, PileForces& o) {
  switch (h.role) {
    case WallRole::Tip:
      o.r_p += h.up;
      if (h.cap) o.r_p_cap += h.up;
      (h.side == 0 ? o.r_p_left : o.r_p_right) += h.up;
      if (above[w.ebody[h.soil]] == h.pipe) o.r_p_inside += h.up;
      break;
    case WallRole::InnerFace: o.r_fi += h.up; break;
    case WallRole::OuterFace:
      o.r_fo += h.up;
      if (h.py - geo[h.pipe].tip <= geo[h.pipe].d) o.r_fe += h.up;
      break;
    case WallRole::Other: break;
  }
  (void)L;
}

}  // namespace

std::vector<PileForces> measure_all(const World& w, const PileLayout& L) {
  const std::size_t np = L.pipes.size();
  std::vector<PileForces> out(np);
  std::vector<PipeGeo> geo(np);
  for (std::size_t i = 0; i < np; ++i) {
    geo[i] = pipe_geo(w, L.pipes[i]);
    out[i].pile = L.pipes[i].pile;
    out[i].tip_y = geo[i].tip;
  }
  const std::vector<int> pm = pipe_of_pile(L);
  const std::size_t nb = w.n_bodies();
  // Per body slot: the pipe whose "above" set A holds it (-1: none), whether it is plug, whether it is
  // a pipe itself (element walls).
  std::vector<int> above(nb, -1);
  std::vector<char> is_plug(nb, 0), is_pipe(nb, 0);
  for (const Pipe& p : L.pipes) is_pipe[w.body_slot[p.body]] = 1;
  const double g = -w.params.gy;  // weight = m·g, upward resistance positive for gravity along −y
  for (std::size_t id = 0; id < nb; ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] == BodyKind::Dynamic) {
      for (std::size_t i = 0; i < np; ++i)
        if (inside_pipe(geo[i], w.bx[b], w.by[b], geo[i].top)) {
          above[b] = static_cast<int>(i);
          out[i].w += w.bm[b] * g;
          ++out[i].n_inside;
          break;
        }
    } else if (w.bkind[b] == BodyKind::Kinematic && w.belemn[b] > 0 && !is_pipe[b]) {
      const int i = lookup(pm, w.bpile[b]);
      if (i >= 0) { above[b] = i; is_plug[b] = 1; }
    }
  }

  // Plug length: the soil column's top across the inside (columns as measure_surface draws them).
  {
    double rmax = 0;
    for (std::size_t k = 0; k < w.n_elements(); ++k)
      if (w.bkind[w.ebody[k]] == BodyKind::Dynamic) rmax = std::max(rmax, w.el[k].r);
    for (std::size_t i = 0; i < np; ++i) {
      if (out[i].n_inside == 0 || !(rmax > 0)) continue;
      const double width = geo[i].xr - geo[i].xl;
      const int n = std::max(1, static_cast<int>(std::floor(width / (4 * rmax))));
      std::vector<double> top(n, -std::numeric_limits<double>::infinity());
      for (std::size_t id = 0; id < nb; ++id) {
        const int b = w.body_slot[id];
        if (above[b] != static_cast<int>(i) || is_plug[b]) continue;
        for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) {
          double x, y;
          elem_xy(w, k, x, y);
          const int c = std::clamp(static_cast<int>(std::floor((x - geo[i].xl) / width * n)), 0, n - 1);
          top[c] = std::max(top[c], y + w.el[k].r);
        }
      }
      double sum = 0;
      int m = 0;
      for (double t : top)
        if (std::isfinite(t)) { sum += t; ++m; }
      out[i].plug_length = m ? sum / m - geo[i].tip : 0.0;
    }
  }

  const std::size_t ncc = w.n_cc, ncs = w.n_cs;
  for (const std::int32_t k : w.corder) {
    const std::size_t kk = static_cast<std::size_t>(k);
    const ContactForce& f = w.cforce[kk];
    const Contact& c = w.contacts[kk];
    if (kk < ncc) {
      // A contact that does not touch holds a zero force (the engine clears it on separation).
      if (f.fx == 0 && f.fy == 0) continue;
      const int ba = w.ebody[c.a], bb = w.ebody[c.b];
      if (is_pipe[ba] || is_pipe[bb]) {
        const WallHit h = wall_hit(w, L, pm, geo, kk);
        if (h.pipe >= 0) book_wall(w, L, geo, above, h, out[static_cast<std::size_t>(h.pipe)]);
        continue;
      }
      const int pa = above[ba], pb = above[bb];
      // f acts on a, −f on b (Newton III, engine.cpp gather).
      if (pa != pb) {
        if (pa >= 0 && w.by[bb] <= geo[pa].tip) out[pa].r_s_direct += f.fy;
        if (pb >= 0 && w.by[ba] <= geo[pb].tip) out[pb].r_s_direct -= f.fy;
      }
      if (is_plug[ba] && w.bkind[bb] == BodyKind::Dynamic) out[pa].r_plug += f.fy;
      if (is_plug[bb] && w.bkind[ba] == BodyKind::Dynamic) out[pb].r_plug -= f.fy;
      // Ring and core: the force this contact carries across the lines of each tip's window.
      const ElemHot& ea = w.el[c.a];
      const ElemHot& eb = w.el[c.b];
      const double ylo = std::min(ea.y, eb.y), yhi = std::max(ea.y, eb.y);
      if (!(yhi > ylo)) continue;
      double cx = 0;
      bool have_cx = false;
      for (std::size_t i = 0; i < np; ++i) {
        const double h = L.ring_window;
        const double lo = std::max(ylo, geo[i].tip - h), hi = std::min(yhi, geo[i].tip);
        if (!(hi > lo)) continue;
        if (!have_cx) {
          const double dx = eb.x - ea.x, dy = eb.y - ea.y, d = std::hypot(dx, dy);
          const double arm = ea.r - 0.5 * (ea.r + eb.r - d);
          cx = ea.x + arm * dx / d;
          have_cx = true;
        }
        const Pipe& p = L.pipes[i];
        const double ax = std::fabs(cx - geo[i].axis);
        const double inner = 0.5 * p.diameter - p.thickness - L.ring_margin;
        if (ax > 0.5 * p.diameter + L.ring_margin) continue;
        const double carried = (ea.y > eb.y ? f.fy : -f.fy) * ((hi - lo) / h);
        (ax < inner ? out[i].core : out[i].ring) += carried;
      }
    } else if (kk < ncc + ncs) {
      const WallHit h = wall_hit(w, L, pm, geo, kk);
      if (h.pipe >= 0) book_wall(w, L, geo, above, h, out[static_cast<std::size_t>(h.pipe)]);
    }
  }
  for (PileForces& o : out) {
    o.r_s = (o.r_fi + o.r_plug) + o.w;  // the index's order: (R_fi column) + W
    o.r_ps = o.r_p + o.r_s;
    o.r_t = o.r_ps + o.r_fe;
    o.total = ((o.r_p + o.r_fi) + o.r_fo) + o.r_plug;
  }
  return out;
}

std::vector<WallForces> wall_forces(const World& w, const PileLayout& L, WallContactCache& cache) {
  const std::size_t np = L.pipes.size();
  std::vector<PipeGeo> geo(np);
  for (std::size_t i = 0; i < np; ++i) geo[i] = pipe_geo(w, L.pipes[i]);
  const std::vector<int> pm = pipe_of_pile(L);
  if (cache.rebuilds != w.n_rebuilds || cache.n_contacts != w.contacts.size()) {
    cache.contacts.clear();
    for (const std::int32_t k : w.corder) {
      const std::size_t kk = static_cast<std::size_t>(k);
      const Contact& c = w.contacts[kk];
      bool wall = false;
      if (kk < w.n_cc)
        wall = pipe_of_body(L, w.bid[w.ebody[c.a]]) >= 0 || pipe_of_body(L, w.bid[w.ebody[c.b]]) >= 0;
      else if (kk < w.n_cc + w.n_cs)
        wall = lookup(pm, w.segs[c.b].pile) >= 0;
      if (wall) cache.contacts.push_back(k);
    }
    cache.rebuilds = w.n_rebuilds;
    cache.n_contacts = w.contacts.size();
  }
  std::vector<WallForces> out(np);
  for (const std::int32_t k : cache.contacts) {
    const WallHit h = wall_hit(w, L, pm, geo, static_cast<std::size_t>(k));
    if (h.pipe < 0) continue;
    WallForces& o = out[static_cast<std::size_t>(h.pipe)];
    (h.role == WallRole::Tip ? o.r_p : h.role == WallRole::InnerFace ? o.r_fi : o.r_fo) += h.up;
  }
  return out;
}

double median_particle_size(const World& w) {
  std::vector<double> sizes;
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    if (w.bkind[b] != BodyKind::Dynamic || w.belemn[b] == 0) continue;
    double ext = 0;
    const int k0 = w.belem0[b], k1 = k0 + w.belemn[b];
    for (int i = k0; i < k1; ++i)
      for (int j = i; j < k1; ++j)
        ext = std::max(ext, std::hypot(w.elx[i] - w.elx[j], w.ely[i] - w.ely[j]) + w.el[i].r + w.el[j].r);
    sizes.push_back(ext);
  }
  if (sizes.empty()) return 0.0;
  const std::size_t m = sizes.size() / 2;
  std::nth_element(sizes.begin(), sizes.begin() + static_cast<std::ptrdiff_t>(m), sizes.end());
  if (sizes.size() % 2) return sizes[m];
  const double hi = sizes[m];
  return 0.5 * (*std::max_element(sizes.begin(), sizes.begin() + static_cast<std::ptrdiff_t>(m)) + hi);
}

double ifr_at(const std::vector<double>& depth, const std::vector<double>& plug, std::size_t i) {
  if (i == 0 || i >= depth.size() || i >= plug.size() || !(depth[i] != depth[i - 1])) return 0.0;
  return (plug[i] - plug[i - 1]) / (depth[i] - depth[i - 1]);
}

double plr_at(const std::vector<double>& depth, const std::vector<double>& plug, std::size_t i) {
  if (i >= depth.size() || i >= plug.size() || !(depth[i] > 0)) return 0.0;
  return plug[i] / depth[i];
}

double ifr_over_last(const std::vector<double>& depth, const std::vector<double>& plug, double span) {
  if (depth.empty() || plug.size() != depth.size()) return 0.0;
  const std::size_t last = depth.size() - 1;
  std::size_t j = last;
  while (j > 0 && depth[last] - depth[j] < span) --j;
  return depth[last] > depth[j] ? (plug[last] - plug[j]) / (depth[last] - depth[j]) : 0.0;
}

const char* plug_mode(double ifr) {
  if (ifr <= 0.2) return "plugged";
  if (ifr >= 0.8) return "coring";
  return "partially plugged";
}

PileForces measure(const World& w, const PileLayout& L, int pile) {
  const int i = lookup(pipe_of_pile(L), pile);
  if (i < 0) throw Error("measure: the layout has no pile " + std::to_string(pile));
  return measure_all(w, L)[static_cast<std::size_t>(i)];
}

// ---- frozen plug --------------------------------------------------------------------------------

FreezeResult freeze_plug(World& w, const PileLayout& L, double height) {
  if (!(height >= 0)) throw Error("freeze_plug: height must be >= 0 (0: the whole plug), got " + num(height));
  const std::size_t np = L.pipes.size();
  FreezeResult res;
  res.bodies.resize(np);
  std::vector<PipeGeo> geo(np);
  std::vector<double> ymax(np);
  for (std::size_t i = 0; i < np; ++i) {
    geo[i] = pipe_geo(w, L.pipes[i]);
    ymax[i] = height > 0 ? std::min(geo[i].tip + height, geo[i].top) : geo[i].top;
  }
  for (std::size_t id = 0; id < w.n_bodies(); ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] != BodyKind::Dynamic || w.belemn[b] == 0) continue;
    for (std::size_t i = 0; i < np; ++i) {
      if (!inside_pipe(geo[i], w.bx[b], w.by[b], ymax[i])) continue;
      const int ps = geo[i].slot;
      w.bkind[b] = BodyKind::Kinematic;
      w.binvm[b] = 0;
      w.binvI[b] = 0;
      w.bvx[b] = w.bvx[ps];
      w.bvy[b] = w.bvy[ps];
      w.bw[b] = 0;
      w.bpile[b] = L.pipes[i].pile;
      for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) {
        w.el[k].driven = 1;
        w.el[k].w = 0;
      }
      res.bodies[i].push_back(static_cast<int>(id));
      ++res.total;
      break;
    }
  }
  w.list_valid = false;
  w.forces_valid = false;
  return res;
}

// ---- stage phases ---------------------------------------------------------------------------------

namespace {

const char* const kForceNames[] = {"R_p", "R_p_left", "R_p_right", "R_p_inside", "R_fi", "W", "R_plug", "R_s",
                                   "R_s_direct", "R_fe", "R_fo", "R_t", "R_ps", "total", "R_p_cap", "ring", "core",
                                   "plug_length"};

std::string prefix(int pile) { return "p" + std::to_string(pile) + "_"; }

void push_forces(StageState& st, const PileForces& f) {
  const std::string p = prefix(f.pile);
  const double v[] = {f.r_p, f.r_p_left, f.r_p_right, f.r_p_inside, f.r_fi, f.w, f.r_plug, f.r_s,
                      f.r_s_direct, f.r_fe, f.r_fo, f.r_t, f.r_ps, f.total, f.r_p_cap, f.ring, f.core, f.plug_length};
  for (std::size_t i = 0; i < std::size(kForceNames); ++i) st.series[p + kForceNames[i]].push_back(v[i]);
}

// The world step of each record, to line the records up with the ledger rows the run loop writes
// (ledger_step, ledger_e_pot, ...; run_loop.hpp).
void push_step(const World& w, StageState& st) { st.series["step"].push_back(static_cast<double>(w.step)); }

const std::vector<double>& series(const StageState& st, const std::string& name) {
  auto it = st.series.find(name);
  if (it == st.series.end()) throw Error("stage state: no series '" + name + "'");
  return it->second;
}

json forces_json(const PileForces& f) {
  return json{{"pile", f.pile}, {"tip_y", f.tip_y}, {"R_p", f.r_p}, {"R_p_left", f.r_p_left},
              {"R_p_right", f.r_p_right}, {"R_p_inside", f.r_p_inside}, {"R_fi", f.r_fi}, {"W", f.w}, {"R_plug", f.r_plug}, {"R_s", f.r_s},
              {"R_s_direct", f.r_s_direct}, {"R_fe", f.r_fe}, {"R_fo", f.r_fo}, {"R_t", f.r_t}, {"R_ps", f.r_ps},
              {"total", f.total}, {"R_p_cap", f.r_p_cap}, {"ring", f.ring}, {"core", f.core},
              {"ring_share", f.ring_share()}, {"plug_length", f.plug_length}, {"n_inside", f.n_inside}};
}

std::int64_t steps_for(double distance, double per_step) {
  return std::max<std::int64_t>(1, static_cast<std::int64_t>(std::ceil(distance / per_step - 1e-9)));
}

// The driving record's running sums: per pipe R_p, R_fi, R_fo summed over the steps since the last
// row, then the count of those steps (a series, so that a checkpoint carries it).
constexpr const char* kDriveAcc = "drive_acc";

void accumulate_drive(const World& w, const PileLayout& L, WallContactCache& cache, StageState& st) {
  const std::vector<WallForces> f = wall_forces(w, L, cache);
  std::vector<double>& acc = st.series[kDriveAcc];
  if (acc.size() != 3 * f.size() + 1) throw Error("install: the driving record's running sums have the wrong size");
  for (std::size_t i = 0; i < f.size(); ++i) {
    acc[3 * i] += f[i].r_p;
    acc[3 * i + 1] += f[i].r_fi;
    acc[3 * i + 2] += f[i].r_fo;
  }
  acc.back() += 1;
}

void record_install(const World& w, const PileLayout& L, double surface_y, StageState& st) {
  const std::vector<PileForces> f = measure_all(w, L);
  const double tip = f[L.reported].tip_y;
  std::vector<double>& depth = st.series["depth"];
  depth.push_back(surface_y - tip);
  st.series["tip_y"].push_back(tip);
  for (const PileForces& x : f) push_forces(st, x);
  std::vector<double>& acc = st.series[kDriveAcc];
  if (acc.size() != 3 * f.size() + 1) acc.assign(3 * f.size() + 1, 0.0);
  const double n = acc.back();
  const std::size_t r = depth.size();
  for (std::size_t i = 0; i < f.size(); ++i) {
    const std::string p = prefix(f[i].pile);
    // Work done ÷ penetration over the row's interval: at constant speed the mean over its steps (the
    // first row has no interval: its own forces).
    const double rp = n > 0 ? acc[3 * i] / n : f[i].r_p, rfi = n > 0 ? acc[3 * i + 1] / n : f[i].r_fi,
                 rfo = n > 0 ? acc[3 * i + 2] / n : f[i].r_fo;
    st.series[p + "R_p_avg"].push_back(rp);
    st.series[p + "R_fi_avg"].push_back(rfi);
    st.series[p + "R_fo_avg"].push_back(rfo);
    st.series[p + "total_avg"].push_back((rp + rfi) + rfo);
    const std::vector<double>& pl = series(st, p + "plug_length");
    const double ifr = ifr_at(depth, pl, r - 1), plr = plr_at(depth, pl, r - 1);
    st.series[p + "ifr"].push_back(ifr);
    st.series[p + "plr"].push_back(plr);
    if (i == L.reported) {
      st.series["plug_length"].push_back(pl[r - 1]);
      st.series["ifr"].push_back(ifr);
      st.series["plr"].push_back(plr);
    }
  }
  std::fill(acc.begin(), acc.end(), 0.0);
  push_step(w, st);
}

void record_cure(const World& w, const PileLayout& L, std::int64_t start, StageState& st) {
  const std::vector<PileForces> f = measure_all(w, L);
  st.series["time"].push_back(static_cast<double>(w.step - start) * w.params.dt);
  for (const PileForces& x : f) push_forces(st, x);
  push_step(w, st);
}

struct Window {
  double x0, x1, y0, y1;
};

// Touching contacts whose contact point lies in the window, as lines (study Fig. 9).
void write_snapshot(const World& w, const Window& win, StageState& st) {
  std::vector<double> x1, y1, x2, y2, fm, fn;
  for (const std::int32_t k : w.corder) {
    const std::size_t kk = static_cast<std::size_t>(k);
    const ContactForce& f = w.cforce[kk];
    if (f.fx == 0 && f.fy == 0) continue;
    const ContactGeometry g = contact_geometry(w, kk);
    if (!g.touching || g.px < win.x0 || g.px > win.x1 || g.py < win.y0 || g.py > win.y1) continue;
    const Contact& c = w.contacts[kk];
    const bool cc = kk < w.n_cc;
    x1.push_back(w.el[c.a].x);
    y1.push_back(w.el[c.a].y);
    x2.push_back(cc ? w.el[c.b].x : g.px);
    y2.push_back(cc ? w.el[c.b].y : g.py);
    fm.push_back(std::hypot(f.fx, f.fy));
    fn.push_back(-(f.fx * g.nx + f.fy * g.ny));
  }
  st.series["snap_x1"] = std::move(x1);
  st.series["snap_y1"] = std::move(y1);
  st.series["snap_x2"] = std::move(x2);
  st.series["snap_y2"] = std::move(y2);
  st.series["snap_f"] = std::move(fm);
  st.series["snap_fn"] = std::move(fn);
}

void record_load(const World& w, const PileLayout& L, double tip0, const Window& win, StageState& st) {
  const std::vector<PileForces> f = measure_all(w, L);
  const double s = tip0 - f[L.reported].tip_y;
  std::vector<double>& sv = st.series["settlement"];
  sv.push_back(s);
  for (const PileForces& x : f) push_forces(st, x);
  push_step(w, st);
  json& mx = st.meta["load"]["max"];
  const double rt = f[L.reported].r_t;
  if (mx["record"].get<long long>() < 0 || rt > mx["R_t"].get<double>()) {
    mx = json{{"record", static_cast<long long>(sv.size() - 1)}, {"R_t", rt}, {"settlement", s}};
    write_snapshot(w, win, st);
  }
}

LoadPoint point_at(const StageState& st, const PileLayout& L, std::size_t i, std::size_t rec) {
  LoadPoint p;
  p.record = rec;
  p.settlement = series(st, "settlement")[rec];
  p.f = forces_at(st, L.pipes[i].pile, rec);
  return p;
}

}  // namespace

double quasi_static(const PileForces& f) {
  const double ref = f.r_s + f.r_p_inside;
  return (f.r_s_direct - ref) / (std::fabs(ref) > 0 ? std::fabs(ref) : 1.0);
}

PileForces forces_at(const StageState& st, int pile, std::size_t i) {
  const std::string p = prefix(pile);
  double v[std::size(kForceNames)];
  for (std::size_t q = 0; q < std::size(kForceNames); ++q) {
    const std::vector<double>& s = series(st, p + kForceNames[q]);
    if (i >= s.size()) throw Error("stage state: series '" + p + kForceNames[q] + "' has no record " + std::to_string(i));
    v[q] = s[i];
  }
  PileForces f;
  f.pile = pile;
  f.r_p = v[0]; f.r_p_left = v[1]; f.r_p_right = v[2]; f.r_p_inside = v[3]; f.r_fi = v[4]; f.w = v[5];
  f.r_plug = v[6]; f.r_s = v[7]; f.r_s_direct = v[8]; f.r_fe = v[9]; f.r_fo = v[10]; f.r_t = v[11]; f.r_ps = v[12];
  f.total = v[13]; f.r_p_cap = v[14]; f.ring = v[15]; f.core = v[16]; f.plug_length = v[17];
  return f;
}

void check_install(const PileLayout& L, const PileSpec& spec, double surface_y, const std::string& file) {
  const double D = L.diameter;
  const double target = surface_y - spec.install_depth;
  if (target < L.chamber.bottom + D)
    throw InputError(file, "pile.install_depth",
                     "a depth that leaves the tip at least one diameter above the chamber bottom (y = " +
                         num(L.chamber.bottom) + " m, surface at " + num(surface_y) + " m): at most " +
                         num(surface_y - L.chamber.bottom - D) + " m",
                     num(spec.install_depth));
  if (spec.length < spec.install_depth + D)
    throw InputError(file, "pile.length",
                     "at least pile.install_depth + pile.diameter = " + num(spec.install_depth + D) +
                         " m, so that the pipe top stays a diameter above the surface (the plug rises inside)",
                     num(spec.length));
}

Phase begin_install(World& w, PileLayout& L, StageState& st, const PileSpec& spec, double surface_y,
                    const std::string& file) {
  check_install(L, spec, surface_y, file);
  const double target = surface_y - spec.install_depth;
  if (!L.pipes.empty() && L.pipes[0].body >= 0) throw Error("begin_install: the layout is already placed");
  w.params.dt = spec.dt;
  const double tip0 = clear_tip_level(w, L);
  const double dist = tip0 - target;
  if (!(dist > 0))
    throw InputError(file, "pile.install_depth",
                     "a tip target below the soil under the pile (the soil reaches " + num(tip0) +
                         " m; the target is " + num(target) + " m: is the bed's surface height right?)",
                     num(spec.install_depth));
  add_piles(w, L, tip0);
  // A whole number of steps at a speed at most the nominal one ends exactly at the target depth.
  const std::int64_t n = steps_for(dist, spec.install_speed * spec.dt);
  const double v = dist / (static_cast<double>(n) * spec.dt);
  set_pile_velocity(w, L, 0.0, -v);
  prepare(w);
  reset_ledger(w);
  const std::int64_t rec = std::max<std::int64_t>(1, std::llround(spec.record_every / (v * spec.dt)));
  const std::int64_t start = w.step;
  json lj = layout_to_json(L);
  lj["surface_y"] = surface_y;
  lj["tip_y_placed"] = tip0;
  st.meta["piles"] = lj;
  st.meta["install"] = {{"speed", v}, {"speed_nominal", spec.install_speed}, {"dt", spec.dt}, {"steps", n},
                        {"start_step", start}, {"record_every_steps", rec}, {"surface_y", surface_y},
                        {"tip_y_start", tip0}, {"tip_y_target", target}, {"distance", dist}};
  st.series.clear();
  record_install(w, L, surface_y, st);
  Phase ph;
  ph.steps = n;
  const PileLayout Lc = L;
  // The wall-contact cache is a function of the contact list alone (rebuilt with it), so a resumed
  // process that starts with an empty one books the same sums.
  auto cache = std::make_shared<WallContactCache>();
  ph.after_step = [Lc, surface_y, start, n, rec, cache](World& ww, StageState& s) {
    accumulate_drive(ww, Lc, *cache, s);
    const std::int64_t d = ww.step - start;
    if (d % rec == 0 || d == n) record_install(ww, Lc, surface_y, s);
  };
  return ph;
}

std::vector<PileForces> end_install(World& w, const PileLayout& L, StageState& st) {
  std::vector<PileForces> f = measure_all(w, L);
  set_pile_velocity(w, L, 0.0, 0.0);
  st.meta["piles"]["tip_y_installed"] = f[L.reported].tip_y;
  json fin = json::array();
  for (const PileForces& x : f) fin.push_back(forces_json(x));
  st.meta["install"]["final"] = fin;
  // The plug: IFR over the last diameter of driving (the last rows' own IFR is one row's noise).
  const std::vector<double>& depth = series(st, "depth");
  json plug = json::array();
  for (std::size_t i = 0; i < L.pipes.size(); ++i) {
    const std::vector<double>& pl = series(st, prefix(L.pipes[i].pile) + "plug_length");
    const std::size_t last = depth.size() - 1;
    const double ifr = ifr_over_last(depth, pl, L.diameter), plr = plr_at(depth, pl, last);
    plug.push_back({{"pile", L.pipes[i].pile}, {"role", to_string(L.pipes[i].role)}, {"plug_length", pl[last]},
                    {"depth", depth[last]}, {"ifr_last_D", ifr}, {"plr", plr}, {"mode", plug_mode(ifr)}});
  }
  st.meta["install"]["plug"] = plug;
  return f;
}

Phase begin_cure(World& w, const PileLayout& L, StageState& st, const CureSpec& spec) {
  w.params.dt = spec.dt;
  if (spec.plug == "frozen") {
    const FreezeResult fr = freeze_plug(w, L, spec.plug_height);
    json bodies = json::array();
    for (const auto& v : fr.bodies) bodies.push_back(v);
    st.meta["plug"] = {{"frozen", true}, {"height", spec.plug_height}, {"total", fr.total}, {"bodies", bodies}};
  } else if (spec.plug == "open") {
    st.meta["plug"] = {{"frozen", false}, {"total", 0}};
  } else {
    throw InputError("scene", "cure.plug", "\"open\" or \"frozen\"", spec.plug);
  }
  set_pile_velocity(w, L, 0.0, 0.0);
  prepare(w);
  reset_ledger(w);
  const std::int64_t n = std::max<std::int64_t>(1, std::llround(spec.time / spec.dt));
  const std::int64_t rec = std::max<std::int64_t>(1, std::llround(spec.record_every / spec.dt));
  const std::int64_t start = w.step;
  st.meta["cure"] = {{"time", static_cast<double>(n) * spec.dt}, {"dt", spec.dt}, {"steps", n},
                     {"start_step", start}, {"record_every_steps", rec}, {"plug", spec.plug}};
  st.series.clear();
  record_cure(w, L, start, st);
  Phase ph;
  ph.steps = n;
  ph.after_step = [L, start, n, rec](World& ww, StageState& s) {
    const std::int64_t d = ww.step - start;
    if (d % rec == 0 || d == n) record_cure(ww, L, start, s);
  };
  return ph;
}

CureSummary end_cure(const World& w, const PileLayout& L, StageState& st) {
  CureSummary s;
  s.final = measure_all(w, L);
  s.frozen = st.meta.contains("plug") && st.meta["plug"].contains("total") ? st.meta["plug"]["total"].get<int>() : 0;
  const std::vector<double>& t = series(st, "time");
  const std::vector<double>& rp = series(st, prefix(L.pipes[L.reported].pile) + "R_p");
  const std::size_t n = t.size();
  if (n >= 2) {
    const double T = t.back();
    std::size_t i0 = n - 1;
    while (i0 > 0 && t[i0 - 1] >= 0.9 * T) --i0;
    double lo = rp[i0], hi = rp[i0], sum = 0;
    for (std::size_t i = i0; i < n; ++i) { lo = std::min(lo, rp[i]); hi = std::max(hi, rp[i]); sum += rp[i]; }
    // Relative to the final force, but never to less than 1e-3 of the peak of the hold: a tip that has
    // let go of the soil (force ~0) converged, it did not change by "infinitely many percent".
    double peak = 0;
    for (double v : rp) peak = std::max(peak, std::fabs(v));
    const double ref = std::max(std::fabs(rp.back()), 1e-3 * peak);
    const double mean = std::max(std::fabs(sum / static_cast<double>(n - i0)), 1e-3 * peak);
    s.tip_rel_change = ref > 0 ? std::fabs(rp.back() - rp[i0]) / ref : 0.0;
    s.tip_rel_range = mean > 0 ? (hi - lo) / mean : 0.0;
  }
  s.quasi_static = quasi_static(s.final[L.reported]);
  if (n >= 1) {
    const int pile = L.pipes[L.reported].pile;
    std::size_t i0 = n - 1;
    while (i0 > 0 && t[i0 - 1] >= 0.9 * t.back()) --i0;
    PileForces mean;
    for (std::size_t i = i0; i < n; ++i) {
      const PileForces f = forces_at(st, pile, i);
      mean.r_s_direct += f.r_s_direct;
      mean.r_s += f.r_s;
      mean.r_p_inside += f.r_p_inside;
    }
    s.quasi_static_mean = quasi_static(mean);
  }
  json fin = json::array();
  for (const PileForces& x : s.final) fin.push_back(forces_json(x));
  st.meta["cure"]["summary"] = {{"final", fin}, {"frozen", s.frozen}, {"tip_rel_change_last10pct", s.tip_rel_change},
                                {"tip_rel_range_last10pct", s.tip_rel_range}, {"quasi_static", s.quasi_static},
                                {"quasi_static_mean_last10pct", s.quasi_static_mean}};
  return s;
}

Phase begin_load(World& w, const PileLayout& L, StageState& st, const LoadSpec& spec) {
  w.params.dt = spec.dt;
  const std::int64_t n = steps_for(spec.settlement, spec.rate * spec.dt);
  const double v = spec.settlement / (static_cast<double>(n) * spec.dt);
  set_pile_velocity(w, L, 0.0, -v);
  prepare(w);
  reset_ledger(w);
  const std::int64_t rec = std::max<std::int64_t>(1, std::llround(spec.record_every / (v * spec.dt)));
  const std::int64_t start = w.step;
  const double tip0 = tip_level(w, L.pipes[L.reported]);
  // Snapshot window: the row and two diameters either side, three below the tip and two above
  // (study Fig. 9 shows the tip region).
  const double D = L.diameter;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const Pipe& p : L.pipes) {
    lo = std::min(lo, p.x - 0.5 * p.diameter);
    hi = std::max(hi, p.x + 0.5 * p.diameter);
  }
  const Window win{lo - 2 * D, hi + 2 * D, tip0 - 3 * D, tip0 + 2 * D};
  st.meta["load"] = {{"rate", v}, {"rate_nominal", spec.rate}, {"dt", spec.dt}, {"steps", n},
                     {"start_step", start}, {"record_every_steps", rec}, {"tip_y_start", tip0},
                     {"settlement", spec.settlement},
                     {"snapshot", {{"window", {win.x0, win.x1, win.y0, win.y1}}}},
                     {"max", {{"record", -1}, {"R_t", 0.0}, {"settlement", 0.0}}}};
  st.series.clear();
  std::vector<double> x0(w.n_bodies()), y0(w.n_bodies());
  for (std::size_t id = 0; id < w.n_bodies(); ++id) {
    x0[id] = w.bx[w.body_slot[id]];
    y0[id] = w.by[w.body_slot[id]];
  }
  st.series["disp_x0"] = std::move(x0);
  st.series["disp_y0"] = std::move(y0);
  record_load(w, L, tip0, win, st);
  Phase ph;
  ph.steps = n;
  ph.after_step = [L, tip0, win, start, n, rec](World& ww, StageState& s) {
    const std::int64_t d = ww.step - start;
    if (d % rec == 0 || d == n) record_load(ww, L, tip0, win, s);
  };
  return ph;
}

LoadSummary end_load(World& w, const PileLayout& L, StageState& st) {
  const std::vector<double>& x0 = series(st, "disp_x0");
  const std::vector<double>& y0 = series(st, "disp_y0");
  if (x0.size() != w.n_bodies()) throw Error("end_load: the displacement reference does not match the bodies");
  std::vector<double> dx(w.n_bodies()), dy(w.n_bodies());
  for (std::size_t id = 0; id < w.n_bodies(); ++id) {
    dx[id] = w.bx[w.body_slot[id]] - x0[id];
    dy[id] = w.by[w.body_slot[id]] - y0[id];
  }
  st.series["disp_dx"] = std::move(dx);
  st.series["disp_dy"] = std::move(dy);
  set_pile_velocity(w, L, 0.0, 0.0);

  LoadSummary s;
  const std::vector<double>& sv = series(st, "settlement");
  const std::size_t n = sv.size();
  if (n == 0) throw Error("end_load: no records");
  const double crit = 0.1 * L.diameter;
  std::size_t r01 = n - 1;
  s.reached_0_1D = false;
  for (std::size_t i = 0; i < n; ++i)
    if (sv[i] >= crit * (1 - 1e-6)) { r01 = i; s.reached_0_1D = true; break; }
  json sj = json::array();
  for (std::size_t i = 0; i < L.pipes.size(); ++i) {
    const std::vector<double>& rt = series(st, prefix(L.pipes[i].pile) + "R_t");
    std::size_t im = 0;
    for (std::size_t q = 1; q < n; ++q)
      if (rt[q] > rt[im]) im = q;
    s.at_0_1D.push_back(point_at(st, L, i, r01));
    s.at_max.push_back(point_at(st, L, i, im));
    s.final.push_back(point_at(st, L, i, n - 1));
    sj.push_back({{"pile", L.pipes[i].pile}, {"role", to_string(L.pipes[i].role)},
                  {"at_0.1D", forces_json(s.at_0_1D.back().f)}, {"settlement_0.1D", s.at_0_1D.back().settlement},
                  {"max", forces_json(s.at_max.back().f)}, {"settlement_max", s.at_max.back().settlement}});
  }
  s.quasi_static = quasi_static(s.at_0_1D[L.reported].f);
  st.meta["load"]["summary"] = {{"piles", sj}, {"reached_0.1D", s.reached_0_1D}, {"quasi_static", s.quasi_static}};
  return s;
}

std::vector<Capacity> capacities(const LoadSummary& s, const PileLayout& L) {
  std::vector<Capacity> out;
  for (std::size_t i = 0; i < L.pipes.size(); ++i) {
    const Pipe& p = L.pipes[i];
    if (p.joint()) continue;
    const PileRole role = p.role == PipeRole::Single ? PileRole::single
                          : p.role == PipeRole::Left ? PileRole::left
                          : p.role == PipeRole::Centre ? PileRole::centre
                          : p.role == PipeRole::Right ? PileRole::right
                                                      : PileRole::other;
    for (const auto& [kind, pt] : {std::pair{CapacityKind::at_0_1D, &s.at_0_1D[i]}, {CapacityKind::max, &s.at_max[i]}}) {
      Capacity c;
      c.pile_index = p.pile;
      c.role = role;
      c.kind = kind;
      c.settlement_m = pt->settlement;
      c.r_p = pt->f.r_p;
      c.r_fi = pt->f.r_fi + pt->f.r_plug;
      c.w = pt->f.w;
      c.r_s_direct = pt->f.r_s_direct;
      c.r_fe = pt->f.r_fe;
      out.push_back(c);
    }
  }
  return out;
}

std::string format_load_table(const LoadSummary& s, const PileLayout& L) {
  std::string out;
  char buf[512];
  std::snprintf(buf, sizeof buf, "%-4s %-7s %-6s %8s %10s %9s %9s %9s %9s %9s %10s %9s %10s %7s\n", "pile", "role",
                "kind", "s mm", "R_p", "R_p_in", "R_fi", "W", "R_plug", "R_s", "R_s_dir", "R_fe", "R_t", "R_p/R_t");
  out += buf;
  for (std::size_t i = 0; i < L.pipes.size(); ++i)
    for (const auto& [kind, pt] : {std::pair{"0.1D", &s.at_0_1D[i]}, {"max", &s.at_max[i]}}) {
      const PileForces& f = pt->f;
      std::snprintf(buf, sizeof buf,
                    "%-4d %-7s %-6s %8.2f %10.2f %9.2f %9.2f %9.2f %9.2f %9.2f %10.2f %9.2f %10.2f %7.3f\n",
                    L.pipes[i].pile, to_string(L.pipes[i].role), kind, 1e3 * pt->settlement, 1e-3 * f.r_p,
                    1e-3 * f.r_p_inside, 1e-3 * f.r_fi, 1e-3 * f.w, 1e-3 * f.r_plug, 1e-3 * f.r_s, 1e-3 * f.r_s_direct, 1e-3 * f.r_fe,
                    1e-3 * f.r_t, f.r_t != 0 ? f.r_p / f.r_t : 0.0);
      out += buf;
    }
  out += "(forces kN per metre of thickness; s: settlement of the reported pile's tip; R_p_in: the part of R_p "
         "from soil inside the pipe)\n";
  return out;
}

}  // namespace pilebed
