// The body set of a deposition (deposit_steps.hpp): the chamber's boundary circles, the particles of a
// lift drawn from keyed random numbers and placed without overlap, and bodies removed by the trim, each
// change of the set with the ledger's reference moved so that the energy balance stays about the dynamics.
#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/base/error.hpp"
#include "core/engine/engine.hpp"
#include "core/model/deposit_steps.hpp"

namespace pilebed::deposition {
namespace {

constexpr double kPi = std::numbers::pi;

// ---- keyed randomness -------------------------------------------------------------------------------------
// Every draw is a pure function of (seed, particle index, stream): no generator state to checkpoint, and the
// bed does not depend on how the work is split. The salt keeps these streams apart from the outline
// generator's and the fitter's, which key on the same seed with small indices.
constexpr std::uint64_t kDepositSalt = 0x6465706f73697431ull;  // "deposit1"
enum Stream : std::uint64_t { kTemplate = 0, kSize = 1, kAngle = 2, kJitterX = 3, kJitterY = 4 };

double keyed_u01(std::uint64_t seed, std::uint64_t index, std::uint64_t stream) {
  const std::uint64_t h = mix_seed(mix_seed(mix_seed(seed, kDepositSalt), index), stream);
  return static_cast<double>(h >> 11) * 0x1.0p-53;
}

// One particle as drawn: which template, its size and orientation, and two jitter numbers.
struct Draw {
  int tmpl = 0;
  double size = 0, angle = 0, jx = 0, jy = 0;
};

Draw draw_particle(std::uint64_t seed, std::uint64_t index, int ntmpl, double smin, double smax) {
  Draw d;
  d.tmpl = std::min(ntmpl - 1, static_cast<int>(keyed_u01(seed, index, kTemplate) * ntmpl));
  d.size = smin + (smax - smin) * keyed_u01(seed, index, kSize);
  d.angle = 2 * kPi * keyed_u01(seed, index, kAngle);
  d.jx = keyed_u01(seed, index, kJitterX);
  d.jy = keyed_u01(seed, index, kJitterY);
  return d;
}

// A drawn particle ready to add: body-frame offsets from its mass centroid and its world bounding box
// relative to that centroid.
struct Shaped {
  std::vector<double> ox, oy, r;
  double mass = 0, inertia = 0, angle = 0;
  double minx = 0, maxx = 0, miny = 0, maxy = 0;
};

Shaped shape_particle(const TemplateInfo& t, const Draw& d, double density) {
  Shaped s;
  const double sz = d.size, c = std::cos(d.angle), sn = std::sin(d.angle);
  s.angle = d.angle;
  s.minx = s.miny = 1e300;
  s.maxx = s.maxy = -1e300;
  for (int k = 0; k < 2; ++k) {
    const double lx = sz * (t.c[k].x() - t.mass.centroid.x()), ly = sz * (t.c[k].y() - t.mass.centroid.y());
    const double rr = sz * t.r[k];
    s.ox.push_back(lx);
    s.oy.push_back(ly);
    s.r.push_back(rr);
    const double wx = c * lx - sn * ly, wy = sn * lx + c * ly;
    s.minx = std::min(s.minx, wx - rr);
    s.maxx = std::max(s.maxx, wx + rr);
    s.miny = std::min(s.miny, wy - rr);
    s.maxy = std::max(s.maxy, wy + rr);
  }
  s.mass = density * sz * sz * t.mass.area;
  s.inertia = density * sz * sz * sz * sz * t.mass.polar_moment;
  return s;
}

}  // namespace

// ---- the chamber ---------------------------------------------------------------------------------------------
std::int64_t build_chamber(World& w, const Setup& s) {
  const double rb = s.rb, rho = s.table.material(s.m_boundary).density;
  const double m = rho * kPi * rb * rb, I = 0.5 * m * rb * rb;
  auto circle = [&](double x, double y) { w.add_body(BodyKind::Fixed, x, y, 0, m, I, {0.0}, {0.0}, {rb}, {s.m_boundary}); };
  // Touching circles: spacing at most 2 r_b (slightly less where the span is not a multiple), so no gap
  // anywhere; fixed–fixed pairs are never contacts, so the slight overlap costs nothing.
  const double span = s.W + 2 * rb;
  const int nx = static_cast<int>(std::ceil(span / (2 * rb) - 1e-9));
  for (int i = 0; i <= nx; ++i) circle(-rb + span * i / nx, 0.0);
  const int ny = static_cast<int>(std::ceil(s.wall_top / (2 * rb) - 1e-9));
  for (int side = 0; side < 2; ++side)
    for (int j = 1; j <= ny; ++j) circle(side == 0 ? -rb : s.W + rb, s.wall_top * j / ny);
  return static_cast<std::int64_t>(w.n_bodies());
}

// ---- editing the body set ------------------------------------------------------------------------------------
// Bodies that enter or leave the world bring or take their energy; shifting the ledger's reference by the
// jump in the state terms keeps the balance (and the engine's energy guard) about what the dynamics did,
// across the whole deposition.
void rebase_ledger(World& w, const Ledger& before) {
  const Ledger& now = evaluate_ledger(w);
  Ledger& L = w.ledger;
  L.e_pot0 = before.e_pot0 + (now.e_pot - before.e_pot);
  L.e_kin0 = before.e_kin0 + (now.e_kin - before.e_kin);
  L.e_strain0 = before.e_strain0 + (now.e_strain - before.e_strain);
  evaluate_ledger(w);
}

// A copy of w without the bodies marked in drop (by stable id): ids are compacted in order, the state of
// every kept body is copied bit for bit (angle cosine and sine included), and the contact list is restored
// from the reference positions with its history and books re-keyed; the books of contacts that lose a side
// join the retired totals, so no dissipation is lost.
World without_bodies(const World& w, const std::vector<char>& drop) {
  if (!w.segs.empty()) throw Error("deposition: removing bodies from a world with wall segments is not supported");
  World out;
  out.params = w.params;
  out.set_materials(w.n_mat, w.pair_table);
  std::vector<std::int64_t> new_eid(w.el.size(), -1);
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    if (drop[id]) continue;
    const int s = w.body_slot[id];
    std::vector<double> ox, oy, rr;
    std::vector<int> mm;
    for (int k = w.belem0[s]; k < w.belem0[s] + w.belemn[s]; ++k) {
      ox.push_back(w.el_offset_x[k]);
      oy.push_back(w.el_offset_y[k]);
      rr.push_back(w.el[k].r);
      mm.push_back(w.el[k].mat);
    }
    const int nid = out.add_body(w.bkind[s], w.bx[s], w.by[s], w.bth[s], w.bm[s], w.bI[s], ox, oy, rr, mm);
    const int ns = out.body_slot[nid];
    out.bc[ns] = w.bc[s];
    out.bs[ns] = w.bs[s];
    out.bvx[ns] = w.bvx[s];
    out.bvy[ns] = w.bvy[s];
    out.bw[ns] = w.bw[s];
    out.bpile[ns] = w.bpile[s];
    for (int q = 0; q < w.belemn[s]; ++q) {
      const int ko = w.belem0[s] + q, kn = out.belem0[ns] + q;
      new_eid[w.eid[ko]] = out.eid[kn];
      out.xref[kn] = w.xref[ko];
      out.yref[kn] = w.yref[ko];
    }
  }
  for (const Plane& p : w.planes) out.add_plane(p);
  out.step = w.step;
  out.time = w.time;
  out.n_rebuilds = w.n_rebuilds;
  out.times = w.times;  // the wall time spent so far stays the stage's (the trims do not reset it)
  out.ledger = w.ledger;
  out.ledger_set = w.ledger_set;
  out.ledger_ref_visc = w.ledger_ref_visc;
  out.ledger_ref_fric = w.ledger_ref_fric;
  out.ledger_ref_w = w.ledger_ref_w;
  out.retired_visc = w.retired_visc;
  out.retired_fric = w.retired_fric;
  out.retired_w = w.retired_w;
  std::vector<ContactRecord> kept;
  for (ContactRecord r : w.contact_records()) {
    const std::uint32_t lo = static_cast<std::uint32_t>(r.key >> 32), hi = static_cast<std::uint32_t>(r.key);
    const std::int64_t nlo = new_eid[lo];
    const std::int64_t nhi = hi < kSegmentIdBase ? new_eid[hi] : static_cast<std::int64_t>(hi);
    if (nlo < 0 || nhi < 0) {
      out.retired_visc += r.d_visc;
      out.retired_fric += r.d_fric;
      out.retired_w += r.w_bnd;
      continue;
    }
    r.key = contact_key(static_cast<std::uint32_t>(nlo), static_cast<std::uint32_t>(nhi));
    kept.push_back(r);
  }
  std::sort(kept.begin(), kept.end(), [](const ContactRecord& a, const ContactRecord& b) { return a.key < b.key; });
  if (w.list_valid) restore_contacts(out, kept);
  out.seg_ref_disp = w.seg_ref_disp;
  out.forces_valid = false;  // the removed bodies' forces on their neighbours are gone
  return out;
}

