#include "core/model/shape_fit.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <numbers>
#include <numeric>

#include "core/base/error.hpp"

namespace pilebed {
namespace {

using Vec = Eigen::Vector2d;
constexpr double kPi = std::numbers::pi;

double cross(const Vec& a, const Vec& b) { return a.x() * b.y() - a.y() * b.x(); }

void check_disc(double r, const char* what) {
  if (!(r >= 0) || !std::isfinite(r))
    throw Error(std::string(what) + ": radius must be finite and >= 0, got " + std::to_string(r));
}

// ---- disc cut by a line -------------------------------------------------------
// The piece {u : |u| <= r, u·n <= h} of a disc centred at 0 (n a unit vector).
// With w = sqrt(r² - h²) and the integrals ∫ 2w du, ∫ 2u w du and
// ∫ (2u² w + 2w³/3) du from -r to h:
//   area          A = h w + r² (asin(h/r) + π/2)
//   ∫ u dA        M = -(2/3) w³          (the v-moment vanishes by symmetry)
//   ∫ |u|² dA     J = h w (2h² + r²)/6 + (r⁴/2)(asin(h/r) + π/2)
// (h = r gives π r², 0, π r⁴/2: the whole disc.)
struct Piece {
  double area = 0, moment = 0, polar = 0;
};

Piece cut_disc(double r, double h) {
  if (h >= r) return {kPi * r * r, 0.0, 0.5 * kPi * r * r * r * r};
  if (h <= -r) return {};
  const double w = std::sqrt(std::max(0.0, r * r - h * h));
  const double ang = std::asin(std::clamp(h / r, -1.0, 1.0)) + 0.5 * kPi;
  return {h * w + r * r * ang, -(2.0 / 3.0) * w * w * w,
          h * w * (2.0 * h * h + r * r) / 6.0 + 0.5 * r * r * r * r * ang};
}

// The power split of two discs: unit vector e from c1 to c2, and the radical
// line at signed distance a from c1 along e (H1 = {(x - c1)·e <= a}).
// Returns false when the centres coincide (no line; the union is the larger disc).
bool radical_line(const Disc& d1, const Disc& d2, Vec& e, double& a, double& dist) {
  const Vec v = d2.c - d1.c;
  dist = v.norm();
  if (!(dist > 1e-14 * (d1.r + d2.r)) || dist == 0) return false;
  e = v / dist;
  a = 0.5 * (dist * dist + d1.r * d1.r - d2.r * d2.r) / dist;
  return true;
}

// ---- polygon ∩ disc ----------------------------------------------------------
// Signed area of triangle (0, p, q) ∩ disc(0, r), r2 = r². The segment p→q is
// split at its crossings with the circle; parts inside contribute their
// triangle with the origin, parts outside the circular sector they subtend.
// The angle of a sector is atan2(cross, dot) of its end rays: always the
// signed angle in (-π, π) that the triangle subtends, since a segment through
// the origin is inside the disc there and never reaches the sector branch.
double tri_disc(const Vec& p, const Vec& q, double r2) {
  const Vec d = q - p;
  const double a = d.dot(d);
  if (a == 0) return 0.0;
  auto sector = [r2](const Vec& u, const Vec& v) { return 0.5 * r2 * std::atan2(cross(u, v), u.dot(v)); };
  const double b = p.dot(d);
  const double c = p.dot(p) - r2;
  const double disc = b * b - a * c;
  if (disc <= 0) return sector(p, q);
  const double s = std::sqrt(disc);
  // Roots of a t² + 2b t + c without cancellation.
  const double qq = b >= 0 ? -(b + s) : (-b + s);
  double t1 = qq / a, t2 = c / qq;
  if (t1 > t2) std::swap(t1, t2);
  if (t2 <= 0 || t1 >= 1) return sector(p, q);
  double area = 0;
  Vec p1 = p, p2 = q;
  if (t1 > 0) {
    p1 = p + t1 * d;
    area += sector(p, p1);
  }
  if (t2 < 1) {
    p2 = p + t2 * d;
    area += sector(p2, q);
  }
  return area + 0.5 * cross(p1, p2);
}

// Σ over the closed polygon `rel` (vertices relative to the disc centre).
double fan_disc(const std::vector<Vec>& rel, double r) {
  const double r2 = r * r;
  const std::size_t n = rel.size();
  double s = 0;
  for (std::size_t i = 0; i < n; ++i) s += tri_disc(rel[i], rel[(i + 1) % n], r2);
  return s;
}

// Sutherland–Hodgman against one half-plane {s <= 0}, s_i given per vertex,
// output relative to `origin`. For a non-convex polygon the result may contain
// zero-width bridges along the clip line; they are traversed once each way, so
// their signed fan contributions cancel and the area stays exact.
void clip(const std::vector<Vec>& poly, const std::vector<double>& s, double sign, const Vec& origin,
          std::vector<Vec>& out) {
  out.clear();
  const std::size_t n = poly.size();
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t j = (i + 1) % n;
    const double si = sign * s[i], sj = sign * s[j];
    const bool in_i = si <= 0, in_j = sj <= 0;
    if (in_i) out.push_back(poly[i] - origin);
    if (in_i != in_j) {
      // The same t for both signs, so the two clips meet at identical points.
      const double t = s[i] / (s[i] - s[j]);
      out.push_back(poly[i] + t * (poly[j] - poly[i]) - origin);
    }
  }
}

struct Scratch {
  std::vector<Vec> rel;
  std::vector<double> s;
};

double orientation_sign(const std::vector<Vec>& poly) { return signed_area(poly) < 0 ? -1.0 : 1.0; }

double disc_area_oriented(const std::vector<Vec>& poly, const Disc& d, Scratch& w) {
  w.rel.resize(poly.size());
  for (std::size_t i = 0; i < poly.size(); ++i) w.rel[i] = poly[i] - d.c;
  return fan_disc(w.rel, d.r);
}

// Signed |P ∩ (D1 ∪ D2)| (union = true) or |P ∩ D1 ∩ D2| (union = false),
// sign of P's orientation.
double two_disc_oriented(const std::vector<Vec>& poly, const Disc& d1, const Disc& d2, bool uni,
                         Scratch& w) {
  Vec e;
  double a = 0, dist = 0;
  if (!radical_line(d1, d2, e, a, dist)) {
    const bool first_big = d1.r >= d2.r;
    return disc_area_oriented(poly, (first_big == uni) ? d1 : d2, w);
  }
  const std::size_t n = poly.size();
  w.s.resize(n);
  for (std::size_t i = 0; i < n; ++i) w.s[i] = (poly[i] - d1.c).dot(e) - a;
  // union: D1 on H1 (s <= 0) and D2 on H2; intersection: D2 on H1 and D1 on H2.
  const Disc& on_h1 = uni ? d1 : d2;
  const Disc& on_h2 = uni ? d2 : d1;
  clip(poly, w.s, 1.0, on_h1.c, w.rel);
  double area = fan_disc(w.rel, on_h1.r);
  clip(poly, w.s, -1.0, on_h2.c, w.rel);
  area += fan_disc(w.rel, on_h2.r);
  return area;
}

double union_area(const Disc& d1, const Disc& d2) {
  Vec e;
  double a = 0, dist = 0;
  if (!radical_line(d1, d2, e, a, dist)) {
    const double r = std::max(d1.r, d2.r);
    return kPi * r * r;
  }
  return cut_disc(d1.r, a).area + cut_disc(d2.r, dist - a).area;
}

double iou_from(double inter, double a_poly, double a_shape) {
  const double uni = a_poly + a_shape - inter;
  return uni > 0 ? inter / uni : 0.0;
}

// ∫ x³ dA of a polygon (Green: ∮ x⁴/4 dy, edge by edge in closed form).
double third_moment_x(const std::vector<Vec>& p) {
  const std::size_t n = p.size();
  double s = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double x0 = p[i].x(), x1 = p[(i + 1) % n].x();
    const double dy = p[(i + 1) % n].y() - p[i].y();
    s += dy * (x0 * x0 * x0 * x0 + x0 * x0 * x0 * x1 + x0 * x0 * x1 * x1 + x0 * x1 * x1 * x1 +
               x1 * x1 * x1 * x1);
  }
  return s / 20.0;
}

