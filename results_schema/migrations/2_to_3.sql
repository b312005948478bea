-- pilebed results index: version 2 to version 3 (results_schema/index.md, "Changing the schema").
--
-- What changes: the table study_runs (a run made as one variant of a study: --study/--variant on the
-- stage) and the view study_variants over it, which pilebed-query's `studies` lists. Nothing else is
-- touched: older rows belong to no study. The text is index.sql's, so a migrated file's schema reads as
-- a fresh one's.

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
