#include "core/io/index.hpp"

#include <sqlite3.h>

#include <algorithm>
#include <map>
#include <set>
#include <tuple>
#include <array>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <thread>
#include <type_traits>

#include "core/base/error.hpp"

namespace pilebed {
namespace {

// results_schema/index.sql, embedded (see the header of the .inc for why and how it is kept equal).
constexpr std::string_view kSchemaSql =
#include "index_schema.inc"
    ;

// kMigrations[v - 1] upgrades an index from version v to v + 1, inside the transaction that also records
// the new version; each is a copy of results_schema/migrations/<v>_to_<v+1>.sql, embedded the way the
// schema is.
constexpr std::array<std::string_view, 2> kMigrations{
    std::string_view{
#include "index_migration_1_to_2.inc"
    },
    std::string_view{
#include "index_migration_2_to_3.inc"
    },
};
static_assert(kMigrations.size() == kIndexSchemaVersion - 1,
              "every schema version above 1 needs the migration that reaches it");

using Clock = std::chrono::steady_clock;

bool is_busy(int rc) { return (rc & 0xff) == SQLITE_BUSY || (rc & 0xff) == SQLITE_LOCKED; }

std::string shortest(double x) {
  char buf[32];
  auto r = std::to_chars(buf, buf + sizeof buf, x);
  return std::string(buf, r.ptr);
}

RunStatus status_from_string(std::string_view s) {
  if (s == "ok") return RunStatus::ok;
  if (s == "failed") return RunStatus::failed;
  return RunStatus::running;
}

}  // namespace

std::string_view to_string(Stage s) {
  switch (s) {
    case Stage::fit: return "fit";
    case Stage::deposit: return "deposit";
    case Stage::install: return "install";
    case Stage::cure: return "cure";
    case Stage::load: return "load";
  }
  return "?";
}

std::string_view to_string(RunStatus s) {
  switch (s) {
    case RunStatus::running: return "running";
    case RunStatus::ok: return "ok";
    case RunStatus::failed: return "failed";
  }
  return "?";
}

std::string_view to_string(PileRole r) {
  switch (r) {
    case PileRole::single: return "single";
    case PileRole::left: return "left";
    case PileRole::centre: return "centre";
    case PileRole::right: return "right";
    case PileRole::other: return "other";
  }
  return "?";
}

std::string_view to_string(CapacityKind k) { return k == CapacityKind::max ? "max" : "at_0.1D"; }

void check_stage_name(std::string_view name, const std::string& source, const std::string& field) {
  bool ok = !name.empty() && name.size() <= kMaxStageName && name[0] >= 'a' && name[0] <= 'z';
  for (char c : name) ok = ok && ((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_');
  if (!ok)
    throw InputError(source, field,
                     "a stage name: a lowercase letter, then lowercase letters, digits or '_', at most " +
                         std::to_string(kMaxStageName) + " characters",
                     "\"" + std::string(name) + "\"");
}

// ---------------------------------------------------------------------------------------------------
// The connection and the few primitives everything else is written in.

namespace {

struct Connection {
  using Mode = Index::Mode;
  std::string path;
  Mode mode;
  double busy_timeout_s;
  sqlite3* db = nullptr;
  int tx_depth = 0;

  Connection(std::string p, Mode m, double timeout_s) : path(std::move(p)), mode(m), busy_timeout_s(timeout_s) {}
  ~Connection() { sqlite3_close_v2(db); }
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  std::string errmsg(int rc) const { return db ? sqlite3_errmsg(db) : sqlite3_errstr(rc); }

  // What a failure means to the user decides the exception: a lock held too long, a file that is not
  // an index, or a value the schema refuses are bad input (exit 2); anything else (disk full, I/O) is
  // not.
  [[noreturn]] void fail(int rc, const std::string& what) const {
    const std::string msg = errmsg(rc);
    switch (rc & 0xff) {
      case SQLITE_BUSY:
      case SQLITE_LOCKED:
        throw InputError(path, what,
                         "the index to be free within " + shortest(busy_timeout_s) + " s",
                         "another process kept it locked (" + msg + ")");
      case SQLITE_NOTADB:
        throw InputError(path, "header", "an SQLite database holding a pilebed index", msg);
      case SQLITE_CORRUPT:
        throw InputError(path, what, "an intact SQLite database", msg);
      case SQLITE_CONSTRAINT:
      case SQLITE_MISMATCH:
      case SQLITE_RANGE:
        throw InputError(path, what, "values the index schema accepts", msg);
      case SQLITE_READONLY:
      case SQLITE_PERM:
      case SQLITE_CANTOPEN:
      case SQLITE_AUTH:
        throw InputError(path, what, "a file this process may open and write", msg);
      default:
        throw Error(path + ": " + what + ": " + msg);
    }
  }

  // The busy timeout covers ordinary lock waits; this loop covers the SQLITE_BUSY answers that SQLite
  // gives without calling the busy handler (WAL recovery by another connection, a lock taken while
  // the WAL index is being rebuilt), up to the same deadline.
  int step_retry(sqlite3_stmt* s) const {
    const auto deadline = Clock::now() + std::chrono::duration<double>(busy_timeout_s);
    auto pause = std::chrono::milliseconds(1);
    for (;;) {
      const int rc = sqlite3_step(s);
      if (!is_busy(rc) || Clock::now() >= deadline) return rc;
      sqlite3_reset(s);
      std::this_thread::sleep_for(pause);
      pause = std::min(pause * 2, std::chrono::milliseconds(50));
    }
  }

  void exec(const std::string& sql, const std::string& what) const {
    sqlite3_stmt* s = nullptr;
    int rc = sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr);
    if (rc == SQLITE_OK) {
      rc = step_retry(s);
      if (rc == SQLITE_ROW || rc == SQLITE_DONE) rc = SQLITE_OK;
    }
    sqlite3_finalize(s);
    if (rc != SQLITE_OK) fail(rc, what);
  }

  // A script of several statements, run inside a transaction that already holds the write lock.
  void exec_script(std::string_view sql, const std::string& what) const {
    const std::string text(sql);
    char* err = nullptr;
    const int rc = sqlite3_exec(db, text.c_str(), nullptr, nullptr, &err);
    if (rc != SQLITE_OK) {
      const std::string msg = err ? err : sqlite3_errstr(rc);
      sqlite3_free(err);
      throw Error(path + ": " + what + ": " + msg);
    }
  }

  void require_writable(const std::string& what) const {
    if (mode == Mode::read_only)
      throw InputError(path, what, "an index opened for writing", "it was opened read-only");
  }

  int begin() {
    require_writable("transaction");
    if (tx_depth == 0)
      exec("BEGIN IMMEDIATE", "BEGIN IMMEDIATE");
    else
      exec("SAVEPOINT pilebed_" + std::to_string(tx_depth), "SAVEPOINT");
    return ++tx_depth;
  }

  void commit(int depth) {
    if (depth != tx_depth) throw Error(path + ": transactions committed out of order");
    if (depth == 1)
      exec("COMMIT", "COMMIT");
    else
      exec("RELEASE pilebed_" + std::to_string(depth - 1), "RELEASE");
    --tx_depth;
  }

  // Never throws: it runs from destructors, often while an exception is on its way out. SQLite may
  // already have rolled back on its own (disk full, I/O error), which is why the errors are ignored.
  void rollback(int depth) noexcept {
    if (depth == 1) {
      if (!sqlite3_get_autocommit(db)) sqlite3_exec(db, "ROLLBACK", nullptr, nullptr, nullptr);
    } else {
      const std::string sp = "pilebed_" + std::to_string(depth - 1);
      sqlite3_exec(db, ("ROLLBACK TO " + sp + "; RELEASE " + sp).c_str(), nullptr, nullptr, nullptr);
    }
    tx_depth = depth - 1;
  }

  // -1: an SQLite file with tables but no schema_version (not ours); 0: empty; else the version.
  int read_version() const;
  void open();
  void create_or_migrate();
  void check_foreign_keys(int from_version) const;
  void check_version(int version) const;
};

// A prepared statement bound to the connection that reports its errors.
class Stmt {
 public:
  Stmt(const Connection& c, std::string_view sql, std::string what) : c_(c), what_(std::move(what)) {
    const int rc = sqlite3_prepare_v2(c_.db, sql.data(), static_cast<int>(sql.size()), &s_, nullptr);
    if (rc != SQLITE_OK) c_.fail(rc, what_);
  }
  ~Stmt() { sqlite3_finalize(s_); }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;

  Stmt& bind(int i, std::int64_t v) { return check(sqlite3_bind_int64(s_, i, v)); }
  Stmt& bind(int i, double v) { return check(sqlite3_bind_double(s_, i, v)); }
  // Empty text is "not known": NULL.
  Stmt& bind(int i, const std::string& v) {
    if (v.empty()) return check(sqlite3_bind_null(s_, i));
    return check(sqlite3_bind_text(s_, i, v.data(), static_cast<int>(v.size()), SQLITE_TRANSIENT));
  }
  Stmt& bind(int i, std::string_view v) { return bind(i, std::string(v)); }
  // A value read from another statement, as SQLite holds it (type and bits).
  Stmt& bind_value(int i, const sqlite3_value* v) { return check(sqlite3_bind_value(s_, i, v)); }
  template <class T>
  Stmt& bind(int i, const std::optional<T>& v) {
    if (!v) return check(sqlite3_bind_null(s_, i));
    if constexpr (std::is_floating_point_v<T>)
      return bind(i, static_cast<double>(*v));
    else
      return bind(i, static_cast<std::int64_t>(*v));
  }

  // true: a row is ready. Only the first step of an execution is retried on SQLITE_BUSY: once rows
  // have been read, starting over would repeat them.
  bool step() {
    const int rc = stepped_ ? sqlite3_step(s_) : c_.step_retry(s_);
    stepped_ = true;
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    c_.fail(rc, what_);
  }
  void run() {
    while (step()) {
    }
    reset();
  }
  void reset() {
    sqlite3_reset(s_);
    sqlite3_clear_bindings(s_);
    stepped_ = false;
  }

  bool null(int col) const { return sqlite3_column_type(s_, col) == SQLITE_NULL; }
  std::int64_t integer(int col) const { return sqlite3_column_int64(s_, col); }
  double real(int col) const { return sqlite3_column_double(s_, col); }
  std::string text(int col) const {
    const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(s_, col));
    return p ? std::string(p, static_cast<std::size_t>(sqlite3_column_bytes(s_, col))) : std::string();
  }
  template <class T>
  std::optional<T> opt(int col) const {
    if (null(col)) return std::nullopt;
    if constexpr (std::is_floating_point_v<T>)
      return static_cast<T>(real(col));
    else
      return static_cast<T>(integer(col));
  }
  sqlite3_stmt* get() const { return s_; }

 private:
  Stmt& check(int rc) {
    if (rc != SQLITE_OK) c_.fail(rc, what_);
    return *this;
  }
  const Connection& c_;
  std::string what_;
  sqlite3_stmt* s_ = nullptr;
  bool stepped_ = false;
};

int Connection::read_version() const {
  Stmt s(*this,
         "SELECT (SELECT count(*) FROM sqlite_master),"
         "       (SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = 'schema_version')",
         "sqlite_master");
  s.step();
  const std::int64_t objects = s.integer(0), has_version = s.integer(1);
  if (has_version == 0) return objects == 0 ? 0 : -1;
  Stmt v(*this, "SELECT MAX(version) FROM schema_version", "schema_version");
  v.step();
  return v.null(0) ? -1 : static_cast<int>(v.integer(0));
}

void Connection::check_version(int version) const {
  const std::string want = std::to_string(kIndexSchemaVersion);
  if (version < 0)
    throw InputError(path, "schema_version", "a pilebed index (an SQLite database with a schema_version table)",
                     "an SQLite database without one");
  if (version > kIndexSchemaVersion)
    throw InputError(path, "schema_version", "schema version " + want + " or older (what this pilebed reads)",
                     "version " + std::to_string(version) + "; use the newer pilebed that wrote it");
  if (mode == Mode::read_only && version == 0)
    throw InputError(path, "schema_version", "a pilebed index", "an empty SQLite database");
  if (mode == Mode::read_only && version < kIndexSchemaVersion)
    throw InputError(path, "schema_version", "schema version " + want,
                     "version " + std::to_string(version) + "; open it once for writing (any stage) to migrate it");
}

// Every refusal happens before the first write, so a file that is refused is left as it was.
void Connection::open() {
  std::error_code ec;
  const auto kind = std::filesystem::status(path, ec).type();
  if (kind == std::filesystem::file_type::none)
    throw InputError(path, "file", "a path this process may look at", ec.message());
  if (mode == Mode::read_only && kind == std::filesystem::file_type::not_found)
    throw InputError(path, "file", "an existing pilebed index", "no such file");
  if (kind != std::filesystem::file_type::not_found && kind != std::filesystem::file_type::regular)
    throw InputError(path, "file", "an SQLite index file", "something that is not a regular file");
  const int flags = (mode == Mode::read_only ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE) |
                    SQLITE_OPEN_NOMUTEX;
  const int rc = sqlite3_open_v2(path.c_str(), &db, flags, nullptr);
  if (rc != SQLITE_OK) fail(rc, "open");
  sqlite3_extended_result_codes(db, 1);
  sqlite3_busy_timeout(db, static_cast<int>(std::lround(busy_timeout_s * 1000)));
  // A record takes its lock before the first read and keeps it: set before anything touches the file.
  if (mode == Mode::record) exec("PRAGMA locking_mode = EXCLUSIVE", "PRAGMA locking_mode");
  check_version(read_version());
  exec("PRAGMA foreign_keys = ON", "PRAGMA foreign_keys");
  if (mode == Mode::read_only) return;

  if (mode == Mode::record) {
    // The rollback journal: no shared-memory file, so a network file system serves as well as a local
    // disk. A killed job leaves a hot journal that its next attempt rolls back on opening.
    Stmt j(*this, "PRAGMA journal_mode = DELETE", "PRAGMA journal_mode");
    j.step();
    if (j.text(0) != "delete") throw InputError(path, "journal_mode", "delete (a rollback journal)", j.text(0));
    exec("PRAGMA synchronous = FULL", "PRAGMA synchronous");
  } else {
    Stmt wal(*this, "PRAGMA journal_mode = WAL", "PRAGMA journal_mode");
    wal.step();
    const std::string got = wal.text(0);
    if (got != "wal")
      throw InputError(path, "journal_mode", "wal (a local file system that supports it)", got);
    // In WAL mode NORMAL keeps every committed transaction through a killed process; only a power cut
    // can lose the last few commits, and never corrupts the file.
    exec("PRAGMA synchronous = NORMAL", "PRAGMA synchronous");
  }

  // Creation and migration race between parallel stages on a new file: the version is read again
  // under the write lock, so exactly one of them does the work.
  if (read_version() == kIndexSchemaVersion) return;
  create_or_migrate();
}

// A new file gets the schema; an older one every migration up to this version, with the version rows, in
// one transaction (a failure leaves the file as it was). A migration may remake a table that others refer
// to, the way SQLite prescribes (lang_altertable.html, "Making Other Kinds Of Table Schema Changes"):
// foreign keys off, set outside the transaction (inside one the pragma does nothing), so that dropping the
// old table deletes nothing; legacy_alter_table on, so that renaming it leaves the other tables' references
// to its name as they are (results_schema/migrations/); PRAGMA foreign_key_check before the commit. Both
// settings go back to what open() set, whatever happens.
void Connection::create_or_migrate() {
  exec("PRAGMA foreign_keys = OFF", "PRAGMA foreign_keys");
  exec("PRAGMA legacy_alter_table = ON", "PRAGMA legacy_alter_table");
  try {
    const int depth = begin();
    try {
      const int version = read_version();
      check_version(version);
      if (version == 0) {
        exec_script(kSchemaSql, "creating the schema");
      } else {
        for (int v = version; v < kIndexSchemaVersion; ++v) {
          exec_script(kMigrations[static_cast<std::size_t>(v - 1)], "migrating from version " + std::to_string(v));
          Stmt(*this, "INSERT INTO schema_version (version) VALUES (?1)", "schema_version")
              .bind(1, std::int64_t{v + 1})
              .run();
        }
        check_foreign_keys(version);
      }
      commit(depth);
    } catch (...) {
      rollback(depth);
      throw;
    }
  } catch (...) {
    sqlite3_exec(db, "PRAGMA legacy_alter_table = OFF; PRAGMA foreign_keys = ON", nullptr, nullptr, nullptr);
    throw;
  }
  exec("PRAGMA legacy_alter_table = OFF", "PRAGMA legacy_alter_table");
  exec("PRAGMA foreign_keys = ON", "PRAGMA foreign_keys");
}

// After a migration, with the keys off while it ran: every row must still refer to rows the index holds.
void Connection::check_foreign_keys(int from_version) const {
  Stmt fk(*this, "PRAGMA foreign_key_check", "foreign_key_check");
  if (fk.step())
    throw InputError(path, "foreign_key_check", "rows that refer to rows the index holds",
                     "row " + fk.text(1) + " of " + fk.text(0) + " refers to a missing row of " + fk.text(2) +
                         " (migrating from version " + std::to_string(from_version) + "; the file is left as it was)");
}

}  // namespace

// ---------------------------------------------------------------------------------------------------

struct Index::Impl : Connection {
  using Connection::Connection;

