// One writer per output (core/base/output_lock.hpp; results_schema/index.md, "One writer per output"):
// a stage holds a lock tied to its output, a second run on the same output is refused at once naming
// the holder (or waits with --wait), a killed holder blocks nobody, and the index keeps no stale row:
// an interrupted run becomes `abandoned` when the next run of its output starts, an ok run `superseded`
// when another ok run of its output finishes, so at most one ok run describes each file.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/base/digest.hpp"
#include "core/base/error.hpp"
#include "core/base/output_lock.hpp"
#include "core/io/index.hpp"
#include "files.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif
#ifndef PILEBED_BINARY_DIR
#define PILEBED_BINARY_DIR "build"
#endif

extern char** environ;

namespace {

namespace fs = std::filesystem;
using namespace pilebed;
using pilebed::testing::slurp;
using pilebed::testing::TempDir;
using Clock = std::chrono::steady_clock;

std::string host() {
  char buf[256] = {};
  ::gethostname(buf, sizeof buf - 1);
  return buf;
}

std::string exe(const std::string& name) { return (fs::path(PILEBED_BINARY_DIR) / name).string(); }

// A program started with stdout and stderr into `log`; its pid.
pid_t spawn(const std::vector<std::string>& argv, const std::string& log) {
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  std::vector<char*> args;
  for (const std::string& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, args[0], &fa, nullptr, args.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  return rc == 0 ? pid : -1;
}

// Its exit code (-1: killed by a signal).
int wait_exit(pid_t pid) {
  int st = 0;
  ::waitpid(pid, &st, 0);
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

// Still running after `seconds`? (nullopt: it is; otherwise its exit code.)
std::optional<int> exited_within(pid_t pid, double seconds) {
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  do {
    int st = 0;
    if (::waitpid(pid, &st, WNOHANG) == pid) return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  } while (Clock::now() < end);
  return std::nullopt;
}

bool wait_for_text(const std::string& file, const std::string& text, double seconds) {
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  while (Clock::now() < end) {
    if (slurp(file).find(text) != std::string::npos) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return false;
}

std::string cell(const Table& t, std::size_t row, const std::string& col) {
  for (std::size_t c = 0; c < t.columns.size(); ++c)
    if (t.columns[c] == col) return t.rows.at(row).at(c).text.value_or("NULL");
  return "no column " + col;
}

// ---- the lock ---------------------------------------------------------------------------------------

// A second holder of one output is refused at once, by an InputError naming the output, "--out" and the
// first holder as it wrote itself (stage, this host, this pid); once the first lets go, the lock file is
// gone and the second takes it.
TEST(OutputLock, ASecondHolderIsRefusedNamingTheFirst) {
  TempDir dir("pilebed_lock_refused_");
  const std::string out = dir / "installed.h5";
  std::optional<OutputLock> first(std::in_place, out, "install", false);
  EXPECT_EQ(first->path(), dir / ".installed.h5.lock");
  EXPECT_NE(slurp(first->path()).find("pid " + std::to_string(::getpid())), std::string::npos);
  const auto t0 = Clock::now();
  try {
    OutputLock second(out, "cure", false);
    ADD_FAILURE() << "a second lock on " << out << " was taken";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), out);
    EXPECT_EQ(e.field(), "--out");
    const std::string what = e.what();
    EXPECT_NE(what.find("held by pilebed-install, host " + host() + ", pid " + std::to_string(::getpid()) +
                        ", started 20"),
              std::string::npos)
        << what;
  }
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - t0).count(), 1.0);  // at once, not after a wait
  first.reset();
  EXPECT_FALSE(fs::exists(dir / ".installed.h5.lock"));
  OutputLock again(out, "cure", false);
  EXPECT_NE(slurp(again.path()).find("pilebed-cure"), std::string::npos);
  // Another output of the same folder is another lock.
  EXPECT_NO_THROW(OutputLock(dir / "cured.h5", "cure", false));
}