bool point_in_polygon(const std::vector<Vec>& p, const Vec& x) {
  bool in = false;
  const std::size_t n = p.size();
  for (std::size_t i = 0, j = n - 1; i < n; j = i++) {
    if ((p[i].y() > x.y()) != (p[j].y() > x.y())) {
      const double xc = p[j].x() + (x.y() - p[j].y()) * (p[i].x() - p[j].x()) / (p[i].y() - p[j].y());
      if (x.x() < xc) in = !in;
    }
  }
  return in;
}

// ---- optimiser -------------------------------------------------------------------
// Why DE + Nelder–Mead: 1 - IoU is continuous and piecewise smooth in the disc
// parameters but flat (= 1) wherever the shapes miss each other, has a
// symmetric twin of every optimum (swap the discs) and, for elongated grains,
// competing local optima (both discs at one end, nested discs = the one-disc
// fit). Population-based DE crosses those basins; Nelder–Mead then converges
// the incumbent far below DE's resolution, which is what makes the fitted IoU
// reproducible to ~1e-12 under rigid motions of the input. CMA-ES would do as
// well at this dimension (3 and 6) but needs an eigen-decomposition and more
// code for no measured gain here. Gradient polish was rejected: the area
// derivatives are arc lengths, exact but piecewise, and kink where a circle
// passes a vertex, so a quasi-Newton step gains little over Nelder–Mead.
using Objective = std::function<double(const std::vector<double>&)>;

