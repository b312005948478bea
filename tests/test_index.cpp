// The results index (core/io/index.hpp): schema, round trips, lineage, the Table 2 views, formatting, and
// what parallel and killed writers may and may not do to the file.
#include "core/io/index.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <string>

#include "core/base/error.hpp"
#include "core/base/stats.hpp"
#include "core/io/ensemble.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif
#ifndef PILEBED_BINARY_DIR
#define PILEBED_BINARY_DIR "."
#endif

namespace fs = std::filesystem;
using namespace pilebed;

namespace {

std::string read_file(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Each test gets its own directory, so that -wal and -shm files of one test never meet another's.
class IndexTest : public ::testing::Test {
 protected:
  void SetUp() override {
    static std::atomic<int> counter{0};
    dir_ = fs::temp_directory_path() /
           ("pilebed_index_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string file(const std::string& name = "index.sqlite") const { return (dir_ / name).string(); }

  fs::path dir_;
};

std::string cell(const Table& t, std::size_t row, const std::string& column) {
  for (std::size_t c = 0; c < t.columns.size(); ++c)
    if (t.columns[c] == column) return t.rows.at(row).at(c).text.value_or("NULL");
  ADD_FAILURE() << "no column " << column;
  return {};
}

double number(const Table& t, std::size_t row, const std::string& column) { return std::stod(cell(t, row, column)); }

std::int64_t count(const Index& ix, const std::string& sql) { return std::stoll(*ix.query(sql).rows.at(0).at(0).text); }

RunRecord run_of(Stage stage, std::optional<std::int64_t> parent, std::optional<CaseRecord> c = std::nullopt) {
  RunRecord r;
  r.stage = to_string(stage);
  r.parent_run_id = parent;
  r.case_record = std::move(c);
  return r;
}

CaseRecord case_of(const std::string& name) { return {name, "tiny", ""}; }

// A load run that finished ok with the given reported-pile capacity at 0.1 D.
std::int64_t add_load(Index& ix, std::int64_t parent, const std::string& case_name, double r_p, double r_fi, double w,
                      double r_fe, PipeRole role) {
  const auto id = ix.begin_run(run_of(Stage::load, parent, case_of(case_name)));
  Capacity c;
  c.pile_index = role == PipeRole::Single ? 0 : 1;
  c.role = role;
  c.reported = true;
  c.kind = CapacityKind::at_0_1D;
  c.settlement_m = 0.1;
  c.r_p = r_p;
  c.r_fi = r_fi;
  c.w = w;
  c.r_s_direct = r_fi + w;
  c.r_fe = r_fe;
  std::vector<Capacity> caps{c};
  if (role == PipeRole::Centre) {  // neighbours must not be mistaken for the reported pile
    Capacity left = c, right = c;
    left.pile_index = 0, left.role = PipeRole::Left, left.reported = false, left.r_p *= 3;
    right.pile_index = 2, right.role = PipeRole::Right, right.reported = false, right.r_p *= 5;
    caps.push_back(left);
    caps.push_back(right);
  }
  ix.add_capacities(id, caps);
  ix.finish_run(id, RunStatus::ok);
  return id;
}

template <class F>
void expect_input_error_naming(const std::string& path, F&& f, const std::string& also = {}) {
  try {
    f();
    ADD_FAILURE() << "no InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), path);
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
    if (!also.empty()) {
      EXPECT_NE(std::string(e.what()).find(also), std::string::npos) << e.what();
    }
  }
}

// A script run on the file by SQLite itself, as an older build would have written it (foreign keys are
// not enforced on this connection).
void sqlite_script(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr), SQLITE_OK);
  char* err = nullptr;
  EXPECT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << (err ? err : "");
  sqlite3_free(err);
  sqlite3_close(db);
}

// The first column of the first row of a query, read by SQLite itself (an index this build refuses to read).
std::string sqlite_value(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  std::string out = "no row";
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &st, nullptr) == SQLITE_OK && sqlite3_step(st) == SQLITE_ROW)
      out = reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
    sqlite3_finalize(st);
  }
  sqlite3_close(db);
  return out;
}

// Every object of the schema as SQLite stores it (rootpages left out: they depend on the history).
std::string schema_objects(const Index& ix) {
  const Table t = ix.query("SELECT type, name, tbl_name, sql FROM sqlite_master ORDER BY type, name");
  std::string out;
  for (std::size_t r = 0; r < t.rows.size(); ++r)
    out += cell(t, r, "type") + " " + cell(t, r, "name") + " on " + cell(t, r, "tbl_name") + ": " + cell(t, r, "sql") +
           "\n";
  return out;
}

// An index of schema version 1 as that version's pipeline left it: the two branches single_open and
// three_open on one bed, a failed run deleted afterwards (so the run ids handed out go past those kept),
// and a ledger, a parameter and a metric.
void write_version1_index(const std::string& path) {
  sqlite_script(path, "BEGIN;\n" + read_file(fs::path(PILEBED_SOURCE_DIR) / "tests" / "fixtures" / "index_v1.sql") + R"(
INSERT INTO cases (case_id, name, scale) VALUES (1, 'single_open', 'tiny'), (2, 'three_open', 'tiny');
INSERT INTO runs (run_id, case_id, stage, parent_run_id, status, started_at, ended_at, output_digest) VALUES
  (1, NULL, 'fit', NULL, 'ok', '2024-05-01T10:00:00.000Z', '2024-05-01T10:01:00.000Z', 'shapes'),
  (2, NULL, 'deposit', 1, 'ok', '2024-05-01T10:02:00.000Z', '2024-05-01T10:03:00.000Z', 'bed'),
  (3, 1, 'install', 2, 'ok', '2024-05-01T10:04:00.000Z', '2024-05-01T10:05:00.000Z', 'i1'),
  (4, 1, 'cure', 3, 'ok', '2024-05-01T10:06:00.000Z', '2024-05-01T10:07:00.000Z', 'c1'),
  (5, 1, 'load', 4, 'ok', '2024-05-01T10:08:00.000Z', '2024-05-01T10:09:00.000Z', 'l1'),
  (6, 2, 'install', 2, 'ok', '2024-05-01T10:10:00.000Z', '2024-05-01T10:11:00.000Z', 'i3'),
  (7, 2, 'cure', 6, 'ok', '2024-05-01T10:12:00.000Z', '2024-05-01T10:13:00.000Z', 'c3'),
  (8, 2, 'load', 7, 'ok', '2024-05-01T10:14:00.000Z', '2024-05-01T10:15:00.000Z', 'l3'),
  (9, NULL, 'fit', NULL, 'failed', '2024-05-01T10:16:00.000Z', '2024-05-01T10:17:00.000Z', NULL);
DELETE FROM runs WHERE run_id = 9;
INSERT INTO parameters (run_id, name, value, unit) VALUES (5, 'pile.layout', '"single"', '');
INSERT INTO metrics (run_id, name, value, unit) VALUES (5, 'q_u', 123.5, 'kN/m2');
INSERT INTO capacities (run_id, pile_index, role, kind, settlement_m, R_p, R_fi, W, R_s_direct, R_fe) VALUES
  (5, 0, 'single', 'at_0.1D', 0.075, 2.5e7, 2.0e6, 1.0e6, 2.9e6, 5.0e5),
  (5, 0, 'single', 'max', 0.07, 2.6e7, 2.0e6, 1.0e6, 2.9e6, 5.0e5),
  (8, 0, 'left', 'at_0.1D', 0.075, 3.0e7, 1.0e6, 0.5e6, 1.4e6, 2.0e5),
  (8, 1, 'centre', 'at_0.1D', 0.075, 2.0e7, 1.0e6, 0.5e6, 1.4e6, 2.0e5),
  (8, 2, 'right', 'at_0.1D', 0.075, 3.5e7, 1.0e6, 0.5e6, 1.4e6, 2.0e5),
  (8, 1, 'centre', 'max', 0.06, 2.2e7, 1.0e6, 0.5e6, 1.4e6, 2.0e5);
INSERT INTO ledger (run_id, stage, step, time_s, E_pot, E_kin, E_strain, D_visc, D_fric, W_boundary, err_abs, err_rel)
  VALUES (2, 'deposit', 0, 0.0, 10, 0, 0, 0, 0, 0, 0, 0), (2, 'deposit', 100, 0.01, 9, 0.5, 0.25, 0.1, 0.1, 0, 0.05, 0.005);
COMMIT;
)");
}

}  // namespace

