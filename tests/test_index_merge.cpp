// Per-job records and their merge into the index (core/io/index.hpp, Index::Mode::record and
// merge_records; results_schema/index.md, "Records"). The reference is always an index written
// directly, run by run, as the stages write it locally: the merged index must answer table2 and the
// group ratios with the same bits, keep every lineage, add nothing when merged again, and a damaged
// record must be refused before anything is written.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "core/base/error.hpp"
#include "core/io/index.hpp"

#ifndef PILEBED_BINARY_DIR
#define PILEBED_BINARY_DIR "."
#endif

namespace fs = std::filesystem;
using namespace pilebed;

namespace {

class MergeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    static std::atomic<int> counter{0};
    dir_ = fs::temp_directory_path() /
           ("pilebed_merge_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string file(const std::string& name) const { return (dir_ / name).string(); }
  fs::path dir_;
};

// One run as a stage writes it: what it read and wrote (digests), its case, and its numbers.
struct Spec {
  std::string name;  // also the record's file name
  Stage stage = Stage::fit;
  std::string case_name;  // empty: a run every case shares
  std::string input_digest, output_digest;
  std::int64_t seed = 1;
  std::vector<Capacity> capacities;
  std::vector<Metric> metrics;
  LedgerRow ledger;
};

// What StageRun does: parent found by the input digest in the file it writes to, parameters, then the
// ledger, metrics, capacities and the finish in one transaction.
void write_run(Index& ix, const Spec& s) {
  RunRecord r;
  r.stage = to_string(s.stage);
  if (!s.case_name.empty()) r.case_record = CaseRecord{s.case_name, "tiny", ""};
  if (!s.input_digest.empty()) r.parent_run_id = ix.find_run_by_output(s.input_digest);
  r.input_digest = s.input_digest;
  r.output_path = s.name + ".h5";
  r.threads = 1;
  r.seed = s.seed;
  r.scene_digest = "scene";
  const std::int64_t id = ix.begin_run(r);
  ix.add_parameters(id, {{"seed", std::to_string(s.seed), ""}, {"pile.layout", s.case_name, ""}});
  Index::Transaction tx(ix);
  ix.add_ledger(id, {s.ledger});
  ix.add_metrics(id, s.metrics);
  if (!s.capacities.empty()) ix.add_capacities(id, s.capacities);
  RunFinish f;
  f.output_digest = s.output_digest;
  f.wall_time_s = 1.25;
  f.steps = 1000;
  ix.finish_run(id, RunStatus::ok, f);
  tx.commit();
}

// A begin_run that never finishes: a stage SIGKILLed mid-run (its destructor does not run).
void write_killed_attempt(Index& ix, const Spec& s) {
  RunRecord r;
  r.stage = to_string(s.stage);
  if (!s.case_name.empty()) r.case_record = CaseRecord{s.case_name, "tiny", ""};
  r.input_digest = s.input_digest;
  r.seed = s.seed;
  ix.begin_run(r);
}

// Two beds with the study's three branches each (pipeline.mk's DAG), with capacities drawn over the
// whole mantissa so that any rounding on the way shows.
std::vector<Spec> study_runs() {
  std::mt19937_64 rng(20240501);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  auto force = [&] { return 1e5 + 4e6 * u(rng); };
  std::vector<Spec> out;
  for (int bed = 1; bed <= 2; ++bed) {
    const std::string b = std::to_string(bed);
    out.push_back({"fit" + b, Stage::fit, "", "outlines", "shapes" + b, bed, {}, {{"grains", 49, "-"}}, {}});
    out.push_back({"bed" + b, Stage::deposit, "", "shapes" + b, "bed" + b, bed, {}, {{"porosity", u(rng), "-"}},
                   {4000, 0.2, -1.5 * u(rng), 0, 0, u(rng), u(rng), 0, 1e-9 * u(rng), 1e-6 * u(rng)}});
    out.push_back({"inst_single" + b, Stage::install, "single_open", "bed" + b, "inst_single" + b, bed, {}, {}, {}});
    out.push_back({"inst_three" + b, Stage::install, "three_open", "bed" + b, "inst_three" + b, bed, {}, {}, {}});
    const std::vector<std::pair<std::string, std::string>> cases = {
        {"single_open", "inst_single"}, {"three_open", "inst_three"}, {"three_closed", "inst_three"}};
    for (const auto& [c, inst] : cases)
      out.push_back({"cure_" + c + b, Stage::cure, c, inst + b, "cure_" + c + b, bed, {}, {}, {}});
    for (const auto& [c, inst] : cases) {
      Spec s{"load_" + c + b, Stage::load, c, "cure_" + c + b, "load_" + c + b, bed, {}, {}, {}};
      const bool row = c != "single_open";
      for (CapacityKind kind : {CapacityKind::at_0_1D, CapacityKind::max})
        for (int pile = 0; pile < (row ? 3 : 1); ++pile) {
          Capacity k;
          k.pile_index = pile;
          k.role = !row ? PipeRole::Single : pile == 1 ? PipeRole::Centre : pile == 0 ? PipeRole::Left : PipeRole::Right;
          k.reported = !row || pile == 1;
          k.kind = kind;
          k.settlement_m = 0.075 * u(rng);
          k.r_p = force();
          k.r_fi = force() / 3;
          k.w = u(rng) * 1e4;
          k.r_s_direct = force() / 7;
          k.r_fe = force() / 11;
          s.capacities.push_back(k);
        }
      s.metrics = {{"R_p_over_R_t", u(rng), "-"}, {"q_u", force(), "kN/m2"}};
      s.ledger = {3750, 0.075, u(rng), u(rng), u(rng), u(rng), u(rng), u(rng), u(rng) * 1e-3, u(rng) * 1e-5};
      out.push_back(s);
    }
  }
  return out;
}

// The index written directly, run after run, with bed 2's deposition killed once and run again.
void write_direct(const std::string& path, const std::vector<Spec>& runs) {
  Index ix(path);
  for (const Spec& s : runs) {
    if (s.name == "bed2") write_killed_attempt(ix, s);
    write_run(ix, s);
  }
}

// One record per run, as the cluster jobs write them (bed 2's record holds the killed attempt too).
std::vector<std::string> write_records(const fs::path& dir, const std::vector<Spec>& runs) {
  std::vector<std::string> out;
  for (const Spec& s : runs) {
    const std::string path = (dir / (s.name + ".record.sqlite")).string();
    if (s.name == "bed2") {
      Index killed(path, Index::Mode::record);
      write_killed_attempt(killed, s);
    }
    Index rec(path, Index::Mode::record);
    write_run(rec, s);
    out.push_back(path);
  }
  return out;
}

std::vector<std::string> rows(const Index& ix, const std::string& sql) {
  std::vector<std::string> out;
  for (const auto& row : ix.query(sql).rows) {
    std::string line;
    for (const auto& c : row) line += c.text.value_or("NULL") + "|";
    out.push_back(line);
  }
  return out;
}

// What must not depend on how the index was written. Beds are told apart by their seed, not their run
// id (ids are given anew by a merge); numbers print as the shortest text that reads back to the same
// bits (Index::query), so equal text is equal doubles.
const char* kTable2 =
    "SELECT (SELECT seed FROM runs WHERE run_id = t.bed_run_id) AS bed, t.scale, t.case_name, t.R_t, t.R_p, t.R_s,"
    " t.R_t_ratio, t.R_p_ratio, t.R_s_ratio, (SELECT output_digest FROM runs WHERE run_id = t.load_run_id)"
    " FROM table2 t ORDER BY bed, t.case_name";
const char* kRatios =
    "SELECT (SELECT seed FROM runs WHERE run_id = g.bed_run_id) AS bed, g.three_open_R_t_ratio, "
    "g.three_closed_R_t_ratio, g.three_open_R_p_plus_R_s_ratio, g.three_closed_R_p_plus_R_s_ratio"
    " FROM group_ratios g ORDER BY bed";
const char* kCapacities =
    "SELECT r.output_digest, k.pile_index, k.role, k.kind, k.settlement_m, k.R_p, k.R_fi, k.W, k.R_s, k.R_s_direct,"
    " k.R_fe, k.R_t, k.R_p_plus_R_s FROM capacities k JOIN runs r USING (run_id) ORDER BY 1, 2, 4";
const char* kRunsOk =
    "SELECT r.stage, c.name, r.input_digest, r.output_digest, r.output_path, r.status, r.seed, r.threads,"
    " r.wall_time_s, r.steps, p.output_digest, r.started_at, r.ended_at"
    " FROM runs r LEFT JOIN cases c USING (case_id) LEFT JOIN runs p ON p.run_id = r.parent_run_id"
    " WHERE r.status = 'ok' ORDER BY r.output_digest";
const char* kChildren =
    "SELECT r.output_digest, m.name, m.value, m.unit FROM metrics m JOIN runs r USING (run_id) "
    "UNION ALL SELECT r.output_digest, p.name, p.value, p.unit FROM parameters p JOIN runs r USING (run_id) "
    "WHERE r.status = 'ok' "
    "UNION ALL SELECT r.output_digest, l.stage, l.step, l.E_pot || ' ' || l.err_rel FROM ledger l JOIN runs r USING (run_id) "
    "ORDER BY 1, 2, 3";

// Everything a refused merge must leave as it was.
std::vector<std::string> snapshot(const std::string& path) {
  Index ix(path, Index::Mode::read_only);
  std::vector<std::string> out = rows(ix, kRunsOk);
  for (const char* t : {"runs", "cases", "parameters", "metrics", "capacities", "ledger"})
    out.push_back(rows(ix, std::string("SELECT '") + t + "', count(*) FROM " + t).at(0));
  return out;
}

std::string lineage_text(const Index& ix, std::int64_t run_id) {
  std::string s;
  for (const RunRecord& r : ix.lineage(run_id))
    s += r.stage + ":" + (r.case_record ? r.case_record->name : "-") + ":" + r.output_digest + " ";
  return s;
}

}  // namespace