struct Counter {
  Objective f;
  long evals = 0;
  double operator()(const std::vector<double>& x) {
    ++evals;
    return f(x);
  }
};

struct Best {
  std::vector<double> x;
  double f = std::numeric_limits<double>::infinity();
};

// DE/current-to-pbest/1/bin (JADE without the archive and without parameter
// adaptation): v = x_i + F (x_pbest - x_i) + F (x_r1 - x_r2), F dithered per
// generation in [0.5, 0.9], CR = 0.9. It converges several times faster than
// DE/rand/1 on these smooth low-dimensional objectives; the restarts restore
// the globality the greedier strategy gives up.
Best differential_evolution(Counter& f, const std::vector<std::vector<double>>& init,
                            const std::vector<double>& lo, const std::vector<double>& hi,
                            int generations, double tol, std::mt19937_64& g,
                            const std::function<void(std::vector<double>&)>& canon) {
  const std::size_t np = init.size(), dim = lo.size();
  std::vector<std::vector<double>> pop = init, trial(np, std::vector<double>(dim));
  for (auto& x : pop) canon(x);
  std::vector<double> fit(np), ftrial(np);
  for (std::size_t i = 0; i < np; ++i) fit[i] = f(pop[i]);
  std::vector<std::size_t> order(np);
  const std::size_t pbest = std::max<std::size_t>(2, np / 5);
  auto pick = [&](std::size_t n) { return static_cast<std::size_t>(uniform01(g) * static_cast<double>(n)); };
  for (int gen = 0; gen < generations; ++gen) {
    std::iota(order.begin(), order.end(), std::size_t{0});
    // Stable sort on (f, index): ties broken by index, never by the library.
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return fit[a] < fit[b]; });
    if (fit[order.back()] - fit[order.front()] < tol) break;
    const double F = 0.5 + 0.4 * uniform01(g);
    for (std::size_t i = 0; i < np; ++i) {
      const std::size_t b = order[pick(pbest)];
      std::size_t r1, r2;
      do r1 = pick(np); while (r1 == i);
      do r2 = pick(np); while (r2 == i || r2 == r1);
      const std::size_t jr = pick(dim);
      for (std::size_t j = 0; j < dim; ++j) {
        double v = pop[i][j];
        if (j == jr || uniform01(g) < 0.9) v = pop[i][j] + F * (pop[b][j] - pop[i][j]) + F * (pop[r1][j] - pop[r2][j]);
        // Bounce back halfway towards the parent: keeps the diversity that
        // clamping to the bound would collapse onto the box faces.
        if (v < lo[j]) v = 0.5 * (lo[j] + pop[i][j]);
        if (v > hi[j]) v = 0.5 * (hi[j] + pop[i][j]);
        trial[i][j] = v;
      }
      canon(trial[i]);
    }
    for (std::size_t i = 0; i < np; ++i) ftrial[i] = f(trial[i]);
    for (std::size_t i = 0; i < np; ++i)
      if (ftrial[i] <= fit[i]) pop[i].swap(trial[i]), fit[i] = ftrial[i];
  }
  Best best;
  for (std::size_t i = 0; i < np; ++i)
    if (fit[i] < best.f) best.f = fit[i], best.x = pop[i];
  return best;
}