// ---------------------------------------------------------------------------------------------------
// Schema

TEST(IndexSchema, EmbeddedEqualsFile) {
  const fs::path sql = fs::path(PILEBED_SOURCE_DIR) / "results_schema" / "index.sql";
  ASSERT_TRUE(fs::exists(sql)) << sql << " (is PILEBED_SOURCE_DIR the repository root?)";
  EXPECT_TRUE(Index::schema_sql() == read_file(sql))
      << "core/io/index_schema.inc is out of date with results_schema/index.sql; regenerate it with the command "
         "at the top of core/io/index_schema.inc";
}

TEST(IndexSchema, MigrationsMatchFiles) {
  const fs::path dir = fs::path(PILEBED_SOURCE_DIR) / "results_schema" / "migrations";
  std::set<std::string> files;
  if (fs::exists(dir))
    for (const auto& e : fs::directory_iterator(dir))
      if (e.path().extension() == ".sql") files.insert(e.path().filename().string());
  std::set<std::string> expected;
  for (int v = 1; v < kIndexSchemaVersion; ++v) {
    const std::string name = std::to_string(v) + "_to_" + std::to_string(v + 1) + ".sql";
    expected.insert(name);
    if (fs::exists(dir / name)) {
      EXPECT_TRUE(Index::migration_sql(v) == read_file(dir / name)) << name;
    }
  }
  EXPECT_EQ(files, expected);
}

// Version 1 to 2: the stage CHECKs gone, capacities.reported filled by version 1's rule (role single or
// centre), the views on the flag; every row kept, the run ids going on past the deleted run, and the
// schema the same, object for object, as a fresh file's.
TEST_F(IndexTest, MigratesAVersion1Index) {
  const std::string old = file("v1.sqlite");
  write_version1_index(old);
  ASSERT_EQ(sqlite_value(old, "SELECT MAX(version) FROM schema_version"), "1");
  expect_input_error_naming(old, [&] { Index reader(old, Index::Mode::read_only); }, "migrate");

  Index ix(old);
  EXPECT_EQ(ix.schema_version(), kIndexSchemaVersion);  // 1 to 2, then every later migration
  const Table versions = ix.query("SELECT version FROM schema_version ORDER BY version");
  ASSERT_EQ(versions.rows.size(), static_cast<std::size_t>(kIndexSchemaVersion));
  EXPECT_EQ(cell(versions, 1, "version"), "2");
  {
    Index fresh(file("fresh.sqlite"));
    EXPECT_EQ(schema_objects(ix), schema_objects(fresh));
  }
  EXPECT_EQ(cell(ix.query("PRAGMA foreign_keys"), 0, "foreign_keys"), "1");
  EXPECT_EQ(cell(ix.query("PRAGMA legacy_alter_table"), 0, "legacy_alter_table"), "0");

  const Table runs = ix.query("SELECT run_id, stage, parent_run_id, case_id, status, ended_at FROM runs ORDER BY run_id");
  ASSERT_EQ(runs.rows.size(), 8u);
  const char* stages[] = {"fit", "deposit", "install", "cure", "load", "install", "cure", "load"};
  const char* parents[] = {"NULL", "1", "2", "3", "4", "2", "6", "7"};
  for (std::size_t i = 0; i < 8; ++i) {
    EXPECT_EQ(cell(runs, i, "run_id"), std::to_string(i + 1));
    EXPECT_EQ(cell(runs, i, "stage"), stages[i]);
    EXPECT_EQ(cell(runs, i, "parent_run_id"), parents[i]);
    EXPECT_EQ(cell(runs, i, "status"), "ok");
  }
  EXPECT_EQ(cell(runs, 7, "ended_at"), "2024-05-01T10:15:00.000Z");
  EXPECT_EQ(cell(runs, 7, "case_id"), "2");

  const Table caps = ix.query("SELECT run_id, pile_index, kind, role, reported, R_t FROM capacities ORDER BY rowid");
  ASSERT_EQ(caps.rows.size(), 6u);
  const char* reported[] = {"1", "1", "0", "1", "0", "1"};  // single, single, left, centre, right, centre
  const double r_t[] = {2.85e7, 2.95e7, 3.17e7, 2.17e7, 3.67e7, 2.37e7};  // R_p + (R_fi + W) + R_fe
  for (std::size_t i = 0; i < 6; ++i) {
    EXPECT_EQ(cell(caps, i, "reported"), reported[i]) << i;
    EXPECT_NEAR(number(caps, i, "R_t"), r_t[i], 1e-6) << i;
  }
  EXPECT_EQ(cell(caps, 3, "role"), "centre");
  EXPECT_EQ(count(ix, "SELECT count(*) FROM ledger WHERE stage = 'deposit' AND run_id = 2"), 2);
  EXPECT_EQ(number(ix.query("SELECT err_rel FROM ledger WHERE step = 100"), 0, "err_rel"), 0.005);
  EXPECT_EQ(cell(ix.query("SELECT value FROM parameters WHERE run_id = 5"), 0, "value"), "\"single\"");
  EXPECT_EQ(number(ix.query("SELECT value FROM metrics WHERE run_id = 5"), 0, "value"), 123.5);

  // Table 2 as version 1 showed it: the single pile, and the centre pile of the row (not its neighbours).
  const Table t = ix.query("SELECT case_name, R_t, R_p, R_t_ratio FROM table2 ORDER BY load_run_id");
  ASSERT_EQ(t.rows.size(), 2u);
  EXPECT_EQ(cell(t, 0, "case_name"), "single_open");
  EXPECT_NEAR(number(t, 0, "R_t"), 2.8e7, 1e-6);
  EXPECT_NEAR(number(t, 1, "R_p"), 2.0e7, 1e-6);
  EXPECT_NEAR(number(t, 1, "R_t_ratio"), 21.5 / 28.0, 1e-12);

  // New rows: the next id follows the deleted run 9, a later stage is taken, foreign keys hold again.
  EXPECT_EQ(ix.begin_run(run_of(Stage::fit, std::nullopt)), 10);
  RunRecord later = run_of(Stage::load, 8, case_of("three_open"));
  later.stage = "extract";
  EXPECT_EQ(ix.begin_run(later), 11);
  expect_input_error_naming(old, [&] { ix.add_capacities(99, {Capacity{}}); });
  Index again(old);  // opening it again migrates nothing
  EXPECT_EQ(count(again, "SELECT count(*) FROM schema_version"), kIndexSchemaVersion);
}

