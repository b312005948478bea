// pilebed-query: read the results index (SPEC §5; tables and views in results_schema/index.md).
// Never creates or changes the index: it is opened read-only, so `sql` cannot write either.
#include <CLI/CLI.hpp>

#include <charconv>
#include <cstdint>
#include <iostream>
#include <string>

#include "core/base/error.hpp"
#include "core/io/ensemble.hpp"
#include "core/io/index.hpp"
#include "core/phases/biaxial.hpp"
#include "pilebed/version.hpp"

namespace {

using namespace pilebed;

Table::Cell text(const std::string& s) {
  return s.empty() ? Table::Cell{} : Table::Cell{s, false};
}
// Shortest text that reads back to the same value, as Index::query prints numbers.
template <class T>
Table::Cell number(const std::optional<T>& v) {
  if (!v) return {};
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, *v);
  return Table::Cell{std::string(buf, r.ptr), true};
}

Table lineage_table(const std::vector<pilebed::RunRecord>& runs) {
  Table t;
  t.columns = {"run_id", "stage", "case_name", "scale", "parent_run_id", "status", "started_at", "ended_at",
               "wall_time_s", "steps", "threads", "seed", "git_revision", "input_digest", "output_digest",
               "output_path", "message", "replaced_by"};
  for (const auto& r : runs) {
    t.rows.push_back({number(std::optional<std::int64_t>(r.run_id)), text(r.stage),
                      text(r.case_record ? r.case_record->name : ""), text(r.case_record ? r.case_record->scale : ""),
                      number(r.parent_run_id), text(std::string(to_string(r.status))), text(r.started_at),
                      text(r.ended_at), number(r.wall_time_s), number(r.steps), number(r.threads), number(r.seed),
                      text(r.git_revision), text(r.input_digest), text(r.output_digest), text(r.output_path),
                      text(r.message), number(r.replaced_by)});
  }
  return t;
}

// `costs`: the metrics every stepping stage records of its time (results_schema/index.md, "metrics"), one
// row per finished run, each phase as a share of the stepping loop (the rest of the wall time is reading the
// input and writing the output), then a row for all of them. A resumed stage's wall time and steps count its
// interrupted attempts; its phases count the last attempt (their shares are of its own loop).
constexpr const char* kCostsSql = R"sql(
WITH m AS (
  SELECT run_id,
         max(CASE name WHEN 'world_elements' THEN value END) AS elements,
         max(CASE name WHEN 'time_loop_s' THEN value END) AS loop_s,
         max(CASE name WHEN 'time_forces_s' THEN value END) AS forces_s,
         max(CASE name WHEN 'time_integrate_s' THEN value END) AS integrate_s,
         max(CASE name WHEN 'time_neighbour_s' THEN value END) AS neighbour_s,
         max(CASE name WHEN 'time_guards_s' THEN value END) AS guards_s,
         max(CASE name WHEN 'time_measure_s' THEN value END) AS measure_s,
         max(CASE name WHEN 'time_ledger_s' THEN value END) AS ledger_s,
         max(CASE name WHEN 'time_checkpoint_s' THEN value END) AS checkpoint_s,
         max(CASE name WHEN 'peak_rss_mib' THEN value END) AS peak_rss_mib,
         max(CASE name WHEN 'mean_threads' THEN value END) AS mean_threads
  FROM metrics GROUP BY run_id),
s AS (
  SELECT r.run_id, r.stage, COALESCE(c.name, '(shared)') AS case_name, COALESCE(m.mean_threads, r.threads) AS threads,
         r.steps, r.wall_time_s,
         1000.0 * r.wall_time_s / r.steps AS ms_per_step,
         r.steps * m.elements / r.wall_time_s AS element_steps_per_s,
         m.loop_s, m.forces_s / m.loop_s AS forces, m.integrate_s / m.loop_s AS integrate,
         m.neighbour_s / m.loop_s AS neighbour, m.guards_s / m.loop_s AS guards, m.measure_s / m.loop_s AS measure,
         m.ledger_s / m.loop_s AS ledger, m.checkpoint_s / m.loop_s AS checkpoints,
         (m.loop_s - m.forces_s - m.integrate_s - m.neighbour_s - m.guards_s - m.measure_s - m.ledger_s
          - m.checkpoint_s) / m.loop_s AS other,
         m.peak_rss_mib, (julianday(r.ended_at) - julianday(r.started_at)) * 86400 AS span_s, r.started_at, r.ended_at
  FROM runs r LEFT JOIN cases c ON c.case_id = r.case_id LEFT JOIN m ON m.run_id = r.run_id
  WHERE r.status = 'ok'),