// A holder SIGKILLed (no destructor, the lock file left with its line) blocks nobody: the kernel dropped
// its flock, and the next holder takes the file over and writes its own line.
TEST(OutputLock, AKilledHolderDoesNotBlockTheNext) {
  TempDir dir("pilebed_lock_killed_");
  const std::string out = dir / "bed.h5";
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    try {
      OutputLock held(out, "deposit", false);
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
  EXPECT_THROW(OutputLock(out, "deposit", false), InputError);  // held while the child lives
  ::kill(child, SIGKILL);
  ::waitpid(child, nullptr, 0);
  const std::string path = OutputLock::path_for(out);
  ASSERT_TRUE(fs::exists(path));  // left behind, naming the dead holder
  EXPECT_NE(slurp(path).find("pid " + std::to_string(child)), std::string::npos);
  OutputLock next(out, "deposit", false);
  EXPECT_EQ(slurp(path).find("pid " + std::to_string(child)), std::string::npos);
  EXPECT_NE(slurp(path).find("pid " + std::to_string(::getpid())), std::string::npos);
}

// wait: told who holds it, then blocked until the holder ends normally (removing the file it locked);
// the waiter starts over on a new file rather than keep the removed one.
TEST(OutputLock, AWaiterTakesTheLockWhenTheHolderLetsGo) {
  TempDir dir("pilebed_lock_wait_");
  const std::string out = dir / "loaded.h5";
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    {
      OutputLock held(out, "load", false);
      (void)!::write(ready[1], "x", 1);
      std::this_thread::sleep_for(std::chrono::milliseconds(400));
    }
    ::_exit(0);
  }
  ::close(ready[1]);
  char c = 0;
  ASSERT_EQ(::read(ready[0], &c, 1), 1);
  ::close(ready[0]);
  std::vector<std::string> told;
  const auto t0 = Clock::now();
  OutputLock waited(out, "load", true, [&](const std::string& holder) { told.push_back(holder); });
  const double waited_s = std::chrono::duration<double>(Clock::now() - t0).count();
  ::waitpid(child, nullptr, 0);
  ASSERT_EQ(told.size(), 1u);
  EXPECT_NE(told[0].find("pid " + std::to_string(child)), std::string::npos) << told[0];
  EXPECT_GT(waited_s, 0.2);
  ASSERT_TRUE(fs::exists(waited.path()));  // the path names a file, and it is the one locked
  EXPECT_NE(slurp(waited.path()).find("pid " + std::to_string(::getpid())), std::string::npos);
  EXPECT_THROW(OutputLock(out, "load", false), InputError);
}

// ---- the index: abandoned and superseded --------------------------------------------------------------

class OneWriterIndex : public ::testing::Test {
 protected:
  TempDir dir{"pilebed_one_writer_index_"};
  std::string path() const { return dir / "index.sqlite"; }
  static RunRecord run(const std::string& file, const std::string& stage = "install") {
    RunRecord r;
    r.stage = stage;
    r.case_record = CaseRecord{"single_open", "tiny", ""};
    r.input_digest = "bed";
    r.output_path = file;
    r.output_file = file;
    return r;
  }
  static std::int64_t load_ok(Index& ix, const std::string& file, double r_p) {
    const std::int64_t id = ix.begin_run(run(file, "load"));
    Capacity k;
    k.role = PipeRole::Single;
    k.reported = true;
    k.r_p = r_p;
    ix.add_capacities(id, {k});
    RunFinish f;
    f.output_digest = "digest" + std::to_string(static_cast<int>(r_p));
    ix.finish_run(id, RunStatus::ok, f);
    return id;
  }
};