  // The case's id, the row made if it is new (a description fills one that had none): what a new run
  // and a merged one both need.
  std::int64_t case_id_of(const CaseRecord& c) const {
    Stmt st(*this,
            "INSERT INTO cases (name, scale, description) VALUES (?1, ?2, ?3) "
            "ON CONFLICT (name, scale) DO UPDATE SET description = COALESCE(cases.description, excluded.description) "
            "RETURNING case_id",
            "cases");
    st.bind(1, c.name).bind(2, c.scale).bind(3, c.description);
    st.step();
    return st.integer(0);
  }
};

Index::Index(const std::string& path, Mode mode, double busy_timeout_s)
    : impl_(std::make_unique<Impl>(path, mode, busy_timeout_s)) {
  impl_->open();
}

Index::~Index() = default;

const std::string& Index::path() const { return impl_->path; }
int Index::schema_version() const { return impl_->read_version(); }
std::string_view Index::schema_sql() { return kSchemaSql; }
std::string_view Index::migration_sql(int from_version) {
  if (from_version < 1 || from_version >= kIndexSchemaVersion) return {};
  return kMigrations[static_cast<std::size_t>(from_version - 1)];
}

Index::Transaction::Transaction(Index& index) : index_(index), depth_(index.impl_->begin()) {}

Index::Transaction::~Transaction() {
  if (open_) index_.impl_->rollback(depth_);
}

void Index::Transaction::commit() {
  index_.impl_->commit(depth_);
  open_ = false;
}

std::int64_t Index::begin_run(const RunRecord& run) {
  check_stage_name(run.stage, impl_->path, "runs.stage");
  Transaction tx(*this);
  std::optional<std::int64_t> case_id;
  if (run.case_record) case_id = impl_->case_id_of(*run.case_record);
  Stmt s(*impl_,
         "INSERT INTO runs (case_id, stage, parent_run_id, input_digest, output_digest, output_path, threads,"
         " program_version, git_revision, seed, scene_digest, steps, message)"
         " VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)",
         "runs");
  s.bind(1, case_id)
      .bind(2, run.stage)
      .bind(3, run.parent_run_id)
      .bind(4, run.input_digest)
      .bind(5, run.output_digest)
      .bind(6, run.output_path)
      .bind(7, run.threads)
      .bind(8, run.program_version)
      .bind(9, run.git_revision)
      .bind(10, run.seed)
      .bind(11, run.scene_digest)
      .bind(12, run.steps)
      .bind(13, run.message);
  s.run();
  const std::int64_t id = sqlite3_last_insert_rowid(impl_->db);
  tx.commit();
  return id;
}

void Index::finish_run(std::int64_t run_id, RunStatus status, const RunFinish& result) {
  if (status == RunStatus::running)
    throw Error(impl_->path + ": finish_run: run " + std::to_string(run_id) + " must end ok or failed");
  Transaction tx(*this);
  Stmt s(*impl_,
         "UPDATE runs SET status = ?2, ended_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'),"
         " output_digest = COALESCE(?3, output_digest), output_path = COALESCE(?4, output_path),"
         " wall_time_s = COALESCE(?5, wall_time_s), steps = COALESCE(?6, steps), message = COALESCE(?7, message)"
         " WHERE run_id = ?1 AND status = 'running'",
         "runs");
  s.bind(1, run_id)
      .bind(2, to_string(status))
      .bind(3, result.output_digest)
      .bind(4, result.output_path)
      .bind(5, result.wall_time_s)
      .bind(6, result.steps)
      .bind(7, result.message);
  s.run();
  if (sqlite3_changes(impl_->db) == 0) {
    Stmt q(*impl_, "SELECT status FROM runs WHERE run_id = ?1", "runs");
    q.bind(1, run_id);
    if (!q.step()) throw InputError(impl_->path, "run_id", "an existing run", std::to_string(run_id));
    throw InputError(impl_->path, "runs.status", "run " + std::to_string(run_id) + " to be running", q.text(0));
  }
  tx.commit();
}

void Index::add_parameters(std::int64_t run_id, const std::vector<Parameter>& parameters) {
  Transaction tx(*this);
  Stmt s(*impl_, "INSERT INTO parameters (run_id, name, value, unit) VALUES (?1, ?2, ?3, ?4)", "parameters");
  for (const auto& p : parameters) {
    s.bind(1, run_id).bind(2, p.name).bind(3, p.value).bind(4, p.unit);
    s.run();
  }
  tx.commit();
}

void Index::add_capacities(std::int64_t run_id, const std::vector<Capacity>& capacities) {
  Transaction tx(*this);
  Stmt s(*impl_,
         "INSERT INTO capacities (run_id, pile_index, role, reported, kind, settlement_m, R_p, R_fi, W, R_s_direct,"
         " R_fe) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
         "capacities");
  for (const auto& c : capacities) {
    s.bind(1, run_id)
        .bind(2, std::int64_t{c.pile_index})
        .bind(3, to_string(c.role))
        .bind(4, std::int64_t{c.reported ? 1 : 0})
        .bind(5, to_string(c.kind))
        .bind(6, c.settlement_m)
        .bind(7, c.r_p)
        .bind(8, c.r_fi)
        .bind(9, c.w)
        .bind(10, c.r_s_direct)
        .bind(11, c.r_fe);
    s.run();
  }
  tx.commit();
}

void Index::add_metrics(std::int64_t run_id, const std::vector<Metric>& metrics) {
  Transaction tx(*this);
  Stmt s(*impl_, "INSERT INTO metrics (run_id, name, value, unit) VALUES (?1, ?2, ?3, ?4)", "metrics");
  for (const auto& m : metrics) {
    s.bind(1, run_id).bind(2, m.name).bind(3, m.value).bind(4, m.unit);
    s.run();
  }
  tx.commit();
}

void Index::add_ledger(std::int64_t run_id, const std::vector<LedgerRow>& rows) {
  Transaction tx(*this);
  std::string stage;
  {
    Stmt q(*impl_, "SELECT stage FROM runs WHERE run_id = ?1", "runs");
    q.bind(1, run_id);
    if (!q.step()) throw InputError(impl_->path, "run_id", "an existing run", std::to_string(run_id));
    stage = q.text(0);
  }
  Stmt s(*impl_,
         "INSERT INTO ledger (run_id, stage, step, time_s, E_pot, E_kin, E_strain, D_visc, D_fric, W_boundary,"
         " err_abs, err_rel) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
         "ledger");
  for (const auto& r : rows) {
    s.bind(1, run_id)
        .bind(2, stage)
        .bind(3, r.step)
        .bind(4, r.time_s)
        .bind(5, r.e_pot)
        .bind(6, r.e_kin)
        .bind(7, r.e_strain)
        .bind(8, r.d_visc)
        .bind(9, r.d_fric)
        .bind(10, r.w_boundary)
        .bind(11, r.err_abs)
        .bind(12, r.err_rel);
    s.run();
  }
  tx.commit();
}

namespace {
// A variant's name: letters, digits, '_', '.', '-' (a value such as v0.15 or dt_0.05), at most 64.
void check_variant_name(const std::string& name, const std::string& source) {
  bool ok = !name.empty() && name.size() <= 64;
  for (char c : name)
    ok = ok && ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
                c == '-');
  if (!ok)
    throw InputError(source, "study_runs.variant", "a variant name: 1 to 64 letters, digits, '_', '.' or '-'",
                     "\"" + name + "\"");
}
}  // namespace