TEST_F(MergeTest, MergedRecordsAnswerAsTheDirectIndexDoes) {
  const std::vector<Spec> runs = study_runs();
  write_direct(file("direct.sqlite"), runs);
  std::vector<std::string> records = write_records(dir_, runs);
  // Named in any order (here backwards): parents are found first all the same.
  std::reverse(records.begin(), records.end());
  Index merged(file("merged.sqlite"));
  const Index::MergeSummary s = merged.merge_records(records);
  EXPECT_EQ(s.records, static_cast<int>(runs.size()));
  EXPECT_EQ(s.runs_added, static_cast<int>(runs.size()));
  EXPECT_EQ(s.runs_present, 0);
  EXPECT_EQ(s.attempts_left_out, 1);  // bed 2's killed deposition

  Index direct(file("direct.sqlite"), Index::Mode::read_only);
  ASSERT_EQ(rows(direct, kTable2).size(), 6u);
  EXPECT_EQ(rows(merged, kTable2), rows(direct, kTable2));
  ASSERT_EQ(rows(direct, kRatios).size(), 2u);
  EXPECT_EQ(rows(merged, kRatios), rows(direct, kRatios));
  EXPECT_EQ(rows(merged, kCapacities), rows(direct, kCapacities));
  EXPECT_EQ(rows(merged, kChildren), rows(direct, kChildren));
  // Every column of every ok run, the parent by what it wrote; only the killed attempt is missing.
  auto without_times = [](std::vector<std::string> v) {
    for (auto& line : v) line = line.substr(0, line.rfind('|', line.rfind('|', line.size() - 2) - 1) + 1);
    return v;
  };
  EXPECT_EQ(without_times(rows(merged, kRunsOk)), without_times(rows(direct, kRunsOk)));
  EXPECT_EQ(rows(merged, "SELECT count(*) FROM runs WHERE status = 'running'").at(0), "0|");
  EXPECT_EQ(rows(direct, "SELECT count(*) FROM runs WHERE status = 'running'").at(0), "1|");
  // Lineage from every load run back to the fit, the same chain of files.
  for (const std::string& d : rows(direct, "SELECT output_digest FROM runs WHERE stage = 'load'")) {
    const std::string digest = d.substr(0, d.size() - 1);
    const auto a = direct.find_run_by_output(digest), b = merged.find_run_by_output(digest);
    ASSERT_TRUE(a && b) << digest;
    EXPECT_EQ(lineage_text(merged, *b), lineage_text(direct, *a));
    EXPECT_EQ(merged.lineage(*b).size(), 5u) << digest;  // load, cure, install, deposit, fit
  }
  // The records keep their times: a run's start and end are when the job ran, not when it was merged.
  EXPECT_EQ(rows(merged, "SELECT started_at, ended_at FROM runs WHERE output_digest = 'bed2'"),
            rows(Index(file("bed2.record.sqlite"), Index::Mode::read_only),
                 "SELECT started_at, ended_at FROM runs WHERE status = 'ok'"));
}

