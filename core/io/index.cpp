#include "core/io/index_sqlite.hpp"

namespace pilebed {

using index_sql::Connection;
using index_sql::Stmt;

namespace {

RunStatus status_from_string(std::string_view s) {
  if (s == "ok") return RunStatus::ok;
  if (s == "failed") return RunStatus::failed;
  if (s == "abandoned") return RunStatus::abandoned;
  if (s == "superseded") return RunStatus::superseded;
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
    case RunStatus::abandoned: return "abandoned";
    case RunStatus::superseded: return "superseded";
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

Index::Index(const std::string& path, Mode mode, double busy_timeout_s)
    : impl_(std::make_unique<Impl>(path, mode, busy_timeout_s)) {
  impl_->open();
}

Index::~Index() = default;

const std::string& Index::path() const { return impl_->path; }
int Index::schema_version() const { return impl_->read_version(); }
std::string_view Index::schema_sql() { return index_sql::schema_text(); }
std::string_view Index::migration_sql(int from_version) { return index_sql::migration_text(from_version); }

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
         " program_version, git_revision, seed, scene_digest, steps, message, output_file)"
         " VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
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
      .bind(13, run.message)
      .bind(14, run.output_file);
  s.run();
  const std::int64_t id = sqlite3_last_insert_rowid(impl_->db);
  if (!run.output_file.empty()) {
    Stmt a(*impl_,
           "UPDATE runs SET status = 'abandoned', replaced_by = ?1, ended_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'),"
           " message = COALESCE(message, 'its process ended before it finished: still running when run ' || ?1 ||"
           " ' of its output started')"
           " WHERE output_file = ?2 AND status = 'running' AND run_id <> ?1",
           "runs");
    a.bind(1, id).bind(2, run.output_file);
    a.run();
  }
  tx.commit();
  return id;
}

void Index::finish_run(std::int64_t run_id, RunStatus status, const RunFinish& result) {
  if (status != RunStatus::ok && status != RunStatus::failed)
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
  if (status == RunStatus::ok) {
    Stmt f(*impl_, "SELECT output_file FROM runs WHERE run_id = ?1", "runs");
    f.bind(1, run_id);
    if (f.step() && !f.null(0)) impl_->settle_output_file(f.text(0));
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
    if (c.role == PipeRole::Joint)
      throw Error("capacities of run " + std::to_string(run_id) + ": pile " + std::to_string(c.pile_index) +
                  " has the role 'joint'; joint pipes carry no capacity");
    s.bind(1, run_id)
        .bind(2, std::int64_t{c.pile_index})
        .bind(3, std::string_view(to_string(c.role)))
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
         "  r.threads, r.program_version, r.git_revision, r.seed, r.scene_digest, r.message, r.output_file,"
         "  r.replaced_by"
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
    r.output_file = s.text(20);
    r.replaced_by = s.opt<std::int64_t>(21);
    out.push_back(std::move(r));
  }
  if (out.empty()) throw InputError(impl_->path, "run_id", "an existing run", std::to_string(run_id));
  return out;
}

std::optional<std::int64_t> Index::find_run_by_output(const std::string& digest) const {
  Stmt s(*impl_,
         "SELECT run_id FROM runs WHERE output_digest = ?1 AND status IN ('ok', 'superseded')"
         " ORDER BY status = 'ok' DESC, run_id DESC LIMIT 1",
         "runs");
  s.bind(1, digest);
  if (!s.step()) return std::nullopt;
  return s.integer(0);
}

// ---------------------------------------------------------------------------------------------------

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
