// The restart module of a checkpoint (checkpoint.hpp): every member of World that a step reads, under
// /pilebed, written and read back bit for bit; write_checkpoint puts the file's parts together
// (checkpoint_parts.hpp), read_checkpoint reads only the module.
#include "core/io/checkpoint.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "core/base/error.hpp"
#include "core/engine/engine.hpp"
#include "core/model/json_read.hpp"
#include "core/io/checkpoint_parts.hpp"
#include "core/io/h5.hpp"

namespace pilebed {

// Update these files too: a member added to World (or to a struct it stores) must be written and
// read here and documented in results_schema/checkpoint.md, or a restart silently drops it and is
// no longer bit for bit. The sizes are those of the members checked last (LP64: a std::vector is
// three pointers in every standard library); change them only together with this file.
#if defined(__LP64__)
// World::times (wall-clock and work accounting, 64 bytes) is counted here but deliberately not written: it is not state.
// Nor are cclass, list_serial, esum and scatter (136 bytes): the element sums are zero between force passes, and
// the pair classes and the plan are made again with the list.
static_assert(sizeof(World) == 1408, "World changed: update the checkpoint (checkpoint.cpp, checkpoint.md)");
static_assert(sizeof(SimParams) == 80, "SimParams changed: update write_params_attrs/read_params and the schema");
static_assert(sizeof(Ledger) == 88, "Ledger changed: update /pilebed/ledger and the schema");
static_assert(sizeof(Segment) == 96, "Segment changed: update /pilebed/segments and the schema");
static_assert(sizeof(Plane) == 48, "Plane changed: update /pilebed/planes and the schema");
static_assert(sizeof(Contact) == 56 && sizeof(ContactForce) == 32 && sizeof(ContactRecord) == 88,
              "contact history changed: update /pilebed/contacts and the schema");
#endif

namespace ckpt {

using h5::Group;
using h5::Shape;

Order file_order(const World& w) {
  Order o;
  const std::size_t nb = w.n_bodies();
  o.body_slots.resize(nb);
  for (std::size_t id = 0; id < nb; ++id) o.body_slots[id] = w.body_slot[id];
  o.elem_slots.reserve(w.n_elements());
  for (std::int32_t b : o.body_slots)
    for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) o.elem_slots.push_back(k);
  return o;
}

void write_params_attrs(const Group& g, const SimParams& p) {
  g.write_attr("dt", p.dt);
  g.write_attr("gx", p.gx);
  g.write_attr("gy", p.gy);
  g.write_attr("skin", p.skin);
  g.write_attr("dt_safety", p.dt_safety);
  g.write_attr("allow_unstable_dt", std::int32_t{p.allow_unstable_dt ? 1 : 0});
  g.write_attr("max_overlap_ratio", p.max_overlap_ratio);
  g.write_attr("max_energy_err", p.max_energy_err);
  g.write_attr("energy_err_floor", p.energy_err_floor);
  g.write_attr("resort_every", std::int32_t{p.resort_every});
  g.write_attr("guard_every", std::int32_t{p.guard_every});
}

void write_material_table(const Group& g, const World& w) {
  g.write_attr("n_mat", std::int32_t{w.n_mat});
  const Shape s{w.n_mat, w.n_mat};
  // The fields of the registered laws (contact_params.hpp): the linear law's in every file, another law's
  // and each pair's law only where some pair uses one, so a table of linear pairs is written as it was
  // before there were laws to choose.
  unsigned used = 0;
  for (const ContactParams& p : w.pair_table) used |= law_bit(p.law);
  for (const ContactField& f : kContactFields) {
    if (!(f.laws & (used | law_bit(ContactLaw::linear)))) continue;
    std::vector<double> v(w.pair_table.size());
    for (std::size_t i = 0; i < v.size(); ++i) v[i] = w.pair_table[i].*f.member;
    h5::Object d = g.write(f.name, v, s);
    if (f.unit) d.write_attr_vlen("unit", f.unit);
  }
  if (used & ~law_bit(ContactLaw::linear)) {
    std::vector<std::int32_t> law(w.pair_table.size());
    for (std::size_t i = 0; i < law.size(); ++i) law[i] = static_cast<std::int32_t>(w.pair_table[i].law);
    g.write("law", law, s);
  }
}

}  // namespace ckpt

