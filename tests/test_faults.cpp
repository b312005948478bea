// Faults injected: writes that fail half-way (a file-size limit, RLIMIT_FSIZE, which is what
// `ulimit -f` sets, so that write() fails with EFBIG; a full database). Each must end in a clear
// error, leave the previous rolling checkpoint, the final name and the index as they were, and a
// resumed run must then finish with the bits of an uninterrupted one.
#include <gtest/gtest.h>
#include <omp.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "core/base/error.hpp"
#include "core/engine/engine.hpp"
#include "core/io/checkpoint.hpp"
#include "core/io/h5.hpp"
#include "core/io/index.hpp"
#include "core/phases/run_loop.hpp"
#include "files.hpp"
#include "scenes.hpp"

#ifndef PILEBED_BINARY_DIR
#define PILEBED_BINARY_DIR "build"
#endif

namespace fs = std::filesystem;
using namespace pilebed;
using namespace pilebed::testing;

namespace {

// Files in a folder whose name holds ".tmp." (what an unfinished atomic write leaves).
int temporaries(const fs::path& dir) {
  int n = 0;
  for (const auto& e : fs::directory_iterator(dir)) n += e.path().filename().string().find(".tmp.") != std::string::npos;
  return n;
}

// A file-size limit for this process while in scope; SIGXFSZ ignored, so that write() fails with
// EFBIG instead of the signal ending the process.
class FileSizeLimit {
 public:
  explicit FileSizeLimit(rlim_t bytes) {
    getrlimit(RLIMIT_FSIZE, &old_);
    old_handler_ = std::signal(SIGXFSZ, SIG_IGN);
    rlimit r = old_;
    r.rlim_cur = bytes;
    EXPECT_EQ(setrlimit(RLIMIT_FSIZE, &r), 0);
  }
  ~FileSizeLimit() {
    setrlimit(RLIMIT_FSIZE, &old_);
    std::signal(SIGXFSZ, old_handler_);
  }

 private:
  rlimit old_{};
  void (*old_handler_)(int) = SIG_DFL;
};

struct OneThread {
  int prev = omp_get_max_threads();
  OneThread() { omp_set_num_threads(1); }
  ~OneThread() { omp_set_num_threads(prev); }
};

World scene() {
  World w = dense_bed(10, 8, 0.04, 0.05, 2640, law(1e7, 2.5e6, 2000, 500, 0.5), 1e-4, true, 3);
  w.params.skin = 5e-4;
  return w;
}

void record(World& w, StageState& st) {
  if (w.step % 20 == 0) st.series["y0"].push_back(w.by[w.body_slot[0]]);
}

RunOptions options(std::int64_t total, const std::string& rolling) {
  RunOptions o;
  o.total_steps = total;
  o.checkpoint_every_steps = 100;
  o.checkpoint_path = rolling;
  o.after_step = record;
  o.progress = [](const RunProgress&) {};
  return o;
}

Provenance prov() { return make_provenance("install", "scene:faults", "xxh64:0000000000000001", 5); }

struct Crash {};

}  // namespace

TEST(Faults, RollingCheckpointWriteFailsHalfWayThenResumeGivesTheSameBits) {
  const OneThread one;
  TempDir dir("pilebed-faults-");
  const std::int64_t n = 900;

  // The uninterrupted run.
  World ref = scene();
  StageState ref_st;
  run_steps(ref, options(n, ""), ref_st, prov());
  write_checkpoint(dir / "ref.h5", ref, prov(), ref_st);

  // A run that stops after its rolling checkpoint at step 400.
  const std::string roll = dir / "out.partial.h5", out = dir / "out.h5";
  {
    World w = scene();
    StageState st;
    RunOptions o = options(n, roll);
    o.after_step = [](World& w, StageState& s) {
      record(w, s);
      if (w.step == 450) throw Crash{};
    };
    EXPECT_THROW(run_steps(w, o, st, prov()), Crash);
  }
  ASSERT_TRUE(fs::exists(roll));
  const std::string before = slurp(roll);

  // Resumed under a file-size limit of half the checkpoint: the write at step 500 fails half-way.
  {
    World w = scene();
    StageState st;
    const FileSizeLimit limit(before.size() / 2);
    try {
      resume_or_start(w, st, prov(), options(n, roll), /*resume=*/true);
      ADD_FAILURE() << "the rolling checkpoint was written past the file-size limit";
    } catch (const InputError& e) {
      ADD_FAILURE() << "a failed write is not an input error: " << e.what();
    } catch (const Error& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find(roll), std::string::npos) << "the message names the file: " << m;
      EXPECT_EQ(w.step, 500) << "stopped at the first rolling checkpoint after the resume";
    }
  }
  EXPECT_EQ(slurp(roll), before) << "the previous rolling checkpoint is untouched";
  EXPECT_FALSE(fs::exists(out));
  EXPECT_EQ(temporaries(dir.p), 0) << "the half-written file is removed";

  // The final write fails too: the final name stays absent, the rolling file stays.
  {
    World w = scene();
    StageState st;
    resume_or_start(w, st, prov(), options(n, roll), true);
    EXPECT_EQ(w.step, n);
    {
      const FileSizeLimit limit(before.size() / 3);
      EXPECT_THROW(write_checkpoint(out, w, prov(), st), Error);
    }
    EXPECT_FALSE(fs::exists(out));
    EXPECT_EQ(temporaries(dir.p), 0);
    EXPECT_TRUE(fs::exists(roll));
  }

  // Without the limit the resumed run finishes with the uninterrupted run's bits.
  World w = scene();
  StageState st;
  const RunResult r = resume_or_start(w, st, prov(), options(n, roll), true);
  EXPECT_TRUE(r.resumed);
  write_checkpoint(out, w, prov(), st);
  EXPECT_EQ(content_digests(out, "/pilebed"), content_digests(dir / "ref.h5", "/pilebed"));
  EXPECT_GT(content_digests(out, "/pilebed").size(), 50u);
}