// Version 3 to 4 (one writer per output): runs remade with the statuses abandoned and superseded and the
// columns output_file and replaced_by; every row kept as it was (a run left running by a killed stage of
// an older build stays running: nothing told which file it wrote), the run ids going on past a deleted
// run, the views answering as before, and the schema the same, object for object, as a fresh file's.
TEST_F(IndexTest, MigratesAVersion3Index) {
  const std::string old = file("v3.sqlite");
  sqlite_script(old, "BEGIN;\n" + read_file(fs::path(PILEBED_SOURCE_DIR) / "tests" / "fixtures" / "index_v3.sql") + R"(
INSERT INTO cases (case_id, name, scale) VALUES (1, 'single_open', 'tiny');
INSERT INTO runs (run_id, case_id, stage, parent_run_id, status, started_at, ended_at, output_digest, output_path) VALUES
  (1, NULL, 'deposit', NULL, 'ok', '2024-05-01T10:02:00.000Z', '2024-05-01T10:03:00.000Z', 'bed', 'bed.h5'),
  (2, 1, 'load', 1, 'ok', '2024-05-01T10:08:00.000Z', '2024-05-01T10:09:00.000Z', 'l1', 'loaded.h5'),
  (3, 1, 'load', 1, 'running', '2024-05-01T10:10:00.000Z', NULL, NULL, 'loaded.h5'),
  (4, NULL, 'fit', NULL, 'failed', '2024-05-01T10:16:00.000Z', '2024-05-01T10:17:00.000Z', NULL, NULL);
DELETE FROM runs WHERE run_id = 4;
INSERT INTO capacities (run_id, pile_index, role, reported, kind, settlement_m, R_p, R_fi, W, R_s_direct, R_fe) VALUES
  (2, 0, 'single', 1, 'at_0.1D', 0.075, 2.5e7, 2.0e6, 1.0e6, 2.9e6, 5.0e5);
INSERT INTO study_runs (run_id, study, variant, value, reference) VALUES (2, 'load_rate', 'v0.3', 0.3, 1);
COMMIT;
)");
  ASSERT_EQ(sqlite_value(old, "SELECT MAX(version) FROM schema_version"), "3");
  Index ix(old);
  EXPECT_EQ(ix.schema_version(), kIndexSchemaVersion);
  {
    Index fresh(file("fresh.sqlite"));
    EXPECT_EQ(schema_objects(ix), schema_objects(fresh));
  }
  const Table runs = ix.query("SELECT run_id, status, output_path, output_file, replaced_by FROM runs ORDER BY run_id");
  ASSERT_EQ(runs.rows.size(), 3u);
  EXPECT_EQ(cell(runs, 1, "status"), "ok");
  EXPECT_EQ(cell(runs, 2, "status"), "running");
  EXPECT_EQ(cell(runs, 2, "output_path"), "loaded.h5");
  EXPECT_EQ(cell(runs, 2, "output_file"), "NULL");
  EXPECT_EQ(cell(runs, 2, "replaced_by"), "NULL");
  EXPECT_NEAR(number(ix.query("SELECT R_p FROM table2"), 0, "R_p"), 2.5e7, 1e-6);
  EXPECT_EQ(cell(ix.query("SELECT runs FROM study_variants"), 0, "runs"), "1");
  // New rows: the next id follows the deleted run 4, and the new statuses are taken.
  RunRecord next = run_of(Stage::load, 1, case_of("single_open"));
  next.output_file = "/runs/tiny/single_open/loaded.h5";
  EXPECT_EQ(ix.begin_run(next), 5);
  EXPECT_EQ(ix.begin_run(next), 6);
  EXPECT_EQ(cell(ix.query("SELECT status FROM runs WHERE run_id = 5"), 0, "status"), "abandoned");
}

// A version 1 file whose rows break a foreign key (written with the keys off) cannot be migrated: the
// check before the commit refuses it, naming the file, and leaves it at version 1 as it was.
TEST_F(IndexTest, AMigrationThatFailsLeavesTheFileAtItsVersion) {
  const std::string old = file("v1.sqlite");
  write_version1_index(old);
  sqlite_script(old, "INSERT INTO metrics (run_id, name, value, unit) VALUES (42, 'orphan', 1, '-')");
  expect_input_error_naming(old, [&] { Index ix(old); }, "foreign_key_check");
  EXPECT_EQ(sqlite_value(old, "SELECT MAX(version) FROM schema_version"), "1");
  EXPECT_NE(sqlite_value(old, "SELECT sql FROM sqlite_master WHERE name = 'runs'").find("stage IN ('fit'"),
            std::string::npos);
  EXPECT_EQ(sqlite_value(old, "SELECT count(*) FROM sqlite_master WHERE name LIKE '%_v1'"), "0");
  EXPECT_EQ(sqlite_value(old, "SELECT count(*) FROM runs"), "8");
}

TEST_F(IndexTest, CreatesAVersionedWalIndexOnce) {
  {
    Index ix(file());
    EXPECT_EQ(ix.schema_version(), kIndexSchemaVersion);  // index.sql and kIndexSchemaVersion agree
    EXPECT_EQ(cell(ix.query("PRAGMA journal_mode"), 0, "journal_mode"), "wal");
    for (const char* name : {"cases", "runs", "parameters", "capacities", "metrics", "ledger", "schema_version",
                             "run_beds", "case_capacities", "table2", "group_ratios"})
      EXPECT_EQ(count(ix, std::string("SELECT count(*) FROM sqlite_master WHERE name = '") + name + "'"), 1) << name;
  }
  Index again(file());  // reopening neither fails nor adds a version row
  EXPECT_EQ(count(again, "SELECT count(*) FROM schema_version"), 1);
  Index reader(file(), Index::Mode::read_only);
  EXPECT_EQ(reader.schema_version(), kIndexSchemaVersion);
}

// ---------------------------------------------------------------------------------------------------
// Round trips

// A joint pipe is a pipe of the row but not a pile: a capacity booked to it is refused, naming the run and pile.
TEST_F(IndexTest, CapacityOfAJointPipeIsRefused) {
  Index ix(file());
  const auto id = ix.begin_run(run_of(Stage::load, std::nullopt, CaseRecord{"three_open", "tiny", "row"}));
  Capacity c;
  c.pile_index = 4;
  c.role = PipeRole::Joint;
  try {
    ix.add_capacities(id, {c});
    FAIL() << "a joint's capacity was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("pile 4 has the role 'joint'"), std::string::npos) << e.what();
  }
  c.role = PipeRole::Right;
  EXPECT_NO_THROW(ix.add_capacities(id, {c}));
}

TEST_F(IndexTest, InsertAndReadBack) {
  Index ix(file());
  RunRecord r = run_of(Stage::load, std::nullopt, CaseRecord{"single_open", "tiny", "open single pile"});
  r.input_digest = "sha256:in";
  r.output_path = "out/loaded.h5";
  r.threads = 2;
  r.program_version = "0.1.0";
  r.git_revision = "abc";
  r.seed = 42;
  r.scene_digest = "sha256:scene";
  const auto id = ix.begin_run(r);
  ix.add_parameters(id, {{"dt", "1e-5", "s"}, {"rate", "0.3", "m/s"}});
  ix.add_metrics(id, {{"porosity", 0.21, "-"}, {"energy_err_rel", 1e-4, "-"}});
  Capacity c;
  c.role = PipeRole::Single;
  c.reported = true;
  c.kind = CapacityKind::max;
  c.settlement_m = 0.08;
  c.r_p = 2.5e7, c.r_fi = 2.0e6, c.w = 0.5e6, c.r_s_direct = 2.4e6, c.r_fe = 1.0e5;
  ix.add_capacities(id, {c});
  ix.add_ledger(id, {{0, 0.0, 10, 0, 0, 0, 0, 0, 0, 0}, {100, 1e-3, 9, 0.5, 0.25, 0.1, 0.1, 0.0, 0.05, 0.005}});
  ix.finish_run(id, RunStatus::ok, {"sha256:out", "", 1.5, 1000, ""});

  const auto runs = ix.lineage(id);
  ASSERT_EQ(runs.size(), 1u);
  const RunRecord& got = runs[0];
  EXPECT_EQ(got.run_id, id);
  ASSERT_TRUE(got.case_record);
  EXPECT_EQ(got.case_record->name, "single_open");
  EXPECT_EQ(got.case_record->description, "open single pile");
  EXPECT_EQ(got.stage, "load");
  EXPECT_EQ(got.status, RunStatus::ok);
  EXPECT_EQ(got.input_digest, "sha256:in");
  EXPECT_EQ(got.output_digest, "sha256:out");
  EXPECT_EQ(got.output_path, "out/loaded.h5");  // kept: finish_run gave none
  EXPECT_EQ(got.wall_time_s, 1.5);
  EXPECT_EQ(got.steps, 1000);
  EXPECT_EQ(got.threads, 2);
  EXPECT_EQ(got.seed, 42);
  EXPECT_EQ(got.scene_digest, "sha256:scene");
  EXPECT_FALSE(got.started_at.empty());
  EXPECT_EQ(got.started_at.back(), 'Z');
  EXPECT_FALSE(got.ended_at.empty());

  const Table cap = ix.query("SELECT kind, role, reported, R_s, R_t, R_p_plus_R_s FROM capacities WHERE run_id = ?1",
                             {std::to_string(id)});
  ASSERT_EQ(cap.rows.size(), 1u);
  EXPECT_EQ(cell(cap, 0, "kind"), "max");
  EXPECT_EQ(cell(cap, 0, "role"), "single");
  EXPECT_EQ(cell(cap, 0, "reported"), "1");
  EXPECT_EQ(number(cap, 0, "R_s"), c.r_fi + c.w);
  EXPECT_EQ(number(cap, 0, "R_t"), (c.r_p + (c.r_fi + c.w)) + c.r_fe);  // the documented order, to the bit
  EXPECT_EQ(number(cap, 0, "R_p_plus_R_s"), c.r_p + (c.r_fi + c.w));

  EXPECT_EQ(cell(ix.query("SELECT value FROM parameters WHERE name = 'dt'"), 0, "value"), "1e-5");
  EXPECT_EQ(number(ix.query("SELECT value FROM metrics WHERE name = 'porosity'"), 0, "value"), 0.21);
  const Table led = ix.query("SELECT stage, step, err_rel FROM ledger ORDER BY step");
  ASSERT_EQ(led.rows.size(), 2u);
  EXPECT_EQ(cell(led, 1, "stage"), "load");  // copied from the run
  EXPECT_EQ(number(led, 1, "err_rel"), 0.005);
}