// A run still `running` when the next run of its file starts was killed (the next one holds the lock):
// it becomes abandoned, naming the new run, with a message; a run of another file, or one without a
// file, is left alone.
TEST_F(OneWriterIndex, TheNextRunOfAFileAbandonsTheRunningOne) {
  Index ix(path());
  const auto killed = ix.begin_run(run("/r/a.h5"));
  const auto other = ix.begin_run(run("/r/b.h5"));
  RunRecord nofile = run("");
  const auto unknown = ix.begin_run(nofile);
  const auto resumed = ix.begin_run(run("/r/a.h5"));
  const Table t = ix.query("SELECT run_id, status, replaced_by, ended_at IS NOT NULL AS ended, message FROM runs ORDER BY run_id");
  ASSERT_EQ(t.rows.size(), 4u);
  EXPECT_EQ(cell(t, 0, "status"), "abandoned");
  EXPECT_EQ(cell(t, 0, "replaced_by"), std::to_string(resumed));
  EXPECT_EQ(cell(t, 0, "ended"), "1");
  EXPECT_NE(cell(t, 0, "message").find("run " + std::to_string(resumed)), std::string::npos);
  EXPECT_EQ(cell(t, 1, "status"), "running");
  EXPECT_EQ(cell(t, 2, "status"), "running");
  EXPECT_EQ(cell(t, 3, "status"), "running");
  EXPECT_EQ(ix.lineage(killed).front().status, RunStatus::abandoned);
  EXPECT_EQ(ix.lineage(killed).front().replaced_by, resumed);
  (void)other, (void)unknown;
  // A finished run is never abandoned, only superseded by a later ok one.
  ix.finish_run(resumed, RunStatus::failed);
  ix.begin_run(run("/r/a.h5"));
  EXPECT_EQ(ix.lineage(resumed).front().status, RunStatus::failed);
}

// The same output loaded twice (a rerun with other parameters): the first ok run becomes superseded by
// the second, case_capacities (and so table2) reports the second's capacity, and a child that read the
// first file still finds its parent by digest.
TEST_F(OneWriterIndex, ALaterOkRunOfAFileSupersedesTheEarlier) {
  Index ix(path());
  const auto first = load_ok(ix, "/r/single_open/loaded.h5", 1000);
  const auto elsewhere = load_ok(ix, "/r/three_open/loaded.h5", 3000);
  const auto second = load_ok(ix, "/r/single_open/loaded.h5", 2000);
  const Table t = ix.query("SELECT run_id, status, replaced_by FROM runs ORDER BY run_id");
  EXPECT_EQ(cell(t, 0, "status"), "superseded");
  EXPECT_EQ(cell(t, 0, "replaced_by"), std::to_string(second));
  EXPECT_EQ(cell(t, 1, "status"), "ok");
  EXPECT_EQ(cell(t, 2, "status"), "ok");
  EXPECT_EQ(cell(t, 2, "replaced_by"), "NULL");
  EXPECT_EQ(ix.query("SELECT count(*) AS n FROM runs WHERE status = 'ok' AND output_file = '/r/single_open/loaded.h5'")
                .rows[0][0].text, "1");
  EXPECT_EQ(ix.find_run_by_output("digest1000"), first);  // superseded, but it did write that file
  EXPECT_EQ(ix.find_run_by_output("digest2000"), second);
  (void)elsewhere;
}

// Records: the rule of "the same run" is one for every run: two fits that wrote equal bytes into two
// beds' folders are two runs (as the index the stages write directly holds them), whatever the digest.
TEST_F(OneWriterIndex, AMergeKeepsTwoRunsThatWroteEqualBytes) {
  std::vector<std::string> records;
  for (int bed = 1; bed <= 2; ++bed) {
    const std::string rec = dir / ("seed" + std::to_string(bed) + ".record.sqlite");
    Index r(rec, Index::Mode::record);
    RunRecord fit = run("/r/seed" + std::to_string(bed) + "/shapes.h5", "fit");
    fit.case_record.reset();
    fit.input_digest = "outlines";
    const auto id = r.begin_run(fit);
    RunFinish f;
    f.output_digest = "the same shapes";
    r.finish_run(id, RunStatus::ok, f);
    records.push_back(rec);
  }
  Index ix(path());
  const Index::MergeSummary s = ix.merge_records(records);
  EXPECT_EQ(s.runs_added, 2);
  EXPECT_EQ(ix.query("SELECT count(*) FROM runs WHERE status = 'ok' AND stage = 'fit'").rows[0][0].text, "2");
  EXPECT_EQ(ix.merge_records(records).runs_present, 2);  // and merging again still adds nothing
}

