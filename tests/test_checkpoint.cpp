// Checkpoints (SPEC §5, §7): a restored World continues bit for bit; the file holds exactly the paths
// results_schema/checkpoint.md documents; bad files get an InputError naming file and path; a run
// killed with SIGKILL at random moments never leaves an unreadable file under a final name and,
// resumed, ends in the state of the uninterrupted run.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "core/io/checkpoint.hpp"
#include "core/base/error.hpp"
#include "core/io/h5.hpp"
#include "core/model/json_read.hpp"
#include "core/base/progress.hpp"
#include "core/phases/run_loop.hpp"
#include "scenes.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif

extern char** environ;

using namespace pilebed;
using namespace pilebed::testing;
namespace fs = std::filesystem;

namespace {

// One OpenMP thread while a test runs: results do not depend on the count (the engine tests check
// that, and the kill test resumes on another count), and on a shared machine spinning worker threads
// only slow the suite down.
struct OneThread {
  int prev = omp_get_max_threads();
  OneThread() { omp_set_num_threads(1); }
  ~OneThread() { omp_set_num_threads(prev); }
};

// Soft enough that the bed settles in a few thousand steps of 1e-4 s, damped enough that it does.
const ContactParams kSoil = law(1e7, 2.5e6, 2000, 500, 0.5);

// A small bed with every kind of thing a checkpoint carries: discs and two-disc clumps (dynamic),
// a fixed boundary circle, three planes; a tight skin and frequent re-sorts, so that rebuilds,
// history hand-over and slot permutations all happen within a few hundred steps.
World base_scene() {
  World w = dense_bed(12, 10, 0.04, 0.05, 2640, kSoil, 1e-4, true, 11);
  w.params.skin = 5e-4;
  w.params.resort_every = 3;
  add_disc(w, 0.5, -0.04, 0.05, 2640, BodyKind::Fixed);  // sticks 1 cm out of the floor
  return w;
}

// A kinematic pipe (two capsule walls D apart, tips at the bottom) just above the bed, driven down.
void add_pile(World& w, double vy) {
  // The bed's top under the pile, from the bodies (the element copies are stale before a first step).
  double top = 0;
  for (std::size_t b = 0; b < w.n_bodies(); ++b)
    for (int k = w.belem0[b]; k < w.belem0[b] + w.belemn[b]; ++k) {
      const double x = w.bx[b] + w.bc[b] * w.el_offset_x[k] - w.bs[b] * w.el_offset_y[k];
      if (std::fabs(x - 0.6) < 0.25)
        top = std::max(top, w.by[b] + w.bs[b] * w.el_offset_x[k] + w.bc[b] * w.el_offset_y[k] + w.el[k].r);
    }
  const int body = w.add_body(BodyKind::Kinematic, 0.6, top + 0.012 + 0.4, 0, 0, 0, {}, {}, {}, {});
  for (int side = 0; side < 2; ++side) {
    Segment s;
    s.body = body;
    s.end_ax = side ? 0.15 : -0.15;
    s.end_bx = s.end_ax;
    s.end_ay = 0;
    s.end_by = -0.4;
    s.half_t = 0.011;
    s.pile = 0;
    s.inner_left = side == 1;
    w.add_segment(s);
  }
  w.bvy[w.body_slot[body]] = vy;
  w.bpile[w.body_slot[body]] = 0;
}

// The round-trip world: settled, then a pile added and driven in for a while.
World driven_scene() {
  World w = base_scene();
  advance(w, 2000);
  add_pile(w, -2.0);
  advance(w, 400);
  return w;
}

// ---- exact comparison -----------------------------------------------------------------------------------

bool same(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// Every body's state by stable id, bit for bit; the message names the first difference.
::testing::AssertionResult same_bodies(const World& a, const World& b) {
  if (a.n_bodies() != b.n_bodies()) return ::testing::AssertionFailure() << "body counts differ";
  const char* names[] = {"x", "y", "theta", "cos", "sin", "vx", "vy", "w", "fx", "fy", "torque"};
  for (std::size_t id = 0; id < a.n_bodies(); ++id) {
    const int sa = a.body_slot[id], sb = b.body_slot[id];
    const double va[] = {a.bx[sa], a.by[sa], a.bth[sa], a.bc[sa], a.bs[sa], a.bvx[sa], a.bvy[sa], a.bw[sa],
                         a.bfx[sa], a.bfy[sa], a.btq[sa]};
    const double vb[] = {b.bx[sb], b.by[sb], b.bth[sb], b.bc[sb], b.bs[sb], b.bvx[sb], b.bvy[sb], b.bw[sb],
                         b.bfx[sb], b.bfy[sb], b.btq[sb]};
    for (int f = 0; f < 11; ++f)
      if (!same(va[f], vb[f]))
        return ::testing::AssertionFailure() << "body " << id << " " << names[f] << ": " << std::hexfloat << va[f]
                                             << " vs " << vb[f];
  }
  return ::testing::AssertionSuccess();
}

::testing::AssertionResult same_contacts(const World& a, const World& b) {
  const auto ra = a.contact_records(), rb = b.contact_records();
  if (ra.size() != rb.size()) return ::testing::AssertionFailure() << ra.size() << " vs " << rb.size() << " contacts";
  for (std::size_t i = 0; i < ra.size(); ++i)
    if (std::memcmp(&ra[i], &rb[i], sizeof(ContactRecord)) != 0)
      return ::testing::AssertionFailure() << "contact record " << i << " (key " << ra[i].key << ") differs";
  return ::testing::AssertionSuccess();
}

// Ledger after a fresh evaluation (on copies: evaluating writes the ledger), and the counters.
::testing::AssertionResult same_books(const World& a0, const World& b0) {
  World a = a0, b = b0;
  evaluate_ledger(a);
  evaluate_ledger(b);
  if (std::memcmp(&a.ledger, &b.ledger, sizeof(Ledger)) != 0) return ::testing::AssertionFailure() << "ledgers differ";
  if (a.step != b.step || !same(a.time, b.time) || a.n_rebuilds != b.n_rebuilds)
    return ::testing::AssertionFailure() << "step/time/rebuild counters differ";
  if (!same(a.retired_visc, b.retired_visc) || !same(a.retired_fric, b.retired_fric) || !same(a.retired_w, b.retired_w))
    return ::testing::AssertionFailure() << "retired books differ";
  return ::testing::AssertionSuccess();
}

// Every World member a step reads, compared by stable id right after a restore: the behavioural
// comparisons above can miss a member that only matters in rare steps (a skin bound, a counter).
::testing::AssertionResult same_members(const World& a, const World& b) {
  auto fail = [](const std::string& what) { return ::testing::AssertionFailure() << what << " differs"; };
  const SimParams &p = a.params, &q = b.params;
  if (!same(p.dt, q.dt) || !same(p.gx, q.gx) || !same(p.gy, q.gy) || !same(p.skin, q.skin) ||
      !same(p.dt_safety, q.dt_safety) || p.allow_unstable_dt != q.allow_unstable_dt ||
      !same(p.max_overlap_ratio, q.max_overlap_ratio) || !same(p.max_energy_err, q.max_energy_err) ||
      !same(p.energy_err_floor, q.energy_err_floor) || p.resort_every != q.resort_every ||
      p.guard_every != q.guard_every)
    return fail("params");
  if (a.n_mat != b.n_mat || a.pair_table.size() != b.pair_table.size() ||
      std::memcmp(a.pair_table.data(), b.pair_table.data(), a.pair_table.size() * sizeof(ContactParams)) != 0)
    return fail("pair table");
  if (a.n_bodies() != b.n_bodies() || a.n_elements() != b.n_elements()) return fail("sizes");
  for (std::size_t id = 0; id < a.n_bodies(); ++id) {
    const int x = a.body_slot[id], y = b.body_slot[id];
    const double da[] = {a.bm[x], a.bI[x], a.binvm[x], a.binvI[x]}, db[] = {b.bm[y], b.bI[y], b.binvm[y], b.binvI[y]};
    if (std::memcmp(da, db, sizeof da) != 0 || a.bkind[x] != b.bkind[y] || a.bpile[x] != b.bpile[y] ||
        a.belemn[x] != b.belemn[y])
      return fail("body " + std::to_string(id));
    for (int k = 0; k < a.belemn[x]; ++k) {
      const int ka = a.belem0[x] + k, kb = b.belem0[y] + k;
      // (The element copies of the body state, el[].x etc., are derived: the next step recomputes them.)
      const double ea[] = {a.el_offset_x[ka], a.el_offset_y[ka], a.xref[ka], a.yref[ka], a.el[ka].r};
      const double eb[] = {b.el_offset_x[kb], b.el_offset_y[kb], b.xref[kb], b.yref[kb], b.el[kb].r};
      if (a.eid[ka] != b.eid[kb] || std::memcmp(ea, eb, sizeof ea) != 0 || a.el[ka].mat != b.el[kb].mat ||
          a.el[ka].driven != b.el[kb].driven)
        return fail("element " + std::to_string(a.eid[ka]));
    }
  }
  if (a.segs.size() != b.segs.size() || a.planes.size() != b.planes.size()) return fail("wall counts");
  for (std::size_t i = 0; i < a.segs.size(); ++i) {
    const Segment &s = a.segs[i], &t = b.segs[i];
    // world_*: derived, not stored
    const double da[] = {s.end_ax, s.end_ay, s.end_bx, s.end_by, s.half_t, a.seg_refx[i], a.seg_refy[i]};
    const double db[] = {t.end_ax, t.end_ay, t.end_bx, t.end_by, t.half_t, b.seg_refx[i], b.seg_refy[i]};
    if (s.id != t.id || s.body != t.body || s.mat != t.mat || s.pile != t.pile || s.tip_at_b != t.tip_at_b ||
        s.inner_left != t.inner_left || s.feature_override != t.feature_override || std::memcmp(da, db, sizeof da) != 0)
      return fail("segment " + std::to_string(i));
  }
  for (std::size_t i = 0; i < a.planes.size(); ++i) {
    const Plane &s = a.planes[i], &t = b.planes[i];
    if (s.id != t.id || s.mat != t.mat || !same(s.px, t.px) || !same(s.py, t.py) || !same(s.nx, t.nx) ||
        !same(s.ny, t.ny))
      return fail("plane " + std::to_string(i));
  }
  const double ca[] = {a.time, a.seg_ref_disp, a.retired_visc, a.retired_fric, a.retired_w,
                       a.ledger_ref_visc, a.ledger_ref_fric, a.ledger_ref_w};
  const double cb[] = {b.time, b.seg_ref_disp, b.retired_visc, b.retired_fric, b.retired_w,
                       b.ledger_ref_visc, b.ledger_ref_fric, b.ledger_ref_w};
  if (a.step != b.step || a.n_rebuilds != b.n_rebuilds || a.list_valid != b.list_valid ||
      a.forces_valid != b.forces_valid || a.ledger_set != b.ledger_set || std::memcmp(ca, cb, sizeof ca) != 0)
    return fail("counters and books");
  if (std::memcmp(&a.ledger, &b.ledger, sizeof(Ledger)) != 0) return fail("stored ledger");
  if (a.n_cc != b.n_cc || a.n_cs != b.n_cs || a.n_cp != b.n_cp) return fail("contact ranges");
  return same_contacts(a, b);
}

void expect_same_world(const World& a, const World& b) {
  EXPECT_TRUE(same_bodies(a, b));
  EXPECT_TRUE(same_contacts(a, b));
  EXPECT_TRUE(same_books(a, b));
}

// ---- files ------------------------------------------------------------------------------------------------

class TempDir {
 public:
  TempDir() {
    std::string tmpl = ::testing::TempDir() + "pilebed_ckpt_XXXXXX";
    if (!::mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  std::string operator/(const std::string& name) const { return (fs::path(path_) / name).string(); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

StageState sample_state() {
  StageState st;
  st.meta = {{"case", "unit test"}, {"speed", 1.0}, {"piles", {0}}};
  st.series["tip_force"] = {0.0, 1.5, -2.25, 1e300};
  st.series["empty"] = {};
  return st;
}

Provenance test_provenance(const std::string& stage = "install") {
  return make_provenance(stage, "scene:abc", "xxh64:0123456789abcdef", 42);
}

std::string read_all(const std::string& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

void copy_file(const std::string& from, const std::string& to) {
  fs::copy_file(from, to, fs::copy_options::overwrite_existing);
}

// Expects read_checkpoint to throw an InputError whose message contains every fragment.
void expect_refused(const std::string& path, const std::vector<std::string>& fragments,
                    const std::string& stage = "install", bool allow_partial = false) {
  try {
    read_checkpoint(path, stage, allow_partial);
    ADD_FAILURE() << path << ": read without error";
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(path), std::string::npos) << m;
    for (const std::string& f : fragments) EXPECT_NE(m.find(f), std::string::npos) << "'" << f << "' not in: " << m;
  } catch (const std::exception& e) {
    ADD_FAILURE() << path << ": not an InputError: " << e.what();
  }
}

}  // namespace

// ===========================================================================================================
// Round trips
// ===========================================================================================================

TEST(Checkpoint, RestoredWorldContinuesBitForBit) {
  const OneThread one;
  World w = driven_scene();
  // The test means something only if slots were permuted and the pile is in contact.
  bool permuted = false;
  for (std::size_t s = 0; s < w.n_bodies(); ++s) permuted |= w.bid[s] != static_cast<int>(s);
  ASSERT_TRUE(permuted) << "no re-sort happened: the slot-order independence is not exercised";

  TempDir dir;
  const std::string path = dir / "installed.h5";
  write_checkpoint(path, w, test_provenance(), sample_state());
  Checkpoint c = read_checkpoint(path, "install");
  World& r = c.world;
  EXPECT_TRUE(same_members(w, r));
  expect_same_world(w, r);

  // Over the continuation, every kind of contact must have carried force at some step.
  std::size_t wall_touch = 0, fixed_touch = 0, plane_touch = 0;
  advance(w, 500, [&](const World& v) {
    for (std::size_t k = 0; k < v.contacts.size(); ++k) {
      if (!contact_geometry(v, k).touching) continue;
      if (k >= v.n_cc + v.n_cs) ++plane_touch;
      else if (k >= v.n_cc) ++wall_touch;
      else if (v.el[v.contacts[k].b].driven || v.el[v.contacts[k].a].driven) ++fixed_touch;
    }
  });
  advance(r, 500);
  expect_same_world(w, r);
  EXPECT_GT(wall_touch, 0u) << "the pile never touched the soil";
  EXPECT_GT(plane_touch, 0u);
  EXPECT_GT(fixed_touch, 0u) << "the fixed circle never touched the soil";
}

TEST(Checkpoint, StaleListAndUnsetForcesRoundTrip) {
  const OneThread one;
  // Added bodies invalidate the list and the forces: the next step rebuilds, carrying the old history
  // over by key and retiring the rest. The restored world must do exactly the same.
  World w = base_scene();
  advance(w, 1500);
  add_disc(w, 0.3, 1.2, 0.045, 2640);
  add_pile(w, -1.0);
  ASSERT_FALSE(w.list_valid);
  ASSERT_FALSE(w.forces_valid);
  ASSERT_GT(w.contacts.size(), 0u);

  TempDir dir;
  write_checkpoint(dir / "a.h5", w, test_provenance(), {});
  Checkpoint c = read_checkpoint(dir / "a.h5", "install");
  EXPECT_FALSE(c.world.list_valid);
  EXPECT_FALSE(c.world.forces_valid);
  EXPECT_TRUE(same_contacts(w, c.world));
  EXPECT_TRUE(same_members(w, c.world));
  advance(w, 500);
  advance(c.world, 500);
  expect_same_world(w, c.world);
}

TEST(Checkpoint, UnpreparedWorldRoundTrips) {
  const OneThread one;
  World w = base_scene();
  TempDir dir;
  write_checkpoint(dir / "a.h5", w, test_provenance("deposit"), {});
  Checkpoint c = read_checkpoint(dir / "a.h5", "deposit");
  advance(w, 300);
  advance(c.world, 300);
  expect_same_world(w, c.world);
}

TEST(Checkpoint, ProvenanceAndStageStateRoundTrip) {
  World w = base_scene();
  TempDir dir;
  Provenance p = test_provenance();
  p.threads = 3;
  p.created.clear();
  const StageState st = sample_state();
  write_checkpoint(dir / "a.h5", w, p, st);
  const Checkpoint c = read_checkpoint(dir / "a.h5", "");
  EXPECT_EQ(c.provenance.file_type, "pilebed checkpoint");
  EXPECT_EQ(c.provenance.schema_version, kCheckpointSchemaVersion);
  EXPECT_EQ(c.provenance.stage, "install");
  EXPECT_EQ(c.provenance.scene_digest, p.scene_digest);
  EXPECT_EQ(c.provenance.parent_digest, p.parent_digest);
  EXPECT_EQ(c.provenance.seed, 42u);
  EXPECT_EQ(c.provenance.threads, 3);
  EXPECT_FALSE(c.provenance.partial);
  EXPECT_FALSE(c.provenance.program_version.empty());
  EXPECT_FALSE(c.provenance.git_revision.empty());
  EXPECT_TRUE(std::regex_match(c.provenance.created, std::regex(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)")))
      << c.provenance.created;
  EXPECT_EQ(c.state.meta, st.meta);
  ASSERT_EQ(c.state.series.size(), st.series.size());
  for (const auto& [name, v] : st.series) {
    ASSERT_EQ(c.state.series.at(name).size(), v.size()) << name;
    if (!v.empty()) {
      EXPECT_EQ(std::memcmp(c.state.series.at(name).data(), v.data(), v.size() * sizeof(double)), 0);
    }
  }
  EXPECT_EQ(read_provenance(dir / "a.h5").stage, "install");

  StageState bad;
  bad.series["a/b"] = {1};
  EXPECT_THROW(write_checkpoint(dir / "b.h5", w, p, bad), Error);
  EXPECT_FALSE(fs::exists(dir / "b.h5"));
}

TEST(Checkpoint, ViewsDescribeTheState) {
  const OneThread one;
  World w = driven_scene();
  TempDir dir;
  const std::string path = dir / "v.h5";
  write_checkpoint(path, w, test_provenance(), {});
  const h5::File f = h5::File::open_read(path);
  const std::int64_t ne = static_cast<std::int64_t>(w.n_elements());
  const auto pos = f.open_group("particles/soil/position").read<double>("value", {1, ne, 2});
  const auto ids = f.open_group("particles/soil").read<std::int32_t>("id", {ne});
  for (std::int64_t i = 0; i < ne; ++i) {
    const ElemHot& e = w.el[w.elem_slot[ids[i]]];
    EXPECT_DOUBLE_EQ(pos[2 * i], e.x);
    EXPECT_DOUBLE_EQ(pos[2 * i + 1], e.y);
  }
  std::size_t touching = 0;
  for (std::size_t k = 0; k < w.contacts.size(); ++k) touching += contact_geometry(w, k).touching;
  const auto force = f.open_group("pilebed/contacts").read<double>("line_force", {h5::kAny});
  EXPECT_EQ(force.size(), touching);

  // The sidecar: every HDF reference names a dataset of the file with the stated dimensions.
  const std::string x = write_xdmf(path);
  EXPECT_EQ(x, dir / "v.xdmf");
  const std::string xml = read_all(x);
  for (const char* must : {"Polyvertex", "Polyline", "contact_forces", "walls", "radius", "velocity"})
    EXPECT_NE(xml.find(must), std::string::npos) << must;
  const std::regex item(R"re(<DataItem Dimensions="([0-9 ]+)" NumberType="\w+" Precision="\d" Format="HDF">([^:<]+):([^<]+)</DataItem>)re");
  int n = 0;
  for (auto it = std::sregex_iterator(xml.begin(), xml.end(), item); it != std::sregex_iterator(); ++it, ++n) {
    EXPECT_EQ((*it)[2].str(), "v.h5");
    const std::string ds = (*it)[3].str();
    const std::string parent = ds.substr(0, ds.rfind('/')), leaf = ds.substr(ds.rfind('/') + 1);
    const h5::Shape s = f.open_group(parent.substr(1)).shape(leaf);
    std::string dims;
    for (std::size_t i = 0; i < s.size(); ++i) dims += (i ? " " : "") + std::to_string(s[i]);
    EXPECT_EQ((*it)[1].str(), dims) << ds;
  }
  EXPECT_GE(n, 14);
}

// ===========================================================================================================
// The schema page and the file agree
// ===========================================================================================================

namespace {

// Paths of the schema page's tables: the first cell of a row, in backticks, starting with '/'.
// "{a,b}" expands to one path per alternative; "<name>" matches any one name.
std::vector<std::string> documented_paths(const std::string& md) {
  std::vector<std::string> out;
  std::istringstream in(md);
  std::string line;
  const std::regex row(R"(^\|\s*`(/[^`]*)`\s*\|)");
  while (std::getline(in, line)) {
    std::smatch m;
    if (!std::regex_search(line, m, row)) continue;
    std::vector<std::string> todo{m[1].str()};
    while (!todo.empty()) {
      const std::string p = todo.back();
      todo.pop_back();
      const std::size_t a = p.find('{');
      if (a == std::string::npos) {
        out.push_back(p);
        continue;
      }
      const std::size_t b = p.find('}', a);
      std::istringstream alts(p.substr(a + 1, b - a - 1));
      std::string alt;
      while (std::getline(alts, alt, ',')) todo.push_back(p.substr(0, a) + alt + p.substr(b + 1));
    }
  }
  return out;
}

std::regex path_pattern(const std::string& doc) {
  std::string re;
  for (std::size_t i = 0; i < doc.size(); ++i) {
    const char c = doc[i];
    if (c == '<') {
      i = doc.find('>', i);
      re += "[^/@]+";
    } else if (std::strchr(".^$|()[]*+?\\", c)) {
      re += '\\';
      re += c;
    } else {
      re += c;
    }
  }
  return std::regex(re);
}

}  // namespace

TEST(Checkpoint, FileMatchesTheSchemaPage) {
  const OneThread one;
  const std::string page = std::string(PILEBED_SOURCE_DIR) + "/results_schema/checkpoint.md";
  const std::string md = read_all(page);
  ASSERT_FALSE(md.empty()) << "cannot read " << page;
  const std::vector<std::string> doc = documented_paths(md);
  ASSERT_GT(doc.size(), 100u);

  World w = driven_scene();
  TempDir dir;
  write_checkpoint(dir / "s.h5", w, test_provenance(), sample_state());
  std::vector<std::string> have = h5::File::open_read(dir / "s.h5").list_contents();
  // The paths a table of linear pairs leaves out (each pair's law, the other laws' fields): from the same
  // scene with one pair under the Hertz law.
  std::vector<ContactParams> table = w.pair_table;
  table[0].law = ContactLaw::hertz;
  table[0].E = 1e8;
  table[0].en = 0.5;
  w.set_materials(w.n_mat, table);
  write_checkpoint(dir / "h.h5", w, test_provenance(), sample_state());
  for (const std::string& p : h5::File::open_read(dir / "h.h5").list_contents())
    if (std::find(have.begin(), have.end(), p) == have.end()) have.push_back(p);

  std::vector<std::regex> pats;
  for (const std::string& d : doc) pats.push_back(path_pattern(d));
  for (const std::string& p : have) {
    bool ok = false;
    for (const std::regex& r : pats) ok = ok || std::regex_match(p, r);
    EXPECT_TRUE(ok) << p << " is in the file but not in results_schema/checkpoint.md";
  }
  for (std::size_t i = 0; i < doc.size(); ++i) {
    bool ok = false;
    for (const std::string& p : have) ok = ok || std::regex_match(p, pats[i]);
    EXPECT_TRUE(ok) << doc[i] << " is documented but not in the file";
  }
  const std::string ver = "schema version " + std::to_string(kCheckpointSchemaVersion);
  EXPECT_NE(md.find(ver), std::string::npos) << "the page's title must name " << ver;
}

// ===========================================================================================================
// Bad input: one InputError naming the file and the path
// ===========================================================================================================

class BadCheckpoint : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const OneThread one;
    dir_ = new TempDir;
    World w = base_scene();
    advance(w, 200);
    write_checkpoint(*dir_ / "good.h5", w, test_provenance(), sample_state());
  }
  static void TearDownTestSuite() {
    delete dir_;
    dir_ = nullptr;
  }
  // A copy of the good file to damage.
  static std::string copy(const std::string& name) {
    const std::string p = *dir_ / name;
    copy_file(*dir_ / "good.h5", p);
    return p;
  }
  static TempDir* dir_;
};
TempDir* BadCheckpoint::dir_ = nullptr;

// Fresh content digests for a file changed on purpose (and, once it is closed, h5::reseal_file for a
// fresh seal): an intact file with wrong content, which the reader's own checks must refuse (damage is
// the seal's and the digests' part, tested below).
void reseal(const h5::File& f) {
  h5::seal_tree(f.open_group("pilebed"));
  f.write_attr(h5::kDigestAttr, f.content_digest());
}

// Where `needle` first occurs in `hay` (npos if nowhere).
std::size_t find_bytes(const std::string& hay, const void* needle, std::size_t n) {
  return hay.find(std::string(static_cast<const char*>(needle), n));
}

TEST_F(BadCheckpoint, MissingFile) { expect_refused(*dir_ / "nothing.h5", {"expected an existing HDF5 file"}); }

TEST_F(BadCheckpoint, NotHdf5) {
  const std::string p = *dir_ / "text.h5";
  std::ofstream(p) << "step,x,y\n0,1,2\n";
  expect_refused(p, {"expected an HDF5 file", "not HDF5"});
}

TEST_F(BadCheckpoint, HdfFromAnotherProgram) {
  const std::string p = *dir_ / "foreign.h5";
  {
    h5::File f = h5::File::create(p);
    f.write("data", std::vector<double>{1, 2, 3});
    f.close();
  }
  expect_refused(p, {"/@file_type", "pilebed checkpoint", "not a pilebed checkpoint"});
  {
    h5::File f = h5::File::open_rw(p);
    f.write_attr("file_type", std::string("pilebed shapes"));
    f.close();
  }
  expect_refused(p, {"/@file_type", "\"pilebed shapes\""});
}

TEST_F(BadCheckpoint, NewerAndInvalidSchemaVersion) {
  const std::string p = copy("newer.h5");
  {
    h5::File f = h5::File::open_rw(p);
    f.write_attr("schema_version", std::int32_t{kCheckpointSchemaVersion + 1});
    f.close();
  }
  h5::reseal_file(p);
  expect_refused(p, {"/@schema_version", std::to_string(kCheckpointSchemaVersion + 1), "newer"});
  {
    h5::File f = h5::File::open_rw(p);
    f.write_attr("schema_version", std::int32_t{0});
    f.close();
  }
  h5::reseal_file(p);
  expect_refused(p, {"/@schema_version"});
  {
    h5::File f = h5::File::open_rw(p);
    f.write_attr("schema_version", std::int32_t{1});
    f.close();
  }
  h5::reseal_file(p);
  expect_refused(p, {"/@schema_version", "got 1", "before restart digests", "again"});
}

// Damage that HDF5 cannot see (a small dataset is stored without a checksum): 16 and 64 bytes of
// /pilebed/bodies/x inverted, one bit of it flipped, an attribute's value changed, a member removed
// without new digests. Each is refused before anything is used, naming the object.
TEST_F(BadCheckpoint, DamagedBytesAreRefusedNamingTheObject) {
  const std::string good = *dir_ / "good.h5";
  const World w = read_checkpoint(good, "install").world;
  ASSERT_LT(w.n_bodies() * sizeof(double), h5::kChunkThreshold) << "the test needs a contiguous dataset";
  const std::string bytes = read_all(good);
  const std::size_t at = find_bytes(bytes, w.bx.data(), w.n_bodies() * sizeof(double));
  ASSERT_NE(at, std::string::npos) << "the body x values are not stored as they are";
  ASSERT_EQ(find_bytes(bytes.substr(at + 1), w.bx.data(), w.n_bodies() * sizeof(double)), std::string::npos);
  for (const std::size_t n : {std::size_t{64}, std::size_t{16}, std::size_t{0}}) {
    std::string damaged = bytes;
    if (n == 0) damaged[at + 13] = static_cast<char>(damaged[at + 13] ^ 0x10);  // one bit of one mantissa
    for (std::size_t i = 0; i < n; ++i) damaged[at + 8 + i] = static_cast<char>(~damaged[at + 8 + i]);
    const std::string p = *dir_ / "damaged.h5";
    std::ofstream(p, std::ios::binary).write(damaged.data(), static_cast<std::streamsize>(damaged.size()));
    expect_refused(p, {"/pilebed/bodies/x", "damaged"});
  }
  const std::string q = copy("attr_damaged.h5");
  h5::File::open_rw(q).open_group("pilebed/counters").write_attr("step", std::int64_t{w.step + 1});
  expect_refused(q, {"/pilebed/counters", "damaged"});
  const std::string r = copy("removed.h5");
  h5::File::open_rw(r).open_group("pilebed/stage/series").remove(
      h5::File::open_read(good).open_group("pilebed/stage/series").children().at(0));
  expect_refused(r, {"/pilebed/stage/series", "damaged"});
  const std::string t = copy("root_damaged.h5");
  h5::File::open_rw(t).write_attr("stage", std::string("instal"));
  expect_refused(t, {": /: ", "damaged"});
}

TEST_F(BadCheckpoint, WrongStageNamesBoth) {
  expect_refused(*dir_ / "good.h5", {"/@stage", "'cure'", "'install'"}, "cure");
}

TEST_F(BadCheckpoint, PartialFileIsNotAStageInput) {
  const std::string p = *dir_ / "partial.h5";
  World w = base_scene();
  Provenance pr = test_provenance();
  pr.partial = true;
  write_checkpoint(p, w, pr, {});
  expect_refused(p, {"/@partial", "unfinished", "--resume"});
  EXPECT_NO_THROW(read_checkpoint(p, "install", /*allow_partial=*/true));
}

TEST_F(BadCheckpoint, TruncatedFile) {
  const std::string good = *dir_ / "good.h5";
  const auto size = fs::file_size(good);
  for (const double frac : {0.99, 0.75, 0.5, 0.1}) {
    const std::string p = copy("trunc.h5");
    fs::resize_file(p, static_cast<std::uintmax_t>(frac * static_cast<double>(size)));
    expect_refused(p, {});
  }
  for (const std::uintmax_t n : {0u, 7u, 600u}) {
    const std::string p = copy("trunc.h5");
    fs::resize_file(p, n);
    expect_refused(p, {});
  }
}

TEST_F(BadCheckpoint, MissingDataset) {
  const std::string p = copy("missing.h5");
  {
    h5::File f = h5::File::open_rw(p);
    f.open_group("pilebed/contacts").remove("fs");
    reseal(f);
    f.close();
  }
  h5::reseal_file(p);
  expect_refused(p, {"/pilebed/contacts/fs", "expected a dataset"});
}

// Stage metadata nested deeper than any reader takes (core/model/json_read.hpp), given fresh digests:
// refused by the depth bound, naming the dataset and the depth, before a tree is built. At the bound it
// is read back as written.
TEST_F(BadCheckpoint, DeeplyNestedStageMetaIsRefusedNamingTheDepth) {
  const auto meta_nested = [&](const std::string& name, std::size_t depth) {
    const std::string p = copy(name);
    h5::File f = h5::File::open_rw(p);
    const h5::Group g = f.open_group("pilebed/stage");
    g.remove("meta");
    // One level is the object itself, the rest arrays: {"x":[[...[1]...]]}.
    g.write_string("meta", "{\"x\":" + std::string(depth - 1, '[') + "1" + std::string(depth - 1, ']') + "}");
    reseal(f);
    f.close();
    h5::reseal_file(p);
    return p;
  };
  expect_refused(meta_nested("deep.h5", 300000), {"/pilebed/stage/meta", "300000 levels", "at most 64 levels"});
  expect_refused(meta_nested("over.h5", kMaxJsonDepth + 1), {"/pilebed/stage/meta", "65 levels", "byte 69"});
  EXPECT_EQ(json_depth(read_checkpoint(meta_nested("at.h5", kMaxJsonDepth), "install").state.meta), kMaxJsonDepth);
}

TEST_F(BadCheckpoint, ShapeAndTypeMismatch) {
  const std::int64_t nb = static_cast<std::int64_t>(read_checkpoint(*dir_ / "good.h5", "install").world.n_bodies());
  const std::string p = copy("shape.h5");
  {
    h5::File f = h5::File::open_rw(p);
    const h5::Group b = f.open_group("pilebed/bodies");
    b.remove("vx");
    b.write("vx", std::vector<double>(static_cast<std::size_t>(nb - 1), 0.0));
    reseal(f);
    f.close();
  }
  h5::reseal_file(p);
  expect_refused(p, {"/pilebed/bodies/vx", "expected shape [" + std::to_string(nb) + "]",
                     "got shape [" + std::to_string(nb - 1) + "]"});
  const std::string q = copy("type.h5");
  {
    h5::File f = h5::File::open_rw(q);
    const h5::Group b = f.open_group("pilebed/bodies");
    b.remove("x");
    b.write("x", std::vector<std::int32_t>(static_cast<std::size_t>(nb), 0));
    reseal(f);
    f.close();
  }
  h5::reseal_file(q);
  expect_refused(q, {"/pilebed/bodies/x", "float64", "int32"});
  const std::string r = copy("attr.h5");
  {
    h5::File f = h5::File::open_rw(r);
    f.open_group("pilebed/counters").write_attr("step", 1.5);
    reseal(f);
    f.close();
  }
  h5::reseal_file(r);
  expect_refused(r, {"/pilebed/counters@step", "int64"});
}

TEST_F(BadCheckpoint, ContactsThatDoNotBelongToTheState) {
  const std::string p = copy("contacts.h5");
  {
    h5::File f = h5::File::open_rw(p);
    const h5::Group e = f.open_group("pilebed/elements");
    auto x = e.read<double>("xref", {h5::kAny});
    for (double& v : x) v += 10.0;  // the list rebuilt from these no longer has the saved contacts
    e.remove("xref");
    e.write("xref", x);
    reseal(f);
    f.close();
  }
  h5::reseal_file(p);
  expect_refused(p, {"/pilebed/contacts/key"});
}

TEST(CheckpointOutput, MissingFolderIsRefusedBeforeAnyWork) {
  World w = base_scene();
  TempDir dir;
  const std::string out = dir / "no/such/folder/bed.h5";
  try {
    write_checkpoint(out, w, test_provenance(), {});
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("does not exist"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(out), std::string::npos) << e.what();
  }
  RunOptions opt;
  opt.total_steps = 10;
  opt.checkpoint_every_steps = 1;
  opt.checkpoint_path = out;
  opt.progress = [](const RunProgress&) {};
  StageState st;
  EXPECT_THROW(run_steps(w, opt, st, test_provenance()), InputError);
  EXPECT_EQ(w.step, 0) << "steps were taken before the output path was checked";
  EXPECT_THROW(h5::check_output_path(dir.path()), InputError);  // a folder, not a file name
  if (::geteuid() != 0) {  // root writes anywhere
    const std::string ro = dir / "ro";
    fs::create_directory(ro);
    fs::permissions(ro, fs::perms::owner_read | fs::perms::owner_exec);
    EXPECT_THROW(write_checkpoint(ro + "/x.h5", w, test_provenance(), {}), InputError);
    fs::permissions(ro, fs::perms::owner_all);
  }
}

TEST(CheckpointOutput, AbandonedWriteLeavesTheOldFileAndNoTemporary) {
  TempDir dir;
  const std::string p = dir / "bed.h5";
  World w = base_scene();
  write_checkpoint(p, w, test_provenance(), {});
  const std::string before = digest_file(p);
  {
    h5::AtomicFile a(p);
    a.file().write("half", std::vector<double>(1000, 1.0));
    // destroyed without commit, as when an exception unwinds a writer
  }
  EXPECT_EQ(digest_file(p), before);
  for (const auto& e : fs::directory_iterator(dir.path()))
    EXPECT_EQ(e.path().filename().string(), "bed.h5") << "left behind: " << e.path();

  // A temporary file of a process that no longer runs is cleared by the next writer of that name.
  pid_t pid = 0;
  char arg0[] = "true";
  char* argv[] = {arg0, nullptr};
  ASSERT_EQ(::posix_spawnp(&pid, "true", nullptr, nullptr, argv, environ), 0);
  int status = 0;
  ::waitpid(pid, &status, 0);
  const std::string stale = h5::temp_name_for(p, pid);
  std::ofstream(stale) << "half a file";
  write_checkpoint(p, w, test_provenance(), {});
  EXPECT_FALSE(fs::exists(stale));
  EXPECT_NO_THROW(read_checkpoint(p, "install"));
}

TEST(CheckpointDigest, Xxh64OfBytesAndFiles) {
  // Reference values of XXH64 with seed 0.
  EXPECT_EQ(digest_bytes("", 0), "xxh64:ef46db3751d8e999");
  EXPECT_EQ(digest_bytes("abc", 3), "xxh64:44bc2cf5ad770999");
  const std::string fox = "The quick brown fox jumps over the lazy dog";
  EXPECT_EQ(digest_bytes(fox.data(), fox.size()), "xxh64:0b242d361fda71bc");
  std::string bytes;
  for (int r = 0; r < 3; ++r)
    for (int i = 0; i < 256; ++i) bytes.push_back(static_cast<char>(i));
  bytes += "xyz";
  EXPECT_EQ(digest_bytes(bytes.data(), bytes.size()), "xxh64:e921a1b45bd779f8");

  // A file larger than the read buffer hashes like its bytes.
  std::mt19937_64 rng(3);
  std::string big(3 * (1 << 20) + 17, '\0');
  for (char& c : big) c = static_cast<char>(rng());
  TempDir dir;
  std::ofstream(dir / "big.bin", std::ios::binary).write(big.data(), static_cast<std::streamsize>(big.size()));
  EXPECT_EQ(digest_file(dir / "big.bin"), digest_bytes(big.data(), big.size()));
  EXPECT_THROW(digest_file(dir / "none"), InputError);
}

// ===========================================================================================================
// Rolling checkpoints and resume
// ===========================================================================================================

namespace {

// What a stage records while it runs: here the height of body 0 every 25 steps.
void record(World& w, StageState& st) {
  if (w.step % 25 == 0) {
    st.series["y0"].push_back(w.by[w.body_slot[0]]);
    st.series["step"].push_back(static_cast<double>(w.step));
  }
}

World run_scene() {
  World w = base_scene();
  add_pile(w, -1.0);
  return w;
}

RunOptions quiet(std::int64_t total, std::int64_t every, const std::string& path) {
  RunOptions o;
  o.total_steps = total;
  o.checkpoint_every_steps = every;
  o.checkpoint_path = path;
  o.after_step = record;
  o.progress = [](const RunProgress&) {};
  return o;
}

struct Crash {};

::testing::AssertionResult same_series(const StageState& a, const StageState& b) {
  if (a.series.size() != b.series.size()) return ::testing::AssertionFailure() << "series sets differ";
  for (const auto& [k, v] : a.series) {
    const auto it = b.series.find(k);
    if (it == b.series.end() || it->second.size() != v.size() ||
        (!v.empty() && std::memcmp(v.data(), it->second.data(), v.size() * sizeof(double)) != 0))
      return ::testing::AssertionFailure() << "series " << k << " differs";
  }
  return ::testing::AssertionSuccess();
}

}  // namespace

TEST(RunLoop, ResumedRunEqualsUninterrupted) {
  const OneThread one;
  const std::int64_t n = 1200;
  World ref = run_scene();
  StageState ref_st;
  run_steps(ref, quiet(n, 0, ""), ref_st, test_provenance());

  TempDir dir;
  const std::string roll = dir / "installed.partial.h5";
  double crashed_wall = 0;
  {
    World w = run_scene();
    StageState st;
    RunOptions o = quiet(n, 100, roll);
    o.after_step = [](World& w, StageState& s) {
      record(w, s);
      if (w.step == 350) std::this_thread::sleep_for(std::chrono::milliseconds(200));  // a cost to carry over
      if (w.step == 730) throw Crash{};
    };
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_THROW(run_steps(w, o, st, test_provenance()), Crash);
    crashed_wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  ASSERT_TRUE(fs::exists(roll));
  EXPECT_EQ(read_checkpoint(roll, "install", true).world.step, 700);

  World w = run_scene();
  StageState st;
  const RunResult r = resume_or_start(w, st, test_provenance(), quiet(n, 100, roll), true);
  EXPECT_TRUE(r.resumed);
  // The wall time of the crashed attempt up to its checkpoint at step 700: the pause at step 350 and at
  // most the whole attempt, as the test's own clock measured it.
  EXPECT_GE(r.earlier_wall_s, 0.2);
  EXPECT_LE(r.earlier_wall_s, crashed_wall);
  EXPECT_EQ(r.resumed_at, 700);
  EXPECT_EQ(r.end_step, n);
  EXPECT_EQ(r.checkpoints, 4);  // 800, 900, 1000, 1100
  expect_same_world(ref, w);
  EXPECT_TRUE(same_series(ref_st, st));
  EXPECT_FALSE(st.meta.contains("run_loop"));
  discard_rolling_checkpoint(quiet(n, 100, roll));
  EXPECT_FALSE(fs::exists(roll));

  // Without a hook the loop lets the engine fuse steps; the bodies end the same.
  {
    World v = run_scene();
    StageState sv;
    RunOptions o = quiet(n, 100, dir / "nohook.partial.h5");
    o.after_step = nullptr;
    const RunResult rv = run_steps(v, o, sv, test_provenance());
    EXPECT_EQ(rv.checkpoints, 11);
    EXPECT_TRUE(same_bodies(ref, v));
    EXPECT_EQ(read_checkpoint(dir / "nohook.partial.h5", "install", true).world.step, 1100);
  }

  // Without --resume, or with no rolling file, the run starts from the given world.
  World w2 = run_scene();
  StageState st2;
  EXPECT_FALSE(resume_or_start(w2, st2, test_provenance(), quiet(n, 0, roll), true).resumed);
  expect_same_world(ref, w2);
}

// A hook with a cadence runs on its steps only (every k from its start, and the last), an on_forces hook in
// every step with the step's end positions and forces (what an every-step hook at the boundary reads); the
// stretches between are fused, and the world ends in the bits of a run whose hook runs after every step.
TEST(RunLoop, AHookWithACadenceRunsOnItsStepsAndTheStepsBetweenKeepTheirBits) {
  const OneThread one;
  const std::int64_t n = 250, k = 60;
  // The vertical contact forces summed in list order: what a driving record reads.
  auto sum_fy = [](const World& w) {
    double f = 0;
    for (const ContactForce& c : w.cforce) f += c.fy;
    return f;
  };
  auto hooks = [&sum_fy](RunOptions& o, std::vector<double>& at, std::vector<double>& fy) {
    o.after_step = [&at](World& w, StageState&) { at.push_back(static_cast<double>(w.step)); };
    o.on_forces = [&fy, &sum_fy](const World& w, StageState&) { fy.push_back(sum_fy(w)); };
  };
  World a = run_scene();
  StageState sa;
  const std::int64_t s0 = a.step;
  RunOptions oa = quiet(n, 0, "");
  std::vector<double> at_a, fy_a;
  hooks(oa, at_a, fy_a);
  oa.after_step_every = k;
  oa.after_step_start = s0;
  run_steps(a, oa, sa, test_provenance());

  World b = run_scene();
  StageState sb;
  RunOptions ob = quiet(n, 0, "");
  std::vector<double> at_b, fy_b;
  hooks(ob, at_b, fy_b);  // after every step: nothing fused
  std::vector<double> fy_boundary;
  ob.after_step = [&at_b, &fy_boundary, &sum_fy](World& w, StageState&) {
    at_b.push_back(static_cast<double>(w.step));
    fy_boundary.push_back(sum_fy(w));
  };
  run_steps(b, ob, sb, test_provenance());

  const std::vector<double> expected = {static_cast<double>(s0 + 60), static_cast<double>(s0 + 120),
                                        static_cast<double>(s0 + 180), static_cast<double>(s0 + 240),
                                        static_cast<double>(s0 + 250)};
  EXPECT_EQ(at_a, expected);
  EXPECT_EQ(at_b.size(), static_cast<std::size_t>(n));
  ASSERT_EQ(fy_a.size(), static_cast<std::size_t>(n));  // once in every step
  EXPECT_EQ(fy_a, fy_b);
  EXPECT_EQ(fy_a, fy_boundary);  // inside the step = at its boundary
  EXPECT_NE(fy_a.front(), fy_a.back());  // the force read moves: the comparison can fail
  expect_same_world(a, b);
}

TEST(RunLoop, RefusesTheRollingFileOfAnotherRun) {
  const OneThread one;
  TempDir dir;
  const std::string roll = dir / "x.partial.h5";
  {
    World w = run_scene();
    StageState st;
    RunOptions o = quiet(300, 50, roll);
    o.after_step = [](World& w, StageState&) {
      if (w.step == 120) throw Crash{};
    };
    EXPECT_THROW(run_steps(w, o, st, test_provenance()), Crash);
  }
  World w = run_scene();
  StageState st;
  Provenance other = test_provenance();
  other.parent_digest = "xxh64:ffffffffffffffff";
  try {
    resume_or_start(w, st, other, quiet(300, 50, roll), true);
    ADD_FAILURE() << "resumed another run's checkpoint";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/@parent_digest"), std::string::npos) << e.what();
  }
  EXPECT_THROW(resume_or_start(w, st, test_provenance(), quiet(400, 50, roll), true), InputError);
  EXPECT_THROW(resume_or_start(w, st, test_provenance("cure"), quiet(300, 50, roll), true), InputError);
  EXPECT_EQ(w.step, 0);
}

TEST(Progress, LogModeWritesAFewLinesWithRateAndEta) {
  std::FILE* f = std::tmpfile();
  ASSERT_NE(f, nullptr);
  {
    Progress p("install", 1000, 0, Progress::Mode::Log, f);
    for (int i = 1; i <= 1000; ++i) p.update(i);
    p.finish();
  }
  std::rewind(f);
  std::string text;
  char buf[512];
  while (std::fgets(buf, sizeof buf, f)) text += buf;
  std::fclose(f);
  const auto lines = std::count(text.begin(), text.end(), '\n');
  EXPECT_GE(lines, 10);  // every 10 %
  EXPECT_LE(lines, 12);
  EXPECT_NE(text.find("[install]  50% 500/1000 steps"), std::string::npos) << text;
  EXPECT_NE(text.find("ETA"), std::string::npos);
  EXPECT_EQ(text.find('\r'), std::string::npos);
  EXPECT_EQ(Progress::format_duration(3725), "1:02:05");
  EXPECT_EQ(Progress::format_duration(65), "1:05");
  EXPECT_EQ(Progress::format_duration(-1), "--:--");
}

// ===========================================================================================================
// SIGKILL at random moments
// ===========================================================================================================
//
// The child is this test binary itself, started with fork + exec (never fork alone: OpenMP's threads
// do not survive a fork) and a filter that selects CheckpointKill.Child, which runs only when
// PILEBED_CKPT_CHILD_DIR is set. It steps the scene with a rolling checkpoint every few steps, so
// most of its time is spent writing one and many kills land in the middle of a write.

namespace {

constexpr std::int64_t kKillSteps = 1600;
constexpr std::int64_t kKillEvery = 40;

const char* kChildDir = "PILEBED_CKPT_CHILD_DIR";
const char* kChildName = "PILEBED_CKPT_CHILD_NAME";

struct Child {
  pid_t pid = -1;
};

std::string self_exe() {
  char buf[4096];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0) return "/proc/self/exe";
  buf[n] = '\0';
  return buf;
}

// Everything the child needs is prepared before fork: after it, only exec-safe calls.
Child spawn_child(const std::string& dir, const std::string& name, int threads, const std::string& log) {
  const std::string exe = self_exe();
  std::vector<std::string> env_s;
  for (char** e = environ; *e; ++e) {
    const std::string v = *e;
    if (v.rfind("GTEST_", 0) == 0 || v.rfind("OMP_", 0) == 0 || v.rfind("PILEBED_CKPT_", 0) == 0) continue;
    env_s.push_back(v);
  }
  env_s.push_back(std::string(kChildDir) + "=" + dir);
  env_s.push_back(std::string(kChildName) + "=" + name);
  env_s.push_back("OMP_NUM_THREADS=" + std::to_string(threads));
  env_s.push_back("OMP_WAIT_POLICY=PASSIVE");  // no spinning when the machine is shared
  std::vector<char*> envp;
  for (std::string& s : env_s) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::string a0 = exe, a1 = "--gtest_filter=CheckpointKill.Child", a2 = "--gtest_brief=1";
  char* argv[] = {a0.data(), a1.data(), a2.data(), nullptr};
  Child c;
  c.pid = ::fork();
  if (c.pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (fd >= 0) {
      ::dup2(fd, 1);
      ::dup2(fd, 2);
    }
    ::execve(exe.c_str(), argv, envp.data());
    ::_exit(127);
  }
  return c;
}

int wait_child(const Child& c) {
  int status = 0;
  ::waitpid(c.pid, &status, 0);
  return status;
}

// The child's run, and the parent's reference: one definition, so they cannot drift apart.
RunOptions kill_options(const std::string& rolling) {
  RunOptions o = quiet(kKillSteps, kKillEvery, rolling);
  return o;
}

Provenance kill_provenance() { return make_provenance("killtest", "scene:kill", "xxh64:00000000000000aa", 9); }

}  // namespace

TEST(CheckpointKill, Child) {
  const char* dir = std::getenv(kChildDir);
  const char* name = std::getenv(kChildName);
  if (!dir || !name) GTEST_SKIP() << "the child half of the kill test; runs only when started by it";
  const std::string final_path = (fs::path(dir) / (std::string(name) + ".h5")).string();
  const RunOptions opt = kill_options(rolling_path_for(final_path));
  World w = run_scene();
  StageState st;
  resume_or_start(w, st, kill_provenance(), opt, /*resume=*/true);
  evaluate_ledger(w);
  write_checkpoint(final_path, w, kill_provenance(), st);
  discard_rolling_checkpoint(opt);
}

TEST(CheckpointKill, SigkillAtRandomMomentsNeverCorruptsAndResumesExactly) {
  const OneThread one;
  if (std::getenv(kChildDir)) GTEST_SKIP();
  World ref = run_scene();
  StageState ref_st;
  run_steps(ref, kill_options(""), ref_st, kill_provenance());
  evaluate_ledger(ref);

  TempDir dir;
  using Clock = std::chrono::steady_clock;
  const std::string log = dir / "children.log";

  // One uninterrupted child: it must work, and its duration scales the kill times.
  const Clock::time_point t0 = Clock::now();
  const int st0 = wait_child(spawn_child(dir.path(), "calibrate", 1, log));
  const double full_s = std::chrono::duration<double>(Clock::now() - t0).count();
  ASSERT_TRUE(WIFEXITED(st0) && WEXITSTATUS(st0) == 0) << read_all(log);
  {
    const Checkpoint c = read_checkpoint(dir / "calibrate.h5", "killtest");
    EXPECT_TRUE(same_bodies(ref, c.world));
  }

  std::mt19937_64 rng(20240501);
  const int trials = 24;
  int kills = 0, during_write = 0, resumed_from_rolling = 0, runs = 0;
  for (int t = 0; t < trials; ++t) {
    const std::string name = "trial" + std::to_string(t);
    const std::string final_path = dir / (name + ".h5"), rolling = rolling_path_for(final_path);
    const int n_kills = 1 + t % 3;
    for (int k = 0; k < n_kills && !fs::exists(final_path); ++k) {
      const bool had_rolling = fs::exists(rolling);
      // The first kill anywhere in a full run; later ones within the (shorter) resumed runs.
      std::uniform_real_distribution<double> when(0.02 * full_s, (k == 0 ? 0.95 : 0.6) * full_s);
      const Child c = spawn_child(dir.path(), name, 1, log);
      ++runs;
      resumed_from_rolling += had_rolling;
      std::this_thread::sleep_for(std::chrono::duration<double>(when(rng)));
      ::kill(c.pid, SIGKILL);
      wait_child(c);
      ++kills;
      if (fs::exists(h5::temp_name_for(rolling, c.pid)) || fs::exists(h5::temp_name_for(final_path, c.pid)))
        ++during_write;
      // Whatever is under a final name must be complete.
      for (const std::string& p : {rolling, final_path})
        if (fs::exists(p)) {
          EXPECT_NO_THROW(read_checkpoint(p, "killtest", true)) << name << ": " << p << " unreadable after a kill";
        }
    }
    const bool finished_by_a_kill_victim = fs::exists(final_path);
    if (!finished_by_a_kill_victim) {
      resumed_from_rolling += fs::exists(rolling);
      // Every fourth trial finishes on two threads: a resume need not use the writer's count.
      const int s = wait_child(spawn_child(dir.path(), name, t % 4 == 3 ? 2 : 1, log));
      ++runs;
      ASSERT_TRUE(WIFEXITED(s) && WEXITSTATUS(s) == 0) << name << "\n" << read_all(log);
    }
    const Checkpoint c = read_checkpoint(final_path, "killtest");
    EXPECT_TRUE(same_bodies(ref, c.world)) << name;
    EXPECT_TRUE(same_contacts(ref, c.world)) << name;
    EXPECT_EQ(std::memcmp(&ref.ledger, &c.world.ledger, sizeof(Ledger)), 0) << name;
    EXPECT_TRUE(same_series(ref_st, c.state)) << name;
    // (A child killed between writing its output and removing the rolling file leaves both: legal.)
    if (!finished_by_a_kill_victim) {
      EXPECT_FALSE(fs::exists(rolling)) << name << ": rolling file left after the run";
    }
  }
  std::printf("[ kill test ] %d trials, %d runs, %d SIGKILLs (%d during a checkpoint write), %d resumes from a "
              "rolling checkpoint; full run %.2f s\n",
              trials, runs, kills, during_write, resumed_from_rolling, full_s);
  EXPECT_GE(kills, trials);
  EXPECT_GE(during_write, 1) << "no kill landed during a write: the test did not exercise the atomic rename";
  EXPECT_GE(resumed_from_rolling, trials / 3);
}