void Index::add_study_run(std::int64_t run_id, const StudyTag& tag) {
  check_stage_name(tag.study, impl_->path, "study_runs.study");
  check_variant_name(tag.variant, impl_->path);
  Transaction tx(*this);
  Stmt s(*impl_, "INSERT INTO study_runs (run_id, study, variant, value, reference) VALUES (?1, ?2, ?3, ?4, ?5)",
         "study_runs");
  s.bind(1, run_id).bind(2, tag.study).bind(3, tag.variant).bind(4, tag.value).bind(5, std::int64_t{tag.reference});
  s.run();
  tx.commit();
}

void Index::set_run_message(std::int64_t run_id, const std::string& message) {
  Transaction tx(*this);
  Stmt s(*impl_, "UPDATE runs SET message = ?2 WHERE run_id = ?1 AND status <> 'running'", "runs");
  s.bind(1, run_id).bind(2, message);
  s.run();
  tx.commit();
}

std::vector<RunRecord> Index::lineage(std::int64_t run_id) const {
  // parent_run_id < run_id (a CHECK in the schema) makes the walk end.
  Stmt s(*impl_,
         "WITH RECURSIVE chain (run_id, depth) AS ("
         "  SELECT run_id, 0 FROM runs WHERE run_id = ?1"
         "  UNION ALL"
         "  SELECT r.parent_run_id, chain.depth + 1 FROM chain JOIN runs r ON r.run_id = chain.run_id"
         "  WHERE r.parent_run_id IS NOT NULL)"
         " SELECT r.run_id, c.name, c.scale, c.description, r.stage, r.parent_run_id, r.input_digest,"
         "  r.output_digest, r.output_path, r.status, r.started_at, r.ended_at, r.wall_time_s, r.steps,"
         "  r.threads, r.program_version, r.git_revision, r.seed, r.scene_digest, r.message"
         " FROM chain JOIN runs r ON r.run_id = chain.run_id LEFT JOIN cases c ON c.case_id = r.case_id"
         " ORDER BY chain.depth",
         "runs");
  s.bind(1, run_id);
  std::vector<RunRecord> out;
  while (s.step()) {
    RunRecord r;
    r.run_id = s.integer(0);
    if (!s.null(1)) r.case_record = CaseRecord{s.text(1), s.text(2), s.text(3)};
    r.stage = s.text(4);
    r.parent_run_id = s.opt<std::int64_t>(5);
    r.input_digest = s.text(6);
    r.output_digest = s.text(7);
    r.output_path = s.text(8);
    r.status = status_from_string(s.text(9));
    r.started_at = s.text(10);
    r.ended_at = s.text(11);
    r.wall_time_s = s.opt<double>(12);
    r.steps = s.opt<std::int64_t>(13);
    r.threads = s.opt<int>(14);
    r.program_version = s.text(15);
    r.git_revision = s.text(16);
    r.seed = s.opt<std::int64_t>(17);
    r.scene_digest = s.text(18);
    r.message = s.text(19);
    out.push_back(std::move(r));
  }
  if (out.empty()) throw InputError(impl_->path, "run_id", "an existing run", std::to_string(run_id));
  return out;
}

