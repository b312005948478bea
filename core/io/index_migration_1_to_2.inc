// Generated from results_schema/migrations/1_to_2.sql, which is the source; do not edit here. After changing
// the .sql, from the repository root:
//   (head -n 6 core/io/index_migration_1_to_2.inc; printf 'R"pilebed_sql('; cat results_schema/migrations/1_to_2.sql; echo ')pilebed_sql"') > core/io/index_migration_1_to_2.inc.new && mv core/io/index_migration_1_to_2.inc.new core/io/index_migration_1_to_2.inc
// tests/test_index.cpp (IndexSchema.MigrationsMatchFiles) fails while the two differ.
// A raw string literal that core/io/index.cpp includes into kMigrations, as core/io/index_schema.inc.
//
R"pilebed_sql(-- pilebed results index: version 1 to version 2 (results_schema/index.md, "Changing the schema").
--
-- What changes: runs.stage and ledger.stage take any stage name (the closed list of their CHECKs is
-- gone; the writer checks the name), and capacities has the column reported, which the views now pick
-- the reported pile by. Old rows get it from the rule of version 1: the pile whose role is single or
-- centre.
--
-- SQLite cannot drop a CHECK or put a column in the middle with ALTER TABLE, so each of the three tables
-- is renamed away, made anew with the text of index.sql (a migrated file's schema then reads as a fresh
-- one's), filled with its rows (rowids kept) and dropped. The runner in core/io/index.cpp runs this in
-- the transaction that records version 2, with foreign keys off and legacy_alter_table on, so that
-- renaming a table leaves the references of the other tables to it as they are; it checks the foreign
-- keys before the commit. The views read these tables: dropped first, made again last.

DROP VIEW group_ratios;
DROP VIEW table2;
DROP VIEW case_capacities;
DROP VIEW run_beds;

ALTER TABLE runs RENAME TO runs_v1;
CREATE TABLE runs (
  run_id          INTEGER PRIMARY KEY AUTOINCREMENT,
  case_id         INTEGER REFERENCES cases (case_id),   -- NULL for runs every case shares (fit, deposit)
  stage           TEXT NOT NULL,                         -- fit | deposit | ... : any name the writer accepts
  parent_run_id   INTEGER REFERENCES runs (run_id),
  input_digest    TEXT,
  output_digest   TEXT,
  output_path     TEXT,
  status          TEXT NOT NULL DEFAULT 'running' CHECK (status IN ('running', 'ok', 'failed')),
  started_at      TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
  ended_at        TEXT,
  wall_time_s     REAL,
  steps           INTEGER,
  threads         INTEGER,
  program_version TEXT,
  git_revision    TEXT,
  seed            INTEGER,
  scene_digest    TEXT,
  message         TEXT,                                  -- why a run failed; free text otherwise
  CHECK (parent_run_id IS NULL OR parent_run_id < run_id),
  CHECK ((status = 'running') = (ended_at IS NULL))
);
INSERT INTO runs (
  run_id, case_id, stage, parent_run_id, input_digest, output_digest, output_path, status, started_at, ended_at,
  wall_time_s, steps, threads, program_version, git_revision, seed, scene_digest, message)
SELECT
  run_id, case_id, stage, parent_run_id, input_digest, output_digest, output_path, status, started_at, ended_at,
  wall_time_s, steps, threads, program_version, git_revision, seed, scene_digest, message
FROM runs_v1 ORDER BY run_id;
-- AUTOINCREMENT: the next run id follows the largest one ever handed out, kept or not.
DELETE FROM sqlite_sequence WHERE name = 'runs';
INSERT INTO sqlite_sequence (name, seq) SELECT 'runs', seq FROM sqlite_sequence WHERE name = 'runs_v1';
DROP TABLE runs_v1;
CREATE INDEX runs_by_parent ON runs (parent_run_id);
CREATE INDEX runs_by_output ON runs (output_digest);
CREATE INDEX runs_by_case_stage ON runs (case_id, stage);

ALTER TABLE capacities RENAME TO capacities_v1;
CREATE TABLE capacities (
  run_id       INTEGER NOT NULL REFERENCES runs (run_id),
  pile_index   INTEGER NOT NULL CHECK (pile_index >= 0),
  role         TEXT NOT NULL CHECK (role IN ('single', 'left', 'centre', 'right', 'other')),
  reported     INTEGER NOT NULL CHECK (reported IN (0, 1)),  -- 1: the pile the run reports (its layout says which)
  kind         TEXT NOT NULL CHECK (kind IN ('at_0.1D', 'max')),
  settlement_m REAL NOT NULL,
  R_p          REAL NOT NULL,
  R_fi         REAL NOT NULL,
  W            REAL NOT NULL,
  R_s          REAL GENERATED ALWAYS AS (R_fi + W),
  R_s_direct   REAL NOT NULL,
  R_fe         REAL NOT NULL,
  R_t          REAL GENERATED ALWAYS AS (R_p + R_s + R_fe),
  R_p_plus_R_s REAL GENERATED ALWAYS AS (R_p + R_s),
  PRIMARY KEY (run_id, pile_index, kind)
);
INSERT INTO capacities (rowid, run_id, pile_index, role, reported, kind, settlement_m, R_p, R_fi, W, R_s_direct, R_fe)
SELECT rowid, run_id, pile_index, role, role IN ('single', 'centre'), kind, settlement_m, R_p, R_fi, W, R_s_direct, R_fe
FROM capacities_v1 ORDER BY rowid;
DROP TABLE capacities_v1;
CREATE UNIQUE INDEX capacities_one_reported_pile ON capacities (run_id, kind)
  WHERE reported = 1;

ALTER TABLE ledger RENAME TO ledger_v1;
CREATE TABLE ledger (
  run_id     INTEGER NOT NULL REFERENCES runs (run_id),
  stage      TEXT NOT NULL,
  step       INTEGER NOT NULL,
  time_s     REAL NOT NULL,
  E_pot      REAL NOT NULL,
  E_kin      REAL NOT NULL,
  E_strain   REAL NOT NULL,
  D_visc     REAL NOT NULL,
  D_fric     REAL NOT NULL,
  W_boundary REAL NOT NULL,
  err_abs    REAL NOT NULL,
  err_rel    REAL NOT NULL,
  PRIMARY KEY (run_id, step)
);
INSERT INTO ledger (rowid, run_id, stage, step, time_s, E_pot, E_kin, E_strain, D_visc, D_fric, W_boundary, err_abs, err_rel)
SELECT rowid, run_id, stage, step, time_s, E_pot, E_kin, E_strain, D_visc, D_fric, W_boundary, err_abs, err_rel
FROM ledger_v1 ORDER BY rowid;
DROP TABLE ledger_v1;

CREATE VIEW run_beds AS
WITH RECURSIVE up (run_id, ancestor_id, ancestor_stage) AS (
  SELECT run_id, run_id, stage FROM runs
  UNION ALL
  SELECT up.run_id, p.run_id, p.stage
  FROM up
  JOIN runs c ON c.run_id = up.ancestor_id
  JOIN runs p ON p.run_id = c.parent_run_id
  WHERE up.ancestor_stage <> 'deposit'
)
SELECT run_id, ancestor_id AS bed_run_id FROM up WHERE ancestor_stage = 'deposit';

CREATE VIEW case_capacities AS
WITH newest AS (
  SELECT b.bed_run_id, r.case_id, MAX(r.run_id) AS load_run_id
  FROM runs r
  JOIN run_beds b ON b.run_id = r.run_id
  JOIN capacities k ON k.run_id = r.run_id AND k.kind = 'at_0.1D' AND k.reported = 1
  WHERE r.stage = 'load' AND r.status = 'ok' AND r.case_id IS NOT NULL
  GROUP BY b.bed_run_id, r.case_id
)
SELECT n.bed_run_id, c.name AS case_name, c.scale, n.load_run_id, k.pile_index, k.role,
       k.settlement_m, k.R_p, k.R_fi, k.W, k.R_s, k.R_s_direct, k.R_fe, k.R_t, k.R_p_plus_R_s
FROM newest n
JOIN cases c ON c.case_id = n.case_id
JOIN capacities k ON k.run_id = n.load_run_id AND k.kind = 'at_0.1D' AND k.reported = 1;

CREATE VIEW table2 AS
SELECT v.bed_run_id, v.scale, v.case_name, v.load_run_id,
       v.R_p_plus_R_s AS R_t, v.R_p, v.R_s,
       v.R_p_plus_R_s / s.R_p_plus_R_s AS R_t_ratio,
       v.R_p / s.R_p AS R_p_ratio,
       v.R_s / s.R_s AS R_s_ratio
FROM case_capacities v
LEFT JOIN case_capacities s ON s.bed_run_id = v.bed_run_id AND s.case_name = 'single_open';

CREATE VIEW group_ratios AS
SELECT s.bed_run_id, s.scale,
       s.load_run_id AS single_open_run_id,
       o.load_run_id AS three_open_run_id,
       c.load_run_id AS three_closed_run_id,
       o.R_t / s.R_t AS three_open_R_t_ratio,
       c.R_t / s.R_t AS three_closed_R_t_ratio,
       o.R_p_plus_R_s / s.R_p_plus_R_s AS three_open_R_p_plus_R_s_ratio,
       c.R_p_plus_R_s / s.R_p_plus_R_s AS three_closed_R_p_plus_R_s_ratio
FROM case_capacities s
LEFT JOIN case_capacities o ON o.bed_run_id = s.bed_run_id AND o.case_name = 'three_open'
LEFT JOIN case_capacities c ON c.bed_run_id = s.bed_run_id AND c.case_name = 'three_closed'
WHERE s.case_name = 'single_open';
)pilebed_sql"