TEST_F(IndexTest, RefusesWhatTheSchemaForbids) {
  Index ix(file());
  const auto id = ix.begin_run(run_of(Stage::fit, std::nullopt));
  expect_input_error_naming(file(), [&] { ix.begin_run(run_of(Stage::deposit, id + 10)); });  // no such parent
  expect_input_error_naming(file(), [&] { ix.add_metrics(id, {{"m", 1, ""}, {"m", 2, ""}}); });
  EXPECT_EQ(count(ix, "SELECT count(*) FROM metrics"), 0);  // the whole call or nothing
  ix.finish_run(id, RunStatus::failed, {"", "", std::nullopt, std::nullopt, "NaN at step 7"});
  expect_input_error_naming(file(), [&] { ix.finish_run(id, RunStatus::ok); }, "running");
  expect_input_error_naming(file(), [&] { ix.finish_run(id + 99, RunStatus::ok); });
  expect_input_error_naming(file(), [&] { ix.lineage(id + 99); });
  EXPECT_THROW(ix.finish_run(id, RunStatus::running), Error);
  EXPECT_EQ(ix.lineage(id)[0].message, "NaN at step 7");
}

// Stages are an open list: a later stage records its runs with no schema change; a name that is not a
// stage name is refused before anything is written.
TEST_F(IndexTest, ARunOfANewStageIsRecorded) {
  Index ix(file());
  const auto load = ix.begin_run(run_of(Stage::load, std::nullopt, case_of("three_open")));
  ix.finish_run(load, RunStatus::ok);
  RunRecord r = run_of(Stage::load, load, case_of("three_open"));
  r.stage = "extract_2d";
  const auto id = ix.begin_run(r);
  ix.add_ledger(id, {{0, 0.0, 1, 0, 0, 0, 0, 0, 0, 0}});
  ix.finish_run(id, RunStatus::ok, {"sha256:extract", "", 0.5, 10, ""});
  const auto chain = ix.lineage(id);
  ASSERT_EQ(chain.size(), 2u);
  EXPECT_EQ(chain[0].stage, "extract_2d");
  EXPECT_EQ(chain[1].stage, "load");
  EXPECT_EQ(cell(ix.query("SELECT stage FROM ledger WHERE run_id = ?1", {std::to_string(id)}), 0, "stage"), "extract_2d");
  EXPECT_EQ(ix.find_run_by_output("sha256:extract").value_or(-1), id);

  for (const char* bad : {"", "Load", "load stage", "1fit", "fit;", "x23456789012345678901234567890123"}) {
    r.stage = bad;
    try {
      ix.begin_run(r);
      ADD_FAILURE() << "stage \"" << bad << "\" was accepted";
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), file());
      EXPECT_EQ(e.field(), "runs.stage");
    }
  }
  r.stage = "x2345678901234567890123456789012";  // 32 characters: the longest name taken
  EXPECT_NO_THROW(ix.begin_run(r));
  EXPECT_EQ(count(ix, "SELECT count(*) FROM runs"), 3);
}

// The views take the pile a load run flags as reported, whatever its role; two flagged piles of one run
// and kind are refused.
TEST_F(IndexTest, TheViewsReadTheReportedFlagNotTheRole) {
  Index ix(file());
  const auto bed = ix.begin_run(run_of(Stage::deposit, std::nullopt));
  const auto cure = ix.begin_run(run_of(Stage::cure, bed, case_of("row5_open")));
  const auto load = ix.begin_run(run_of(Stage::load, cure, case_of("row5_open")));
  std::vector<Capacity> caps;
  const PipeRole roles[] = {PipeRole::Left, PipeRole::Other, PipeRole::Centre, PipeRole::Other, PipeRole::Right};
  for (int i = 0; i < 5; ++i) {
    Capacity c;
    c.pile_index = i;
    c.role = roles[i];
    c.reported = i == 3;  // not the centre: the flag decides
    c.r_p = 1e6 * (i + 1);
    caps.push_back(c);
  }
  ix.add_capacities(load, caps);
  ix.finish_run(load, RunStatus::ok);
  const Table t = ix.query("SELECT pile_index, role, R_p FROM case_capacities");
  ASSERT_EQ(t.rows.size(), 1u);
  EXPECT_EQ(cell(t, 0, "pile_index"), "3");
  EXPECT_EQ(cell(t, 0, "role"), "other");
  EXPECT_EQ(number(t, 0, "R_p"), 4e6);

  const auto again = ix.begin_run(run_of(Stage::load, cure, case_of("row5_open")));
  caps[2].reported = true;
  expect_input_error_naming(file(), [&] { ix.add_capacities(again, caps); });
  EXPECT_EQ(count(ix, "SELECT count(*) FROM capacities WHERE run_id = " + std::to_string(again)), 0);
}

TEST_F(IndexTest, TransactionsRollBackUnlessCommitted) {
  Index ix(file());
  const auto id = ix.begin_run(run_of(Stage::fit, std::nullopt));
  try {
    Index::Transaction tx(ix);
    ix.add_parameters(id, {{"a", "1", ""}});
    ix.add_metrics(id, {{"b", 2, ""}});
    throw std::runtime_error("stage failed");
  } catch (const std::runtime_error&) {
  }
  EXPECT_EQ(count(ix, "SELECT count(*) FROM parameters") + count(ix, "SELECT count(*) FROM metrics"), 0);
  {
    Index::Transaction outer(ix);
    ix.add_parameters(id, {{"kept", "1", ""}});
    {
      Index::Transaction inner(ix);
      ix.add_parameters(id, {{"dropped", "1", ""}});
    }  // the savepoint alone rolls back
    outer.commit();
  }
  EXPECT_EQ(cell(ix.query("SELECT group_concat(name) AS n FROM parameters"), 0, "n"), "kept");
}

