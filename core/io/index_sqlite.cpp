#include "core/io/index_sqlite.hpp"

namespace pilebed::index_sql {
namespace {

// results_schema/index.sql, embedded (see the header of the .inc for why and how it is kept equal).
constexpr std::string_view kSchemaSql =
#include "index_schema.inc"
    ;

// kMigrations[v - 1] upgrades an index from version v to v + 1, inside the transaction that also records
// the new version; each is a copy of results_schema/migrations/<v>_to_<v+1>.sql, embedded the way the
// schema is.
constexpr std::array<std::string_view, 3> kMigrations{
    std::string_view{
#include "index_migration_1_to_2.inc"
    },
    std::string_view{
#include "index_migration_2_to_3.inc"
    },
    std::string_view{
#include "index_migration_3_to_4.inc"
    },
};
static_assert(kMigrations.size() == kIndexSchemaVersion - 1,
              "every schema version above 1 needs the migration that reaches it");

}  // namespace

std::string_view schema_text() { return kSchemaSql; }

std::string_view migration_text(int from_version) {
  if (from_version < 1 || from_version >= kIndexSchemaVersion) return {};
  return kMigrations[static_cast<std::size_t>(from_version - 1)];
}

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
        exec_script(schema_text(), "creating the schema");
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

}  // namespace pilebed::index_sql
