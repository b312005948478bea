#include "core/engine/world.hpp"

#include <algorithm>
#include <cmath>

#include "core/base/error.hpp"

namespace pilebed {

void World::set_materials(int n, std::vector<ContactParams> table) {
  if (n <= 0 || table.size() != static_cast<std::size_t>(n) * n)
    throw Error("material pair table: expected " + std::to_string(n) + "x" + std::to_string(n) +
                " entries, got " + std::to_string(table.size()));
  if (n != n_mat) list_valid = false;  // the list's pair classes index the table by n_mat
  n_mat = n;
  pair_table = std::move(table);
}

int World::add_body(BodyKind kind, double x, double y, double theta, double mass, double inertia,
                    const std::vector<double>& ox, const std::vector<double>& oy,
                    const std::vector<double>& radius, const std::vector<int>& material) {
  const std::size_t ne = ox.size();
  if (oy.size() != ne || radius.size() != ne || material.size() != ne)
    throw Error("add_body: element offset, radius and material lists differ in length");
  if (kind == BodyKind::Dynamic && !(mass > 0 && inertia > 0))
    throw Error("add_body: a dynamic body needs positive mass and polar moment, got m=" +
                std::to_string(mass) + " I=" + std::to_string(inertia));
  for (std::size_t k = 0; k < ne; ++k) {
    if (!(radius[k] > 0)) throw Error("add_body: element radius must be positive, got " + std::to_string(radius[k]));
    if (material[k] < 0 || material[k] >= n_mat)
      throw Error("add_body: material index " + std::to_string(material[k]) + " outside the pair table (" +
                  std::to_string(n_mat) + " materials)");
  }
  const int id = static_cast<int>(bx.size());
  bx.push_back(x); by.push_back(y); bth.push_back(theta);
  bc.push_back(std::cos(theta)); bs.push_back(std::sin(theta));
  bvx.push_back(0); bvy.push_back(0); bw.push_back(0);
  bfx.push_back(0); bfy.push_back(0); btq.push_back(0);
  bm.push_back(mass); bI.push_back(inertia);
  binvm.push_back(kind == BodyKind::Dynamic ? 1.0 / mass : 0.0);
  binvI.push_back(kind == BodyKind::Dynamic ? 1.0 / inertia : 0.0);
  bkind.push_back(kind);
  bid.push_back(id);
  belem0.push_back(static_cast<std::int32_t>(el.size()));
  belemn.push_back(static_cast<std::int32_t>(ne));
  bpile.push_back(-1);
  body_slot.push_back(id);
  for (std::size_t k = 0; k < ne; ++k) {
    ElemHot e{};
    e.r = radius[k];
    e.mat = material[k];
    e.driven = kind == BodyKind::Dynamic ? 0 : 1;
    const int eidv = static_cast<int>(el.size());
    el.push_back(e);
    el_offset_x.push_back(ox[k]); el_offset_y.push_back(oy[k]);
    eid.push_back(eidv);
    ebody.push_back(id);
    elem_slot.push_back(eidv);
    xref.push_back(0); yref.push_back(0);
  }
  list_valid = false;
  forces_valid = false;
  return id;
}

int World::add_segment(const Segment& s0) {
  if (s0.body < 0 || static_cast<std::size_t>(s0.body) >= bx.size())
    throw Error("add_segment: owner body " + std::to_string(s0.body) + " does not exist");
  if (bkind[body_slot[s0.body]] == BodyKind::Dynamic)
    throw Error("add_segment: wall segments belong to fixed or kinematic bodies, body " +
                std::to_string(s0.body) + " is dynamic");
  if (s0.mat < 0 || s0.mat >= n_mat) throw Error("add_segment: material index outside the pair table");
  if (!(s0.half_t >= 0)) throw Error("add_segment: half thickness must be >= 0");
  Segment s = s0;
  s.id = static_cast<int>(segs.size());
  segs.push_back(s);
  seg_refx.push_back(0); seg_refy.push_back(0);
  list_valid = false;
  forces_valid = false;
  return s.id;
}

int World::add_plane(const Plane& p0) {
  if (p0.mat < 0 || p0.mat >= n_mat) throw Error("add_plane: material index outside the pair table");
  Plane p = p0;
  const double n = std::hypot(p.nx, p.ny);
  if (!(n > 0)) throw Error("add_plane: the normal must be non-zero");
  p.nx /= n; p.ny /= n;
  p.id = static_cast<int>(planes.size());
  planes.push_back(p);
  list_valid = false;
  forces_valid = false;
  return p.id;
}

void World::sync_elements() {
  const std::size_t nb = bx.size();
  for (std::size_t b = 0; b < nb; ++b) {
    const double c = bc[b], s = bs[b];
    const bool driven = bkind[b] != BodyKind::Dynamic;
    for (int k = belem0[b], ke = belem0[b] + belemn[b]; k < ke; ++k) {
      const double rx = c * el_offset_x[k] - s * el_offset_y[k], ry = s * el_offset_x[k] + c * el_offset_y[k];
      ElemHot& e = el[k];
      e.x = bx[b] + rx; e.y = by[b] + ry;
      e.vx = bvx[b] - bw[b] * ry; e.vy = bvy[b] + bw[b] * rx;
      e.w = bw[b];
      e.driven = driven ? 1 : 0;
      ebody[k] = static_cast<std::int32_t>(b);
    }
  }
  for (Segment& s : segs) {
    const int b = body_slot[s.body];
    s.world_ax = bx[b] + s.end_ax; s.world_ay = by[b] + s.end_ay;
    s.world_bx = bx[b] + s.end_bx; s.world_by = by[b] + s.end_by;
  }
}

std::vector<ContactRecord> World::contact_records() const {
  std::vector<ContactRecord> out;
  out.reserve(contacts.size());
  for (std::int32_t k : corder) {
    const Contact& c = contacts[k];
    const ContactForce& f = cforce[k];
    out.push_back({ckey[k], c.fs, f.fx, f.fy, f.ta, f.tb, c.d_visc, c.d_fric, c.w_bnd, c.vis_n, c.vis_t});
  }
  return out;
}

}  // namespace pilebed