TEST_F(IndexTest, LineageWalksParentsToTheRoot) {
  Index ix(file());
  const auto fit = ix.begin_run(run_of(Stage::fit, std::nullopt));
  const auto dep = ix.begin_run(run_of(Stage::deposit, fit));
  const auto ins = ix.begin_run(run_of(Stage::install, dep, case_of("three_open")));
  const auto cure = ix.begin_run(run_of(Stage::cure, ins, case_of("three_closed")));
  const auto load = ix.begin_run(run_of(Stage::load, cure, case_of("three_closed")));
  ix.begin_run(run_of(Stage::cure, ins, case_of("three_open")));  // a sibling branch stays out
  const auto chain = ix.lineage(load);
  ASSERT_EQ(chain.size(), 5u);
  const std::int64_t ids[] = {load, cure, ins, dep, fit};
  const Stage stages[] = {Stage::load, Stage::cure, Stage::install, Stage::deposit, Stage::fit};
  for (std::size_t i = 0; i < 5; ++i) {
    EXPECT_EQ(chain[i].run_id, ids[i]);
    EXPECT_EQ(chain[i].stage, to_string(stages[i]));
  }
  EXPECT_FALSE(chain[4].parent_run_id);
  EXPECT_FALSE(chain[3].case_record);
  EXPECT_EQ(chain[2].case_record->name, "three_open");
  EXPECT_EQ(count(ix, "SELECT bed_run_id FROM run_beds WHERE run_id = " + std::to_string(load)), dep);
}

TEST_F(IndexTest, FindsTheRunThatWroteADigest) {
  Index ix(file());
  const auto a = ix.begin_run(run_of(Stage::deposit, std::nullopt));
  ix.finish_run(a, RunStatus::ok, {"sha256:bed", "bed.h5", 1, 1, ""});
  const auto b = ix.begin_run(run_of(Stage::deposit, std::nullopt));
  ix.finish_run(b, RunStatus::failed, {"sha256:bed", "", std::nullopt, std::nullopt, ""});
  EXPECT_EQ(ix.find_run_by_output("sha256:bed"), a);  // a failed run is nobody's parent
  EXPECT_FALSE(ix.find_run_by_output("sha256:none"));
}

// Two beds; study Table 2 magnitudes on the first. Every ratio must come from the single pile on its own
// bed, a failed or superseded run must not count, and neighbours of the centre pile must not leak in.
TEST_F(IndexTest, Table2AndGroupRatiosCompareWithinOneBed) {
  Index ix(file());
  const auto fit = ix.begin_run(run_of(Stage::fit, std::nullopt));
  const auto bed1 = ix.begin_run(run_of(Stage::deposit, fit));
  const auto bed2 = ix.begin_run(run_of(Stage::deposit, fit));
  auto branch = [&](std::int64_t bed, const std::string& install_case, const std::string& cure_case) {
    const auto ins = ix.begin_run(run_of(Stage::install, bed, case_of(install_case)));
    return ix.begin_run(run_of(Stage::cure, ins, case_of(cure_case)));
  };
  // bed 1: R_p, R_fi, W, R_fe in N/m
  add_load(ix, branch(bed1, "single_open", "single_open"), "single_open", 1.0e7, 1.0e6, 1.0e6, 7.0e5,
           PipeRole::Single);  // superseded by the rerun below
  const auto s1 = add_load(ix, branch(bed1, "single_open", "single_open"), "single_open", 25504e3, 2000e3, 870e3,
                           500e3, PipeRole::Single);
  const auto three_cure = branch(bed1, "three_open", "three_open");
  const auto o1 = add_load(ix, three_cure, "three_open", 21360e3, 1000e3, 503e3, 300e3, PipeRole::Centre);
  // the closed case branches off the open row's installation
  const auto closed_cure =
      ix.begin_run(run_of(Stage::cure, ix.lineage(three_cure)[1].run_id, case_of("three_closed")));
  const auto c1 = add_load(ix, closed_cure, "three_closed", 15400e3, 3000e3, 785e3, 200e3, PipeRole::Centre);
  const auto failed = ix.begin_run(run_of(Stage::load, closed_cure, case_of("three_closed")));
  ix.finish_run(failed, RunStatus::failed);
  // bed 2: a different single pile, and a three_open row
  const auto s2 = add_load(ix, branch(bed2, "single_open", "single_open"), "single_open", 2e7, 1e6, 1e6, 0,
                           PipeRole::Single);
  const auto o2 = add_load(ix, branch(bed2, "three_open", "three_open"), "three_open", 1e7, 1e6, 0, 0, PipeRole::Centre);

  const Table t = ix.query("SELECT * FROM table2 ORDER BY bed_run_id, load_run_id");
  ASSERT_EQ(t.rows.size(), 5u);
  EXPECT_EQ(cell(t, 0, "load_run_id"), std::to_string(s1));
  EXPECT_EQ(cell(t, 1, "load_run_id"), std::to_string(o1));
  EXPECT_EQ(cell(t, 2, "load_run_id"), std::to_string(c1));
  EXPECT_EQ(cell(t, 3, "load_run_id"), std::to_string(s2));
  EXPECT_EQ(cell(t, 4, "load_run_id"), std::to_string(o2));
  EXPECT_EQ(cell(t, 2, "bed_run_id"), std::to_string(bed1));
  EXPECT_EQ(cell(t, 4, "bed_run_id"), std::to_string(bed2));

  const double single_rs = 2000e3 + 870e3, single_rt = 25504e3 + single_rs;
  EXPECT_EQ(number(t, 0, "R_t"), single_rt);  // R_p + R_s: no R_fe, as the study's table sums it
  EXPECT_EQ(number(t, 0, "R_t_ratio"), 1.0);
  EXPECT_EQ(number(t, 1, "R_p"), 21360e3);  // the centre pile, not its neighbours
  EXPECT_EQ(number(t, 1, "R_p_ratio"), 21360e3 / 25504e3);
  EXPECT_EQ(number(t, 1, "R_s_ratio"), (1000e3 + 503e3) / single_rs);
  EXPECT_EQ(number(t, 2, "R_t_ratio"), (15400e3 + (3000e3 + 785e3)) / single_rt);
  EXPECT_NEAR(number(t, 2, "R_t_ratio"), 0.68, 0.01);  // the study's trend
  EXPECT_EQ(number(t, 4, "R_t_ratio"), (1e7 + 1e6) / (2e7 + 2e6));  // bed 2's own single pile

  const Table g = ix.query("SELECT * FROM group_ratios ORDER BY bed_run_id");
  ASSERT_EQ(g.rows.size(), 2u);
  EXPECT_EQ(number(g, 0, "three_open_R_t_ratio"), ((21360e3 + 1503e3) + 300e3) / ((25504e3 + single_rs) + 500e3));
  EXPECT_EQ(number(g, 0, "three_closed_R_p_plus_R_s_ratio"), number(t, 2, "R_t_ratio"));
  EXPECT_EQ(cell(g, 1, "three_closed_run_id"), "NULL");
  EXPECT_EQ(cell(g, 1, "three_closed_R_t_ratio"), "NULL");
  EXPECT_EQ(number(g, 1, "three_open_R_t_ratio"), 1.1e7 / 2.2e7);
}

// ---------------------------------------------------------------------------------------------------
// Ensembles: statistics over beds

// Student's t has closed forms for one and two degrees of freedom (the Cauchy distribution, and
// t = (2p − 1) / √(2p(1 − p))); four degrees: 2.776445 in every printed table.
TEST(EnsembleStats, StudentTQuantileMatchesClosedFormsAndTables) {
  const double pi = std::acos(-1.0);
  EXPECT_NEAR(student_t_quantile(0.975, 1), std::tan(pi * (0.975 - 0.5)), 1e-9);
  EXPECT_NEAR(student_t_quantile(0.975, 2), 0.95 / std::sqrt(2 * 0.975 * 0.025), 1e-9);
  EXPECT_NEAR(student_t_quantile(0.975, 4), 2.776445, 1e-6);
  EXPECT_NEAR(student_t_quantile(0.975, 1e7), 1.959964, 1e-5);  // the normal limit
}