TEST_F(MergeTest, MergingAgainOrInBatchesAddsNothing) {
  const std::vector<Spec> runs = study_runs();
  const std::vector<std::string> records = write_records(dir_, runs);
  const std::vector<std::string> bed1(records.begin(), records.begin() + 10);
  ASSERT_EQ(runs[9].name, "load_three_closed1");
  {
    Index once(file("once.sqlite"));
    once.merge_records(records);
  }
  Index batches(file("batches.sqlite"));
  EXPECT_EQ(batches.merge_records(bed1).runs_added, 10);
  const Index::MergeSummary again = batches.merge_records(records);
  EXPECT_EQ(again.runs_added, static_cast<int>(runs.size()) - 10);
  EXPECT_EQ(again.runs_present, 10);
  const std::vector<std::string> before = snapshot(file("batches.sqlite"));
  const Index::MergeSummary third = batches.merge_records(records);
  EXPECT_EQ(third.runs_added, 0);
  EXPECT_EQ(third.runs_present, static_cast<int>(runs.size()));
  EXPECT_EQ(snapshot(file("batches.sqlite")), before);
  Index once(file("once.sqlite"), Index::Mode::read_only);
  EXPECT_EQ(rows(batches, kTable2), rows(once, kTable2));
  EXPECT_EQ(rows(batches, kCapacities), rows(once, kCapacities));
  EXPECT_EQ(snapshot(file("batches.sqlite")), snapshot(file("once.sqlite")));
}

