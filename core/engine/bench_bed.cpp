#include "core/engine/bench_bed.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <vector>

#include "core/base/digest.hpp"
#include "core/base/error.hpp"

namespace pilebed {

namespace {

struct CsvDisc {
  double x, y, r, vx, vy, w;
};

// The discs of the file, in file order: InputError naming the file and line for anything else.
std::vector<CsvDisc> read_discs(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path, "file", "a readable CSV file with columns x,y,r,vx,vy,omega");
  std::string line;
  if (!std::getline(in, line)) throw InputError(path, "line 1", "the header x,y,r,vx,vy,omega", "an empty file");
  if (!line.empty() && line.back() == '\r') line.pop_back();
  if (line != "x,y,r,vx,vy,omega") throw InputError(path, "line 1", "the header x,y,r,vx,vy,omega", line);
  std::vector<CsvDisc> d;
  long lineno = 1;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty() || line == "\r") continue;
    std::replace(line.begin(), line.end(), ',', ' ');
    std::istringstream ss(line);
    CsvDisc q{};
    if (!(ss >> q.x >> q.y >> q.r >> q.vx >> q.vy >> q.w))
      throw InputError(path, "line " + std::to_string(lineno), "six numbers x,y,r,vx,vy,omega");
    if (!(q.r > 0)) throw InputError(path, "line " + std::to_string(lineno) + " r", "a positive radius");
    d.push_back(q);
  }
  if (d.empty()) throw InputError(path, "rows", "at least one disc");
  return d;
}

// Greedy matching of touching neighbours, in file order: each disc joins the closest unmatched disc it
// overlaps. The bed keeps its element positions. partner[i]: the disc i is paired with, -1 for none.
std::vector<int> match_neighbours(const std::vector<CsvDisc>& d) {
  std::vector<int> partner(d.size(), -1);
  const double h = 0.25;
  std::vector<std::vector<int>> cells;
  double xmax = 0, ymax = 0;
  for (auto& q : d) { xmax = std::max(xmax, q.x); ymax = std::max(ymax, q.y); }
  const int nx = static_cast<int>(xmax / h) + 2, ny = static_cast<int>(ymax / h) + 2;
  cells.resize(static_cast<std::size_t>(nx) * ny);
  auto cidx = [&](double x, double y) {
    const int cx = std::clamp(static_cast<int>(x / h), 0, nx - 1), cy = std::clamp(static_cast<int>(y / h), 0, ny - 1);
    return cy * nx + cx;
  };
  for (std::size_t i = 0; i < d.size(); ++i) cells[cidx(d[i].x, d[i].y)].push_back(static_cast<int>(i));
  for (std::size_t i = 0; i < d.size(); ++i) {
    if (partner[i] >= 0) continue;
    const int cx = std::clamp(static_cast<int>(d[i].x / h), 0, nx - 1), cy = std::clamp(static_cast<int>(d[i].y / h), 0, ny - 1);
    int best = -1;
    double bestd = 1e300;
    for (int yy = std::max(cy - 1, 0); yy <= std::min(cy + 1, ny - 1); ++yy)
      for (int xx = std::max(cx - 1, 0); xx <= std::min(cx + 1, nx - 1); ++xx)
        for (int j : cells[yy * nx + xx]) {
          if (j == static_cast<int>(i) || partner[j] >= 0) continue;
          const double dist = std::hypot(d[j].x - d[i].x, d[j].y - d[i].y);
          if (dist < d[i].r + d[j].r + 1e-3 && dist < bestd) { bestd = dist; best = j; }
        }
    if (best >= 0) { partner[i] = best; partner[best] = static_cast<int>(i); }
  }
  return partner;
}

// One body per unpaired disc, one two-element clump per pair (added at the first of the two).
void add_bodies(World& w, const std::vector<CsvDisc>& d, const std::vector<int>& partner, double rho) {
  auto disc_m = [&](double r) { return rho * M_PI * r * r; };
  for (std::size_t i = 0; i < d.size(); ++i) {
    const int j = partner[i];
    if (j >= 0 && j < static_cast<int>(i)) continue;  // added with its partner
    if (j < 0) {
      const double m = disc_m(d[i].r);
      const int b = w.add_body(BodyKind::Dynamic, d[i].x, d[i].y, 0, m, 0.5 * m * d[i].r * d[i].r, {0.0}, {0.0},
                               {d[i].r}, {0});
      w.bvx[b] = d[i].vx; w.bvy[b] = d[i].vy; w.bw[b] = d[i].w;
      continue;
    }
    // Element-sum mass properties: the pair barely overlaps, so the union and
    // the sum agree to well below a percent here, and the cost of a step is the same.
    const double m1 = disc_m(d[i].r), m2 = disc_m(d[j].r), m = m1 + m2;
    const double cx = (m1 * d[i].x + m2 * d[j].x) / m, cy = (m1 * d[i].y + m2 * d[j].y) / m;
    const double I = 0.5 * m1 * d[i].r * d[i].r + 0.5 * m2 * d[j].r * d[j].r +
                     m1 * (std::pow(d[i].x - cx, 2) + std::pow(d[i].y - cy, 2)) +
                     m2 * (std::pow(d[j].x - cx, 2) + std::pow(d[j].y - cy, 2));
    const int b = w.add_body(BodyKind::Dynamic, cx, cy, 0, m, I, {d[i].x - cx, d[j].x - cx},
                             {d[i].y - cy, d[j].y - cy}, {d[i].r, d[j].r}, {0, 0});
    w.bvx[b] = (m1 * d[i].vx + m2 * d[j].vx) / m;
    w.bvy[b] = (m1 * d[i].vy + m2 * d[j].vy) / m;
  }
}

}  // namespace

World load_bench_bed(const std::string& path, const BenchBedOptions& opt) {
  const std::vector<CsvDisc> d = read_discs(path);
  World w;
  // Bearing-layer values for disc–disc and disc–wall contacts alike.
  w.set_materials(1, {ContactParams{6.9e8, 1.2e8, 480, 200, std::tan(23.0 * M_PI / 180.0)}});
  w.params.dt = 1e-5;
  w.params.skin = 0.02;
  const std::vector<int> partner = opt.clumps ? match_neighbours(d) : std::vector<int>(d.size(), -1);
  add_bodies(w, d, partner, opt.density);
  w.add_plane({0, 0.0, 0.0, 1, 0, 0});
  w.add_plane({0, opt.width, 0.0, -1, 0, 0});
  w.add_plane({0, 0.0, 0.0, 0, 1, 0});
  return w;
}

std::string bench_state_digest(const World& w) {
  Digester d;
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    const double v[] = {w.bx[b], w.by[b], w.bth[b], w.bc[b], w.bs[b], w.bvx[b], w.bvy[b], w.bw[b], w.bfx[b], w.bfy[b], w.btq[b]};
    d.add(v, sizeof v);
  }
  for (const std::int32_t k : w.corder) {
    const Contact& c = w.contacts[k];
    const ContactForce& f = w.cforce[k];
    const double v[] = {c.fs, c.d_visc, c.d_fric, c.w_bnd, f.fx, f.fy, f.ta, f.tb};
    d.add(&w.ckey[k], sizeof(std::uint64_t));
    d.add(v, sizeof v);
  }
  return d.hex();
}

}  // namespace pilebed
