#include "core/measure/pile_forces.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "core/base/error.hpp"
#include "core/engine/engine.hpp"

namespace pilebed {
namespace {

// A touching soil–wall contact of the layout, classified (SPEC §4 roles; piles.hpp, geometry).
struct WallHit {
  int pipe = -1;  // position in layout.pipes; -1: not a touching wall contact of the layout
  WallFeature feature = WallFeature::Other;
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
      h.feature = WallFeature::Tip;
      h.cap = cg.py < geo[i].tip + p.elem_radius;
    } else {
      const double xw = geo[i].axis + (left ? -geo[i].off : geo[i].off);
      h.feature = (w.el[h.soil].x - xw) * (geo[i].axis - xw) > 0 ? WallFeature::InnerFace : WallFeature::OuterFace;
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
  h.feature = cg.feature;
  h.cap = cg.feature == WallFeature::Tip;
  h.side = sg.id == L.pipes[i].seg_left ? 0 : 1;
  h.soil = c.a;
  h.up = -f.fy;  // the soil's force on the wall
  h.py = cg.py;
  return h;
}


}  // namespace

// ---- measurement --------------------------------------------------------------------------------

namespace {

// Books a classified wall contact into the pipe's forces (the roles of SPEC §4).
inline void book_wall(const World& w, const std::vector<PipeGeo>& geo,
                      const std::vector<int>& above, const WallHit& h, PileForces& o) {
  switch (h.feature) {
    case WallFeature::Tip:
      o.r_p += h.up;
      if (h.cap) o.r_p_cap += h.up;
      (h.side == 0 ? o.r_p_left : o.r_p_right) += h.up;
      if (above[w.ebody[h.soil]] == h.pipe) o.r_p_inside += h.up;
      break;
    case WallFeature::InnerFace: o.r_fi += h.up; break;
    case WallFeature::OuterFace:
      o.r_fo += h.up;
      if (h.py - geo[h.pipe].tip <= geo[h.pipe].d) o.r_fe += h.up;
      break;
    case WallFeature::Other: break;
  }
}

}  // namespace

// ---- the steps of measure_all ------------------------------------------------------------------------------

namespace {

// Per body slot: the pipe whose "above" set A holds it (-1: none), whether it is plug, whether it is a
// pipe itself (element walls).
struct BodyRoles {
  std::vector<int> above;
  std::vector<char> is_plug, is_pipe;
};

// Each body's role; the weight W and the count of the soil inside each pipe, in stable-id order.
BodyRoles classify_bodies(const World& w, const PileLayout& L, const std::vector<PipeGeo>& geo,
                          const std::vector<int>& pm, std::vector<PileForces>& out) {
  const std::size_t np = L.pipes.size(), nb = w.n_bodies();
  BodyRoles r;
  r.above.assign(nb, -1);
  r.is_plug.assign(nb, 0);
  r.is_pipe.assign(nb, 0);
  for (const Pipe& p : L.pipes) r.is_pipe[w.body_slot[p.body]] = 1;
  const double g = -w.params.gy;  // weight = m·g, upward resistance positive for gravity along −y
  for (std::size_t id = 0; id < nb; ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] == BodyKind::Dynamic) {
      for (std::size_t i = 0; i < np; ++i)
        if (inside_pipe(geo[i], w.bx[b], w.by[b], geo[i].top)) {
          r.above[b] = static_cast<int>(i);
          out[i].w += w.bm[b] * g;
          ++out[i].n_inside;
          break;
        }
    } else if (w.bkind[b] == BodyKind::Kinematic && w.belemn[b] > 0 && !r.is_pipe[b]) {
      const int i = lookup(pm, w.bpile[b]);
      if (i >= 0) { r.above[b] = i; r.is_plug[b] = 1; }
    }
  }
  return r;
}