t AS (
  SELECT * FROM s
  UNION ALL
    SELECT NULL, '(all)', NULL, NULL, sum(steps), sum(wall_time_s), NULL, NULL, sum(loop_s), NULL, NULL, NULL, NULL,
         NULL, NULL, NULL, NULL, max(peak_rss_mib), (julianday(max(ended_at)) - julianday(min(started_at))) * 86400,
         min(started_at), max(ended_at)
  FROM s HAVING count(*) > 0)
SELECT * FROM t ORDER BY run_id IS NULL, run_id)sql";

// The subcommands and their options, as parsed.
struct QueryCli {
  std::string index_path, format = "table";
  std::string stage, case_name, status, study, statement;
  std::int64_t run_id = 0;
  bool ensemble = false, fit = false;
  bool all = false;
  CLI::App *soil = nullptr, *runs = nullptr, *cases = nullptr, *lineage = nullptr, *table2 = nullptr, *ratios = nullptr,
           *studies = nullptr, *costs = nullptr, *sql = nullptr;
};

void add_options(CLI::App& app, QueryCli& q) {
  app.add_option("--index", q.index_path, "SQLite results index to read (never created)")->required();
  app.add_option("--format", q.format, "table (aligned, numbers rounded for reading) | csv | json (every digit)")
      ->check(CLI::IsMember({"table", "csv", "json"}));
  app.require_subcommand(0, 1);  // "none" is reported below, after an unknown word has been named
  app.fallthrough();  // --index and --format may follow the subcommand

  q.runs = app.add_subcommand("runs", "runs, oldest first");
  q.runs->add_option("--stage", q.stage, "only this stage (fit, deposit, install, cure, load, or another name the index holds)");
  q.runs->add_option("--case", q.case_name, "only this case (e.g. single_open)");
  q.runs->add_option("--status", q.status, "only this status (running, ok, failed, superseded, abandoned)");
  q.runs->add_flag("--all", q.all,
                   "the abandoned attempts too (runs whose process ended unfinished, each replaced by the run that "
                   "started over on its output; hidden unless asked for, here or by --status abandoned)");
  q.cases = app.add_subcommand("cases", "cases with their number of runs");
  q.lineage = app.add_subcommand("lineage", "a run and its ancestors, back to the root");
  q.lineage->add_option("RUN_ID", q.run_id, "run id")->required();
  const char* ensemble_help =
      "over every bed of each scale instead of per bed: mean, sample standard deviation and the 95% confidence "
      "interval of the mean (Student t over the beds)";
  q.table2 = app.add_subcommand("table2", "the study's Table 2 per bed: R_p + R_s, R_p, R_s at 0.1 D, ratios");
  q.table2->add_flag("--ensemble", q.ensemble, ensemble_help);
  q.ratios = app.add_subcommand("ratios", "group-pile ratios per bed: three-pile centre over single pile");
  q.ratios->add_flag("--ensemble", q.ensemble, std::string(ensemble_help) + "; open − closed paired per bed");
  q.studies = app.add_subcommand(
      "studies", "speed against accuracy: one row per variant of each study (its cost, its answer, its change "
                 "against the study's reference and against halving and doubling, the quasi-static check)");
  q.studies->add_option("--study", q.study, "only this study (e.g. load_rate)");
  q.costs = app.add_subcommand(
      "costs", "where the time went: per finished run its threads, steps, wall time, milliseconds a step, "
               "element-steps a second, each phase's share of the stepping loop and peak resident memory; then "
               "all of them: steps and wall times summed, the largest memory, first start to last end");
  q.soil = app.add_subcommand("soil", "the soil measured: one row per biaxial test (bed, layer, sigma3, phi_peak, "
                                      "phi_cv, psi, E50, porosity and the quasi-static checks)");
  q.soil->add_flag("--fit", q.fit, "one row per bed and layer: the Mohr-Coulomb envelope (phi, c) through its tests");
  q.sql = app.add_subcommand("sql", "run one read-only SQL statement");
  q.sql->add_option("STATEMENT", q.statement, "e.g. \"SELECT * FROM metrics\"")->required();
}