// Records of one output from two attempts that both finished (a retried job, the first not dead after
// all): after the merge one ok run describes the file, the one that ended last, whichever started first
// or was merged first; an abandoned attempt is left out with the running ones.
TEST_F(OneWriterIndex, AMergeSupersedesAllButTheLastFinisherOfAFile) {
  const std::string a = dir / "a.record.sqlite", b = dir / "b.record.sqlite";
  // a's attempt started first and ended last (b's job ran beside it, without the lock between them).
  for (const auto& [rec, r_p, started, ended] :
       {std::tuple{a, 1000.0, "2024-05-01T10:01:00.000Z", "2024-05-01T10:09:00.000Z"},
        std::tuple{b, 2000.0, "2024-05-01T10:02:00.000Z", "2024-05-01T10:05:00.000Z"}}) {
    Index r(rec, Index::Mode::record);
    load_ok(r, "/r/single_open/loaded.h5", r_p);
    r.query("UPDATE runs SET started_at = '" + std::string(started) + "', ended_at = '" + std::string(ended) + "'");
  }
  {
    Index r(b, Index::Mode::record);  // b's job also left a killed attempt, abandoned by a later one
    const auto killed = r.begin_run(run("/r/single_open/other.h5"));
    r.begin_run(run("/r/single_open/other.h5"));
    EXPECT_EQ(r.lineage(killed).front().status, RunStatus::abandoned);
  }
  Index ix(path());
  {  // the bed the loads read, for case_capacities to find them under
    RunRecord bed = run("/r/bed.h5", "deposit");
    bed.case_record.reset();
    bed.input_digest.clear();
    const auto id = ix.begin_run(bed);
    RunFinish f;
    f.output_digest = "bed";
    ix.finish_run(id, RunStatus::ok, f);
  }
  const Index::MergeSummary s = ix.merge_records({b, a});
  EXPECT_EQ(s.runs_added, 2);
  EXPECT_EQ(s.attempts_left_out, 2);  // the abandoned attempt and the one still running
  const Table t = ix.query("SELECT status, replaced_by, (SELECT R_p FROM capacities k WHERE k.run_id = r.run_id) AS R_p"
                           " FROM runs r WHERE stage = 'load' ORDER BY R_p");
  ASSERT_EQ(t.rows.size(), 2u);
  EXPECT_EQ(cell(t, 0, "status"), "ok");          // a's: it ended last
  EXPECT_EQ(cell(t, 1, "status"), "superseded");  // b's
  EXPECT_EQ(ix.query("SELECT R_p FROM case_capacities").rows.at(0).at(0).text, "1000");
}

// ---- the stages ---------------------------------------------------------------------------------------