std::optional<std::int64_t> Index::find_run_by_output(const std::string& digest) const {
  Stmt s(*impl_,
         "SELECT run_id FROM runs WHERE output_digest = ?1 AND status = 'ok' ORDER BY run_id DESC LIMIT 1",
         "runs");
  s.bind(1, digest);
  if (!s.step()) return std::nullopt;
  return s.integer(0);
}

// ---------------------------------------------------------------------------------------------------
// Merging records (results_schema/index.md, "Records")

namespace {

// One finished run of a record: what merge_records orders by and looks up; the rest is copied as is.
struct RecordRun {
  std::size_t record = 0;  // position in the list of records
  std::int64_t run_id = 0;  // its id in the record
  std::string stage, status, input_digest, output_digest, started_at;
  std::optional<CaseRecord> case_record;
};

// Copies the rows `select` yields for run `from_id` of `from` into `to` through `insert`, whose ?1 is
// the run's new id and ?2, ?3, ... the selected columns in order. Values go across as SQLite holds them
// (type and bits), so a capacity reads back as the same double it was in the record.
void copy_rows(const Connection& from, std::int64_t from_id, std::string_view select, const Connection& to,
               std::int64_t to_id, std::string_view insert, const std::string& what) {
  Stmt src(from, select, what);
  src.bind(1, from_id);
  Stmt dst(to, insert, what);
  const int n = sqlite3_column_count(src.get());
  while (src.step()) {
    dst.bind(1, to_id);
    for (int c = 0; c < n; ++c) dst.bind_value(c + 2, sqlite3_column_value(src.get(), c));
    dst.run();
  }
}

// Parents before children: Kahn's order over "my input digest is your output digest", taking among the
// runs that are free the one that started first (then record and run id), so the order, and with it the
// run ids the index hands out, depends only on the records, not on the order they were named in.
std::vector<RecordRun> parents_first(std::vector<RecordRun> runs, const std::vector<std::string>& records) {
  std::map<std::string, std::vector<std::size_t>> producers;  // output digest -> ok runs that wrote it
  for (std::size_t i = 0; i < runs.size(); ++i)
    if (runs[i].status == "ok") producers[runs[i].output_digest].push_back(i);
  std::vector<std::size_t> waiting(runs.size(), 0);
  std::vector<std::vector<std::size_t>> children(runs.size());
  for (std::size_t i = 0; i < runs.size(); ++i) {
    if (runs[i].input_digest.empty()) continue;
    const auto p = producers.find(runs[i].input_digest);
    if (p == producers.end()) continue;
    for (std::size_t j : p->second) {
      if (j == i) continue;
      children[j].push_back(i);
      ++waiting[i];
    }
  }
  auto key = [&](std::size_t i) { return std::tie(runs[i].started_at, runs[i].record, runs[i].run_id); };
  auto earlier = [&](std::size_t a, std::size_t b) { return key(a) < key(b); };
  std::set<std::size_t, decltype(earlier)> free(earlier);
  for (std::size_t i = 0; i < runs.size(); ++i)
    if (waiting[i] == 0) free.insert(i);
  std::vector<RecordRun> out;
  out.reserve(runs.size());
  while (!free.empty()) {
    const std::size_t i = *free.begin();
    free.erase(free.begin());
    out.push_back(runs[i]);
    for (std::size_t c : children[i])
      if (--waiting[c] == 0) free.insert(c);
  }
  if (out.size() != runs.size()) {
    for (std::size_t i = 0; i < runs.size(); ++i)
      if (waiting[i] != 0)
        throw InputError(records[runs[i].record], "runs.input_digest",
                         "a lineage without cycles (no run reads a file that it or its descendants wrote)",
                         "run " + std::to_string(runs[i].run_id) + " in a cycle");
  }
  return out;
}

}  // namespace