TEST(Faults, AStageWhoseOutputWriteFailsExitsWithAnIoErrorAndWritesNothing) {
  const std::string bin = std::string(PILEBED_BINARY_DIR) + "/pilebed-fit";
  if (!fs::exists(bin)) GTEST_SKIP() << "pilebed-fit is not built";
  TempDir dir("pilebed-faults-");
  const std::string out = dir / "shapes.h5", log = dir / "fit.txt";
  // The log is written before the output; a 16 KiB limit lets it through and stops the shapes file.
  const std::string cmd = "trap '' XFSZ; ulimit -f 16; exec '" + bin + "' --generate 40 --threads 1 --out '" + out +
                          "' --log '" + (dir / "fit.log") + "' > '" + log + "' 2>&1";
  const int rc = std::system(("bash -c \"" + cmd + "\"").c_str());
  ASSERT_TRUE(WIFEXITED(rc));
  EXPECT_EQ(WEXITSTATUS(rc), 4) << slurp(log);
  EXPECT_NE(slurp(log).find(out), std::string::npos) << "the message names the output: " << slurp(log);
  EXPECT_FALSE(fs::exists(out));
  EXPECT_EQ(temporaries(dir.p), 0);
  // The same command without the limit writes it.
  const int ok = std::system(("'" + bin + "' --generate 40 --threads 1 --out '" + out + "' > '" + log + "' 2>&1").c_str());
  EXPECT_EQ(WEXITSTATUS(ok), 0) << slurp(log);
  EXPECT_GT(fs::file_size(out), 16u * 1024u) << "the limit must be below the file's size for the test to mean anything";
}

namespace {

std::string scalar(const Index& ix, const std::string& sql) {
  const Table t = ix.query(sql);
  return t.rows.empty() ? "" : t.rows[0][0].text.value_or("NULL");
}

// n parameters of about 1 KiB each, named from `first` on (names are unique per run).
std::vector<Parameter> many_parameters(int first, int n) {
  std::vector<Parameter> v;
  for (int i = first; i < first + n; ++i) v.push_back({"p" + std::to_string(i), std::string(1000, 'x'), ""});
  return v;
}

std::int64_t a_run(Index& ix) {
  RunRecord r;
  r.case_record = CaseRecord{"faults", "tiny", ""};
  r.stage = to_string(Stage::load);
  r.output_path = "loaded.h5";
  return ix.begin_run(r);
}

}  // namespace

TEST(Faults, AFailedIndexWriteLeavesItConsistentWithoutAHalfRow) {
  TempDir dir("pilebed-faults-");
  const std::string path = dir / "index.sqlite";
  Index ix(path);
  const std::int64_t run = a_run(ix);
  ix.add_parameters(run, many_parameters(0, 3));
  const std::string rows = scalar(ix, "SELECT count(*) FROM parameters");
  ASSERT_EQ(rows, "3");

  // A full database: SQLite's own page limit.
  ix.query("PRAGMA max_page_count = " + scalar(ix, "PRAGMA page_count"));
  EXPECT_THROW(ix.add_parameters(run, many_parameters(100, 500)), Error);
  EXPECT_EQ(scalar(ix, "PRAGMA integrity_check"), "ok");
  EXPECT_EQ(scalar(ix, "SELECT count(*) FROM parameters"), rows) << "no part of the failed write landed";
  ix.query("PRAGMA max_page_count = 1073741823");

  // The file system refuses the write (the limit is what the files hold now, plus a little).
  {
    std::uintmax_t biggest = 0;
    for (const auto& e : fs::directory_iterator(dir.p)) biggest = std::max(biggest, e.file_size());
    const FileSizeLimit limit(biggest + 1024);
    EXPECT_THROW(ix.add_parameters(run, many_parameters(1000, 2000)), Error);
  }
  EXPECT_EQ(scalar(ix, "PRAGMA integrity_check"), "ok");
  EXPECT_EQ(scalar(ix, "SELECT count(*) FROM parameters"), rows);

  // The index goes on working, and another connection sees the same consistent file.
  ix.add_parameters(run, many_parameters(5000, 2));
  ix.finish_run(run, RunStatus::ok);
  const Index other(path, Index::Mode::read_only);
  EXPECT_EQ(scalar(other, "PRAGMA integrity_check"), "ok");
  EXPECT_EQ(scalar(other, "SELECT count(*) FROM parameters"), "5");
  EXPECT_EQ(scalar(other, "SELECT status FROM runs WHERE run_id = " + std::to_string(run)), "ok");
}