// Plug length: the soil column's top across the inside (columns as measure_surface draws them).
void plug_lengths(const World& w, const std::vector<PipeGeo>& geo, const BodyRoles& r, std::vector<PileForces>& out) {
  const std::size_t np = geo.size(), nb = w.n_bodies();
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
      if (r.above[b] != static_cast<int>(i) || r.is_plug[b]) continue;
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

// Ring and core: the force a soil–soil contact carries across the lines of each tip's window.
void book_ring_core(const PileLayout& L, const std::vector<PipeGeo>& geo, const ElemHot& ea, const ElemHot& eb,
                    const ContactForce& f, std::vector<PileForces>& out) {
  const double ylo = std::min(ea.y, eb.y), yhi = std::max(ea.y, eb.y);
  if (!(yhi > ylo)) return;
  double cx = 0;
  bool have_cx = false;
  for (std::size_t i = 0; i < geo.size(); ++i) {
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
    if (ax > 0.5 * p.diameter + p.tip_shift + L.ring_margin) continue;  // the tip's footprint inside the ring
    const double carried = (ea.y > eb.y ? f.fy : -f.fy) * ((hi - lo) / h);
    (ax < inner ? out[i].core : out[i].ring) += carried;
  }
}

// A touching contact between two elements of which neither is a pipe's: R_s_direct across a tip plane,
// the frozen plug's R_plug, and the ring/core share below each tip.
void book_soil_contact(const World& w, const PileLayout& L, const std::vector<PipeGeo>& geo, const BodyRoles& r,
                       const Contact& c, const ContactForce& f, std::vector<PileForces>& out) {
  const int ba = w.ebody[c.a], bb = w.ebody[c.b];
  const int pa = r.above[ba], pb = r.above[bb];
  // f acts on a, −f on b (Newton III, engine.cpp gather).
  if (pa != pb) {
    if (pa >= 0 && w.by[bb] <= geo[pa].tip) out[pa].r_s_direct += f.fy;
    if (pb >= 0 && w.by[ba] <= geo[pb].tip) out[pb].r_s_direct -= f.fy;
  }
  if (r.is_plug[ba] && w.bkind[bb] == BodyKind::Dynamic) out[pa].r_plug += f.fy;
  if (r.is_plug[bb] && w.bkind[ba] == BodyKind::Dynamic) out[pb].r_plug -= f.fy;
  book_ring_core(L, geo, w.el[c.a], w.el[c.b], f, out);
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
  const BodyRoles roles = classify_bodies(w, L, geo, pm, out);
  plug_lengths(w, geo, roles, out);

  // One pass over the contacts in key order: element–element contacts with a pipe side and element–
  // segment contacts are wall contacts, booked by role; the other touching element pairs are soil.
  const std::size_t ncc = w.n_cc, ncs = w.n_cs;
  for (const std::int32_t k : w.corder) {
    const std::size_t kk = static_cast<std::size_t>(k);
    const ContactForce& f = w.cforce[kk];
    const Contact& c = w.contacts[kk];
    if (kk < ncc) {
      // A contact that does not touch holds a zero force (the engine clears it on separation).
      if (f.fx == 0 && f.fy == 0) continue;
      if (roles.is_pipe[w.ebody[c.a]] || roles.is_pipe[w.ebody[c.b]]) {
        const WallHit h = wall_hit(w, L, pm, geo, kk);
        if (h.pipe >= 0) book_wall(w, geo, roles.above, h, out[static_cast<std::size_t>(h.pipe)]);
        continue;
      }
      book_soil_contact(w, L, geo, roles, c, f, out);
    } else if (kk < ncc + ncs) {
      const WallHit h = wall_hit(w, L, pm, geo, kk);
      if (h.pipe >= 0) book_wall(w, geo, roles.above, h, out[static_cast<std::size_t>(h.pipe)]);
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
    (h.feature == WallFeature::Tip ? o.r_p : h.feature == WallFeature::InnerFace ? o.r_fi : o.r_fo) += h.up;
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
        ext = std::max(ext, std::hypot(w.el_offset_x[i] - w.el_offset_x[j], w.el_offset_y[i] - w.el_offset_y[j]) +
                                w.el[i].r + w.el[j].r);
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

}  // namespace pilebed
