#include "core/measure/biaxial_measure.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/base/error.hpp"
#include "core/engine/engine.hpp"

namespace pilebed {
namespace {

constexpr double kDeg = 180.0 / std::numbers::pi;

// Which wall a segment index is, or -1.
int wall_of(const BiaxialWalls& walls, int seg) {
  for (int i = 0; i < 4; ++i)
    if (walls.seg[i] == seg) return i;
  return -1;
}

// Least-squares slope of y on x over rows [i0, i1].
double slope(const std::vector<double>& x, const std::vector<double>& y, std::size_t i0, std::size_t i1) {
  double sx = 0, sy = 0, n = 0;
  for (std::size_t i = i0; i <= i1; ++i) {
    sx += x[i];
    sy += y[i];
    ++n;
  }
  const double mx = sx / n, my = sy / n;
  double sxy = 0, sxx = 0;
  for (std::size_t i = i0; i <= i1; ++i) {
    sxy += (x[i] - mx) * (y[i] - my);
    sxx += (x[i] - mx) * (x[i] - mx);
  }
  return sxx > 0 ? sxy / sxx : 0.0;
}

double dilatancy_deg(double dv_da) { return kDeg * std::asin(std::clamp(-dv_da / (2 - dv_da), -1.0, 1.0)); }

}  // namespace

PlatenForces measure_walls(const World& w, const BiaxialWalls& walls) {
  PlatenForces out;
  const std::size_t k0 = w.n_cc, k1 = w.n_cc + w.n_cs;
  for (std::size_t k = k0; k < k1; ++k) {
    const int i = wall_of(walls, w.contacts[k].b);
    if (i < 0) continue;
    const ContactForce& f = w.cforce[k];
    if (f.fx == 0 && f.fy == 0) continue;
    ++out.contacts[i];
    // f is the force on the grain; the wall takes the opposite, and presses back along its inward normal.
    out.force[i] += i == kWallBottom ? f.fy : i == kWallTop ? -f.fy : i == kWallLeft ? f.fx : -f.fx;
  }
  const double r = walls.radius;
  const Segment& b = w.segs[walls.seg[kWallBottom]];
  const Segment& t = w.segs[walls.seg[kWallTop]];
  const Segment& l = w.segs[walls.seg[kWallLeft]];
  const Segment& rr = w.segs[walls.seg[kWallRight]];
  out.height = (t.world_ay - r) - (b.world_ay + r);
  out.width = (rr.world_ax - r) - (l.world_ax + r);
  out.s_yy = 0.5 * (out.force[kWallBottom] + out.force[kWallTop]) / out.width;
  out.s_xx = 0.5 * (out.force[kWallLeft] + out.force[kWallRight]) / out.height;
  return out;
}

double clump_area(const World& w, int s) {
  const int k0 = w.belem0[s], n = w.belemn[s];
  const double pi = std::numbers::pi;
  if (n == 1) return pi * w.el[k0].r * w.el[k0].r;
  if (n != 2) throw Error("biaxial sample: clump area of a body of " + std::to_string(n) + " elements (two at most)");
  const double r1 = w.el[k0].r, r2 = w.el[k0 + 1].r;
  const double d = std::hypot(w.el_offset_x[k0] - w.el_offset_x[k0 + 1], w.el_offset_y[k0] - w.el_offset_y[k0 + 1]);
  if (d >= r1 + r2) return pi * (r1 * r1 + r2 * r2);
  if (d <= std::fabs(r1 - r2)) return pi * std::max(r1, r2) * std::max(r1, r2);
  const double lens = r1 * r1 * std::acos(std::clamp((d * d + r1 * r1 - r2 * r2) / (2 * d * r1), -1.0, 1.0)) +
                      r2 * r2 * std::acos(std::clamp((d * d + r2 * r2 - r1 * r1) / (2 * d * r2), -1.0, 1.0)) -
                      0.5 * std::sqrt(std::max(0.0, (-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2)));
  return pi * (r1 * r1 + r2 * r2) - lens;
}

ContactStress love_weber(const World& w, const BiaxialWalls& walls, const PlatenForces& f) {
  double sxx = 0, syy = 0, sxy = 0, syx = 0;
  // Clump–clump contacts: l ⊗ f, l from a's clump to b's, f the force on b (−cforce, the force on a).
  for (std::size_t k = 0; k < w.n_cc; ++k) {
    const ContactForce& c = w.cforce[k];
    if (c.fx == 0 && c.fy == 0) continue;
    const int A = w.ebody[w.contacts[k].a], B = w.ebody[w.contacts[k].b];
    if (A == B) continue;
    const double lx = w.bx[B] - w.bx[A], ly = w.by[B] - w.by[A];
    sxx -= lx * c.fx;
    syy -= ly * c.fy;
    sxy -= lx * c.fy;
    syx -= ly * c.fx;
  }
  // Wall contacts: −(x_c − x_A) ⊗ f, f the force on the clump A, x_c the contact point.
  for (std::size_t k = w.n_cc; k < w.n_cc + w.n_cs; ++k) {
    const ContactForce& c = w.cforce[k];
    if (c.fx == 0 && c.fy == 0) continue;
    if (wall_of(walls, w.contacts[k].b) < 0) continue;
    const ContactGeometry g = contact_geometry(w, k);
    const int A = w.ebody[w.contacts[k].a];
    const double ax = g.px - w.bx[A], ay = g.py - w.by[A];
    sxx -= ax * c.fx;
    syy -= ay * c.fy;
    sxy -= ax * c.fy;
    syx -= ay * c.fx;
  }
  const double area = f.width * f.height;
  return {sxx / area, syy / area, 0.5 * (sxy + syx) / area};
}

SampleStress measure_sample(const World& w, const BiaxialWalls& walls) {
  SampleStress out;
  out.walls = measure_walls(w, walls);
  const ContactStress lw = love_weber(w, walls, out.walls);
  out.s_xx = lw.s_xx;
  out.s_yy = lw.s_yy;
  out.s_xy = lw.s_xy;
  double fsum = 0;
  std::int64_t touching = 0, ends = 0;
  for (std::size_t k = 0; k < w.n_cc + w.n_cs; ++k) {
    const ContactForce& c = w.cforce[k];
    if (c.fx == 0 && c.fy == 0) continue;
    if (k >= w.n_cc && wall_of(walls, w.contacts[k].b) < 0) continue;
    ++touching;
    ends += k < w.n_cc ? 2 : 1;
    fsum += std::hypot(c.fx, c.fy);
  }
  const double area = out.walls.width * out.walls.height;
  double solid = 0, unb = 0;
  std::int64_t grains = 0;
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int s = w.body_slot[id];
    if (w.bkind[s] != BodyKind::Dynamic) continue;
    solid += clump_area(w, s);
    unb += std::hypot(w.bfx[s], w.bfy[s]);
    ++grains;
  }
  out.porosity = 1 - solid / area;
  out.unbalanced = (grains > 0 && fsum > 0) ? (unb / grains) / (fsum / touching) : 0.0;
  out.coordination = grains > 0 ? static_cast<double>(ends) / grains : 0.0;
  return out;
}

