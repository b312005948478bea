-- pilebed results index, schema version 4. Documented in results_schema/index.md.
--
-- This file is the whole current schema: a fresh index is made by running it once, inside one
-- transaction, by core/io/index.cpp (which embeds a copy: core/io/index_schema.inc, checked against this
-- file by tests/test_index.cpp). Connection settings (WAL, busy timeout, foreign keys) live in the code,
-- not here, because they are not stored in the file or cannot change inside a transaction.
-- Any change a reader or writer could notice is a new schema version: see "Changing the schema" in
-- index.md. Any change at all needs core/io/index_schema.inc regenerated (the command is at its top).
--
-- Units: SI; forces and resistances are per metre of out-of-plane thickness (N/m), energies J/m.
-- Times are ISO-8601 UTC text, e.g. 2024-05-01T12:00:00.000Z.

CREATE TABLE schema_version (
  version    INTEGER PRIMARY KEY,             -- one row per version applied; the index is at MAX(version)
  applied_at TEXT NOT NULL DEFAULT (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);
INSERT INTO schema_version (version) VALUES (4);

-- A case is one branch of the study at one scale; its runs share the case's meaning, not a bed.
CREATE TABLE cases (
  case_id     INTEGER PRIMARY KEY,
  name        TEXT NOT NULL,                  -- single_open | three_open | three_closed | ...
  scale       TEXT NOT NULL,                  -- paper | demo | tiny | ...
  description TEXT,
  UNIQUE (name, scale)
);

-- One row per execution of a stage. parent_run_id is the run whose output this run read, so every
-- number can be walked back to the bed and the outlines. A parent is always older (smaller id) than its
-- child, which keeps the lineage acyclic without a trigger. AUTOINCREMENT: ids are written into
-- checkpoints, so an id must never be handed out twice, even after rows are deleted.
-- One writer per output (the stage's lock, results_schema/index.md "One writer per output"): a run
-- still `running` when another run of its output_file starts was killed, and becomes `abandoned`,
-- replaced_by the new run; an `ok` run becomes `superseded`, replaced_by the run of its output_file that
-- finished last, so at most one `ok` run describes each file.
CREATE TABLE runs (
  run_id          INTEGER PRIMARY KEY AUTOINCREMENT,
  case_id         INTEGER REFERENCES cases (case_id),   -- NULL for runs every case shares (fit, deposit)
  stage           TEXT NOT NULL,                         -- fit | deposit | ... : any name the writer accepts
  parent_run_id   INTEGER REFERENCES runs (run_id),
  input_digest    TEXT,
  output_digest   TEXT,
  output_path     TEXT,
  status          TEXT NOT NULL DEFAULT 'running'
                  CHECK (status IN ('running', 'ok', 'failed', 'abandoned', 'superseded')),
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
  output_file     TEXT,                                  -- output_path made absolute and normal: the file the run's lock guards
  replaced_by     INTEGER REFERENCES runs (run_id),      -- abandoned: the run that started over; superseded: the later run
  CHECK (parent_run_id IS NULL OR parent_run_id < run_id),
  CHECK ((status = 'running') = (ended_at IS NULL)),
  CHECK ((status IN ('abandoned', 'superseded')) = (replaced_by IS NOT NULL)),
  CHECK (replaced_by IS NULL OR replaced_by <> run_id)
);
CREATE INDEX runs_by_parent ON runs (parent_run_id);
CREATE INDEX runs_by_output ON runs (output_digest);
CREATE INDEX runs_by_output_file ON runs (output_file);
CREATE INDEX runs_by_case_stage ON runs (case_id, stage);

CREATE TABLE parameters (
  run_id INTEGER NOT NULL REFERENCES runs (run_id),
  name   TEXT NOT NULL,
  value  TEXT,                                 -- as written in the scene or on the command line
  unit   TEXT,
  PRIMARY KEY (run_id, name)
);

-- Tip capacity per pile, decomposed as in the study (eq. 6, 7). The sums are generated so that they
-- cannot disagree with their terms; they add left to right, R_t = (R_p + R_s) + R_fe, which a writer
-- must follow to get the same bits.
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
-- Table 2 reads "the" reported pile of a run; two would make it ambiguous.
CREATE UNIQUE INDEX capacities_one_reported_pile ON capacities (run_id, kind)
  WHERE reported = 1;

CREATE TABLE metrics (
  run_id INTEGER NOT NULL REFERENCES runs (run_id),
  name   TEXT NOT NULL,
  value  REAL,
  unit   TEXT,
  PRIMARY KEY (run_id, name)
);

-- Energy ledger (study Fig. 6) over the steps of a run. stage repeats runs.stage so that ledger rows can
-- be filtered without a join; the writer copies it from the run, never from its caller.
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

-- The bed of a run: its nearest ancestor of stage 'deposit' (a deposit run is its own bed). The walk
-- stops at the first deposit it meets, so each run has at most one row.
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

-- For every (bed, case): the newest successful load run and the 0.1D capacity of its reported pile
-- (capacities.reported: the middle pile of a row, the only pile of a single-pile scene). Reruns of a
-- case on one bed thus replace, not add to, what table2 and group_ratios show.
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

-- The study's Table 2, one row per case: R_t is R_p + R_s as the study's table sums it (no R_fe), and
-- every ratio is to the single open pile on the same bed (NULL where that bed has none).
CREATE VIEW table2 AS
SELECT v.bed_run_id, v.scale, v.case_name, v.load_run_id,
       v.R_p_plus_R_s AS R_t, v.R_p, v.R_s,
       v.R_p_plus_R_s / s.R_p_plus_R_s AS R_t_ratio,
       v.R_p / s.R_p AS R_p_ratio,
       v.R_s / s.R_s AS R_s_ratio
FROM case_capacities v
LEFT JOIN case_capacities s ON s.bed_run_id = v.bed_run_id AND s.case_name = 'single_open';

-- Group-pile reduction per bed (SPEC §4): centre pile of the row over the single pile, with the full
-- R_t = R_p + R_s + R_fe and with the study's Table 2 sum R_p + R_s.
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

-- Studies (speed against accuracy): a run made as one variant of a study, i.e. one setting of one knob,
-- tagged by the stage's --study/--variant options. A study is run on one bed seed; a variant's runs are
-- the stages it ran itself (its branch from the deepest checkpoint it shares with the others).
CREATE TABLE study_runs (
  run_id    INTEGER PRIMARY KEY REFERENCES runs (run_id),
  study     TEXT NOT NULL,                   -- the knob: install_speed | cure_time | load_rate | dt | ...
  variant   TEXT NOT NULL,                   -- its setting, e.g. v3.5
  value     REAL,                            -- the knob's value (the order of the rows, halving and doubling)
  reference INTEGER NOT NULL DEFAULT 0 CHECK (reference IN (0, 1))  -- 1: the study's most accurate setting
);
CREATE INDEX study_runs_by_variant ON study_runs (study, variant);

-- One row per study, variant and seed: its cost (the wall time and steps of its own runs, the newest
-- attempt of each stage and case), its answer
-- (the newest ok load of each case, the reported pile at 0.1 D, R_t = R_p + R_s as Table 2 sums it),
-- the largest |energy error| of its runs, and its change against the reference variant of the study and
-- against the variants at half and at double its value. quasi_static: the change against the reference
-- and against halving and doubling (where run) at most 3% of R_t, |energy error| at most 5%, no failed run.
CREATE VIEW study_variants AS
WITH latest AS (  -- a stage run again (a variant re-made) counts once: its newest attempt
  SELECT s.study, s.variant, r.seed, MAX(r.run_id) AS run_id
  FROM study_runs s JOIN runs r ON r.run_id = s.run_id
  GROUP BY s.study, s.variant, r.seed, r.stage, r.case_id
),
v AS (
  SELECT l.study, l.variant, l.seed, MAX(s.value) AS value, MAX(s.reference) AS reference,
         count(*) AS runs, sum(r.status = 'failed') AS failed_runs,
         sum(r.wall_time_s) AS wall_time_s, sum(r.steps) AS steps,
         sum(CASE WHEN r.status = 'ok' THEN r.steps * e.value END)
           / sum(CASE WHEN r.status = 'ok' AND e.value IS NOT NULL THEN r.wall_time_s END) AS element_steps_per_s,
         max(abs(err.value)) AS energy_err_rel,
         (SELECT f.stage || ': ' || coalesce(f.message, '') FROM latest t JOIN runs f ON f.run_id = t.run_id
          WHERE t.study = l.study AND t.variant = l.variant AND t.seed IS l.seed AND f.status = 'failed'
          ORDER BY f.run_id LIMIT 1) AS failure
  FROM latest l
  JOIN study_runs s ON s.run_id = l.run_id
  JOIN runs r ON r.run_id = l.run_id
  LEFT JOIN metrics e ON e.run_id = r.run_id AND e.name = 'world_elements'
  LEFT JOIN metrics err ON err.run_id = r.run_id AND err.name = 'energy_err_rel'
  GROUP BY l.study, l.variant, l.seed
),
loads AS (
  SELECT s.study, s.variant, r.seed, c.name AS case_name, MAX(r.run_id) AS run_id
  FROM study_runs s
  JOIN runs r ON r.run_id = s.run_id
  JOIN cases c ON c.case_id = r.case_id
  WHERE r.stage = 'load' AND r.status = 'ok'
  GROUP BY s.study, s.variant, r.seed, c.name
),
cap AS (
  SELECT l.study, l.variant, l.seed, l.case_name, k.R_p, k.R_p_plus_R_s
  FROM loads l JOIN capacities k ON k.run_id = l.run_id AND k.kind = 'at_0.1D' AND k.reported = 1
),
answer AS (
  SELECT v.*, so.R_p_plus_R_s AS R_t, so.R_p / so.R_p_plus_R_s AS R_p_over_R_t,
         o.R_p_plus_R_s / so.R_p_plus_R_s AS three_open_ratio,
         c.R_p_plus_R_s / so.R_p_plus_R_s AS three_closed_ratio
  FROM v
  LEFT JOIN cap so ON so.study = v.study AND so.variant = v.variant AND so.seed IS v.seed AND so.case_name = 'single_open'
  LEFT JOIN cap o ON o.study = v.study AND o.variant = v.variant AND o.seed IS v.seed AND o.case_name = 'three_open'
  LEFT JOIN cap c ON c.study = v.study AND c.variant = v.variant AND c.seed IS v.seed AND c.case_name = 'three_closed'
),
compared AS (
  SELECT a.*,
         (a.R_t - ref.R_t) / ref.R_t AS dR_t_vs_reference,
         a.three_open_ratio - ref.three_open_ratio AS d_open_ratio_vs_reference,
         (SELECT max(abs(n.R_t - a.R_t)) / a.R_t FROM answer n
          WHERE n.study = a.study AND n.seed IS a.seed AND n.R_t IS NOT NULL AND a.value <> 0
            AND (abs(n.value - a.value / 2) <= 1e-9 * abs(a.value) OR abs(n.value - 2 * a.value) <= 1e-9 * abs(a.value)))
           AS dR_t_half_double
  FROM answer a
  LEFT JOIN answer ref ON ref.study = a.study AND ref.seed IS a.seed AND ref.reference = 1
)
SELECT study, variant, value, reference, seed, runs, failed_runs, wall_time_s, steps, element_steps_per_s,
       R_t, R_p_over_R_t, three_open_ratio, three_closed_ratio, energy_err_rel, dR_t_vs_reference,
       d_open_ratio_vs_reference, dR_t_half_double,
       CASE WHEN R_t IS NULL OR dR_t_vs_reference IS NULL THEN NULL
            WHEN failed_runs = 0 AND abs(dR_t_vs_reference) <= 0.03 AND coalesce(dR_t_half_double, 0) <= 0.03
                 AND coalesce(energy_err_rel, 0) <= 0.05 THEN 1 ELSE 0 END AS quasi_static,
       failure
FROM compared;
