// The H5MD view of a checkpoint (checkpoint_parts.hpp): /h5md, /particles, /observables and /parameters,
// a snapshot of the current frame that generic H5MD tools read. pilebed never reads it back.
#include <utility>

#include "core/io/checkpoint_parts.hpp"
#include "pilebed/version.hpp"

namespace pilebed::ckpt {
namespace {

using h5::Group;
using h5::Shape;

// An H5MD time-dependent element holding the current frame only: step [1], time [1], value [1][...].
void write_frame(const Group& parent, const std::string& name, const World& w, const std::vector<double>& value,
                 const Shape& item_shape, const char* unit) {
  Group g = parent.create_group(name);
  g.write("step", std::vector<std::int64_t>{w.step});
  g.write("time", std::vector<double>{w.time}).write_attr_vlen("unit", "s");
  Shape s{1};
  s.insert(s.end(), item_shape.begin(), item_shape.end());
  h5::Object v = g.write("value", value, s);
  if (unit) v.write_attr_vlen("unit", unit);
}

void write_box(const Group& particles_group) {
  Group box = particles_group.create_group("box");
  box.write_attr("dimension", std::int32_t{2});
  box.write_attr("boundary", std::vector<std::string>{"none", "none"});
}

}  // namespace

void write_h5md_meta(const Group& root) {
  Group h = root.create_group("h5md");
  h.write_attr("version", std::vector<std::int32_t>{1, 1});
  h.create_group("author").write_attr("name", std::string("pilebed"));
  Group c = h.create_group("creator");
  c.write_attr("name", std::string("pilebed"));
  c.write_attr("version", std::string(kProgramVersion));
  Group units = h.create_group("modules").create_group("units");
  units.write_attr("version", std::vector<std::int32_t>{1, 0});
  units.write_attr_vlen("system", "SI");
}

void write_particles(const Group& root, const World& w, const Order& o) {
  Group particles = root.create_group("particles");
  const std::size_t ne = o.elem_slots.size(), nb = o.body_slots.size();

  // Element centres and velocities from the body state (the hot element copies may lag a step
  // behind in their velocities: they hold the half-step values the contact loop used).
  std::vector<double> pos(2 * ne), vel(2 * ne);
  for (std::size_t i = 0; i < ne; ++i) {
    const int k = o.elem_slots[i];
    const int b = w.ebody[k];
    const double rx = w.bc[b] * w.el_offset_x[k] - w.bs[b] * w.el_offset_y[k];
    const double ry = w.bs[b] * w.el_offset_x[k] + w.bc[b] * w.el_offset_y[k];
    pos[2 * i] = w.bx[b] + rx;
    pos[2 * i + 1] = w.by[b] + ry;
    vel[2 * i] = w.bvx[b] - w.bw[b] * ry;
    vel[2 * i + 1] = w.bvy[b] + w.bw[b] * rx;
  }
  Group soil = particles.create_group("soil");
  write_box(soil);
  write_frame(soil, "position", w, pos, {n64(ne), 2}, "m");
  write_frame(soil, "velocity", w, vel, {n64(ne), 2}, "m s-1");
  soil.write("radius", gather_by<double>(o.elem_slots, [&](int k) { return w.el[k].r; })).write_attr_vlen("unit", "m");
  soil.write("species", gather_by<std::int32_t>(o.elem_slots, [&](int k) {
    return static_cast<std::int32_t>(w.bkind[w.ebody[k]]);
  }));
  soil.write("id", gather_by<std::int32_t>(o.elem_slots, [&](int k) { return w.eid[k]; }));
  soil.write("body", gather_by<std::int32_t>(o.elem_slots, [&](int k) { return w.bid[w.ebody[k]]; }));
  soil.write("material", gather_by<std::int32_t>(o.elem_slots, [&](int k) { return w.el[k].mat; }));

  Group bodies = particles.create_group("bodies");
  write_box(bodies);
  std::vector<double> bpos(2 * nb), bvel(2 * nb), bf(2 * nb);
  for (std::size_t i = 0; i < nb; ++i) {
    const int b = o.body_slots[i];
    bpos[2 * i] = w.bx[b]; bpos[2 * i + 1] = w.by[b];
    bvel[2 * i] = w.bvx[b]; bvel[2 * i + 1] = w.bvy[b];
    bf[2 * i] = w.bfx[b]; bf[2 * i + 1] = w.bfy[b];
  }
  write_frame(bodies, "position", w, bpos, {n64(nb), 2}, "m");
  write_frame(bodies, "angle", w, gather_by<double>(o.body_slots, [&](int b) { return w.bth[b]; }), {n64(nb)}, "rad");
  write_frame(bodies, "velocity", w, bvel, {n64(nb), 2}, "m s-1");
  write_frame(bodies, "angular_velocity", w, gather_by<double>(o.body_slots, [&](int b) { return w.bw[b]; }),
              {n64(nb)}, "rad s-1");
  write_frame(bodies, "force", w, bf, {n64(nb), 2}, "N");
  write_frame(bodies, "torque", w, gather_by<double>(o.body_slots, [&](int b) { return w.btq[b]; }), {n64(nb)},
              "N m");
  bodies.write("mass", gather_by<double>(o.body_slots, [&](int b) { return w.bm[b]; })).write_attr_vlen("unit", "kg");
  bodies.write("inertia", gather_by<double>(o.body_slots, [&](int b) { return w.bI[b]; }))
      .write_attr_vlen("unit", "kg m+2");
  bodies.write("species", gather_by<std::int32_t>(o.body_slots, [&](int b) { return static_cast<std::int32_t>(w.bkind[b]); }));
  bodies.write("id", gather_by<std::int32_t>(o.body_slots, [&](int b) { return w.bid[b]; }));
  bodies.write("pile", gather_by<std::int32_t>(o.body_slots, [&](int b) { return w.bpile[b]; }));
}

void write_observables(const Group& root, const World& w) {
  Group obs = root.create_group("observables");
  const Ledger& L = w.ledger;
  const std::pair<const char*, double> terms[] = {
      {"e_pot", L.e_pot},   {"e_kin", L.e_kin},   {"e_strain", L.e_strain}, {"d_visc", L.d_visc},
      {"d_fric", L.d_fric}, {"w_bnd", L.w_bnd},   {"err_abs", L.err_abs},
  };
  for (const auto& [name, v] : terms) write_frame(obs, name, w, {v}, {}, "J");
  write_frame(obs, "err_rel", w, {L.err_rel}, {}, nullptr);
}

void write_parameters(const Group& root, const World& w) {
  Group p = root.create_group("parameters");
  write_params_attrs(p.create_group("simulation"), w.params);
  write_material_table(p.create_group("materials"), w);
}

}  // namespace pilebed::ckpt