TEST_F(MergeTest, ADamagedOrUnfinishedRecordIsRefusedAndChangesNothing) {
  const std::vector<Spec> runs = study_runs();
  const std::vector<std::string> records = write_records(dir_, runs);
  const std::string target = file("index.sqlite");
  {
    Index ix(target);
    ix.merge_records({records[0], records[1]});
  }
  const std::vector<std::string> before = snapshot(target);
  const std::string good = records[7];  // a load run's record: capacities, metrics, ledger
  ASSERT_NE(good.find("load_single_open1"), std::string::npos);
  auto copy_of = [&](const std::string& name) {
    const std::string p = file(name);
    fs::copy_file(good, p);
    return p;
  };
  auto refused = [&](const std::string& bad, const std::string& field_part) {
    SCOPED_TRACE(bad);
    Index ix(target);
    try {
      std::vector<std::string> list = records;
      list.insert(list.begin() + 3, bad);
      ix.merge_records(list);
      ADD_FAILURE() << "merged a bad record";
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), bad) << e.what();
      EXPECT_NE(e.field().find(field_part), std::string::npos) << e.what();
    }
  };
  {
    const std::string p = copy_of("half.record.sqlite");  // a copy cut off half-way
    fs::resize_file(p, fs::file_size(p) / 2);
    refused(p, "");
  }
  {
    const std::string p = copy_of("garbled.record.sqlite");  // its last page overwritten
    const auto size = fs::file_size(p);
    std::fstream f(p, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(size - 4096));
    const std::string junk(4096, '\x5a');
    f.write(junk.data(), static_cast<std::streamsize>(junk.size()));
    f.close();
    refused(p, "");
  }
  {
    const std::string p = file("text.record.sqlite");
    std::ofstream(p) << "{\"run\": 1}\n";
    refused(p, "header");
  }
  {
    const std::string p = copy_of("journal.record.sqlite");
    std::ofstream(p + "-journal", std::ios::binary) << std::string(512, '\x01');
    refused(p, "journal");
  }
  {
    const std::string p = file("killed.record.sqlite");  // a job killed and never run again
    Index rec(p, Index::Mode::record);
    write_killed_attempt(rec, runs[7]);
  }
  refused(file("killed.record.sqlite"), "runs.status");
  {
    const std::string p = file("nocap.record.sqlite");  // an ok load run without its capacities
    Index rec(p, Index::Mode::record);
    Spec s = runs[7];
    s.capacities.clear();
    write_run(rec, s);
  }
  refused(file("nocap.record.sqlite"), "capacities");
  EXPECT_EQ(snapshot(target), before);
  // The good records still merge afterwards.
  Index ix(target);
  EXPECT_EQ(ix.merge_records(records).runs_added, static_cast<int>(runs.size()) - 2);
}

