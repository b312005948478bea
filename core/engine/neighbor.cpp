// Neighbour list: a uniform cell grid builds a Verlet list of candidate pairs
// (within the skin); contact history moves from the old list to the new one by
// key, never by slot; contacts that leave the list hand their books to the
// world's retired totals, in key order.
#include <algorithm>
#include <cmath>
#include <numeric>
#include <utility>

#include <omp.h>

#include "core/engine/engine.hpp"
#include "core/base/error.hpp"

namespace pilebed {
namespace {

struct Grid {
  double x0 = 0, y0 = 0, h = 1;
  int nx = 1, ny = 1;
  std::vector<std::int32_t> start;  // nx*ny + 1
  std::vector<std::int32_t> items;  // element slots, grouped by cell, ascending within a cell
  int cx(double x) const { return cell(std::floor((x - x0) / h), nx); }
  int cy(double y) const { return cell(std::floor((y - y0) / h), ny); }
  // Clamped in double before the conversion: a stray element beyond INT_MAX cells (or a NaN, which
  // lands in cell 0 and is caught by the guards) must not meet an undefined float-to-int cast. The
  // same cell as clamping after the cast for every index in range.
  static int cell(double c, int n) { return c >= n - 1 ? n - 1 : c > 0 ? static_cast<int>(c) : 0; }
};

// Bins elements at the given positions (xs, ys). Cell size: the largest
// element–element cutoff, so every candidate lies in the 3×3 neighbourhood.
Grid make_grid(const std::vector<double>& xs, const std::vector<double>& ys, double h) {
  Grid g;
  const std::size_t n = xs.size();
  double xmin = 0, xmax = 1, ymin = 0, ymax = 1;
  if (n) {
    xmin = *std::min_element(xs.begin(), xs.end()); xmax = *std::max_element(xs.begin(), xs.end());
    ymin = *std::min_element(ys.begin(), ys.end()); ymax = *std::max_element(ys.begin(), ys.end());
  }
  g.h = h;
  g.x0 = xmin - h; g.y0 = ymin - h;
  // Cap the grid size: a stray element far away must not allocate a huge grid;
  // clamping puts it in an edge cell, which stays correct (just slower).
  const double maxcells = 4.0 * static_cast<double>(n) + 1024.0;
  g.nx = static_cast<int>(std::min((xmax - g.x0) / h + 2, std::sqrt(maxcells) * 4));
  g.ny = static_cast<int>(std::min((ymax - g.y0) / h + 2, maxcells / std::max(1, g.nx)));
  g.nx = std::max(g.nx, 1); g.ny = std::max(g.ny, 1);
  g.start.assign(static_cast<std::size_t>(g.nx) * g.ny + 1, 0);
  std::vector<std::int32_t> cell(n);
  for (std::size_t i = 0; i < n; ++i) {
    cell[i] = g.cy(ys[i]) * g.nx + g.cx(xs[i]);
    ++g.start[cell[i] + 1];
  }
  std::partial_sum(g.start.begin(), g.start.end(), g.start.begin());
  g.items.resize(n);
  std::vector<std::int32_t> fill(g.start.begin(), g.start.end() - 1);
  for (std::size_t i = 0; i < n; ++i) g.items[fill[cell[i]]++] = static_cast<std::int32_t>(i);
  return g;
}

bool both_driven(const World& w, std::int32_t ea, std::int32_t eb) {
  return w.el[ea].driven && w.el[eb].driven;
}

// Element–element candidates: for each element, its cell (partners of a larger slot) and the four cells ahead. Blocks of
// elements are shared out among the threads, each block's pairs kept apart and joined in block order
// afterwards: the list is that of one thread, in the same order, on any thread count.
void pair_candidates(const World& w, const std::vector<double>& xs, const std::vector<double>& ys, const Grid& g,
                     std::vector<Contact>& out, std::vector<std::uint64_t>& keys) {
  const std::int64_t n = static_cast<std::int64_t>(w.el.size());
  const double skin = w.params.skin;
  constexpr std::int64_t kBlock = 2048;
  const std::int64_t nblocks = (n + kBlock - 1) / kBlock;
  std::vector<std::vector<Contact>> bout(static_cast<std::size_t>(nblocks));
  std::vector<std::vector<std::uint64_t>> bkeys(static_cast<std::size_t>(nblocks));
#pragma omp parallel for schedule(dynamic, 1)
  for (std::int64_t blk = 0; blk < nblocks; ++blk) {
    std::vector<Contact>& o = bout[static_cast<std::size_t>(blk)];
    std::vector<std::uint64_t>& ks = bkeys[static_cast<std::size_t>(blk)];
    o.reserve(static_cast<std::size_t>(2 * kBlock));
    ks.reserve(static_cast<std::size_t>(2 * kBlock));
    for (std::int64_t i = blk * kBlock, ie = std::min(n, i + kBlock); i < ie; ++i) {
      const int cx = g.cx(xs[i]), cy = g.cy(ys[i]);
      const ElemHot& ei = w.el[i];
      // Half the stencil: the element's own cell (partners after it) and the four cells ahead of it; of
      // two neighbouring cells, one is ahead of the other, so every pair is met once. The order found here
      // changes no bit: install() puts the list in key order.
      constexpr int kAhead[5][2] = {{0, 0}, {1, 0}, {-1, 1}, {0, 1}, {1, 1}};
      for (const auto& d : kAhead) {
        const int xx = cx + d[0], yy = cy + d[1];
        if (xx < 0 || xx >= g.nx || yy >= g.ny) continue;
        const int c = yy * g.nx + xx;
        const bool own = d[0] == 0 && d[1] == 0;
        for (int t = g.start[c]; t < g.start[c + 1]; ++t) {
          const std::int32_t j = g.items[t];
          if (own && j <= i) continue;
          if (w.ebody[i] == w.ebody[j]) continue;  // elements of one clump do not touch
          if (both_driven(w, static_cast<std::int32_t>(i), j)) continue;
          const double dx = xs[j] - xs[i], dy = ys[j] - ys[i];
          const double cut = ei.r + w.el[j].r + skin;
          if (dx * dx + dy * dy >= cut * cut) continue;
          Contact k;
          const std::int32_t ii = static_cast<std::int32_t>(i);
          // Side a: the smaller stable id, so orientation never depends on slots.
          if (w.eid[ii] < w.eid[j]) { k.a = ii; k.b = j; } else { k.a = j; k.b = ii; }
          o.push_back(k);
          ks.push_back(contact_key(w.eid[k.a], w.eid[k.b]));
        }
      }
    }
  }
  std::size_t total = out.size();
  for (const auto& o : bout) total += o.size();
  out.reserve(total);
  keys.reserve(total);
  for (std::size_t b = 0; b < bout.size(); ++b) {
    out.insert(out.end(), bout[b].begin(), bout[b].end());
    keys.insert(keys.end(), bkeys[b].begin(), bkeys[b].end());
  }
}

// Element–segment candidates: cells under each wall's bounding box (grown by the cutoff).
void segment_candidates(const World& w, const std::vector<double>& xs, const std::vector<double>& ys, const Grid& g,
                        double rmax, const std::vector<double>& segdx, const std::vector<double>& segdy,
                        std::vector<Contact>& out, std::vector<std::uint64_t>& keys) {
  const double skin = w.params.skin;
  for (std::size_t s = 0; s < w.segs.size(); ++s) {
    const Segment& sg = w.segs[s];
    const std::int32_t owner = w.body_slot[sg.body];
    const double ax = sg.end_ax + segdx[s], ay = sg.end_ay + segdy[s];
    const double bx = sg.end_bx + segdx[s], by = sg.end_by + segdy[s];
    const double grow = sg.half_t + rmax + skin;
    const int x0 = g.cx(std::min(ax, bx) - grow), x1 = g.cx(std::max(ax, bx) + grow);
    const int y0 = g.cy(std::min(ay, by) - grow), y1 = g.cy(std::max(ay, by) + grow);
    for (int yy = y0; yy <= y1; ++yy)
      for (int xx = x0; xx <= x1; ++xx) {
        const int c = yy * g.nx + xx;
        for (int t = g.start[c]; t < g.start[c + 1]; ++t) {
          const std::int32_t i = g.items[t];
          if (w.el[i].driven) continue;  // walls only push free soil
          if (w.ebody[i] == owner) continue;
          const double u = segment_param(ax, ay, bx, by, xs[i], ys[i]);
          const double qx = ax + u * (bx - ax) - xs[i], qy = ay + u * (by - ay) - ys[i];
          const double cut = w.el[i].r + sg.half_t + skin;
          if (qx * qx + qy * qy >= cut * cut) continue;
          Contact k;
          k.a = i; k.b = static_cast<std::int32_t>(s);
          out.push_back(k);
          keys.push_back(contact_key(w.eid[i], kSegmentIdBase + static_cast<std::uint32_t>(sg.id)));
        }
      }
  }
}

// Element–plane candidates: planes are few; every free element is tested.
void plane_candidates(const World& w, const std::vector<double>& xs, const std::vector<double>& ys,
                      std::vector<Contact>& out, std::vector<std::uint64_t>& keys) {
  const std::size_t n = w.el.size();
  const double skin = w.params.skin;
  for (std::size_t p = 0; p < w.planes.size(); ++p) {
    const Plane& pl = w.planes[p];
    for (std::size_t i = 0; i < n; ++i) {
      if (w.el[i].driven) continue;
      const double dist = (xs[i] - pl.px) * pl.nx + (ys[i] - pl.py) * pl.ny;
      if (dist >= w.el[i].r + skin) continue;
      Contact k;
      k.a = static_cast<std::int32_t>(i); k.b = static_cast<std::int32_t>(p);
      out.push_back(k);
      keys.push_back(contact_key(w.eid[i], kPlaneIdBase + static_cast<std::uint32_t>(pl.id)));
    }
  }
}

// Candidate pairs at positions (xs, ys) of the elements and wall translations
// (sx, sy) per segment. Output: contacts with slots set, keys parallel, in three runs: element pairs
// (ncc), element–segment (ncs), element–plane (ncp).
void build_candidates(const World& w, const std::vector<double>& xs, const std::vector<double>& ys,
                      const std::vector<double>& segdx, const std::vector<double>& segdy,
                      std::vector<Contact>& out, std::vector<std::uint64_t>& keys, std::size_t& ncc,
                      std::size_t& ncs, std::size_t& ncp) {
  const double skin = w.params.skin;
  double rmax = 0;
  for (const ElemHot& e : w.el) rmax = std::max(rmax, e.r);
  const double h = std::max(2 * rmax + skin, 1e-6);
  out.clear(); keys.clear();
  Grid g = make_grid(xs, ys, h);
  pair_candidates(w, xs, ys, g, out, keys);
  ncc = out.size();
  segment_candidates(w, xs, ys, g, rmax, segdx, segdy, out, keys);
  ncs = out.size() - ncc;
  plane_candidates(w, xs, ys, out, keys);
  ncp = out.size() - ncc - ncs;
}

// The contacts in key order. Keys are unique (a pair is a candidate once), so any correct sort gives the
// same order: (key, index) pairs sorted in two halves side by side, then merged.
std::vector<std::int32_t> key_order(const std::vector<std::uint64_t>& keys) {
  using KeyIndex = std::pair<std::uint64_t, std::int32_t>;
  const std::size_t m = keys.size();
  std::vector<KeyIndex> ki(m);
  for (std::size_t i = 0; i < m; ++i) ki[i] = {keys[i], static_cast<std::int32_t>(i)};
  const auto by_key = [](const KeyIndex& a, const KeyIndex& b) { return a.first < b.first; };
  if (m < 8192 || omp_get_max_threads() < 2) {
    std::sort(ki.begin(), ki.end(), by_key);
  } else {
    const auto mid = ki.begin() + static_cast<std::ptrdiff_t>(m / 2);
#pragma omp parallel sections num_threads(2)
    {
#pragma omp section
      std::sort(ki.begin(), mid, by_key);
#pragma omp section
      std::sort(mid, ki.end(), by_key);
    }
    std::inplace_merge(ki.begin(), mid, ki.end(), by_key);
  }
  std::vector<std::int32_t> ord(m);
  for (std::size_t i = 0; i < m; ++i) ord[i] = ki[i].second;
  return ord;
}

// Installs a new candidate list, carrying over history and books of the old one
// by key; old contacts absent from the new list retire their books.
void install(World& w, std::vector<Contact>&& fresh, std::vector<std::uint64_t>&& keys, std::size_t ncc,
             std::size_t ncs, std::size_t ncp) {
  // Each range in key order: the force kernels add a contact into its two elements as they walk the list,
  // and key order is every element's partner-id order. The global key order, split by range, gives each
  // range's order (the ranges keep their places) and, in the new places, the global order itself.
  std::vector<std::int32_t> nord = key_order(keys);
  {
    std::size_t fill[3] = {0, ncc, ncc + ncs};
    std::vector<Contact> c2(fresh.size());
    std::vector<std::uint64_t> k2(keys.size());
    for (std::int32_t& i : nord) {
      const std::size_t u = static_cast<std::size_t>(i);
      std::size_t& f = fill[u < ncc ? 0 : u < ncc + ncs ? 1 : 2];
      c2[f] = fresh[u];
      k2[f] = keys[u];
      i = static_cast<std::int32_t>(f++);
    }
    fresh = std::move(c2);
    keys = std::move(k2);
  }
  const std::vector<std::int32_t>& oord = w.corder;
  std::vector<ContactForce> fresh_force(fresh.size());
  std::size_t io = 0, in = 0;
  while (io < oord.size() || in < nord.size()) {
    const bool has_o = io < oord.size(), has_n = in < nord.size();
    const std::uint64_t ko = has_o ? w.ckey[oord[io]] : ~0ull;
    const std::uint64_t kn = has_n ? keys[nord[in]] : ~0ull;
    if (has_o && (!has_n || ko < kn)) {
      const Contact& c = w.contacts[oord[io]];
      w.retired_visc += c.d_visc;
      w.retired_fric += c.d_fric;
      w.retired_w += c.w_bnd;
      ++io;
    } else if (has_n && (!has_o || kn < ko)) {
      ++in;
    } else {
      const Contact& c = w.contacts[oord[io]];
      Contact& d = fresh[nord[in]];
      d.fs = c.fs;
      d.d_visc = c.d_visc; d.d_fric = c.d_fric; d.w_bnd = c.w_bnd;
      d.vis_n = c.vis_n; d.vis_t = c.vis_t;
      fresh_force[nord[in]] = w.cforce[oord[io]];
      ++io; ++in;
    }
  }
  w.contacts = std::move(fresh);
  w.cforce = std::move(fresh_force);
  w.ckey = std::move(keys);
  w.corder = std::move(nord);
  w.n_cc = ncc; w.n_cs = ncs; w.n_cp = ncp;
  w.cclass.assign(ncc, 0);
  for (std::size_t k = 0; k < ncc; ++k) {
    const ElemHot &ea = w.el[w.contacts[k].a], &eb = w.el[w.contacts[k].b];
    w.cclass[k] = static_cast<std::uint32_t>(ea.mat * w.n_mat + eb.mat) | (ea.driven ? World::kClassDrivenA : 0u) |
                  (eb.driven ? World::kClassDrivenB : 0u);
  }
  w.esum.assign(w.el.size(), ElemForce{});
  ++w.list_serial;
  w.list_valid = true;
}

}  // namespace

void resort_bodies(World& w) {
  const std::size_t nb = w.bx.size();
  if (nb == 0) return;
  double rmax = 0;
  for (const ElemHot& e : w.el) rmax = std::max(rmax, e.r);
  const double h = std::max(2 * rmax + w.params.skin, 1e-6);
  Grid g = make_grid(w.bx, w.by, h);
  // Row-major cells in boustrophedon order keep consecutive bodies close in
  // both directions; ties broken by stable id, so the order is deterministic.
  std::vector<std::int64_t> code(nb);
  for (std::size_t b = 0; b < nb; ++b) {
    const int cy = g.cy(w.by[b]);
    int cx = g.cx(w.bx[b]);
    if (cy & 1) cx = g.nx - 1 - cx;
    code[b] = (static_cast<std::int64_t>(cy) * g.nx + cx) * static_cast<std::int64_t>(nb + 1) + w.bid[b];
  }
  std::vector<std::int32_t> perm(nb);
  std::iota(perm.begin(), perm.end(), 0);
  std::sort(perm.begin(), perm.end(), [&](std::int32_t a, std::int32_t b) { return code[a] < code[b]; });

  // Contacts refer to element slots: translate them through the permutation.
  std::vector<std::int32_t> old_to_new_elem(w.el.size());
  auto permute = [&](auto& v) {
    auto tmp = v;
    for (std::size_t i = 0; i < nb; ++i) tmp[i] = v[perm[i]];
    v = std::move(tmp);
  };
  World& W = w;
  std::vector<ElemHot> el2; el2.reserve(W.el.size());
  std::vector<double> lx2, ly2, xr2, yr2; std::vector<std::int32_t> eid2, eb2;
  std::vector<std::int32_t> e0(nb);
  for (std::size_t i = 0; i < nb; ++i) {
    const std::int32_t ob = perm[i];
    e0[i] = static_cast<std::int32_t>(el2.size());
    for (int k = W.belem0[ob]; k < W.belem0[ob] + W.belemn[ob]; ++k) {
      old_to_new_elem[k] = static_cast<std::int32_t>(el2.size());
      el2.push_back(W.el[k]); lx2.push_back(W.el_offset_x[k]); ly2.push_back(W.el_offset_y[k]);
      xr2.push_back(W.xref[k]); yr2.push_back(W.yref[k]);
      eid2.push_back(W.eid[k]); eb2.push_back(static_cast<std::int32_t>(i));
    }
  }
  permute(W.bx); permute(W.by); permute(W.bth); permute(W.bc); permute(W.bs);
  permute(W.bvx); permute(W.bvy); permute(W.bw); permute(W.bfx); permute(W.bfy); permute(W.btq);
  permute(W.bm); permute(W.bI); permute(W.binvm); permute(W.binvI); permute(W.bkind); permute(W.bid); permute(W.belemn); permute(W.bpile);
  W.belem0 = std::move(e0);
  W.el = std::move(el2); W.el_offset_x = std::move(lx2); W.el_offset_y = std::move(ly2);
  W.xref = std::move(xr2); W.yref = std::move(yr2); W.eid = std::move(eid2); W.ebody = std::move(eb2);
  for (std::size_t i = 0; i < nb; ++i) W.body_slot[W.bid[i]] = static_cast<std::int32_t>(i);
  for (std::size_t k = 0; k < W.el.size(); ++k) W.elem_slot[W.eid[k]] = static_cast<std::int32_t>(k);
  for (std::size_t k = 0; k < W.contacts.size(); ++k) {
    W.contacts[k].a = old_to_new_elem[W.contacts[k].a];
    if (k < W.n_cc) W.contacts[k].b = old_to_new_elem[W.contacts[k].b];
  }
}

void rebuild_contacts(World& w, bool allow_resort) {
  if (allow_resort && w.params.resort_every > 0 && w.n_rebuilds % w.params.resort_every == 0) resort_bodies(w);
  w.sync_elements();
  const std::size_t n = w.el.size();
  for (std::size_t i = 0; i < n; ++i) { w.xref[i] = w.el[i].x; w.yref[i] = w.el[i].y; }
  for (std::size_t s = 0; s < w.segs.size(); ++s) {
    const int b = w.body_slot[w.segs[s].body];
    w.seg_refx[s] = w.bx[b]; w.seg_refy[s] = w.by[b];
  }
  w.seg_ref_disp = 0;
  std::vector<Contact> fresh;
  std::vector<std::uint64_t> keys;
  std::size_t ncc, ncs, ncp;
  build_candidates(w, w.xref, w.yref, w.seg_refx, w.seg_refy, fresh, keys, ncc, ncs, ncp);
  install(w, std::move(fresh), std::move(keys), ncc, ncs, ncp);
  ++w.n_rebuilds;
}

void restore_contacts(World& w, const std::vector<ContactRecord>& records) {
  w.sync_elements();
  std::vector<Contact> fresh;
  std::vector<std::uint64_t> keys;
  std::size_t ncc, ncs, ncp;
  build_candidates(w, w.xref, w.yref, w.seg_refx, w.seg_refy, fresh, keys, ncc, ncs, ncp);
  w.contacts.clear(); w.cforce.clear(); w.ckey.clear(); w.corder.clear();
  // Install against an empty list, then attach the saved books by key.
  install(w, std::move(fresh), std::move(keys), ncc, ncs, ncp);
  std::size_t r = 0;
  for (std::int32_t k : w.corder) {
    while (r < records.size() && records[r].key < w.ckey[k]) ++r;
    if (r < records.size() && records[r].key == w.ckey[k]) {
      const ContactRecord& s = records[r];
      Contact& c = w.contacts[k];
      c.fs = s.fs;
      c.d_visc = s.d_visc; c.d_fric = s.d_fric; c.w_bnd = s.w_bnd;
      c.vis_n = s.vis_n; c.vis_t = s.vis_t;
      w.cforce[k] = ContactForce{s.fx, s.fy, s.ta, s.tb};
    }
  }
  for (std::size_t i = 1; i < records.size(); ++i)
    if (records[i].key <= records[i - 1].key) throw Error("contact records: keys must be strictly increasing");
  std::size_t matched = 0;
  {
    std::size_t q = 0;
    for (std::int32_t k : w.corder) {
      while (q < records.size() && records[q].key < w.ckey[k]) ++q;
      if (q < records.size() && records[q].key == w.ckey[k]) ++matched;
    }
  }
  if (matched != records.size())
    throw Error("contact records: " + std::to_string(records.size() - matched) +
                " saved contacts are not in the list rebuilt from the reference positions "
                "(the state and its contacts do not belong together)");
}

std::vector<std::uint64_t> brute_force_touching(const World& w) {
  std::vector<std::uint64_t> out;
  const std::size_t n = w.el.size();
  for (std::size_t i = 0; i < n; ++i)
    for (std::size_t j = i + 1; j < n; ++j) {
      if (w.ebody[i] == w.ebody[j] || (w.el[i].driven && w.el[j].driven)) continue;
      const double dx = w.el[j].x - w.el[i].x, dy = w.el[j].y - w.el[i].y, rr = w.el[i].r + w.el[j].r;
      if (dx * dx + dy * dy < rr * rr) {
        const auto a = std::min(w.eid[i], w.eid[j]), b = std::max(w.eid[i], w.eid[j]);
        out.push_back(contact_key(a, b));
      }
    }
  for (std::size_t i = 0; i < n; ++i) {
    if (w.el[i].driven) continue;
    for (const Segment& s : w.segs) {
      if (w.ebody[i] == w.body_slot[s.body]) continue;
      const double u = segment_param(s.world_ax, s.world_ay, s.world_bx, s.world_by, w.el[i].x, w.el[i].y);
      const double qx = s.world_ax + u * (s.world_bx - s.world_ax) - w.el[i].x;
      const double qy = s.world_ay + u * (s.world_by - s.world_ay) - w.el[i].y;
      const double rr = w.el[i].r + s.half_t;
      if (qx * qx + qy * qy < rr * rr) out.push_back(contact_key(w.eid[i], kSegmentIdBase + s.id));
    }
    for (const Plane& p : w.planes) {
      const double d = (w.el[i].x - p.px) * p.nx + (w.el[i].y - p.py) * p.ny;
      if (d < w.el[i].r) out.push_back(contact_key(w.eid[i], kPlaneIdBase + p.id));
    }
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<std::uint64_t> touching_keys(const World& w) {
  std::vector<std::uint64_t> out;
  for (std::size_t k = 0; k < w.contacts.size(); ++k)
    if (contact_geometry(w, k).touching) out.push_back(w.ckey[k]);
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace pilebed