// A stage built on StageRun (the deposition, from the built-in outlines: no input file) on an output
// another run holds: exit 2 without a wait, naming the holder, before its log or index row exist; with
// --wait it says whom it waits for, waits, and starts once the holder lets go. The holder is this test,
// so the moment is ours to choose.
TEST(OneWriterStages, AHeldOutputIsRefusedOrWaitedFor) {
  if (!fs::exists(exe("pilebed-deposit"))) GTEST_SKIP() << "pilebed-deposit not built";
  TempDir dir("pilebed_one_writer_held_");
  const std::string out = dir / "bed.h5", log = dir / "stderr.txt", index = dir / "index.sqlite";
  const std::string scene = (fs::path(PILEBED_SOURCE_DIR) / "workflows" / "scales" / "tiny.json").string();
  std::optional<OutputLock> held(std::in_place, out, "deposit", false);
  const std::vector<std::string> argv = {exe("pilebed-deposit"), "--scene", scene, "--threads", "1",
                                         "--index", index, "--out", out};
  EXPECT_EQ(wait_exit(spawn(argv, log)), 2);
  const std::string err = slurp(log);
  EXPECT_NE(err.find(out + ": --out: expected an output no other run is writing"), std::string::npos) << err;
  EXPECT_NE(err.find("held by pilebed-deposit, host " + host() + ", pid " + std::to_string(::getpid())),
            std::string::npos)
      << err;
  EXPECT_FALSE(fs::exists(dir / "bed.log"));
  EXPECT_FALSE(fs::exists(index));

  std::vector<std::string> waiting = argv;
  waiting.push_back("--wait");
  const pid_t w = spawn(waiting, log);
  ASSERT_TRUE(wait_for_text(log, "waiting for the run that holds", 60)) << slurp(log);
  EXPECT_FALSE(exited_within(w, 0.5).has_value()) << slurp(log);
  EXPECT_FALSE(fs::exists(dir / "bed.log"));
  held.reset();
  const bool started = wait_for_text(dir / "bed.log", "start:", 60);
  ::kill(w, SIGKILL);
  wait_exit(w);
  EXPECT_TRUE(started) << slurp(log);
}

// Two fits started at once on one output and one index, with the same and with other parameters: one
// runs, the other is refused at once (exit 2, no row); the index holds one ok row and it describes the
// file (its digest is the file's). Then the second run, started after the first, replaces the file: the
// first row is superseded and the one ok row describes the new file.
TEST(OneWriterStages, TwoFitsOnOneOutputLeaveOneOkRowThatDescribesTheFile) {
  if (!fs::exists(exe("pilebed-fit"))) GTEST_SKIP() << "pilebed-fit not built";
  TempDir dir("pilebed_one_writer_fits_");
  const std::string out = dir / "shapes.h5", index = dir / "index.sqlite";
  auto fit = [&](const std::string& seed) {
    return std::vector<std::string>{exe("pilebed-fit"), "--generate", "50", "--threads", "1", "--seed", seed,
                                    "--index", index, "--out", out};
  };
  for (const std::string& second_seed : {std::string("1"), std::string("7")}) {
    SCOPED_TRACE("second fit's --seed " + second_seed);
    fs::remove(out);
    const pid_t a = spawn(fit("1"), dir / "a.txt");
    ASSERT_TRUE(wait_for_text(dir / ".shapes.h5.lock", "pid " + std::to_string(a), 30)) << slurp(dir / "a.txt");
    const pid_t b = spawn(fit(second_seed), dir / "b.txt");
    const std::optional<int> b_rc = exited_within(b, 20);
    ASSERT_TRUE(b_rc.has_value());
    EXPECT_EQ(*b_rc, 2) << slurp(dir / "b.txt");
    EXPECT_FALSE(exited_within(a, 0).has_value()) << "the first fit ended before the second was refused";
    EXPECT_NE(slurp(dir / "b.txt").find("held by pilebed-fit, host " + host() + ", pid " + std::to_string(a)),
              std::string::npos)
        << slurp(dir / "b.txt");
    EXPECT_EQ(wait_exit(a), 0) << slurp(dir / "a.txt");
    Index ix(index, Index::Mode::read_only);
    const Table ok = ix.query("SELECT output_digest FROM runs WHERE status = 'ok'");
    ASSERT_EQ(ok.rows.size(), 1u);
    EXPECT_EQ(ok.rows[0][0].text, digest_file(out));
    EXPECT_EQ(ix.query("SELECT count(*) FROM runs WHERE status NOT IN ('ok', 'superseded')").rows[0][0].text, "0");
  }
  // One after the other: both run, the later one's row is the ok one and describes the file.
  const std::string before = digest_file(out);
  ASSERT_EQ(wait_exit(spawn(fit("7"), dir / "c.txt")), 0) << slurp(dir / "c.txt");
  ASSERT_NE(digest_file(out), before);  // another seed, another file
  Index ix(index, Index::Mode::read_only);
  const Table ok = ix.query("SELECT output_digest FROM runs WHERE status = 'ok'");
  ASSERT_EQ(ok.rows.size(), 1u);
  EXPECT_EQ(ok.rows[0][0].text, digest_file(out));
  EXPECT_EQ(ix.query("SELECT count(*) FROM runs WHERE status = 'superseded'").rows[0][0].text, "2");
}