TEST(EnsembleStats, SummaryOfKnownSamples) {
  const std::vector<double> x{1000, 2000, 3000};  // mean 2000, sample sd 1000
  const Summary s = summarize(x);
  EXPECT_EQ(s.n, 3u);
  EXPECT_DOUBLE_EQ(s.mean, 2000);
  EXPECT_DOUBLE_EQ(s.sd, 1000);
  const double half = 0.95 / std::sqrt(2 * 0.975 * 0.025) * 1000 / std::sqrt(3.0);  // ≈ 2,484
  EXPECT_NEAR(s.ci_low, 2000 - half, 1e-6);
  EXPECT_NEAR(s.ci_high, 2000 + half, 1e-6);
  const Summary one = summarize(std::vector<double>{5.0});
  EXPECT_EQ(one.mean, 5.0);
  EXPECT_TRUE(std::isnan(one.sd) && std::isnan(one.ci_low) && std::isnan(one.ci_high));
  EXPECT_TRUE(std::isnan(summarize(std::vector<double>{}).mean));
}

// Three beds of known capacities: the views must pool per case across beds (never across cases or
// scales), pair open and closed within a bed, and name the seeds of the beds they pooled.
TEST_F(IndexTest, EnsembleViewsPoolBedsOfOneScale) {
  Index ix(file());
  const auto fit = ix.begin_run(run_of(Stage::fit, std::nullopt));
  const double single_rp[] = {8e6, 9e6, 10e6}, open_rp[] = {6e6, 7.2e6, 7e6}, closed_rp[] = {5e6, 5e6, 6.5e6};
  for (int k = 0; k < 3; ++k) {
    RunRecord dep = run_of(Stage::deposit, fit);
    dep.seed = 11 + k;
    const auto bed = ix.begin_run(dep);
    auto branch = [&](const std::string& install_case, const std::string& cure_case) {
      const auto ins = ix.begin_run(run_of(Stage::install, bed, case_of(install_case)));
      return ix.begin_run(run_of(Stage::cure, ins, case_of(cure_case)));
    };
    // R_s = R_fi + W = 2e6 on every pile, R_fe 1e6 on the single pile only
    add_load(ix, branch("single_open", "single_open"), "single_open", single_rp[k], 1.5e6, 0.5e6, 1e6, PipeRole::Single);
    add_load(ix, branch("three_open", "three_open"), "three_open", open_rp[k], 1.5e6, 0.5e6, 0, PipeRole::Centre);
    add_load(ix, branch("three_open", "three_closed"), "three_closed", closed_rp[k], 1.5e6, 0.5e6, 0,
             PipeRole::Centre);
  }
  // a bed of another scale must stay out of the tiny ensemble
  const auto other = ix.begin_run(run_of(Stage::deposit, fit));
  {
    RunRecord ins = run_of(Stage::install, other, CaseRecord{"single_open", "demo", ""});
    RunRecord cure = run_of(Stage::cure, ix.begin_run(ins), CaseRecord{"single_open", "demo", ""});
    const auto cid = ix.begin_run(cure);
    RunRecord load = run_of(Stage::load, cid, CaseRecord{"single_open", "demo", ""});
    const auto lid = ix.begin_run(load);
    Capacity c;
    c.role = PipeRole::Single;
    c.reported = true;
    c.kind = CapacityKind::at_0_1D;
    c.settlement_m = 0.1;
    c.r_p = 1e9;
    ix.add_capacities(lid, {c});
    ix.finish_run(lid, RunStatus::ok);
  }

  const Table t = ensemble_table2(ix);
  auto row = [&](const std::string& scale, const std::string& c, const std::string& q) -> std::size_t {
    for (std::size_t i = 0; i < t.rows.size(); ++i)
      if (cell(t, i, "scale") == scale && cell(t, i, "case_name") == c && cell(t, i, "quantity") == q) return i;
    ADD_FAILURE() << "no row " << scale << " " << c << " " << q;
    return 0;
  };
  const double t2 = 0.95 / std::sqrt(2 * 0.975 * 0.025);  // t_{0.975, 2}
  // single open, R_t = R_p + R_s: 10, 11, 12 MN/m
  std::size_t i = row("tiny", "single_open", "R_t");
  EXPECT_EQ(cell(t, i, "beds"), "3");
  EXPECT_EQ(cell(t, i, "seeds"), "11,12,13");
  EXPECT_NEAR(number(t, i, "mean"), 11e6, 1e-3);
  EXPECT_NEAR(number(t, i, "sd"), 1e6, 1e-3);
  EXPECT_NEAR(number(t, i, "ci95_high") - number(t, i, "mean"), t2 * 1e6 / std::sqrt(3.0), 1e-3);
  // the open ratio per bed: 8/10, 9.2/11, 9/12
  i = row("tiny", "three_open", "R_t_ratio");
  const double r[] = {8.0 / 10, 9.2 / 11, 9.0 / 12};
  const double mr = (r[0] + r[1] + r[2]) / 3;
  EXPECT_NEAR(number(t, i, "mean"), mr, 1e-12);
  EXPECT_NEAR(number(t, i, "sd"),
              std::sqrt(((r[0] - mr) * (r[0] - mr) + (r[1] - mr) * (r[1] - mr) + (r[2] - mr) * (r[2] - mr)) / 2), 1e-12);
  i = row("tiny", "three_closed", "R_p_over_R_t");
  EXPECT_NEAR(number(t, i, "mean"), (5.0 / 7 + 5.0 / 7 + 6.5 / 8.5) / 3, 1e-12);
  i = row("demo", "single_open", "R_p");
  EXPECT_EQ(cell(t, i, "beds"), "1");
  EXPECT_EQ(number(t, i, "mean"), 1e9);
  EXPECT_EQ(cell(t, i, "sd"), "NULL");  // one bed: no spread

  const Table g = ensemble_ratios(ix);
  auto grow = [&](const std::string& q) -> std::size_t {
    for (std::size_t k = 0; k < g.rows.size(); ++k)
      if (cell(g, k, "scale") == "tiny" && cell(g, k, "quantity") == q) return k;
    ADD_FAILURE() << "no ratio row " << q;
    return 0;
  };
  // paired difference open − closed of R_p + R_s: (8 − 7)/10, (9.2 − 7)/11, (9 − 8.5)/12
  const double d[] = {0.1, 2.2 / 11, 0.5 / 12};
  const double md = (d[0] + d[1] + d[2]) / 3;
  const double sd = std::sqrt(((d[0] - md) * (d[0] - md) + (d[1] - md) * (d[1] - md) + (d[2] - md) * (d[2] - md)) / 2);
  i = grow("open_minus_closed_R_p_plus_R_s_ratio");
  EXPECT_NEAR(number(g, i, "mean"), md, 1e-12);
  EXPECT_NEAR(number(g, i, "ci95_low"), md - t2 * sd / std::sqrt(3.0), 1e-12);
  EXPECT_GT(number(g, i, "ci95_low"), -0.2);
  // full R_t: the single pile's R_fe (1 MN/m) enters the denominator
  i = grow("three_open_R_t_ratio");
  EXPECT_NEAR(number(g, i, "mean"), (8.0 / 11 + 9.2 / 12 + 9.0 / 13) / 3, 1e-12);
}

// ---------------------------------------------------------------------------------------------------
// Queries and formatting

TEST_F(IndexTest, QueryRefusesBadSqlAndWritesWhenReadOnly) {
  { Index ix(file()); }
  Index ro(file(), Index::Mode::read_only);
  expect_input_error_naming(file(), [&] { ro.query("SELEC 1"); }, "sql");
  expect_input_error_naming(file(), [&] { ro.query("SELECT 1; SELECT 2"); }, "one SQL statement");
  expect_input_error_naming(file(), [&] { ro.query("DELETE FROM runs"); });
  expect_input_error_naming(file(), [&] { ro.query("VACUUM INTO '" + file("copy.sqlite") + "'"); }, "only reads");
  EXPECT_FALSE(fs::exists(file("copy.sqlite")));
  expect_input_error_naming(file(), [&] { ro.begin_run(run_of(Stage::fit, std::nullopt)); }, "read-only");
  EXPECT_EQ(ro.query("SELECT 1 AS one; -- trailing comment\n").rows.size(), 1u);
}

