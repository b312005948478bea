// The index's SQLite layer, private to core/io: a connection that turns SQLite's answers into the
// project's errors (Connection: open, busy retries, transactions and savepoints, the schema version and
// its migrations) and a prepared statement that reports them (Stmt); Index::Impl is the index's connection.
// index.cpp (the index API: runs and their rows, lineage, queries) and index_merge.cpp (merging records)
// build on it; index_sqlite.cpp holds the schema, the migrations and the connection's lifecycle.
#pragma once

#include <sqlite3.h>

#include <algorithm>
#include <array>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <string_view>
#include <thread>
#include <tuple>
#include <type_traits>

#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/io/index.hpp"

namespace pilebed::index_sql {

using Clock = std::chrono::steady_clock;

inline bool is_busy(int rc) { return (rc & 0xff) == SQLITE_BUSY || (rc & 0xff) == SQLITE_LOCKED; }

using pilebed::shortest;  // base/format.hpp

// results_schema/index.sql and results_schema/migrations/<v>_to_<v+1>.sql, as this build embeds them.
std::string_view schema_text();
std::string_view migration_text(int from_version);  // empty when there is none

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

}  // namespace pilebed::index_sql

namespace pilebed {

struct Index::Impl : index_sql::Connection {
  using index_sql::Connection::Connection;

  // The case's id, the row made if it is new (a description fills one that had none): what a new run
  // and a merged one both need.
  std::int64_t case_id_of(const CaseRecord& c) const {
    index_sql::Stmt st(*this,
            "INSERT INTO cases (name, scale, description) VALUES (?1, ?2, ?3) "
            "ON CONFLICT (name, scale) DO UPDATE SET description = COALESCE(cases.description, excluded.description) "
            "RETURNING case_id",
            "cases");
    st.bind(1, c.name).bind(2, c.scale).bind(3, c.description);
    st.step();
    return st.integer(0);
  }

  // One ok run per file (results_schema/index.md, "One writer per output"): of the ok runs of
  // `output_file`, the one that ended last (then the larger id) stays ok and the others become superseded,
  // replaced_by it. What a stage's finish_run and a merge both apply, so the two agree.
  void settle_output_file(const std::string& output_file) const {
    index_sql::Stmt st(*this,
            "WITH winner AS (SELECT run_id FROM runs WHERE output_file = ?1 AND status = 'ok'"
            "  ORDER BY ended_at DESC, run_id DESC LIMIT 1)"
            " UPDATE runs SET status = 'superseded', replaced_by = (SELECT run_id FROM winner)"
            " WHERE output_file = ?1 AND status = 'ok' AND run_id <> (SELECT run_id FROM winner)",
            "runs");
    st.bind(1, output_file);
    st.run();
  }
};

}  // namespace pilebed