namespace {

using namespace ckpt;
using h5::kAny;

// ---- writing ------------------------------------------------------------------------------------------

// Step, time and the flags that say which parts of the state are current.
void write_counters(const Group& m, const World& w) {
  Group c = m.create_group("counters");
  c.write_attr("step", std::int64_t{w.step});
  c.write_attr("time", w.time);
  c.write_attr("n_rebuilds", std::int64_t{w.n_rebuilds});
  c.write_attr("list_valid", std::int32_t{w.list_valid ? 1 : 0});
  c.write_attr("forces_valid", std::int32_t{w.forces_valid ? 1 : 0});
  c.write_attr("ledger_set", std::int32_t{w.ledger_set ? 1 : 0});
  c.write_attr("seg_ref_disp", w.seg_ref_disp);
}

// The energy ledger, its references and the books of retired contacts.
void write_ledger(const Group& m, const World& w) {
  Group L = m.create_group("ledger");
  const Ledger& l = w.ledger;
  L.write_attr("e_pot", l.e_pot); L.write_attr("e_kin", l.e_kin); L.write_attr("e_strain", l.e_strain);
  L.write_attr("e_pot0", l.e_pot0); L.write_attr("e_kin0", l.e_kin0); L.write_attr("e_strain0", l.e_strain0);
  L.write_attr("d_visc", l.d_visc); L.write_attr("d_fric", l.d_fric); L.write_attr("w_bnd", l.w_bnd);
  L.write_attr("err_abs", l.err_abs); L.write_attr("err_rel", l.err_rel);
  L.write_attr("retired_visc", w.retired_visc); L.write_attr("retired_fric", w.retired_fric);
  L.write_attr("retired_w", w.retired_w);
  L.write_attr("ledger_ref_visc", w.ledger_ref_visc); L.write_attr("ledger_ref_fric", w.ledger_ref_fric);
  L.write_attr("ledger_ref_w", w.ledger_ref_w);
}

// Every body column, in stable-id order.
void write_bodies(const Group& m, const World& w, const std::vector<std::int32_t>& bs) {
  Group b = m.create_group("bodies");
  b.write("id", gather_by<std::int32_t>(bs, [&](int s) { return w.bid[s]; }));
  b.write("kind", gather_by<std::uint8_t>(bs, [&](int s) { return static_cast<std::uint8_t>(w.bkind[s]); }));
  const std::pair<const char*, const std::vector<double>*> bcols[] = {
      {"x", &w.bx},   {"y", &w.by},   {"theta", &w.bth}, {"cos", &w.bc},  {"sin", &w.bs},
      {"vx", &w.bvx}, {"vy", &w.bvy}, {"w", &w.bw},      {"fx", &w.bfx},  {"fy", &w.bfy},
      {"torque", &w.btq}, {"mass", &w.bm}, {"inertia", &w.bI}, {"inv_mass", &w.binvm},
      {"inv_inertia", &w.binvI}};
  for (const auto& [name, col] : bcols) b.write(name, gather_by<double>(bs, [&](int s) { return (*col)[s]; }));
  b.write("pile", gather_by<std::int32_t>(bs, [&](int s) { return w.bpile[s]; }));
  b.write("elem_count", gather_by<std::int32_t>(bs, [&](int s) { return w.belemn[s]; }));
}

// Every element column, in file order (each body's elements in local order).
void write_elements(const Group& m, const World& w, const std::vector<std::int32_t>& es) {
  Group e = m.create_group("elements");
  e.write("id", gather_by<std::int32_t>(es, [&](int k) { return w.eid[k]; }));
  e.write("body", gather_by<std::int32_t>(es, [&](int k) { return w.bid[w.ebody[k]]; }));
  e.write("ox", gather_by<double>(es, [&](int k) { return w.el_offset_x[k]; }));
  e.write("oy", gather_by<double>(es, [&](int k) { return w.el_offset_y[k]; }));
  e.write("radius", gather_by<double>(es, [&](int k) { return w.el[k].r; }));
  e.write("material", gather_by<std::int32_t>(es, [&](int k) { return w.el[k].mat; }));
  e.write("xref", gather_by<double>(es, [&](int k) { return w.xref[k]; }));
  e.write("yref", gather_by<double>(es, [&](int k) { return w.yref[k]; }));
}

// The wall segments, with their end points in the world frame as lines for the XDMF sidecar.
void write_segments(const Group& m, const World& w) {
  const std::size_t ns = w.segs.size();
  Group s = m.create_group("segments");
  std::vector<std::int32_t> sid(ns), sbody(ns), smat(ns), spile(ns), cells(2 * ns);
  std::vector<double> ax(ns), ay(ns), bx(ns), by(ns), ht(ns), pts(4 * ns);
  std::vector<std::uint8_t> tip(ns), inner(ns), role(ns);
  for (std::size_t q = 0; q < ns; ++q) {
    const Segment& g = w.segs[q];
    sid[q] = g.id; sbody[q] = g.body; smat[q] = g.mat; spile[q] = g.pile;
    ax[q] = g.end_ax; ay[q] = g.end_ay; bx[q] = g.end_bx; by[q] = g.end_by; ht[q] = g.half_t;
    tip[q] = g.tip_at_b ? 1 : 0; inner[q] = g.inner_left ? 1 : 0; role[q] = static_cast<std::uint8_t>(g.feature_override);
    const int ob = w.body_slot[g.body];
    pts[4 * q] = w.bx[ob] + g.end_ax; pts[4 * q + 1] = w.by[ob] + g.end_ay;
    pts[4 * q + 2] = w.bx[ob] + g.end_bx; pts[4 * q + 3] = w.by[ob] + g.end_by;
    cells[2 * q] = static_cast<std::int32_t>(2 * q); cells[2 * q + 1] = static_cast<std::int32_t>(2 * q + 1);
  }
  s.write("id", sid); s.write("body", sbody);
  s.write("ax", ax); s.write("ay", ay); s.write("bx", bx); s.write("by", by); s.write("half_t", ht);
  s.write("material", smat); s.write("pile", spile);
  s.write("tip_at_b", tip); s.write("inner_left", inner); s.write("role_override", role);
  s.write("refx", w.seg_refx); s.write("refy", w.seg_refy);
  s.write("line_points", pts, {n64(2 * ns), 2});
  s.write("line_cells", cells, {n64(ns), 2});
}

// The fixed planes.
void write_planes(const Group& m, const World& w) {
  const std::size_t np = w.planes.size();
  Group p = m.create_group("planes");
  std::vector<std::int32_t> pid(np), pmat(np);
  std::vector<double> px(np), py(np), pnx(np), pny(np);
  for (std::size_t q = 0; q < np; ++q) {
    const Plane& g = w.planes[q];
    pid[q] = g.id; pmat[q] = g.mat; px[q] = g.px; py[q] = g.py; pnx[q] = g.nx; pny[q] = g.ny;
  }
  p.write("id", pid); p.write("px", px); p.write("py", py); p.write("nx", pnx); p.write("ny", pny);
  p.write("material", pmat);
}

// History and books by key; the list itself is rebuilt from xref/yref and refx/refy on reading.
// Returns the group, for the lines that follow the records in it.
Group write_contact_records(const Group& m, const World& w) {
  const std::vector<ContactRecord> rec = w.contact_records();
  Group k = m.create_group("contacts");
  std::vector<std::uint64_t> keys(rec.size());
  for (std::size_t i = 0; i < rec.size(); ++i) keys[i] = rec[i].key;
  k.write("key", keys);
  const std::pair<const char*, double ContactRecord::*> kcols[] = {
      {"fs", &ContactRecord::fs},         {"fx", &ContactRecord::fx},         {"fy", &ContactRecord::fy},
      {"ta", &ContactRecord::ta},         {"tb", &ContactRecord::tb},         {"d_visc", &ContactRecord::d_visc},
      {"d_fric", &ContactRecord::d_fric}, {"w_bnd", &ContactRecord::w_bnd},   {"vis_n", &ContactRecord::vis_n},
      {"vis_t", &ContactRecord::vis_t}};
  for (const auto& [name, member] : kcols) {
    std::vector<double> v(rec.size());
    for (std::size_t i = 0; i < rec.size(); ++i) v[i] = rec[i].*member;
    k.write(name, v);
  }
  return k;
}

// Lines of the touching contacts, for the XDMF sidecar (Fig. 9 of the study). Only a valid list
// has element slots that mean something.
void write_contact_lines(const Group& k, const World& w) {
  std::vector<double> lp;
  std::vector<std::int32_t> lc;
  std::vector<std::uint64_t> lkey;
  std::vector<std::uint8_t> lkind, lrole;
  std::vector<double> lf, lfn;
  if (w.list_valid) {
    for (std::int32_t ki : w.corder) {
      const std::size_t kk = static_cast<std::size_t>(ki);
      const ContactGeometry g = contact_geometry(w, kk);
      if (!g.touching) continue;
      const Contact& ct = w.contacts[kk];
      const ContactForce& cf = w.cforce[kk];
      const ElemHot& ea = w.el[ct.a];
      const bool cc = kk < w.n_cc;
      const std::int32_t n0 = static_cast<std::int32_t>(lp.size() / 2);
      lp.push_back(ea.x); lp.push_back(ea.y);
      lp.push_back(cc ? w.el[ct.b].x : g.px); lp.push_back(cc ? w.el[ct.b].y : g.py);
      lc.push_back(n0); lc.push_back(n0 + 1);
      lkey.push_back(w.ckey[kk]);
      lkind.push_back(cc ? 0 : kk < w.n_cc + w.n_cs ? 1 : 2);
      lrole.push_back(static_cast<std::uint8_t>(g.feature));
      lf.push_back(std::hypot(cf.fx, cf.fy));
      lfn.push_back(-(cf.fx * g.nx + cf.fy * g.ny));
    }
  }
  const std::int64_t nl = n64(lkey.size());
  k.write("line_points", lp, {2 * nl, 2}).write_attr_vlen("unit", "m");
  k.write("line_cells", lc, {nl, 2});
  k.write("line_key", lkey);
  k.write("line_kind", lkind);
  k.write("line_role", lrole);
  k.write("line_force", lf).write_attr_vlen("unit", "N");
  k.write("line_normal_force", lfn).write_attr_vlen("unit", "N");
}

// The stage's own state: its meta JSON and named series.
void write_stage(const Group& m, const StageState& st) {
  Group sg = m.create_group("stage");
  sg.write_string("meta", st.meta.dump());
  Group series = sg.create_group("series");
  for (const auto& [name, v] : st.series) {
    if (name.empty() || name.find('/') != std::string::npos || name == "." || name == "..")
      throw Error("stage series name '" + name + "': expected a non-empty name without '/'");
    series.write(name, v);
  }
}

// The module, group by group (the order the groups are created in is part of the file's bytes).
void write_module(const Group& root, const World& w, const Order& o, const StageState& st) {
  Group m = root.create_group("pilebed");
  write_counters(m, w);
  write_ledger(m, w);
  write_params_attrs(m.create_group("params"), w.params);
  write_material_table(m.create_group("materials"), w);
  write_bodies(m, w, o.body_slots);
  write_elements(m, w, o.elem_slots);
  write_segments(m, w);
  write_planes(m, w);
  write_contact_lines(write_contact_records(m, w), w);
  write_stage(m, st);
}

// ---- reading ------------------------------------------------------------------------------------------

[[noreturn]] void bad(const Group& g, const std::string& name, const std::string& expected, const std::string& got) {
  const std::string p = g.path() == "/" ? "/" + name : g.path() + "/" + name;
  throw InputError(g.file(), p, expected, got);
}

SimParams read_params(const Group& g) {
  SimParams p;
  p.dt = g.read_attr<double>("dt");
  p.gx = g.read_attr<double>("gx");
  p.gy = g.read_attr<double>("gy");
  p.skin = g.read_attr<double>("skin");
  p.dt_safety = g.read_attr<double>("dt_safety");
  p.allow_unstable_dt = g.read_attr<std::int32_t>("allow_unstable_dt") != 0;
  p.max_overlap_ratio = g.read_attr<double>("max_overlap_ratio");
  p.max_energy_err = g.read_attr<double>("max_energy_err");
  p.energy_err_floor = g.read_attr<double>("energy_err_floor");
  p.resort_every = g.read_attr<std::int32_t>("resort_every");
  p.guard_every = g.read_attr<std::int32_t>("guard_every");
  return p;
}

void read_materials(const Group& g, World& w) {
  const std::int32_t n = g.read_attr<std::int32_t>("n_mat");
  if (n <= 0) throw InputError(g.file(), g.where("n_mat"), "a positive number of materials", std::to_string(n));
  const Shape s{n, n};
  std::vector<ContactParams> t(static_cast<std::size_t>(n) * n);
  // No `law`: every pair is linear (write_material_table).
  unsigned used = law_bit(ContactLaw::linear);
  if (g.exists("law")) {
    const auto law = g.read<std::int32_t>("law", s);
    for (std::size_t i = 0; i < t.size(); ++i) {
      if (law[i] < 0 || law[i] >= kContactLaws)
        bad(g, "law", "a contact law id in [0, " + std::to_string(kContactLaws) + ")",
            std::to_string(law[i]) + " at index " + std::to_string(i));
      t[i].law = static_cast<ContactLaw>(law[i]);
      used |= law_bit(t[i].law);
    }
  }
  for (const ContactField& f : kContactFields) {
    if (!(f.laws & used)) continue;  // no pair reads it: left at zero, as written
    const auto v = g.read<double>(f.name, s);
    for (std::size_t i = 0; i < t.size(); ++i) t[i].*f.member = v[i];
  }
  w.set_materials(n, std::move(t));
}

void check_material(const Group& g, const std::string& name, const std::vector<std::int32_t>& v, int n_mat) {
  for (std::size_t i = 0; i < v.size(); ++i)
    if (v[i] < 0 || v[i] >= n_mat)
      bad(g, name, "material indices in [0, " + std::to_string(n_mat) + ")",
          std::to_string(v[i]) + " at index " + std::to_string(i));
}

void read_bodies_and_elements(const Group& m, World& w) {
  const Group b = m.open_group("bodies");
  Shape got;
  const auto id = b.read<std::int32_t>("id", {kAny}, &got);
  const std::int64_t nb = got[0];
  const Shape sb{nb};
  for (std::int64_t i = 0; i < nb; ++i)
    if (id[i] != i) bad(b, "id", "stable ids 0.." + std::to_string(nb - 1) + " in order", std::to_string(id[i]) + " at index " + std::to_string(i));
  const auto kind = b.read<std::uint8_t>("kind", sb);
  for (std::int64_t i = 0; i < nb; ++i)
    if (kind[i] > 2) bad(b, "kind", "0 (dynamic), 1 (fixed) or 2 (kinematic)", std::to_string(kind[i]));
  w.bx = b.read<double>("x", sb); w.by = b.read<double>("y", sb); w.bth = b.read<double>("theta", sb);
  w.bc = b.read<double>("cos", sb); w.bs = b.read<double>("sin", sb);
  w.bvx = b.read<double>("vx", sb); w.bvy = b.read<double>("vy", sb); w.bw = b.read<double>("w", sb);
  w.bfx = b.read<double>("fx", sb); w.bfy = b.read<double>("fy", sb); w.btq = b.read<double>("torque", sb);
  w.bm = b.read<double>("mass", sb); w.bI = b.read<double>("inertia", sb);
  w.binvm = b.read<double>("inv_mass", sb); w.binvI = b.read<double>("inv_inertia", sb);
  w.bpile = b.read<std::int32_t>("pile", sb);
  w.belemn = b.read<std::int32_t>("elem_count", sb);
  w.bkind.resize(nb);
  for (std::int64_t i = 0; i < nb; ++i) {
    w.bkind[i] = static_cast<BodyKind>(kind[i]);
    if (w.bkind[i] == BodyKind::Dynamic && !(w.bm[i] > 0 && w.bI[i] > 0 && w.binvm[i] > 0 && w.binvI[i] > 0))
      bad(b, "mass", "positive mass, inertia and their inverses for dynamic bodies", "body " + std::to_string(i));
  }
  w.bid = id;
  w.body_slot = id;  // slot = stable id
  w.belem0.resize(nb);
  std::int64_t total = 0;
  for (std::int64_t i = 0; i < nb; ++i) {
    if (w.belemn[i] < 0) bad(b, "elem_count", "counts >= 0", std::to_string(w.belemn[i]));
    w.belem0[i] = static_cast<std::int32_t>(total);
    total += w.belemn[i];
  }

  const Group e = m.open_group("elements");
  const Shape se{total};
  const std::string from_counts = " (the sum of /pilebed/bodies/elem_count)";
  Shape eg;
  w.eid = e.read<std::int32_t>("id", {kAny}, &eg);
  if (eg[0] != total)
    bad(e, "id", "shape [" + std::to_string(total) + "]" + from_counts, "shape " + h5::shape_str(eg));
  const auto ebody_id = e.read<std::int32_t>("body", se);
  w.el_offset_x = e.read<double>("ox", se); w.el_offset_y = e.read<double>("oy", se);
  const auto r = e.read<double>("radius", se);
  const auto mat = e.read<std::int32_t>("material", se);
  check_material(e, "material", mat, w.n_mat);
  w.xref = e.read<double>("xref", se); w.yref = e.read<double>("yref", se);
  w.el.assign(total, ElemHot{});
  w.ebody.resize(total);
  w.elem_slot.assign(total, -1);
  for (std::int64_t b0 = 0; b0 < nb; ++b0)
    for (std::int64_t k = w.belem0[b0]; k < w.belem0[b0] + w.belemn[b0]; ++k) {
      if (ebody_id[k] != b0)
        bad(e, "body", "owner ids grouped in body order as /pilebed/bodies/elem_count says",
            std::to_string(ebody_id[k]) + " at index " + std::to_string(k));
      w.ebody[k] = static_cast<std::int32_t>(b0);
    }
  for (std::int64_t k = 0; k < total; ++k) {
    const std::int32_t v = w.eid[k];
    if (v < 0 || v >= total || w.elem_slot[v] != -1)
      bad(e, "id", "a permutation of 0.." + std::to_string(total - 1), std::to_string(v) + " at index " + std::to_string(k));
    w.elem_slot[v] = static_cast<std::int32_t>(k);
    if (!(r[k] > 0)) bad(e, "radius", "positive radii", std::to_string(r[k]) + " at index " + std::to_string(k));
    w.el[k].r = r[k];
    w.el[k].mat = mat[k];
    w.el[k].driven = w.bkind[w.ebody[k]] == BodyKind::Dynamic ? 0 : 1;
  }
}

void read_walls(const Group& m, World& w) {
  const Group s = m.open_group("segments");
  Shape got;
  const auto id = s.read<std::int32_t>("id", {kAny}, &got);
  const std::int64_t ns = got[0];
  const Shape ss{ns};
  const auto body = s.read<std::int32_t>("body", ss);
  const auto ax = s.read<double>("ax", ss), ay = s.read<double>("ay", ss), bx = s.read<double>("bx", ss),
             by = s.read<double>("by", ss), ht = s.read<double>("half_t", ss);
  const auto mat = s.read<std::int32_t>("material", ss);
  check_material(s, "material", mat, w.n_mat);
  const auto pile = s.read<std::int32_t>("pile", ss);
  const auto tip = s.read<std::uint8_t>("tip_at_b", ss), inner = s.read<std::uint8_t>("inner_left", ss),
             role = s.read<std::uint8_t>("role_override", ss);
  w.seg_refx = s.read<double>("refx", ss);
  w.seg_refy = s.read<double>("refy", ss);
  s.read<double>("line_points", {2 * ns, 2});
  s.read<std::int32_t>("line_cells", {ns, 2});
  w.segs.resize(ns);
  for (std::int64_t q = 0; q < ns; ++q) {
    if (id[q] != q) bad(s, "id", "segment ids 0.." + std::to_string(ns - 1) + " in order", std::to_string(id[q]));
    if (body[q] < 0 || body[q] >= static_cast<std::int64_t>(w.n_bodies()) ||
        w.bkind[w.body_slot[body[q]]] == BodyKind::Dynamic)
      bad(s, "body", "the stable id of a fixed or kinematic body", std::to_string(body[q]));
    if (role[q] > 3) bad(s, "role_override", "a wall role 0..3", std::to_string(role[q]));
    Segment& g = w.segs[q];
    g.id = id[q]; g.body = body[q];
    g.end_ax = ax[q]; g.end_ay = ay[q]; g.end_bx = bx[q]; g.end_by = by[q]; g.half_t = ht[q];
    g.mat = mat[q]; g.pile = pile[q];
    g.tip_at_b = tip[q] != 0; g.inner_left = inner[q] != 0;
    g.feature_override = static_cast<WallFeature>(role[q]);
  }

  const Group p = m.open_group("planes");
  const auto pid = p.read<std::int32_t>("id", {kAny}, &got);
  const std::int64_t np = got[0];
  const Shape sp{np};
  const auto px = p.read<double>("px", sp), py = p.read<double>("py", sp), nx = p.read<double>("nx", sp),
             ny = p.read<double>("ny", sp);
  const auto pmat = p.read<std::int32_t>("material", sp);
  check_material(p, "material", pmat, w.n_mat);
  w.planes.resize(np);
  for (std::int64_t q = 0; q < np; ++q) {
    if (pid[q] != q) bad(p, "id", "plane ids 0.." + std::to_string(np - 1) + " in order", std::to_string(pid[q]));
    // Stored as written, not through add_plane: normalising again could change the last bit.
    w.planes[q] = Plane{pid[q], px[q], py[q], nx[q], ny[q], pmat[q]};
  }
}

std::vector<ContactRecord> read_contact_records(const Group& k) {
  Shape got;
  const auto key = k.read<std::uint64_t>("key", {kAny}, &got);
  const Shape sc{got[0]};
  std::vector<ContactRecord> rec(key.size());
  const std::pair<const char*, double ContactRecord::*> cols[] = {
      {"fs", &ContactRecord::fs},         {"fx", &ContactRecord::fx},         {"fy", &ContactRecord::fy},
      {"ta", &ContactRecord::ta},         {"tb", &ContactRecord::tb},         {"d_visc", &ContactRecord::d_visc},
      {"d_fric", &ContactRecord::d_fric}, {"w_bnd", &ContactRecord::w_bnd},   {"vis_n", &ContactRecord::vis_n},
      {"vis_t", &ContactRecord::vis_t}};
  for (std::size_t i = 0; i < key.size(); ++i) {
    if (i > 0 && key[i] <= key[i - 1]) bad(k, "key", "strictly increasing contact keys", "a repeat or a step back at index " + std::to_string(i));
    rec[i].key = key[i];
  }
  for (const auto& [name, member] : cols) {
    const auto v = k.read<double>(name, sc);
    for (std::size_t i = 0; i < rec.size(); ++i) rec[i].*member = v[i];
  }
  // The view datasets are not needed to resume, but a file without them is not one we wrote.
  const auto lk = k.read<std::uint64_t>("line_key", {kAny}, &got);
  const std::int64_t nl = got[0];
  k.read<double>("line_points", {2 * nl, 2});
  k.read<std::int32_t>("line_cells", {nl, 2});
  k.read<std::uint8_t>("line_kind", {nl});
  k.read<std::uint8_t>("line_role", {nl});
  k.read<double>("line_force", {nl});
  k.read<double>("line_normal_force", {nl});
  return rec;
}

// A list that was invalid when saved (bodies added or re-kinded since the last rebuild): the next
// step rebuilds it and only needs the old contacts' keys and books, so they are put back by key
// with slots resolved through the id maps. Nothing steps on it before the rebuild.
void restore_stale_list(World& w, const std::vector<ContactRecord>& rec, const Group& k) {
  std::vector<Contact> cc, cs, cp;
  std::vector<ContactForce> fcc, fcs, fcp;
  std::vector<std::uint64_t> kcc, kcs, kcp;
  const std::int64_t ne = static_cast<std::int64_t>(w.n_elements());
  for (const ContactRecord& r : rec) {
    const std::uint32_t lo = static_cast<std::uint32_t>(r.key >> 32), hi = static_cast<std::uint32_t>(r.key);
    if (static_cast<std::int64_t>(lo) >= ne) bad(k, "key", "keys whose first id is an element", std::to_string(r.key));
    Contact c;
    c.a = w.elem_slot[lo];
    c.fs = r.fs;
    c.d_visc = r.d_visc; c.d_fric = r.d_fric; c.w_bnd = r.w_bnd;
    c.vis_n = r.vis_n; c.vis_t = r.vis_t;
    const ContactForce f{r.fx, r.fy, r.ta, r.tb};
    if (hi < kSegmentIdBase) {
      if (static_cast<std::int64_t>(hi) >= ne) bad(k, "key", "keys of existing elements", std::to_string(r.key));
      c.b = w.elem_slot[hi];
      cc.push_back(c); fcc.push_back(f); kcc.push_back(r.key);
    } else if (hi < kPlaneIdBase) {
      if (hi - kSegmentIdBase >= w.segs.size()) bad(k, "key", "keys of existing segments", std::to_string(r.key));
      c.b = static_cast<std::int32_t>(hi - kSegmentIdBase);
      cs.push_back(c); fcs.push_back(f); kcs.push_back(r.key);
    } else {
      if (hi - kPlaneIdBase >= w.planes.size()) bad(k, "key", "keys of existing planes", std::to_string(r.key));
      c.b = static_cast<std::int32_t>(hi - kPlaneIdBase);
      cp.push_back(c); fcp.push_back(f); kcp.push_back(r.key);
    }
  }
  w.n_cc = cc.size(); w.n_cs = cs.size(); w.n_cp = cp.size();
  w.contacts = std::move(cc);
  w.contacts.insert(w.contacts.end(), cs.begin(), cs.end());
  w.contacts.insert(w.contacts.end(), cp.begin(), cp.end());
  w.cforce = std::move(fcc);
  w.cforce.insert(w.cforce.end(), fcs.begin(), fcs.end());
  w.cforce.insert(w.cforce.end(), fcp.begin(), fcp.end());
  w.ckey = std::move(kcc);
  w.ckey.insert(w.ckey.end(), kcs.begin(), kcs.end());
  w.ckey.insert(w.ckey.end(), kcp.begin(), kcp.end());
  w.corder.resize(w.ckey.size());
  std::iota(w.corder.begin(), w.corder.end(), 0);
  std::sort(w.corder.begin(), w.corder.end(), [&](std::int32_t a, std::int32_t b) { return w.ckey[a] < w.ckey[b]; });
}

StageState read_stage(const Group& m, const std::string& path) {
  StageState st;
  const Group g = m.open_group("stage");
  const std::string meta = g.read_string("meta");
  try {
    st.meta = parse_json(meta, path, "/pilebed/stage/meta");
  } catch (const nlohmann::json::exception& e) {
    throw InputError(path, "/pilebed/stage/meta", "a JSON document", e.what());
  }
  const Group s = g.open_group("series");
  for (const std::string& name : s.children()) st.series[name] = s.read<double>(name, {kAny});
  return st;
}

// The module group, once the file is the expected stage's, every object of the module matches its
// content digest, and (unless allowed) it is not a rolling checkpoint.
Group open_module(const h5::File& f, const std::string& path, const Provenance& p, const std::string& expected_stage,
                  bool allow_partial) {
  if (!expected_stage.empty() && p.stage != expected_stage)
    throw InputError(path, "/@stage", "a checkpoint of stage '" + expected_stage + "'",
                     "one of stage '" + p.stage + "'");
  const Group m = f.open_group("pilebed");
  // Every byte of the module is checked before one is used (results_schema/checkpoint.md).
  h5::verify_tree(m);
  if (p.partial && !allow_partial)
    throw InputError(path, "/@partial", "a finished '" + p.stage + "' checkpoint",
                     "the rolling checkpoint of an unfinished run (step " +
                         std::to_string(m.open_group("counters").read_attr<std::int64_t>("step")) +
                         "); finish that run with --resume");
  return m;
}

// The counters: step, time and rebuilds go to w at once; the flags of the list, the forces and the
// segments' reference displacement only once the list is restored (restore_list would reset them).
struct Counters {
  bool list_valid = false, forces_valid = false;
  double seg_ref_disp = 0;
};

Counters read_counters(const Group& counters, World& w) {
  w.step = counters.read_attr<std::int64_t>("step");
  w.time = counters.read_attr<double>("time");
  w.n_rebuilds = counters.read_attr<std::int64_t>("n_rebuilds");
  Counters c;
  c.list_valid = counters.read_attr<std::int32_t>("list_valid") != 0;
  c.forces_valid = counters.read_attr<std::int32_t>("forces_valid") != 0;
  w.ledger_set = counters.read_attr<std::int32_t>("ledger_set") != 0;
  c.seg_ref_disp = counters.read_attr<double>("seg_ref_disp");
  return c;
}

// The ledger and its references go to w at once; the retired books, like the counters' flags, once
// the list is restored.
struct Retired {
  double visc = 0, fric = 0, w = 0;
};

Retired read_ledger(const Group& L, World& w) {
  Ledger& l = w.ledger;
  l.e_pot = L.read_attr<double>("e_pot"); l.e_kin = L.read_attr<double>("e_kin");
  l.e_strain = L.read_attr<double>("e_strain");
  l.e_pot0 = L.read_attr<double>("e_pot0"); l.e_kin0 = L.read_attr<double>("e_kin0");
  l.e_strain0 = L.read_attr<double>("e_strain0");
  l.d_visc = L.read_attr<double>("d_visc"); l.d_fric = L.read_attr<double>("d_fric");
  l.w_bnd = L.read_attr<double>("w_bnd");
  l.err_abs = L.read_attr<double>("err_abs"); l.err_rel = L.read_attr<double>("err_rel");
  Retired r;
  r.visc = L.read_attr<double>("retired_visc");
  r.fric = L.read_attr<double>("retired_fric");
  r.w = L.read_attr<double>("retired_w");
  w.ledger_ref_visc = L.read_attr<double>("ledger_ref_visc");
  w.ledger_ref_fric = L.read_attr<double>("ledger_ref_fric");
  w.ledger_ref_w = L.read_attr<double>("ledger_ref_w");
  return r;
}

// The contact list: rebuilt from the reference positions and given its history by key when it was
// valid when saved (and then it must hold exactly the saved contacts), else put back as it was.
void restore_list(World& w, const std::vector<ContactRecord>& rec, const Group& k, bool list_valid,
                  const std::string& path) {
  if (!list_valid) {
    restore_stale_list(w, rec, k);
    return;
  }
  try {
    restore_contacts(w, rec);
  } catch (const InputError&) {
    throw;
  } catch (const Error& e) {
    throw InputError(path, "/pilebed/contacts/key", "the contacts of the list rebuilt from the reference positions",
                     e.what());
  }
  if (w.contacts.size() != rec.size())
    throw InputError(path, "/pilebed/contacts/key",
                     std::to_string(w.contacts.size()) + " contacts (the list rebuilt from the reference positions)",
                     std::to_string(rec.size()));
}

}  // namespace