namespace {

// A record opened read-only: refused when its job left an unfinished transaction or the file is damaged;
// its finished runs, each checked (a known stage, an ok run's digest, an ok load's capacities); `running`
// counts the attempts its job never finished.
std::vector<RecordRun> read_record(const Connection& rec, const std::string& path, std::size_t k, int& running) {
  {
    Stmt q(rec, "PRAGMA quick_check", "quick_check");
    q.step();
    if (q.text(0) != "ok") throw InputError(path, "quick_check", "an intact SQLite file (quick_check: ok)", q.text(0));
  }
  Stmt s(rec,
         "SELECT r.run_id, r.stage, r.status, r.input_digest, r.output_digest, r.started_at, c.name, c.scale,"
         " c.description, (SELECT count(*) FROM capacities k WHERE k.run_id = r.run_id)"
         " FROM runs r LEFT JOIN cases c ON c.case_id = r.case_id ORDER BY r.run_id",
         "runs");
  std::vector<RecordRun> runs;
  running = 0;
  while (s.step()) {
    RecordRun r;
    r.record = k;
    r.run_id = s.integer(0);
    r.stage = s.text(1);
    r.status = s.text(2);
    r.input_digest = s.text(3);
    r.output_digest = s.text(4);
    r.started_at = s.text(5);
    if (!s.null(6)) r.case_record = CaseRecord{s.text(6), s.text(7), s.text(8)};
    if (r.status == "running") {
      ++running;
      continue;
    }
    const std::string field = "runs[run_id " + std::to_string(r.run_id) + "].";
    check_stage_name(r.stage, path, field + "stage");
    if (r.status == "ok" && r.output_digest.empty())
      throw InputError(path, field + "output_digest", "the digest of the file an ok run wrote", "none");
    if (r.status == "ok" && r.stage == "load" && s.integer(9) == 0)
      throw InputError(path, field + "capacities", "the capacities an ok load run records", "none");
    runs.push_back(std::move(r));
  }
  if (runs.empty())
    throw InputError(path, "runs.status", "a finished run (ok or failed) in a record its job completed",
                     running ? std::to_string(running) + " run(s) still 'running' (a job killed and not run again)"
                             : "no runs");
  return runs;
}

// Merged before? An ok run by what it wrote; a failed one, which wrote nothing, by what it read and when it
// started.
bool merged_before(const Connection& into, const RecordRun& r, std::optional<std::int64_t> case_id) {
  Stmt q(into,
         r.status == "ok"
             ? "SELECT run_id FROM runs WHERE stage = ?1 AND case_id IS ?2 AND output_digest = ?3 AND status = 'ok'"
             : "SELECT run_id FROM runs WHERE stage = ?1 AND case_id IS ?2 AND input_digest IS ?4"
               " AND started_at = ?5 AND status = 'failed'",
         "runs");
  q.bind(1, r.stage).bind(2, case_id);
  if (r.status == "ok")
    q.bind(3, r.output_digest);
  else
    q.bind(4, r.input_digest).bind(5, r.started_at);
  return q.step();
}

// One run copied from its record: the run row under its new case and parent, then its parameters,
// metrics, capacities, ledger and study tag. Returns its new id.
std::int64_t copy_run(const Connection& from, const std::string& path, const RecordRun& r, const Connection& into,
                      std::optional<std::int64_t> case_id, std::optional<std::int64_t> parent) {
  Stmt src(from,
           "SELECT stage, input_digest, output_digest, output_path, status, started_at, ended_at, wall_time_s, steps,"
           " threads, program_version, git_revision, seed, scene_digest, message FROM runs WHERE run_id = ?1",
           "runs");
  src.bind(1, r.run_id);
  if (!src.step()) throw InputError(path, "runs", "run " + std::to_string(r.run_id) + " while the merge reads it");
  Stmt ins(into,
           "INSERT INTO runs (case_id, parent_run_id, stage, input_digest, output_digest, output_path, status,"
           " started_at, ended_at, wall_time_s, steps, threads, program_version, git_revision, seed, scene_digest,"
           " message) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17)",
           "runs");
  ins.bind(1, case_id).bind(2, parent);
  for (int c = 0; c < 15; ++c) ins.bind_value(c + 3, sqlite3_column_value(src.get(), c));
  ins.run();
  const std::int64_t id = sqlite3_last_insert_rowid(into.db);
  copy_rows(from, r.run_id, "SELECT name, value, unit FROM parameters WHERE run_id = ?1 ORDER BY rowid", into, id,
            "INSERT INTO parameters (run_id, name, value, unit) VALUES (?1, ?2, ?3, ?4)", "parameters");
  copy_rows(from, r.run_id, "SELECT name, value, unit FROM metrics WHERE run_id = ?1 ORDER BY rowid", into, id,
            "INSERT INTO metrics (run_id, name, value, unit) VALUES (?1, ?2, ?3, ?4)", "metrics");
  copy_rows(from, r.run_id,
            "SELECT pile_index, role, reported, kind, settlement_m, R_p, R_fi, W, R_s_direct, R_fe FROM capacities"
            " WHERE run_id = ?1 ORDER BY rowid",
            into, id,
            "INSERT INTO capacities (run_id, pile_index, role, reported, kind, settlement_m, R_p, R_fi, W, R_s_direct,"
            " R_fe) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
            "capacities");
  copy_rows(from, r.run_id,
            "SELECT stage, step, time_s, E_pot, E_kin, E_strain, D_visc, D_fric, W_boundary, err_abs, err_rel"
            " FROM ledger WHERE run_id = ?1 ORDER BY rowid",
            into, id,
            "INSERT INTO ledger (run_id, stage, step, time_s, E_pot, E_kin, E_strain, D_visc, D_fric, W_boundary,"
            " err_abs, err_rel) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
            "ledger");
  copy_rows(from, r.run_id, "SELECT study, variant, value, reference FROM study_runs WHERE run_id = ?1", into, id,
            "INSERT INTO study_runs (run_id, study, variant, value, reference) VALUES (?1, ?2, ?3, ?4, ?5)",
            "study_runs");
  return id;
}

}  // namespace