TEST_F(MergeTest, ARecordNeedsNoSharedMemoryAndIsHeldByOneWriter) {
  const std::string p = file("bed.record.sqlite");
  {
    Index rec(p, Index::Mode::record);
    write_run(rec, study_runs()[1]);
    // No WAL and no shared-memory file: nothing a network file system would have to share.
    EXPECT_FALSE(fs::exists(p + "-wal"));
    EXPECT_FALSE(fs::exists(p + "-shm"));
    EXPECT_EQ(rows(rec, "PRAGMA journal_mode").at(0), "delete|");
    // Held exclusively while its job runs: a merge (another connection) waits, then is refused.
    bool refused = false;
    try {
      Index other(p, Index::Mode::read_only, 0.2);
      other.query("SELECT count(*) FROM runs");
    } catch (const InputError& e) {
      refused = true;
      EXPECT_EQ(e.file(), p);
    }
    EXPECT_TRUE(refused) << "a second connection read a record its writer holds";
  }
  // Closed, it is one file that any reader opens.
  EXPECT_FALSE(fs::exists(p + "-journal"));
  Index reader(p, Index::Mode::read_only);
  EXPECT_EQ(rows(reader, "SELECT stage, status FROM runs"), (std::vector<std::string>{"deposit|ok|"}));
}

TEST_F(MergeTest, MergeToolExitCodes) {
  const std::string tool = PILEBED_BINARY_DIR "/pilebed-merge";
  if (!fs::exists(tool)) GTEST_SKIP() << tool << " not built";
  const std::vector<Spec> runs = study_runs();
  const std::vector<std::string> records = write_records(dir_, runs);
  auto run = [&](const std::string& args) {
    const std::string cmd = tool + " " + args + " > '" + file("out.txt") + "' 2>&1";
    const int st = std::system(cmd.c_str());
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  };
  auto output = [&] {
    std::ifstream in(file("out.txt"));
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  std::string all;
  for (const auto& r : records) all += " '" + r + "'";
  // A damaged record: exit 2, the record named, and no index created.
  const std::string bad = file("half.record.sqlite");
  fs::copy_file(records[5], bad);
  fs::resize_file(bad, fs::file_size(bad) / 2);
  EXPECT_EQ(run("--index '" + file("new.sqlite") + "'" + all + " '" + bad + "'"), 2);
  EXPECT_NE(output().find(bad), std::string::npos) << output();
  EXPECT_FALSE(fs::exists(file("new.sqlite")));
  EXPECT_FALSE(fs::exists(file(".new.sqlite.merging")));
  // Good records: exit 0, a summary, and again: nothing added.
  EXPECT_EQ(run("--index '" + file("new.sqlite") + "'" + all), 0) << output();
  EXPECT_NE(output().find(std::to_string(runs.size()) + " run(s) added"), std::string::npos) << output();
  EXPECT_EQ(run("--index '" + file("new.sqlite") + "'" + all), 0) << output();
  EXPECT_NE(output().find("0 run(s) added, " + std::to_string(runs.size()) + " already there"), std::string::npos)
      << output();
  // No records: an existing index is only opened for writing (what migrates an older one), a missing one
  // is not made.
  EXPECT_EQ(run("--index '" + file("new.sqlite") + "'"), 0) << output();
  EXPECT_NE(output().find("0 record(s)"), std::string::npos) << output();
  EXPECT_EQ(Index(file("new.sqlite"), Index::Mode::read_only).query("SELECT run_id FROM runs").rows.size(), runs.size());
  EXPECT_EQ(run("--index '" + file("none.sqlite") + "'"), 2);
  EXPECT_NE(output().find("no records and no index"), std::string::npos) << output();
  EXPECT_FALSE(fs::exists(file("none.sqlite")));
}