// Nelder–Mead (standard coefficients 1, 2, 1/2, 1/2), restarted `rounds` times
// from the incumbent with a shrinking simplex: a single run stalls on a
// collapsed simplex well before the optimum on kinked objectives.
Best nelder_mead(Counter& f, Best start, const std::vector<double>& step0, int rounds, int iters) {
  const std::size_t dim = start.x.size();
  Best best = start;
  double scale = 1.0;
  for (int round = 0; round < rounds; ++round, scale *= 0.2) {
    std::vector<std::vector<double>> s(dim + 1, best.x);
    std::vector<double> fs(dim + 1, best.f);
    for (std::size_t j = 0; j < dim; ++j) {
      s[j + 1][j] += scale * step0[j];
      fs[j + 1] = f(s[j + 1]);
    }
    std::vector<std::size_t> idx(dim + 1);
    std::vector<double> cen(dim), xr(dim), xe(dim), xc(dim);
    for (int it = 0; it < iters; ++it) {
      std::iota(idx.begin(), idx.end(), std::size_t{0});
      std::stable_sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) { return fs[a] < fs[b]; });
      const std::size_t lo = idx.front(), hi = idx.back(), nh = idx[dim - 1];
      if (fs[hi] - fs[lo] <= 1e-16 * (1.0 + std::abs(fs[lo]))) break;
      std::fill(cen.begin(), cen.end(), 0.0);
      for (std::size_t k = 0; k <= dim; ++k)
        if (k != hi)
          for (std::size_t j = 0; j < dim; ++j) cen[j] += s[k][j] / static_cast<double>(dim);
      for (std::size_t j = 0; j < dim; ++j) xr[j] = cen[j] + (cen[j] - s[hi][j]);
      const double fr = f(xr);
      if (fr < fs[lo]) {
        for (std::size_t j = 0; j < dim; ++j) xe[j] = cen[j] + 2.0 * (cen[j] - s[hi][j]);
        const double fe = f(xe);
        if (fe < fr) s[hi] = xe, fs[hi] = fe;
        else s[hi] = xr, fs[hi] = fr;
      } else if (fr < fs[nh]) {
        s[hi] = xr, fs[hi] = fr;
      } else {
        const bool outside = fr < fs[hi];
        for (std::size_t j = 0; j < dim; ++j)
          xc[j] = outside ? cen[j] + 0.5 * (xr[j] - cen[j]) : cen[j] + 0.5 * (s[hi][j] - cen[j]);
        const double fc = f(xc);
        if (fc < (outside ? fr : fs[hi])) {
          s[hi] = xc, fs[hi] = fc;
        } else {
          for (std::size_t k = 0; k <= dim; ++k) {
            if (k == lo) continue;
            for (std::size_t j = 0; j < dim; ++j) s[k][j] = s[lo][j] + 0.5 * (s[k][j] - s[lo][j]);
            fs[k] = f(s[k]);
          }
        }
      }
    }
    for (std::size_t k = 0; k <= dim; ++k)
      if (fs[k] < best.f) best.f = fs[k], best.x = s[k];
  }
  return best;
}

// A point uniformly inside the polygon (rejection from its bounding box;
// grains fill half their box or more, so this takes a few draws).
Vec sample_inside(const std::vector<Vec>& poly, const Vec& lo, const Vec& hi, std::mt19937_64& g) {
  for (int k = 0; k < 1000; ++k) {
    const Vec x(lo.x() + (hi.x() - lo.x()) * uniform01(g), lo.y() + (hi.y() - lo.y()) * uniform01(g));
    if (point_in_polygon(poly, x)) return x;
  }
  return Vec::Zero();  // the centroid of a normalised outline
}

}  // namespace

// ---- public: mass properties ------------------------------------------------------