BiaxialResult analyse_biaxial(const std::vector<double>& ea, const std::vector<double>& ev, const std::vector<double>& s1,
                              const std::vector<double>& s3, double cv_window, double slope_window) {
  const std::size_t n = ea.size();
  if (n < 3 || ev.size() != n || s1.size() != n || s3.size() != n)
    throw Error("biaxial analysis: expected at least three records of equal length");
  BiaxialResult r;
  std::size_t ip = 0;
  double best = -1;
  for (std::size_t i = 0; i < n; ++i) {
    const double ratio = (s1[i] - s3[i]) / (s1[i] + s3[i]);
    if (ratio > best) {
      best = ratio;
      ip = i;
    }
  }
  r.phi_peak_deg = kDeg * std::asin(std::clamp(best, -1.0, 1.0));
  r.q_peak = s1[ip] - s3[ip];
  r.eps_a_at_peak = ea[ip];
  r.s_peak = 0.5 * (s1[ip] + s3[ip]);
  r.t_peak = 0.5 * (s1[ip] - s3[ip]);
  // The critical state: the last cv_window of strain.
  const double e_end = ea.back();
  double rs = 0, ss = 0, ts = 0, cnt = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (ea[i] >= e_end - cv_window) {
      rs += (s1[i] - s3[i]) / (s1[i] + s3[i]);
      ss += 0.5 * (s1[i] + s3[i]);
      ts += 0.5 * (s1[i] - s3[i]);
      ++cnt;
    }
  r.phi_cv_deg = kDeg * std::asin(std::clamp(rs / cnt, -1.0, 1.0));
  r.s_cv = ss / cnt;
  r.t_cv = ts / cnt;
  // Dilatancy: a least-squares slope over each window of slope_window strain (at least three rows).
  auto window_at = [&](std::size_t c, std::size_t& i0, std::size_t& i1) {
    i0 = c;
    i1 = c;
    while (i0 > 0 && ea[c] - ea[i0 - 1] <= 0.5 * slope_window) --i0;
    while (i1 + 1 < n && ea[i1 + 1] - ea[c] <= 0.5 * slope_window) ++i1;
    while (i1 - i0 < 2 && (i0 > 0 || i1 + 1 < n)) {
      if (i0 > 0) --i0;
      if (i1 - i0 < 2 && i1 + 1 < n) ++i1;
    }
  };
  r.psi_max_deg = -90;
  for (std::size_t c = 0; c < n; ++c) {
    std::size_t i0, i1;
    window_at(c, i0, i1);
    r.psi_max_deg = std::max(r.psi_max_deg, dilatancy_deg(slope(ea, ev, i0, i1)));
  }
  {
    std::size_t i0, i1;
    window_at(ip, i0, i1);
    r.psi_at_peak_deg = dilatancy_deg(slope(ea, ev, i0, i1));
  }
  // E50: the first crossing of half the peak deviator, interpolated.
  const double q50 = 0.5 * r.q_peak;
  for (std::size_t i = 1; i <= ip; ++i) {
    const double qa = s1[i - 1] - s3[i - 1], qb = s1[i] - s3[i];
    if (qb >= q50 && qa < q50) {
      const double e = ea[i - 1] + (ea[i] - ea[i - 1]) * (q50 - qa) / (qb - qa);
      r.e50 = e > 0 ? q50 / e : 0.0;
      break;
    }
  }
  return r;
}