Index::MergeSummary Index::merge_records(const std::vector<std::string>& records) {
  MergeSummary sum;
  // Every record is opened and checked before the first write, so a refused one leaves the index as it
  // was (and a record is never changed: it is opened read-only).
  std::vector<std::unique_ptr<Index>> opened;
  std::vector<RecordRun> runs;
  for (std::size_t k = 0; k < records.size(); ++k) {
    const std::string& path = records[k];
    // A non-empty journal beside a record is a transaction its job did not finish (killed while it
    // wrote). Reading would have to roll it back, which is the next attempt's business, not a merge's.
    const std::string journal = path + "-journal";
    std::error_code ec;
    if (std::filesystem::is_regular_file(journal, ec) && std::filesystem::file_size(journal, ec) > 0)
      throw InputError(path, "journal", "a record whose job finished writing it",
                       "an unfinished transaction in " + journal + " (its job was killed while writing: run it again)");
    auto rec = std::make_unique<Index>(path, Mode::read_only, impl_->busy_timeout_s);
    int running = 0;
    for (RecordRun& r : read_record(*rec->impl_, path, k, running)) runs.push_back(std::move(r));
    sum.attempts_left_out += running;
    opened.push_back(std::move(rec));
  }
  sum.records = static_cast<int>(records.size());

  Transaction tx(*this);
  for (const RecordRun& r : parents_first(std::move(runs), records)) {
    std::optional<std::int64_t> case_id;
    if (r.case_record) case_id = impl_->case_id_of(*r.case_record);
    if (merged_before(*impl_, r, case_id)) {
      ++sum.runs_present;
      continue;
    }
    const std::optional<std::int64_t> parent =
        r.input_digest.empty() ? std::nullopt : find_run_by_output(r.input_digest);
    copy_run(*opened[r.record]->impl_, records[r.record], r, *impl_, case_id, parent);
    ++sum.runs_added;
  }
  tx.commit();
  return sum;
}