UnionMass two_disc_union(Vec c1, double r1, Vec c2, double r2) {
  check_disc(r1, "two_disc_union");
  check_disc(r2, "two_disc_union");
  const Disc d1{c1, r1}, d2{c2, r2};
  Vec e;
  double a = 0, dist = 0;
  if (!radical_line(d1, d2, e, a, dist)) {
    const Disc& big = r1 >= r2 ? d1 : d2;
    return {kPi * big.r * big.r, big.c, 0.5 * kPi * big.r * big.r * big.r * big.r};
  }
  // D1 ∩ H1 is D1 cut at a along +e; D2 ∩ H2 is D2 cut at dist - a along -e.
  const Piece p1 = cut_disc(r1, a), p2 = cut_disc(r2, dist - a);
  UnionMass m;
  m.area = p1.area + p2.area;
  if (m.area <= 0) return {0.0, 0.5 * (c1 + c2), 0.0};
  const Vec s1 = p1.moment * e, s2 = -p2.moment * e;  // first moments about own centre
  m.centroid = (p1.area * c1 + s1 + p2.area * c2 + s2) / m.area;
  const Vec g1 = c1 - m.centroid, g2 = c2 - m.centroid;
  // Parallel-axis transfer with the pieces' own first moments, which do not
  // vanish about the disc centres: J_g = J_c + 2 (c - g)·S_c + A |c - g|².
  m.polar_moment = p1.polar + 2.0 * g1.dot(s1) + p1.area * g1.squaredNorm() + p2.polar +
                   2.0 * g2.dot(s2) + p2.area * g2.squaredNorm();
  return m;
}

UnionMass element_sum_mass(Vec c1, double r1, Vec c2, double r2) {
  check_disc(r1, "element_sum_mass");
  check_disc(r2, "element_sum_mass");
  const double a1 = kPi * r1 * r1, a2 = kPi * r2 * r2;
  UnionMass m;
  m.area = a1 + a2;
  if (m.area <= 0) return {0.0, 0.5 * (c1 + c2), 0.0};
  m.centroid = (a1 * c1 + a2 * c2) / m.area;
  m.polar_moment = 0.5 * a1 * r1 * r1 + a1 * (c1 - m.centroid).squaredNorm() + 0.5 * a2 * r2 * r2 +
                   a2 * (c2 - m.centroid).squaredNorm();
  return m;
}

double two_disc_extent(const Disc& a, const Disc& b) {
  return std::max({2.0 * a.r, 2.0 * b.r, (a.c - b.c).norm() + a.r + b.r});
}

// ---- public: polygon ∩ discs --------------------------------------------------------

double polygon_disc_area(const std::vector<Vec>& poly, const Disc& d) {
  Scratch w;
  return orientation_sign(poly) * disc_area_oriented(poly, d, w);
}

double polygon_two_disc_area(const std::vector<Vec>& poly, const Disc& a, const Disc& b) {
  Scratch w;
  return orientation_sign(poly) * two_disc_oriented(poly, a, b, true, w);
}

double polygon_lens_area(const std::vector<Vec>& poly, const Disc& a, const Disc& b) {
  Scratch w;
  return orientation_sign(poly) * two_disc_oriented(poly, a, b, false, w);
}

double one_disc_iou(const std::vector<Vec>& poly, const Disc& d) {
  return iou_from(polygon_disc_area(poly, d), polygon_area(poly), kPi * d.r * d.r);
}

double two_disc_iou(const std::vector<Vec>& poly, const Disc& a, const Disc& b) {
  return iou_from(polygon_two_disc_area(poly, a, b), polygon_area(poly), union_area(a, b));
}

// ---- public: frame ------------------------------------------------------------------

Vec NormalFrame::to_normal(const Vec& x) const {
  const double c = std::cos(angle), s = std::sin(angle);
  const Vec u = x - centroid;
  return Vec(c * u.x() + s * u.y(), -s * u.x() + c * u.y()) / scale;
}

Vec NormalFrame::from_normal(const Vec& xn) const {
  const double c = std::cos(angle), s = std::sin(angle);
  return centroid + scale * Vec(c * xn.x() - s * xn.y(), s * xn.x() + c * xn.y());
}

NormalFrame normal_frame(const Outline& o) {
  validate_outline(o, o.id.empty() ? std::string("outline") : o.id, "points");
  NormalFrame f;
  f.centroid = polygon_centroid(o.pts);
  f.scale = std::sqrt(polygon_area(o.pts) / kPi);
  const SecondMoments m = polygon_second_moments(o.pts);
  f.angle = 0.5 * std::atan2(2.0 * m.sxy, m.sxx - m.syy);
  std::vector<Vec> p = normalised_polygon(o, f);
  // |∫x³| of a normalised grain is O(0.01–1); below 1e-9 the shape is
  // symmetric about the minor axis to rounding and either sign is as good.
  if (third_moment_x(p) * orientation_sign(p) < -1e-9) f.angle += kPi;
  if (f.angle > kPi) f.angle -= 2.0 * kPi;
  return f;
}