// ---- one lift -------------------------------------------------------------------------------------------------
// Places `count` particles (global indices first..first+count-1) in rows above y0: shelf packing of the
// particles' rotated bounding boxes, left to right in index order, a row's height set by its tallest box;
// the slack left at the end of each row is shared out at random between the gaps (keyed jitter in x), and
// each particle sits at a random height within its row (keyed jitter in y). Boxes never overlap, so neither
// do particles. Rows of boxes fill the band about twice as densely as a square grid sized for the largest
// particle, which halves the fall and hence the simulated time of a lift. Returns the band top.
double place_lift(World& w, const Setup& s, std::uint64_t seed, std::int64_t first, std::int64_t count, int layer,
                  double y0) {
  const int mat = soil_material(s, layer);
  const double rho = s.table.material(mat).density, g = s.gap;
  std::vector<Shaped> sh;
  std::vector<Draw> dr;
  sh.reserve(static_cast<std::size_t>(count));
  for (std::int64_t i = 0; i < count; ++i) {
    dr.push_back(draw_particle(seed, static_cast<std::uint64_t>(first + i), static_cast<int>(s.tmpl.size()), s.smin, s.smax));
    sh.push_back(shape_particle(s.tmpl[dr.back().tmpl], dr.back(), rho));
  }
  double row_y = y0;
  std::size_t i = 0;
  while (i < sh.size()) {
    // Take boxes while they fit: gap, box, gap, box, ..., gap.
    std::size_t j = i;
    double used = g, height = 0;
    while (j < sh.size() && (j == i || used + (sh[j].maxx - sh[j].minx) + g <= s.W)) {
      used += (sh[j].maxx - sh[j].minx) + g;
      height = std::max(height, sh[j].maxy - sh[j].miny);
      ++j;
    }
    const double slack = std::max(0.0, s.W - used);
    double wsum = 0;
    for (std::size_t q = i; q < j; ++q) wsum += dr[q].jx;
    wsum += 0.5;  // the share of the gap after the last box
    double x = g, share = 0;
    for (std::size_t q = i; q < j; ++q) {
      share += dr[q].jx;
      const double bw = sh[q].maxx - sh[q].minx, bh = sh[q].maxy - sh[q].miny;
      const double left = x + slack * share / wsum;
      const double cx = left - sh[q].minx;
      const double cy = row_y + (height - bh) * dr[q].jy - sh[q].miny;
      w.add_body(BodyKind::Dynamic, cx, cy, sh[q].angle, sh[q].mass, sh[q].inertia, sh[q].ox, sh[q].oy, sh[q].r,
                 {mat, mat});
      x += bw + g;
    }
    row_y += height + g;
    i = j;
  }
  return row_y;
}

}  // namespace pilebed::deposition