Table Index::query(std::string_view sql, const std::vector<std::string>& params) const {
  auto bad_sql = [&](const std::string& expected, const std::string& got) {
    return InputError(impl_->path, "sql", expected, got);
  };
  sqlite3_stmt* raw = nullptr;
  const char* tail = nullptr;
  int rc = sqlite3_prepare_v2(impl_->db, sql.data(), static_cast<int>(sql.size()), &raw, &tail);
  if (rc != SQLITE_OK) {
    if ((rc & 0xff) == SQLITE_ERROR) throw bad_sql("a valid SQL statement", impl_->errmsg(rc));
    impl_->fail(rc, "sql");
  }
  std::unique_ptr<sqlite3_stmt, int (*)(sqlite3_stmt*)> stmt(raw, sqlite3_finalize);
  if (!stmt) throw bad_sql("an SQL statement", "nothing to run");
  // What follows the first statement must be blank or comments: preparing it tells.
  const std::string_view rest(tail, static_cast<std::size_t>(sql.data() + sql.size() - tail));
  if (!rest.empty()) {
    sqlite3_stmt* next = nullptr;
    sqlite3_prepare_v2(impl_->db, rest.data(), static_cast<int>(rest.size()), &next, nullptr);
    const bool more = next != nullptr;
    sqlite3_finalize(next);
    if (more) throw bad_sql("one SQL statement", "more than one");
  }
  // A read-only connection already refuses writes to the index; this also refuses those that write
  // elsewhere (VACUUM INTO, ATTACH of a new file).
  if (impl_->mode == Mode::read_only && !sqlite3_stmt_readonly(stmt.get()))
    throw bad_sql("a statement that only reads (the index is open read-only)", "one that writes");
  for (std::size_t i = 0; i < params.size(); ++i) {
    rc = sqlite3_bind_text(stmt.get(), static_cast<int>(i + 1), params[i].data(), static_cast<int>(params[i].size()),
                           SQLITE_TRANSIENT);
    if (rc != SQLITE_OK) throw bad_sql("at most " + std::to_string(sqlite3_bind_parameter_count(stmt.get())) +
                                           " parameters",
                                       std::to_string(params.size()));
  }

  Table t;
  const int ncol = sqlite3_column_count(stmt.get());
  for (int c = 0; c < ncol; ++c) t.columns.emplace_back(sqlite3_column_name(stmt.get(), c));
  for (bool first = true;; first = false) {
    rc = first ? impl_->step_retry(stmt.get()) : sqlite3_step(stmt.get());
    if (rc == SQLITE_DONE) break;
    if (rc != SQLITE_ROW) {
      const int base = rc & 0xff;
      if (base == SQLITE_ERROR || base == SQLITE_READONLY || base == SQLITE_CONSTRAINT)
        throw bad_sql(base == SQLITE_READONLY ? "a statement that only reads" : "a valid SQL statement",
                      impl_->errmsg(rc));
      impl_->fail(rc, "sql");
    }
    std::vector<Table::Cell> row(static_cast<std::size_t>(ncol));
    for (int c = 0; c < ncol; ++c) {
      auto& cell = row[static_cast<std::size_t>(c)];
      switch (sqlite3_column_type(stmt.get(), c)) {
        case SQLITE_NULL: break;
        case SQLITE_INTEGER:
          cell = {std::to_string(sqlite3_column_int64(stmt.get(), c)), true};
          break;
        case SQLITE_FLOAT:
          cell = {shortest(sqlite3_column_double(stmt.get(), c)), true};
          break;
        case SQLITE_BLOB: {
          const auto* p = static_cast<const unsigned char*>(sqlite3_column_blob(stmt.get(), c));
          const int n = sqlite3_column_bytes(stmt.get(), c);
          std::string hex = "x'";
          for (int i = 0; i < n; ++i) {
            static constexpr char digits[] = "0123456789abcdef";
            hex += digits[p[i] >> 4];
            hex += digits[p[i] & 15];
          }
          cell = {hex + "'", false};
          break;
        }
        default: {
          const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(stmt.get(), c));
          cell = {std::string(p, static_cast<std::size_t>(sqlite3_column_bytes(stmt.get(), c))), false};
        }
      }
    }
    t.rows.push_back(std::move(row));
  }
  return t;
}

}  // namespace pilebed