TEST(IndexFormat, CsvQuotesOnlyWhatNeedsIt) {
  Table t;
  t.columns = {"name", "value", "note"};
  t.rows = {{{"a,b", false}, {"1.5", true}, {std::nullopt, false}},
            {{"say \"hi\"", false}, {"-2", true}, {"", false}},
            {{"two\nlines", false}, {"1e+20", true}, {"plain", false}}};
  EXPECT_EQ(format_table(t, TableFormat::csv),
            "name,value,note\n"
            "\"a,b\",1.5,\n"
            "\"say \"\"hi\"\"\",-2,\"\"\n"
            "\"two\nlines\",1e+20,plain\n");
}

TEST(IndexFormat, JsonKeepsNumbersAndNulls) {
  Table t;
  t.columns = {"case", "R_t", "ratio"};
  t.rows = {{{"single_open", false}, {"28374000", true}, {"1", true}},
            {{"tab\there \"q\" \\", false}, {"inf", true}, {std::nullopt, false}}};
  EXPECT_EQ(format_table(t, TableFormat::json),
            "[\n"
            "  {\"case\": \"single_open\", \"R_t\": 28374000, \"ratio\": 1},\n"
            "  {\"case\": \"tab\\there \\\"q\\\" \\\\\", \"R_t\": \"inf\", \"ratio\": null}\n"
            "]\n");
  EXPECT_EQ(format_table(Table{{"a"}, {}}, TableFormat::json), "[]\n");
}

TEST(IndexFormat, AlignedPadsAndRounds) {
  Table t;
  t.columns = {"case", "R_t", "ratio"};
  t.rows = {{{"single_open", false}, {"28374000", true}, {"1", true}},
            {{"three_closed", false}, {"23000123.456", true}, {"0.8114176685675722", true}},
            {{"φ", false}, {std::nullopt, false}, {"1e-07", true}}};
  EXPECT_EQ(format_table(t, TableFormat::aligned),
            "case               R_t     ratio\n"
            "------------  --------  --------\n"
            "single_open   28374000         1\n"
            "three_closed  23000123  0.811418\n"
            "φ                          1e-07\n");
}

TEST_F(IndexTest, QueryPrintsRealsThatReadBackExactly) {
  Index ix(file());
  const Table t = ix.query("SELECT 0.1 + 0.2 AS x, 7 AS n, 'txt' AS s, NULL AS z");
  EXPECT_EQ(std::stod(cell(t, 0, "x")), 0.1 + 0.2);
  EXPECT_TRUE(t.rows[0][0].number);
  EXPECT_TRUE(t.rows[0][1].number);
  EXPECT_FALSE(t.rows[0][2].number);
  EXPECT_FALSE(t.rows[0][3].text);
}

// ---------------------------------------------------------------------------------------------------
// Refusals that leave the file alone

TEST_F(IndexTest, RefusesAFileThatIsNotSqlite) {
  const std::string path = file("notes.txt");
  std::string junk;
  for (int i = 0; i < 200; ++i) junk += "this is not a database, line " + std::to_string(i) + "\n";
  std::ofstream(path, std::ios::binary) << junk;
  expect_input_error_naming(path, [&] { Index ix(path); }, "not a database");
  expect_input_error_naming(path, [&] { Index ix(path, Index::Mode::read_only); }, "not a database");
  EXPECT_EQ(read_file(path), junk);
  EXPECT_EQ(std::distance(fs::directory_iterator(dir_), fs::directory_iterator()), 1);  // no -wal, -shm, -journal
}

TEST_F(IndexTest, RefusesANewerSchemaAndAForeignDatabase) {
  {
    Index ix(file());
    ix.begin_run(run_of(Stage::fit, std::nullopt));
    ix.query("INSERT INTO schema_version (version) VALUES (" + std::to_string(kIndexSchemaVersion + 1) + ")");
  }
  const std::string before = read_file(file());
  expect_input_error_naming(file(), [&] { Index ix(file()); }, "version " + std::to_string(kIndexSchemaVersion + 1));
  expect_input_error_naming(file(), [&] { Index ix(file(), Index::Mode::read_only); }, "newer");
  EXPECT_EQ(read_file(file()), before);

  const std::string other = file("other.sqlite");
  {
    Index ix(other);
    ix.query("DROP TABLE schema_version");
  }
  expect_input_error_naming(other, [&] { Index ix(other); }, "schema_version");
}

TEST_F(IndexTest, ReadingAMissingIndexCreatesNothing) {
  expect_input_error_naming(file(), [&] { Index ix(file(), Index::Mode::read_only); }, "no such file");
  EXPECT_FALSE(fs::exists(file()));
}

TEST_F(IndexTest, ALockHeldTooLongIsReportedAndChangesNothing) {
  Index holder(file());
  Index waiter(file(), Index::Mode::read_write, 0.2);
  Index::Transaction tx(holder);
  holder.begin_run(run_of(Stage::fit, std::nullopt));
  expect_input_error_naming(file(), [&] { waiter.begin_run(run_of(Stage::fit, std::nullopt)); }, "locked");
  EXPECT_EQ(count(waiter, "SELECT count(*) FROM runs"), 0);  // readers are not blocked, and see no half
  tx.commit();
  EXPECT_EQ(count(waiter, "SELECT count(*) FROM runs"), 1);
}

// ---------------------------------------------------------------------------------------------------
// Many processes

// Eight processes open a file that does not exist yet, all at once, and each commits 200 transactions;
// every row must land, and the schema must have been made exactly once.
TEST_F(IndexTest, ParallelWritersLoseNoRow) {
  constexpr int kWriters = 8, kTransactions = 200;
  std::vector<pid_t> pids;
  for (int w = 0; w < kWriters; ++w) {
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      int rc = 0;
      try {
        Index ix(file());
        for (int i = 0; i < kTransactions; ++i) {
          RunRecord r = run_of(Stage::load, std::nullopt, case_of("case_" + std::to_string(w % 3)));
          r.seed = w * 1000 + i;
          Index::Transaction tx(ix);  // one transaction: the run and its parameter land together
          const auto id = ix.begin_run(r);
          ix.add_parameters(id, {{"writer", std::to_string(w), ""}});
          tx.commit();
        }
      } catch (const std::exception& e) {
        std::fprintf(stderr, "writer %d: %s\n", w, e.what());
        rc = 1;
      }
      ::_exit(rc);
    }
    pids.push_back(pid);
  }
  for (pid_t pid : pids) {
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  }
  Index ix(file());
  EXPECT_EQ(count(ix, "SELECT count(*) FROM runs"), kWriters * kTransactions);
  EXPECT_EQ(count(ix, "SELECT count(DISTINCT seed) FROM runs"), kWriters * kTransactions);
  EXPECT_EQ(count(ix, "SELECT count(*) FROM parameters"), kWriters * kTransactions);
  EXPECT_EQ(count(ix, "SELECT count(*) FROM cases"), 3);
  EXPECT_EQ(count(ix, "SELECT count(*) FROM schema_version"), 1);
  EXPECT_EQ(cell(ix.query("PRAGMA integrity_check"), 0, "integrity_check"), "ok");
}

// A writer killed inside its transaction must leave a sound file with everything committed before it,
// nothing of its own, and the lock free for the next writer.
TEST_F(IndexTest, AWriterKilledMidTransactionLeavesTheRestIntact) {
  {
    Index ix(file());
    for (int i = 0; i < 20; ++i) ix.add_metrics(ix.begin_run(run_of(Stage::fit, std::nullopt)), {{"m", 1.0 * i, ""}});
  }
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::close(ready[0]);
    try {
      Index ix(file());
      Index::Transaction tx(ix);
      for (int i = 0; i < 500; ++i) {
        const auto id = ix.begin_run(run_of(Stage::deposit, 1));
        ix.add_metrics(id, {{"doomed", 0, ""}});
      }
      (void)!::write(ready[1], "x", 1);
      ::pause();
    } catch (...) {
    }
    ::_exit(1);
  }
  ::close(ready[1]);
  char c = 0;
  ASSERT_EQ(::read(ready[0], &c, 1), 1);
  ::close(ready[0]);
  ::kill(pid, SIGKILL);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFSIGNALED(status));

  Index ix(file(), Index::Mode::read_write, 5.0);
  EXPECT_EQ(cell(ix.query("PRAGMA integrity_check"), 0, "integrity_check"), "ok");
  EXPECT_EQ(count(ix, "SELECT count(*) FROM runs"), 20);
  EXPECT_EQ(count(ix, "SELECT count(*) FROM metrics WHERE name = 'm'"), 20);
  EXPECT_EQ(count(ix, "SELECT count(*) FROM metrics WHERE name = 'doomed'"), 0);
  const auto id = ix.begin_run(run_of(Stage::fit, std::nullopt));
  EXPECT_GT(id, 20);
  EXPECT_EQ(count(ix, "SELECT count(*) FROM runs"), 21);
}