std::vector<Vec> normalised_polygon(const Outline& o, const NormalFrame& f) {
  std::vector<Vec> p;
  p.reserve(o.pts.size());
  for (const Vec& x : o.pts) p.push_back(f.to_normal(x));
  if (signed_area(p) < 0) std::reverse(p.begin(), p.end());
  return p;
}

namespace {

// The winning one- and two-disc fits into `out`: the discs in canonical order, the template at unit
// size, the quality measures against the normalised polygon.
void store_fit(ShapeFit& out, const Best& best1, const Best& best2, const std::vector<Vec>& poly, double a_poly) {
  out.one_disc = {Vec(best1.x[0], best1.x[1]), best1.x[2]};
  Disc d0{Vec(best2.x[0], best2.x[1]), best2.x[4]}, d1{Vec(best2.x[2], best2.x[3]), best2.x[5]};
  // Canonical order: larger disc first; equal radii (to rounding) by x, then y.
  const bool swap = d1.r > d0.r * (1 + 1e-12) ||
                    (std::abs(d1.r - d0.r) <= 1e-12 * d0.r &&
                     (d1.c.x() < d0.c.x() || (d1.c.x() == d0.c.x() && d1.c.y() < d0.c.y())));
  if (swap) std::swap(d0, d1);
  out.discs = {d0, d1};

  const UnionMass um = two_disc_union(d0.c, d0.r, d1.c, d1.r);
  const UnionMass es = element_sum_mass(d0.c, d0.r, d1.c, d1.r);
  const double size = two_disc_extent(d0, d1);
  out.tmpl.offset = {(d0.c - um.centroid) / size, (d1.c - um.centroid) / size};
  out.tmpl.radius = {d0.r / size, d1.r / size};

  FitQuality& q = out.quality;
  q.iou = 1.0 - best2.f;
  q.iou_one_disc = 1.0 - best1.f;
  q.area_error = (um.area - a_poly) / a_poly;
  q.centroid_offset = (um.centroid - polygon_centroid(poly)).norm();  // R_eq = 1 in this frame
  const double j_poly = polygon_polar_moment(poly);
  q.polar_moment_error = (um.polar_moment - j_poly) / j_poly;
  q.radius_ratio = d0.r > 0 ? d1.r / d0.r : 0.0;
  q.spacing_ratio = (d0.c - d1.c).norm() / (d0.r + d1.r);
  q.element_sum_excess = (es.area - um.area) / um.area;
}

// A restart's initial members, one-disc then two-disc (in that order from g): centres inside the outline
// (outside, the objective is flat at 1 and carries no information), radii up to the equivalent radius.
void initial_members(const std::vector<Vec>& poly, const Vec& lo, const Vec& hi, int population, std::mt19937_64& g,
                     std::vector<std::vector<double>>& init1, std::vector<std::vector<double>>& init2) {
  const auto np2 = static_cast<std::size_t>(population);
  const std::size_t np1 = std::max<std::size_t>(6, np2 / 2);
  init1.assign(np1, {});
  init2.assign(np2, {});
  for (auto& x : init1) {
    const Vec c = sample_inside(poly, lo, hi, g);
    x = {c.x(), c.y(), 0.2 + 0.9 * uniform01(g)};
  }
  for (auto& x : init2) {
    const Vec c1 = sample_inside(poly, lo, hi, g), c2 = sample_inside(poly, lo, hi, g);
    x = {c1.x(), c1.y(), c2.x(), c2.y(), 0.2 + 0.8 * uniform01(g), 0.2 + 0.8 * uniform01(g)};
  }
}

}  // namespace

// ---- public: fitting --------------------------------------------------------------