// ---- public ---------------------------------------------------------------------------------------------

void write_checkpoint(const std::string& path, const World& w, const Provenance& prov, const StageState& state) {
  if (prov.stage.empty()) throw Error(path + ": a checkpoint needs a stage name in its provenance");
  h5::AtomicFile out(path);
  {
    const h5::File& f = out.file();
    ckpt::write_root_attrs(f, prov);
    ckpt::write_h5md_meta(f);
    const ckpt::Order o = ckpt::file_order(w);
    ckpt::write_particles(f, w, o);
    ckpt::write_observables(f, w);
    ckpt::write_parameters(f, w);
    write_module(f, w, o, state);
    // Digests last: every object of the module, then the root (its attributes and members).
    h5::seal_tree(f.open_group("pilebed"));
    f.write_attr(h5::kDigestAttr, f.content_digest());
  }
  out.commit();
}

Checkpoint read_checkpoint(const std::string& path, const std::string& expected_stage, bool allow_partial) {
  // Every byte against the seal before HDF5 reads any (results_schema/checkpoint.md).
  const h5::Seal seal = h5::check_seal(path, "/pilebed");
  h5::File f = h5::File::open_read(path);
  Checkpoint ck;
  ck.provenance = ckpt::check_header(f, path, seal);
  const Group m = open_module(f, path, ck.provenance, expected_stage, allow_partial);

  World& w = ck.world;
  w.params = read_params(m.open_group("params"));
  read_materials(m.open_group("materials"), w);
  read_bodies_and_elements(m, w);
  read_walls(m, w);
  const Group k = m.open_group("contacts");
  const std::vector<ContactRecord> rec = read_contact_records(k);
  const Counters counters = read_counters(m.open_group("counters"), w);
  const Retired retired = read_ledger(m.open_group("ledger"), w);
  ck.state = read_stage(m, path);

  // Everything is read; now make the hot state consistent and the contact list current.
  w.sync_elements();
  restore_list(w, rec, k, counters.list_valid, path);
  w.list_valid = counters.list_valid;
  w.forces_valid = counters.forces_valid;
  w.seg_ref_disp = counters.seg_ref_disp;
  w.retired_visc = retired.visc;
  w.retired_fric = retired.fric;
  w.retired_w = retired.w;
  return ck;
}

}  // namespace pilebed
