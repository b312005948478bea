#include "core/model/pile_layout.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "core/base/error.hpp"
#include "core/base/format.hpp"

namespace pilebed {
namespace {
using nlohmann::json;
}  // namespace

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


// ---- layout -------------------------------------------------------------------------------------

const char* to_string(PipeRole r) {
  switch (r) {
    case PipeRole::Single: return "single";
    case PipeRole::Left: return "left";
    case PipeRole::Centre: return "centre";
    case PipeRole::Right: return "right";
    case PipeRole::Joint: return "joint";
    case PipeRole::Other: return "other";
  }
  return "?";
}

namespace {
PipeRole pipe_role_from(const std::string& s, const std::string& file, const std::string& where) {
  for (PipeRole r :
       {PipeRole::Single, PipeRole::Left, PipeRole::Centre, PipeRole::Right, PipeRole::Other, PipeRole::Joint})
    if (s == to_string(r)) return r;
  throw InputError(file, where, "one of single, left, centre, right, other, joint", s);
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

namespace {

// The reported pile of a row of n main pipes, by position (0 = leftmost): the middle pipe, and of an even
// row the left of the two middle ones (n = 4: the second).
int reported_in_row(int n) { return (n - 1) / 2; }

// The role of main pipe i of a row of n: the only pipe is "single"; in a row the reported pipe is "centre"
// (also when it is the left end, n = 2), the other two ends "left" and "right", the pipes between "other".
PipeRole row_role(int i, int n) {
  if (n == 1) return PipeRole::Single;
  if (i == reported_in_row(n)) return PipeRole::Centre;
  if (i == 0) return PipeRole::Left;
  if (i == n - 1) return PipeRole::Right;
  return PipeRole::Other;
}

// The row of n main pipes, their axes D + gap apart and centred on xc, piles 0..n-1 left to right; with
// joints (n >= 2), a joint pipe centred in each gap, piles n..2n-2 left to right. An axis lies a whole or
// half number of spacings from xc, exact in binary, so "three" keeps its bits: xc - sp, xc, xc + sp and
// joints at xc -/+ sp/2.
void add_row(PileLayout& L, const PileSpec& s, double xc, int n, const std::string& file) {
  const double D = s.diameter, t = s.wall_thickness, sp = D + s.gap;  // sp: axis to axis
  const double first = -0.5 * (n - 1);                                // pipe 0's axis, in spacings from xc
  for (int i = 0; i < n; ++i) L.pipes.push_back(Pipe{i, row_role(i, n), xc + (first + i) * sp, D, t, s.length});
  L.reported = static_cast<std::size_t>(reported_in_row(n));
  if (!s.joints || n < 2) return;
  if (!(s.joint_diameter > 0 && s.joint_diameter <= s.gap))
    throw InputError(file, "pile.joint_diameter", "a positive number at most pile.gap", num(s.joint_diameter));
  if (!(s.joint_thickness > 0 && 2 * s.joint_thickness < s.joint_diameter))
    throw InputError(file, "pile.joint_thickness", "a positive number less than half pile.joint_diameter",
                     num(s.joint_thickness));
  L.joints = true;
  // A joint pipe as long as the piles unless pile.joint_length says otherwise, its tip at the row's tip level.
  const double jl = s.joint_length > 0 ? s.joint_length : s.length;
  for (int i = 0; i + 1 < n; ++i)
    L.pipes.push_back(Pipe{n + i, PipeRole::Joint, xc + (first + i + 0.5) * sp, s.joint_diameter, s.joint_thickness, jl});
}

// The element wall models (pile.wall_model "elements" or "capsule_tip"): each pipe's walls as rows of
// elements, a joint pipe's of its own radius and a pitch scaled with it.
void draw_elements(PileLayout& L, const PileSpec& s, const std::string& file) {
  if (!(s.element_radius > 0 && s.element_pitch > 0 && s.element_pitch <= 2 * s.element_radius))
    throw InputError(file, "pile.element_pitch", "a positive number at most 2 pile.element_radius", num(s.element_pitch));
  for (Pipe& p : L.pipes) {
    p.elements = true;
    p.capsule_shaft = s.wall_model == "capsule_tip";
    p.elem_radius = p.joint() ? s.joint_element_radius : s.element_radius;
    p.elem_pitch = p.joint() ? s.element_pitch * (s.joint_element_radius / s.element_radius) : s.element_pitch;
    p.tip_elements = s.tip_elements;
    const char* field = p.joint() ? "pile.joint_element_radius" : "pile.element_radius";
    if (p.joint() && s.joint_elements >= 2) {
      // pile.joint_elements per wall over the joint's length, the lowest bottom at the tip level and the
      // highest top at the pipe top (a pitch above two radii leaves gaps: the study's element count).
      p.elem_pitch = (p.length - 2 * p.elem_radius) / (s.joint_elements - 1);
      if (!(p.elem_pitch > 0))
        throw InputError(file, "pile.joint_elements", "a count whose elements fit the joint's length (" + num(p.length) + " m)",
                         std::to_string(s.joint_elements));
    }
    if (p.capsule_shaft && s.tip_align == "inner_face") p.tip_shift = p.elem_radius - 0.5 * p.thickness;
    if (!(p.elem_radius > 0 && p.inner_half_width() > 0))
      throw InputError(file, field,
                       "a radius that leaves the pipe an inside: less than (diameter - thickness) / 2 = " +
                           num(p.wall_offset()) + " m",
                       num(p.elem_radius));
    if (!(2 * p.elem_radius < p.length))
      throw InputError(file, field, "a radius less than half the pipe length", num(p.elem_radius));
    if (p.capsule_shaft && !(p.elem_radius > 0.5 * p.thickness && 2 * p.elem_radius + (s.tip_elements - 1) * p.elem_pitch < p.length))
      throw InputError(file, field,
                       "with pile.wall_model \"capsule_tip\", a tip element wider than the wall (radius > " +
                           num(0.5 * p.thickness) + " m) whose tip_elements fit below the pipe top",
                       num(p.elem_radius));
  }
}

// The row must keep k main-pipe diameters between its outermost outer faces and the chamber sides.
void check_clearance(const PileLayout& L, const PileSpec& s, const Chamber& ch, double k, const std::string& file) {
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  for (const Pipe& p : L.pipes) {
    lo = std::min(lo, p.x - 0.5 * p.diameter);
    hi = std::max(hi, p.x + 0.5 * p.diameter);
  }
  const double need = k * s.diameter;
  if (lo - ch.left < need || ch.right - hi < need)
    throw InputError(file, "pile.layout",
                     "outer faces at least " + num(k) + " D = " + num(need) + " m from each chamber side, i.e. an inside "
                     "width of at least " + num(hi - lo + 2 * need) + " m for the " + s.layout + " layout (" +
                     num(hi - lo) + " m of pipes)",
                     "an inside width of " + num(ch.width()) + " m (" + ch.source + ", x = " + num(ch.left) + " to " +
                     num(ch.right) + ") leaving " + num(lo - ch.left) + " and " + num(ch.right - hi) +
                     " m; widen chamber.width or reduce pile.diameter / pile.gap");
}

}  // namespace

PileLayout make_layout(const PileSpec& s, const Chamber& ch, int mat, const std::string& file, double k) {
  if (mat < 0) throw InputError(file, "materials", "a material for the pipe walls (\"pile\")");
  if (!(s.diameter > 0)) throw InputError(file, "pile.diameter", "a positive number", num(s.diameter));
  if (!(s.wall_thickness > 0 && 2 * s.wall_thickness < s.diameter))
    throw InputError(file, "pile.wall_thickness", "a positive number less than half the diameter", num(s.wall_thickness));
  const int n = layout_pipe_count(s.layout);
  if (n == 0) throw InputError(file, "pile.layout", kPileLayouts, s.layout);
  PileLayout L;
  L.kind = s.layout;
  L.diameter = s.diameter;
  L.wall_thickness = s.wall_thickness;
  L.length = s.length;
  L.gap = s.gap;
  L.material = mat;
  L.chamber = ch;
  add_row(L, s, ch.centre(), n, file);
  if (!is_wall_model(s.wall_model)) throw InputError(file, "pile.wall_model", kWallModels, s.wall_model);
  L.wall_model = s.wall_model;
  L.ring_margin = s.ring_margin;
  L.ring_window = s.ring_window;
  if (s.wall_model == "elements" || s.wall_model == "capsule_tip") draw_elements(L, s, file);
  check_clearance(L, s, ch, k, file);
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
      const double off = p.wall_offset() + p.tip_shift, reach = r + p.wall_half_width();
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
      // fit below the pipe top (capsule_shaft: the tip elements only); the left wall's ids first, each
      // wall's from its tip up.
      const double off = p.wall_offset(), r = p.elem_radius;
      const int n = p.capsule_shaft ? p.tip_elements
                                    : 1 + static_cast<int>(std::floor((p.length - 2 * r) / p.elem_pitch + 1e-9));
      std::vector<double> ox, oy, rr(2 * static_cast<std::size_t>(n), r);
      std::vector<int> mm(2 * static_cast<std::size_t>(n), L.material);
      for (int side = 0; side < 2; ++side)
        for (int i = 0; i < n; ++i) {
          ox.push_back(side == 0 ? -(off + p.tip_shift) : off + p.tip_shift);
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
    // Capsule walls: down to the tip level (the cap's lowest point there), or with capsule_shaft down
    // to the centre of the highest tip element, whose disc then holds the end cap.
    const double off = 0.5 * (p.diameter - p.thickness), ht = 0.5 * p.thickness;
    const double bottom = p.capsule_shaft ? p.elem_radius + (p.tip_elements - 1) * p.elem_pitch : ht;
    for (int side = 0; side < 2; ++side) {
      Segment s;
      s.body = p.body;
      s.end_ax = side == 0 ? -off : off;
      s.end_bx = s.end_ax;
      s.end_ay = p.length - ht;  // top end: the cap's highest point at the pipe top
      s.end_by = bottom;         // bottom end: the cap's lowest point at the tip level (body y), or in the tip element
      s.half_t = ht;
      s.mat = L.material;
      s.pile = p.pile;
      s.tip_at_b = true;
      // a→b points down (0, −1); "left of a→b" is then +x: the inner side of the left wall.
      s.inner_left = side == 0;
      s.world_ax = p.x + s.end_ax; s.world_ay = tip_y + s.end_ay;
      s.world_bx = p.x + s.end_bx; s.world_by = tip_y + s.end_by;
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
  // Written only where the drawing has it, so that layouts without it keep their bytes (and digests).
  for (std::size_t i = 0; i < L.pipes.size(); ++i)
    if (L.pipes[i].tip_shift != 0) pipes[i]["tip_shift"] = L.pipes[i].tip_shift;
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

// One pipe of a layout, as written (keys of the element wall model only where the pipe has them).
Pipe read_pipe(const JsonReader& r, const json& q, const std::string& at) {
  const std::string& file = r.file;
  const std::string& where = r.where;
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
    // Layouts written before the "capsule_tip" drawing have no capsule_shaft key: false.
    if (q.contains("capsule_shaft")) {
      if (!q["capsule_shaft"].is_boolean()) throw InputError(file, where + at + "capsule_shaft", "true or false");
      p.capsule_shaft = q["capsule_shaft"].get<bool>();
    }
    if (q.contains("tip_shift")) p.tip_shift = r.number(q, "tip_shift", at);
  }
  return p;
}

// A pipe read back must be the world's: its kinematic body, its walls (segments or the two rows of
// elements), in the ranges a pipe can have.
void check_pipe(const Pipe& p, const World& w, const std::string& file, const std::string& where, const std::string& at) {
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
}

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
    if (!is_wall_model(L.wall_model)) throw InputError(file, where + ".wall_model", kWallModels, L.wall_model);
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
    const std::string at = ".pipes[" + std::to_string(i) + "].";
    const Pipe p = read_pipe(r, j["pipes"][i], at);
    check_pipe(p, w, file, where, at);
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

namespace {
// A soil body taken out of the integration (the frozen plug, the frozen far field): `kind`, moving at
// (vx, vy) without spin, its elements driven (the engine lists no contact between two driven elements;
// the elements' velocities follow at the next sync).
void drive_body(World& w, int b, BodyKind kind, double vx, double vy) {
  w.bkind[b] = kind;
  w.binvm[b] = 0;
  w.binvI[b] = 0;
  w.bvx[b] = vx;
  w.bvy[b] = vy;
  w.bw[b] = 0;
  for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) {
    w.el[k].driven = 1;
    w.el[k].w = 0;
  }
}
}  // namespace

// ---- far field ----------------------------------------------------------------------------------

FarFieldResult freeze_far_field(World& w, const PileLayout& L, double distance) {
  if (!(distance > 0)) throw Error("freeze_far_field: distance must be > 0, got " + num(distance));
  FarFieldResult res;
  res.x0 = std::numeric_limits<double>::infinity();
  res.x1 = -res.x0;
  res.y0 = res.x0;
  for (const Pipe& p : L.pipes) {
    const PipeGeo g = pipe_geo(w, p);
    res.x0 = std::min(res.x0, g.axis - 0.5 * p.diameter);
    res.x1 = std::max(res.x1, g.axis + 0.5 * p.diameter);
    res.y0 = std::min(res.y0, g.tip);
  }
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    if (w.bkind[b] != BodyKind::Dynamic || w.belemn[b] == 0) continue;
    bool far = true;
    for (int k = w.belem0[b]; far && k < w.belem0[b] + w.belemn[b]; ++k) {
      // The element's centre from its body's pose (the elements' own copy may not be synced yet).
      const double x = w.bx[b] + w.bc[b] * w.el_offset_x[k] - w.bs[b] * w.el_offset_y[k];
      const double y = w.by[b] + w.bs[b] * w.el_offset_x[k] + w.bc[b] * w.el_offset_y[k];
      const double dx = std::max({res.x0 - x, 0.0, x - res.x1});
      const double dy = std::max(res.y0 - y, 0.0);
      far = std::hypot(dx, dy) - w.el[k].r > distance;
    }
    if (!far) continue;
    drive_body(w, static_cast<int>(b), BodyKind::Fixed, 0.0, 0.0);
    ++res.frozen;
  }
  // Nothing frozen, nothing touched: the forces of the state as read stay valid (recomputing them would
  // give other bits, the damping then seeing full-step velocities).
  if (res.frozen > 0) {
    w.list_valid = false;
    w.forces_valid = false;
  }
  return res;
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
      drive_body(w, b, BodyKind::Kinematic, w.bvx[ps], w.bvy[ps]);
      w.bpile[b] = L.pipes[i].pile;
      res.bodies[i].push_back(static_cast<int>(id));
      ++res.total;
      break;
    }
  }
  w.list_valid = false;
  w.forces_valid = false;
  return res;
}

}  // namespace pilebed