// The table the chosen subcommand asks for.
Table run_query(const Index& index, const QueryCli& q) {
  if (*q.runs) {
    if (!q.stage.empty()) check_stage_name(q.stage, "--stage");
    return index.query(
        "SELECT r.run_id, r.stage, c.name AS case_name, c.scale, r.parent_run_id, r.status, r.started_at,"
        " r.wall_time_s, r.steps, r.threads, r.output_path, r.replaced_by"
        " FROM runs r LEFT JOIN cases c ON c.case_id = r.case_id"
        " WHERE (?1 = '' OR r.stage = ?1) AND (?2 = '' OR c.name = ?2) AND (?3 = '' OR r.status = ?3)"
        " AND (?4 = '1' OR ?3 = 'abandoned' OR r.status <> 'abandoned')"
        " ORDER BY r.run_id",
        {q.stage, q.case_name, q.status, q.all ? "1" : "0"});
  }
  if (*q.cases)
    return index.query(
        "SELECT c.case_id, c.name AS case_name, c.scale, c.description, count(r.run_id) AS runs"
        " FROM cases c LEFT JOIN runs r ON r.case_id = c.case_id GROUP BY c.case_id ORDER BY c.scale, " +
        std::string(kTable2CaseOrder));
  if (*q.lineage) return lineage_table(index.lineage(q.run_id));
  if (*q.table2 && q.ensemble) return ensemble_table2(index);
  if (*q.ratios && q.ensemble) return ensemble_ratios(index);
  if (*q.table2)
    return index.query("SELECT * FROM table2 ORDER BY bed_run_id, " + std::string(kTable2CaseOrder) + ", load_run_id");
  if (*q.ratios) return index.query("SELECT * FROM group_ratios ORDER BY bed_run_id");
  if (*q.costs) return index.query(kCostsSql);
  if (*q.soil) return soil_table(index, q.fit);
  if (*q.studies)
    return index.query("SELECT * FROM study_variants WHERE (?1 = '' OR study = ?1) ORDER BY study, seed, value, variant",
                       {q.study});
  return index.query(q.statement);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace pilebed;
  CLI::App app{"Query the pilebed results index: runs, lineage, the study's Table 2 and group ratios.",
               "pilebed-query"};
  app.set_version_flag("--version", std::string(kProgramVersion) + " (" + kGitRevision + ")");
  app.failure_message([](const CLI::App*, const CLI::Error& e) {
    return "pilebed-query: " + std::string(e.what()) + " (see --help)\n";
  });
  QueryCli q;
  add_options(app, q);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? kExitOk : kExitInput;
  }
  if (app.get_subcommands().empty()) {
    std::cerr << "pilebed-query: expected a subcommand: runs, cases, lineage, table2, ratios, studies, costs, soil or sql (see --help)\n";
    return kExitInput;
  }

  try {
    const TableFormat fmt =
        q.format == "csv" ? TableFormat::csv : q.format == "json" ? TableFormat::json : TableFormat::aligned;
    const Index index(q.index_path, Index::Mode::read_only);
    std::cout << format_table(run_query(index, q), fmt);
    return kExitOk;
  } catch (const InputError& e) {
    std::cerr << "pilebed-query: " << e.what() << "\n";
    return kExitInput;
  } catch (const Error& e) {
    std::cerr << "pilebed-query: " << e.what() << "\n";
    return kExitIo;
  } catch (const std::exception& e) {
    std::cerr << "pilebed-query: internal error: " << e.what() << "\n";
    return kExitInternal;
  }
}