ShapeFit fit_shape(const Outline& o, const FitOptions& opt) {
  if (opt.population < 6 || opt.max_generations < 1 || opt.restarts < 1 || opt.polish_rounds < 0 ||
      opt.polish_iterations < 0)
    throw Error("fit_shape: options need population >= 6, max_generations >= 1, restarts >= 1");
  ShapeFit out;
  out.id = o.id;
  out.frame = normal_frame(o);
  const std::vector<Vec> poly = normalised_polygon(o, out.frame);
  const double a_poly = polygon_area(poly);
  Vec lo = poly[0], hi = poly[0];
  double rmax = 0;
  for (const Vec& p : poly) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p), rmax = std::max(rmax, p.norm());
  const double rmin = 0.01;
  Scratch w;

  // One disc: x = (cx, cy, r).
  Counter f1{[&](const std::vector<double>& x) {
    if (!(x[2] > 0)) return 2.0;
    const Disc d{Vec(x[0], x[1]), x[2]};
    return 1.0 - iou_from(disc_area_oriented(poly, d, w), a_poly, kPi * d.r * d.r);
  }};
  // Two discs: x = (c1x, c1y, c2x, c2y, r1, r2).
  Counter f2{[&](const std::vector<double>& x) {
    if (!(x[4] > 0) || !(x[5] > 0)) return 2.0;
    const Disc d1{Vec(x[0], x[1]), x[4]}, d2{Vec(x[2], x[3]), x[5]};
    return 1.0 - iou_from(two_disc_oriented(poly, d1, d2, true, w), a_poly, union_area(d1, d2));
  }};

  const std::vector<double> lo1{lo.x(), lo.y(), rmin}, hi1{hi.x(), hi.y(), rmax};
  const std::vector<double> lo2{lo.x(), lo.y(), lo.x(), lo.y(), rmin, rmin};
  const std::vector<double> hi2{hi.x(), hi.y(), hi.x(), hi.y(), rmax, rmax};
  const std::vector<double> step1{0.05, 0.05, 0.05}, step2(6, 0.05);

  // Every two-disc optimum has a twin with the discs swapped. Left alone, DE
  // holds both labellings and its difference vectors between twins point
  // nowhere useful; ordering the discs by x (the normalised major axis) before
  // every evaluation leaves one labelling, and with it one copy of each basin.
  const auto no_canon = [](std::vector<double>&) {};
  const auto canon2 = [](std::vector<double>& x) {
    if (x[2] < x[0]) std::swap(x[0], x[2]), std::swap(x[1], x[3]), std::swap(x[4], x[5]);
  };
  Best best1, best2;
  for (int rs = 0; rs < opt.restarts; ++rs) {
    std::mt19937_64 g(mix_seed(opt.seed, static_cast<std::uint64_t>(rs)));
    std::vector<std::vector<double>> init1, init2;
    initial_members(poly, lo, hi, opt.population, g, init1, init2);
    Best b1 = differential_evolution(f1, init1, lo1, hi1, opt.max_generations, opt.de_tolerance, g, no_canon);
    if (b1.f < best1.f) best1 = b1;
    Best b2 = differential_evolution(f2, init2, lo2, hi2, opt.max_generations, opt.de_tolerance, g, canon2);
    if (b2.f < best2.f) best2 = b2;
  }
  // Only the winner is polished: DE stops on a collapsed population, i.e.
  // within ~sqrt(de_tolerance) of the bottom of its basin, so polishing a
  // losing basin cannot overtake the winner by more than ~de_tolerance, and
  // the evaluations are better spent on more restarts.
  best1 = nelder_mead(f1, best1, step1, opt.polish_rounds, opt.polish_iterations);
  best2 = nelder_mead(f2, best2, step2, opt.polish_rounds, opt.polish_iterations);
  // The two-disc family contains every one-disc shape (nested or coincident
  // discs), so its optimum can never be worse; if the search fell short of
  // that, start one more polish from the one-disc fit with a tiny second disc.
  if (best2.f > best1.f) {
    Best seed{{best1.x[0], best1.x[1], best1.x[0], best1.x[1], best1.x[2], 0.5 * best1.x[2]}, 0};
    seed.f = f2(seed.x);
    seed = nelder_mead(f2, seed, step2, opt.polish_rounds, opt.polish_iterations);
    if (seed.f < best2.f) best2 = seed;
  }
  out.evaluations = f1.evals + f2.evals;

  store_fit(out, best1, best2, poly, a_poly);
  return out;
}

std::vector<ShapeFit> fit_shapes(const std::vector<Outline>& outlines, const FitOptions& opt) {
  std::vector<ShapeFit> out;
  out.reserve(outlines.size());
  for (std::size_t k = 0; k < outlines.size(); ++k) {
    FitOptions ok = opt;
    ok.seed = mix_seed(opt.seed, k);
    out.push_back(fit_shape(outlines[k], ok));
  }
  return out;
}

}  // namespace pilebed