MohrCoulomb fit_mohr_coulomb(const std::vector<double>& s, const std::vector<double>& t) {
  MohrCoulomb m;
  m.points = static_cast<int>(s.size());
  if (s.empty() || t.size() != s.size()) throw Error("Mohr–Coulomb fit: expected matching, non-empty s and t");
  if (s.size() == 1) {
    m.phi_deg = kDeg * std::asin(std::clamp(t[0] / s[0], -1.0, 1.0));
    return m;
  }
  double ms = 0, mt = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    ms += s[i];
    mt += t[i];
  }
  ms /= static_cast<double>(s.size());
  mt /= static_cast<double>(s.size());
  double sst = 0, sss = 0, stt = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    sst += (s[i] - ms) * (t[i] - mt);
    sss += (s[i] - ms) * (s[i] - ms);
    stt += (t[i] - mt) * (t[i] - mt);
  }
  if (!(sss > 0)) throw Error("Mohr–Coulomb fit: the tests share one mean stress");
  const double a = sst / sss, b = mt - a * ms;
  const double sphi = std::clamp(a, -1.0, 1.0);
  m.phi_deg = kDeg * std::asin(sphi);
  m.c = b / std::sqrt(1 - sphi * sphi);
  m.r2 = stt > 0 ? (sst * sst) / (sss * stt) : 1.0;
  return m;
}

}  // namespace pilebed