// ---------------------------------------------------------------------------------------------------
// pilebed-query, where the build made it

TEST_F(IndexTest, QueryToolExitCodes) {
  const fs::path tool = fs::path(PILEBED_BINARY_DIR) / "pilebed-query";
  if (!fs::exists(tool)) GTEST_SKIP() << tool << " not built";
  {
    Index ix(file());
    const auto id = ix.begin_run(run_of(Stage::fit, std::nullopt));
    ix.finish_run(id, RunStatus::ok);
  }
  auto run = [&](const std::string& args) {
    const std::string cmd = "'" + tool.string() + "' " + args + " > '" + file("out.txt") + "' 2> '" + file("err.txt") + "'";
    const int status = std::system(cmd.c_str());
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  };
  EXPECT_EQ(run("--index '" + file() + "' runs --format csv"), 0);
  EXPECT_NE(read_file(file("out.txt")).find("fit"), std::string::npos);
  EXPECT_EQ(run("--index '" + file() + "' lineage 1 --format json"), 0);
  EXPECT_EQ(run("--index '" + file() + "' table2"), 0);
  EXPECT_EQ(run("--index '" + file() + "' ratios"), 0);
  EXPECT_EQ(run("--index '" + file() + "' sql 'SELECT count(*) AS n FROM runs' --format csv"), 0);
  EXPECT_EQ(read_file(file("out.txt")), "n\n1\n");
  EXPECT_EQ(run("--index '" + file("missing.sqlite") + "' runs"), 2);
  EXPECT_NE(read_file(file("err.txt")).find(file("missing.sqlite")), std::string::npos);
  EXPECT_FALSE(fs::exists(file("missing.sqlite")));
  EXPECT_EQ(run("--index '" + file() + "' sql 'DELETE FROM runs'"), 2);
  EXPECT_EQ(run("--index '" + file() + "' lineage 99"), 2);
  EXPECT_EQ(run("--index '" + file() + "' nonsense"), 2);
  EXPECT_EQ(run("--version"), 0);
}

// pilebed-query costs on runs whose times are known: each metric lands in its column, the shares are of
// the stepping loop, and the last row sums the runs (the numbers below are worked by hand from the inputs).
TEST_F(IndexTest, QueryCostsGivesEachRunsPhasesAndTheirSum) {
  const fs::path tool = fs::path(PILEBED_BINARY_DIR) / "pilebed-query";
  if (!fs::exists(tool)) GTEST_SKIP() << tool << " not built";
  {
    Index ix(file());
    auto stepping = [&](Stage stage, std::optional<std::int64_t> parent, std::optional<CaseRecord> c, int threads,
                        std::int64_t steps, double wall, double elements, std::vector<double> phases, double rss) {
      RunRecord r = run_of(stage, parent, std::move(c));
      r.threads = threads;
      const auto id = ix.begin_run(r);
      const char* names[] = {"time_loop_s",   "time_forces_s", "time_integrate_s",  "time_neighbour_s",
                             "time_guards_s", "time_measure_s", "time_ledger_s", "time_checkpoint_s"};
      std::vector<Metric> m{{"world_elements", elements, "-"}, {"peak_rss_mib", rss, "MiB"}};
      for (std::size_t i = 0; i < phases.size(); ++i) m.push_back({names[i], phases[i], "s"});
      ix.add_metrics(id, m);
      RunFinish f;
      f.wall_time_s = wall;
      f.steps = steps;
      ix.finish_run(id, RunStatus::ok, f);
      return id;
    };
    const auto fit = ix.begin_run(run_of(Stage::fit, std::nullopt));
    ix.finish_run(fit, RunStatus::ok);
    const auto bed = stepping(Stage::deposit, fit, std::nullopt, 2, 1000, 10.0, 500, {8, 4, 2, 1, 0.5, 0, 0.25, 0.25}, 100);
    const auto ins = stepping(Stage::install, bed, case_of("single_open"), 1, 2000, 30.0, 600, {25, 10, 10, 2.5, 0, 1.25, 0, 0}, 120);
    ix.add_metrics(ins, {{"mean_threads", 1.5, "-"}});  // it shared the cores: started on one, its mean is 1.5
    const auto failed = ix.begin_run(run_of(Stage::cure, bed, case_of("single_open")));
    ix.finish_run(failed, RunStatus::failed);  // not a cost of the results: left out
  }
  const std::string cmd = "'" + tool.string() + "' --index '" + file() + "' --format json costs > '" + file("out.json") + "'";
  ASSERT_EQ(std::system(cmd.c_str()), 0);
  const auto rows = nlohmann::json::parse(read_file(file("out.json")));
  ASSERT_EQ(rows.size(), 4u);  // fit, deposit, install, all
  EXPECT_EQ(rows[0]["stage"], "fit");
  EXPECT_TRUE(rows[0]["ms_per_step"].is_null());
  const auto& d = rows[1];
  EXPECT_EQ(d["case_name"], "(shared)");
  EXPECT_EQ(d["threads"], 2);
  EXPECT_DOUBLE_EQ(d["ms_per_step"].get<double>(), 10.0);                // 10 s / 1000 steps
  EXPECT_DOUBLE_EQ(d["element_steps_per_s"].get<double>(), 50000.0);     // 1000 × 500 / 10 s
  EXPECT_DOUBLE_EQ(d["forces"].get<double>(), 0.5);                      // 4 of the loop's 8 s
  EXPECT_DOUBLE_EQ(d["integrate"].get<double>(), 0.25);
  EXPECT_DOUBLE_EQ(d["neighbour"].get<double>(), 0.125);
  EXPECT_DOUBLE_EQ(d["guards"].get<double>(), 0.0625);
  EXPECT_DOUBLE_EQ(d["ledger"].get<double>(), 0.03125);
  EXPECT_DOUBLE_EQ(d["checkpoints"].get<double>(), 0.03125);
  EXPECT_NEAR(d["other"].get<double>(), 0.0, 1e-15);
  const auto& i = rows[2];
  EXPECT_EQ(i["case_name"], "single_open");
  EXPECT_DOUBLE_EQ(i["threads"].get<double>(), 1.5);  // the mean, not the share it started with
  EXPECT_DOUBLE_EQ(i["ms_per_step"].get<double>(), 15.0);
  EXPECT_DOUBLE_EQ(i["element_steps_per_s"].get<double>(), 40000.0);
  EXPECT_DOUBLE_EQ(i["measure"].get<double>(), 0.05);
  EXPECT_DOUBLE_EQ(i["other"].get<double>(), 0.05);  // 25 − 10 − 10 − 2.5 − 1.25 = 1.25 s of 25
  const auto& all = rows[3];
  EXPECT_EQ(all["stage"], "(all)");
  EXPECT_TRUE(all["run_id"].is_null());
  EXPECT_EQ(all["steps"], 3000);
  EXPECT_DOUBLE_EQ(all["wall_time_s"].get<double>(), 40.0);
  EXPECT_DOUBLE_EQ(all["peak_rss_mib"].get<double>(), 120.0);
  EXPECT_GE(all["span_s"].get<double>(), 0.0);
  EXPECT_EQ(all["started_at"], rows[0]["started_at"]);
  EXPECT_EQ(all["ended_at"], rows[2]["ended_at"]);
}