// A fit SIGKILLed while running (its row `running`, its lock file left) blocks nobody: the next fit of
// the output runs, the killed row becomes abandoned naming it, `pilebed-query runs` hides the abandoned
// row and --all (or --status abandoned) shows it. A `.finishing` left beside the output is removed.
TEST(OneWriterStages, AKilledFitIsAbandonedByTheNextAndHiddenFromRuns) {
  if (!fs::exists(exe("pilebed-fit")) || !fs::exists(exe("pilebed-query"))) GTEST_SKIP() << "stages not built";
  TempDir dir("pilebed_one_writer_killed_");
  const std::string out = dir / "shapes.h5", index = dir / "index.sqlite";
  const std::vector<std::string> argv = {exe("pilebed-fit"), "--generate", "50", "--threads", "1",
                                         "--index", index, "--out", out};
  const pid_t killed = spawn(argv, dir / "a.txt");
  ASSERT_TRUE(wait_for_text(dir / "shapes.log", "start:", 30)) << slurp(dir / "a.txt");
  ::kill(killed, SIGKILL);
  EXPECT_EQ(wait_exit(killed), -1);
  ASSERT_TRUE(fs::exists(dir / ".shapes.h5.lock"));
  fs::create_directories(dir / ".shapes.h5.finishing");  // as a kill between the renames leaves it
  const auto t0 = Clock::now();
  ASSERT_EQ(wait_exit(spawn(argv, dir / "b.txt")), 0) << slurp(dir / "b.txt");
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - t0).count(), 60.0);
  EXPECT_FALSE(fs::exists(dir / ".shapes.h5.finishing"));
  EXPECT_FALSE(fs::exists(dir / ".shapes.h5.lock"));
  {
    Index ix(index, Index::Mode::read_only);
    const Table t = ix.query("SELECT run_id, status, replaced_by FROM runs ORDER BY run_id");
    ASSERT_EQ(t.rows.size(), 2u);
    EXPECT_EQ(cell(t, 0, "status"), "abandoned");
    EXPECT_EQ(cell(t, 0, "replaced_by"), cell(t, 1, "run_id"));
    EXPECT_EQ(cell(t, 1, "status"), "ok");
  }
  const std::string q = dir / "q.txt";
  auto query = [&](std::vector<std::string> extra) {
    std::vector<std::string> a = {exe("pilebed-query"), "--index", index, "--format", "csv", "runs"};
    a.insert(a.end(), extra.begin(), extra.end());
    EXPECT_EQ(wait_exit(spawn(a, q)), 0) << slurp(q);
    return slurp(q);
  };
  const std::string shown = query({});
  EXPECT_EQ(shown.find("abandoned"), std::string::npos) << shown;
  EXPECT_NE(shown.find(",ok,"), std::string::npos) << shown;
  EXPECT_NE(query({"--all"}).find(",abandoned,"), std::string::npos);
  const std::string only = query({"--status", "abandoned"});
  EXPECT_NE(only.find(",abandoned,"), std::string::npos) << only;
  EXPECT_EQ(only.find(",ok,"), std::string::npos) << only;
}

}  // namespace
