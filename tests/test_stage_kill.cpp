// Kill testing at the stage level (the engine-level model is CheckpointKill in test_checkpoint.cpp):
// every stage executable the workflow runs (pilebed-deposit, -install, -cure, -load, on the tiny scale's
// three_closed branch) is SIGKILLed at random moments and started again with --resume until it
// finishes. After every kill, whatever lies under a final name must be complete: a rolling checkpoint
// must read back, and an output may only be there once the stage has finished (its index row ok, its
// sidecar beside it). The resumed output must hold the same state, bit for bit, as an uninterrupted
// run of the same stage (every dataset and attribute of the file but the root's `created` and
// `threads`), and the index rows of the run (metrics but wall time, capacities, ledger, steps,
// parameters) must equal the uninterrupted run's.
//
// Besides the random kills, two land at chosen moments in every stage: in the middle of a rolling
// checkpoint write, and the moment the output appears under its final name. One trial alternates one
// and two threads between resumes: results must not depend on it.
//
// `make test` runs four kills per stage (two of them random); PILEBED_KILLS=N (or `make test-kill`,
// N = 20) runs random kills until each stage has had N. The kill moments come from a fixed-seed generator
// (PILEBED_KILL_SEED to change it) and are printed; PILEBED_KILL_KEEP=1 keeps the scratch folder.
#include <fcntl.h>
#include <hdf5.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/base/digest.hpp"
#include "core/io/checkpoint.hpp"
#include "core/io/h5.hpp"
#include "core/phases/run_loop.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif
#ifndef PILEBED_BINARY_DIR
#define PILEBED_BINARY_DIR "build"
#endif

extern char** environ;

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

// ---- the file's contents, object by object --------------------------------------------------------------

// Every group, dataset and attribute of an HDF5 file, keyed "/a/b" (groups "/a/", attributes "/a/b@name",
// the root's "/@name"), each with its type, shape and raw bytes: two files with equal maps hold the same
// bits, whatever their storage (chunks, compression) does.
struct Contents {
  std::map<std::string, std::string> items;
  std::string error;
};

std::string type_text(hid_t t) {
  std::string s = "class " + std::to_string(static_cast<int>(H5Tget_class(t))) + " size " +
                  std::to_string(H5Tget_size(t));
  if (H5Tget_class(t) == H5T_INTEGER) s += " sign " + std::to_string(static_cast<int>(H5Tget_sign(t)));
  if (H5Tget_class(t) == H5T_INTEGER || H5Tget_class(t) == H5T_FLOAT)
    s += " order " + std::to_string(static_cast<int>(H5Tget_order(t)));
  return s;
}

// Type, shape and bytes of a dataset (is_attr false) or an attribute.
std::string value_text(hid_t obj, bool is_attr, std::string* error) {
  const hid_t type = is_attr ? H5Aget_type(obj) : H5Dget_type(obj);
  const hid_t space = is_attr ? H5Aget_space(obj) : H5Dget_space(obj);
  std::string out = type_text(type) + " shape";
  const int rank = H5Sget_simple_extent_ndims(space);
  std::vector<hsize_t> dims(static_cast<std::size_t>(std::max(rank, 0)));
  if (rank > 0) H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  for (hsize_t d : dims) out += " " + std::to_string(d);
  const hssize_t n = H5Sget_simple_extent_npoints(space);
  out += " | ";
  herr_t rc = 0;
  if (H5Tget_class(type) == H5T_STRING && H5Tis_variable_str(type) > 0) {
    const hid_t mem = H5Tcopy(H5T_C_S1);
    H5Tset_size(mem, H5T_VARIABLE);
    std::vector<char*> v(static_cast<std::size_t>(n), nullptr);
    rc = is_attr ? H5Aread(obj, mem, v.data()) : H5Dread(obj, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
    for (char* p : v) {
      if (p) out += p;
      out += '\0';
      if (p) H5free_memory(p);
    }
    H5Tclose(mem);
  } else if (H5Tdetect_class(type, H5T_VLEN) > 0 || H5Tget_class(type) == H5T_REFERENCE) {
    *error += "unsupported type (variable length or reference); ";
  } else {
    std::string bytes(static_cast<std::size_t>(n) * H5Tget_size(type), '\0');
    rc = is_attr ? H5Aread(obj, type, bytes.data()) : H5Dread(obj, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, bytes.data());
    out += bytes;
  }
  if (rc < 0) *error += "unreadable value; ";
  H5Sclose(space);
  H5Tclose(type);
  return out;
}

struct VisitCtx {
  hid_t file;
  Contents* c;
};

herr_t attr_cb(hid_t loc, const char* name, const H5A_info_t*, void* data) {
  auto* ctx = static_cast<std::pair<std::string, Contents*>*>(data);
  const hid_t a = H5Aopen(loc, name, H5P_DEFAULT);
  if (a < 0) return -1;
  std::string err;
  const std::string key = (ctx->first.empty() ? std::string("/") : ctx->first) + "@" + name;
  ctx->second->items[key] = value_text(a, true, &err);
  if (!err.empty()) ctx->second->error += key + ": " + err;
  H5Aclose(a);
  return 0;
}

void add_attrs(hid_t obj, const std::string& key, Contents* c) {
  std::pair<std::string, Contents*> ctx{key, c};
  hsize_t idx = 0;
  if (H5Aiterate2(obj, H5_INDEX_NAME, H5_ITER_INC, &idx, attr_cb, &ctx) < 0) c->error += key + ": attributes unreadable; ";
}

herr_t link_cb(hid_t, const char* name, const H5L_info_t* info, void* data) {
  auto* ctx = static_cast<VisitCtx*>(data);
  const std::string path = std::string("/") + name;
  if (info->type != H5L_TYPE_HARD) {
    ctx->c->items[path] = "link";
    return 0;
  }
  const hid_t o = H5Oopen(ctx->file, name, H5P_DEFAULT);
  if (o < 0) return -1;
  std::string key = path;
  if (H5Iget_type(o) == H5I_GROUP) {
    key += "/";
    ctx->c->items[key] = "group";
  } else if (H5Iget_type(o) == H5I_DATASET) {
    std::string err;
    ctx->c->items[key] = value_text(o, false, &err);
    if (!err.empty()) ctx->c->error += key + ": " + err;
  } else {
    ctx->c->items[key] = "other object";
  }
  add_attrs(o, path, ctx->c);
  H5Oclose(o);
  return 0;
}

Contents contents(const fs::path& p) {
  Contents c;
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t f = H5Fopen(p.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) {
    c.error = "cannot open " + p.string();
    return c;
  }
  add_attrs(f, "", &c);  // the root's attributes: "/@name"
  VisitCtx ctx{f, &c};
  if (H5Lvisit(f, H5_INDEX_NAME, H5_ITER_INC, link_cb, &ctx) < 0) c.error += "the file tree is unreadable; ";
  H5Fclose(f);
  return c;
}

// The same state: every item of `a` in `b` and back, with the same type, shape and bytes, but the
// provenance that names the moment and the thread count of the writing process (and the root's content
// digest, which covers them).
::testing::AssertionResult same_contents(const fs::path& a, const fs::path& b) {
  static const char* kSkip[] = {"/@created", "/@threads", "/@xxh64"};
  const Contents ca = contents(a), cb = contents(b);
  if (!ca.error.empty() || !cb.error.empty())
    return ::testing::AssertionFailure() << a << ": " << ca.error << " " << b << ": " << cb.error;
  std::vector<std::string> diff;
  std::size_t compared = 0;
  auto skipped = [](const std::string& k) {
    for (const char* s : kSkip)
      if (k == s) return true;
    return false;
  };
  for (const auto& [k, v] : ca.items) {
    if (skipped(k)) continue;
    const auto it = cb.items.find(k);
    if (it == cb.items.end()) diff.push_back(k + " (only in the first)");
    else if (it->second != v) diff.push_back(k);
    ++compared;
  }
  for (const auto& [k, v] : cb.items)
    if (!skipped(k) && !ca.items.count(k)) diff.push_back(k + " (only in the second)");
  if (compared < 100) diff.push_back("only " + std::to_string(compared) + " items: not a checkpoint?");
  if (diff.empty()) return ::testing::AssertionSuccess() << compared << " items equal";
  auto r = ::testing::AssertionFailure();
  r << a << " and " << b << " differ in " << diff.size() << " of " << compared << " items:";
  for (std::size_t i = 0; i < diff.size() && i < 12; ++i) r << " " << diff[i];
  return r;
}

// ---- the index ------------------------------------------------------------------------------------------

// Rows of a query as text (floats to 17 digits: equal text, equal bits).
std::vector<std::string> query(const fs::path& db, const std::string& sql) {
  sqlite3* h = nullptr;
  std::vector<std::string> out;
  if (sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
    sqlite3_close(h);
    return {"(cannot open " + db.string() + ")"};
  }
  sqlite3_stmt* st = nullptr;
  if (sqlite3_prepare_v2(h, sql.c_str(), -1, &st, nullptr) == SQLITE_OK) {
    while (sqlite3_step(st) == SQLITE_ROW) {
      std::string row;
      for (int i = 0; i < sqlite3_column_count(st); ++i) {
        char buf[64];
        if (sqlite3_column_type(st, i) == SQLITE_FLOAT) {
          std::snprintf(buf, sizeof buf, "%.17g", sqlite3_column_double(st, i));
          row += buf;
        } else {
          const unsigned char* t = sqlite3_column_text(st, i);
          row += t ? reinterpret_cast<const char*>(t) : "NULL";
        }
        row += "|";
      }
      out.push_back(row);
    }
  } else {
    out.push_back(std::string("(bad query: ") + sqlite3_errmsg(h) + ")");
  }
  sqlite3_finalize(st);
  sqlite3_close(h);
  return out;
}

std::vector<std::string> ok_runs(const fs::path& db, const std::string& stage) {
  std::vector<std::string> ids;
  for (std::string r : query(db, "SELECT run_id FROM runs WHERE status = 'ok' AND stage = '" + stage + "' ORDER BY run_id"))
    ids.push_back(r.substr(0, r.size() - 1));
  return ids;
}

// What the index holds of one run that must not depend on how the run was made.
std::vector<std::string> run_record(const fs::path& db, const std::string& run_id) {
  std::vector<std::string> out;
  const std::pair<const char*, std::string> parts[] = {
      {"run", "SELECT stage, status, steps, seed, scene_digest, input_digest FROM runs WHERE run_id = " + run_id},
      // What measures the machine, not the run (wall and phase times, peak memory), is left out.
      {"metric", "SELECT name, value, unit FROM metrics WHERE run_id = " + run_id + " AND name NOT LIKE 'wall\\_time%' ESCAPE '\\' AND name <> 'peak_rss_mib' AND name NOT LIKE 'time\\_%' ESCAPE '\\' ORDER BY name"},
      {"capacity", "SELECT pile_index, role, kind, settlement_m, R_p, R_fi, W, R_s_direct, R_fe, R_t FROM capacities "
                   "WHERE run_id = " + run_id + " ORDER BY pile_index, kind"},
      {"ledger", "SELECT step, time_s, E_pot, E_kin, E_strain, D_visc, D_fric, W_boundary, err_abs, err_rel FROM ledger "
                 "WHERE run_id = " + run_id + " ORDER BY step"},
      {"parameter", "SELECT name, value FROM parameters WHERE run_id = " + run_id + " ORDER BY name"},
  };
  for (const auto& [what, sql] : parts)
    for (const std::string& row : query(db, sql)) out.push_back(std::string(what) + ": " + row);
  return out;
}

// ---- the stages -----------------------------------------------------------------------------------------

fs::path bin(const std::string& name) { return fs::path(PILEBED_BINARY_DIR) / ("pilebed-" + name); }
const std::string kScene = PILEBED_SOURCE_DIR "/workflows/scales/tiny.json";
// Rolling checkpoints every 0.25 s of wall time and every 4000 steps: many per run, some at step
// multiples, some wherever the clock says (neither may change a bit).
const std::vector<std::string> kCadence = {"--checkpoint-every-s", "0.25", "--checkpoint-every-steps", "4000"};

// One stage of the three_closed branch (workflows/pipeline.mk), reading the reference's previous output.
struct Spec {
  std::string stage, input_flag, input, output;
  std::vector<std::string> extra;
};

const std::vector<Spec>& specs() {
  static const std::vector<Spec> s = {
      {"deposit", "--shapes", "shapes.h5", "bed.h5", {}},
      {"install", "--in", "bed.h5", "installed.h5", {"--case", "three_open", "--set", "pile.layout=three"}},
      {"cure", "--in", "installed.h5", "cured.h5",
       {"--case", "three_closed", "--set", "pile.layout=three", "--set", "cure.plug=frozen"}},
      {"load", "--in", "cured.h5", "loaded.h5", {"--case", "three_closed", "--set", "pile.layout=three"}},
  };
  return s;
}

// The command of a stage run writing into `dir`, as the pipeline spells it (always --resume).
std::vector<std::string> command(const Spec& s, const fs::path& ref, const fs::path& dir, int threads) {
  std::vector<std::string> a = {bin(s.stage).string(), s.input_flag, (ref / s.input).string(), "--scene", kScene,
                                "--index", (dir / "index.sqlite").string(), "--scale", "tiny", "--threads",
                                std::to_string(threads)};
  a.insert(a.end(), kCadence.begin(), kCadence.end());
  a.insert(a.end(), s.extra.begin(), s.extra.end());
  a.push_back("--out");
  a.push_back((dir / s.output).string());
  a.push_back("--resume");
  return a;
}

struct Child {
  pid_t pid = -1;
  Clock::time_point t0;
};

// fork + exec, output appended to `log`; everything is prepared before the fork.
Child spawn(const std::vector<std::string>& args, const fs::path& log) {
  std::vector<std::string> env_s;
  for (char** e = environ; *e; ++e) {
    const std::string v = *e;
    if (v.rfind("OMP_", 0) == 0 || v.rfind("GTEST_", 0) == 0) continue;
    env_s.push_back(v);
  }
  env_s.push_back("OMP_WAIT_POLICY=PASSIVE");  // the machine may be shared: no spinning
  std::vector<char*> envp, argv;
  for (std::string& s : env_s) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::vector<std::string> a = args;
  for (std::string& s : a) argv.push_back(s.data());
  argv.push_back(nullptr);
  const std::string logs = log.string();
  Child c;
  c.t0 = Clock::now();
  c.pid = ::fork();
  if (c.pid == 0) {
    const int fd = ::open(logs.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (fd >= 0) {
      ::dup2(fd, 1);
      ::dup2(fd, 2);
    }
    ::execve(argv[0], argv.data(), envp.data());
    ::_exit(127);
  }
  return c;
}

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::string slurp(const fs::path& p) {
  std::ifstream f(p);
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string s = ss.str();
  return s.size() > 6000 ? "..." + s.substr(s.size() - 6000) : s;
}

enum class Plan {
  random,       // SIGKILL at a drawn moment
  during_write, // at the first rolling checkpoint write that begins after a drawn moment
  at_output,    // the moment the output appears under its final name
  none,         // let it finish
};
const char* plan_name(Plan p) {
  switch (p) {
    case Plan::random: return "random moment";
    case Plan::during_write: return "during a rolling write";
    case Plan::at_output: return "at the output's appearance";
    case Plan::none: return "none";
  }
  return "?";
}

struct Outcome {
  pid_t pid = -1;
  bool killed = false;
  int status = 0;  // when it exited by itself
  double at_s = 0;
};

// One run of the stage, killed as planned (or not, if it exits first).
Outcome run_once(const std::vector<std::string>& cmd, const fs::path& log, Plan plan, double moment_s,
                 const fs::path& rolling, const fs::path& output) {
  const Child c = spawn(cmd, log);
  const std::string temp = pilebed::h5::temp_name_for(rolling.string(), c.pid);
  Outcome o;
  o.pid = c.pid;
  for (;;) {
    int st = 0;
    if (::waitpid(c.pid, &st, WNOHANG) == c.pid) {
      o.status = st;
      o.at_s = since(c.t0);
      return o;
    }
    const double t = since(c.t0);
    bool fire = false;
    if (plan == Plan::random) fire = t >= moment_s;
    else if (plan == Plan::during_write) fire = t >= moment_s && fs::exists(temp);
    else if (plan == Plan::at_output) fire = fs::exists(output);
    if (fire) {
      ::kill(c.pid, SIGKILL);
      ::waitpid(c.pid, &st, 0);
      o.killed = WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL;
      o.status = st;
      o.at_s = t;
      return o;
    }
    const double left = plan == Plan::random ? moment_s - t : 1.0;
    std::this_thread::sleep_for(std::chrono::duration<double>(std::clamp(left, 2e-4, plan == Plan::random ? 5e-3 : 5e-4)));
  }
}

int env_int(const char* name, int dflt) {
  const char* v = std::getenv(name);
  return v && *v ? std::atoi(v) : dflt;
}

struct Reference {
  bool ok = false;
  std::string message;
  std::map<std::string, double> wall_s;          // by stage
  std::map<std::string, std::int64_t> in_step;   // the input's step (0 for the deposit)
  std::map<std::string, std::int64_t> out_step;  // the output's step
};

fs::path scratch() {
  static const fs::path p = [] {
    fs::path d = fs::temp_directory_path() / ("pilebed-stage-kill-" + std::to_string(::getpid()));
    fs::create_directories(d);
    return d;
  }();
  return p;
}

// The uninterrupted chain: shapes, then each stage once, with the trials' command line; the wall times
// scale the kill moments.
Reference make_reference(const fs::path& ref) {
  Reference r;
  fs::create_directories(ref);
  const fs::path log = ref / "runs.log";
  const Outcome f = run_once({bin("fit").string(), "--generate", "20", "--threads", "1", "--out", (ref / "shapes.h5").string()},
                             log, Plan::none, 0, ref / "none", ref / "none");
  if (!WIFEXITED(f.status) || WEXITSTATUS(f.status) != 0) {
    r.message = "pilebed-fit failed:\n" + slurp(log);
    return r;
  }
  for (const Spec& s : specs()) {
    const Outcome o = run_once(command(s, ref, ref, 1), log, Plan::none, 0, ref / "none", ref / "none");
    if (!WIFEXITED(o.status) || WEXITSTATUS(o.status) != 0) {
      r.message = "reference " + s.stage + " failed:\n" + slurp(log);
      return r;
    }
    r.wall_s[s.stage] = o.at_s;
    for (const fs::path& left : std::vector<fs::path>{pilebed::rolling_path_for((ref / s.output).string()),
                                                    ref / ("." + s.output + ".finishing")})
      if (fs::exists(left)) {
        r.message = "reference " + s.stage + " left " + left.string();
        return r;
      }
    r.in_step[s.stage] = s.stage == "deposit" ? 0 : pilebed::read_checkpoint((ref / s.input).string(), "", false).world.step;
    r.out_step[s.stage] = pilebed::read_checkpoint((ref / s.output).string(), s.stage).world.step;
  }
  r.ok = true;
  return r;
}

struct Tally {
  int kills = 0, random = 0, during_write = 0, at_output = 0, in_a_write = 0, resumed = 0, runs = 0, trials = 0;
  int thread_switches = 0;
  double full_s = 0;  // the shortest uninterrupted run seen (the machine may be shared): scales the moments
};

// After a kill: every .h5 under a final name reads back; the output only with the run ok in the index
// and its sidecar beside it. Returns whether a temporary file of the victim was left (a write cut).
bool check_after_kill(const Spec& s, const fs::path& dir, pid_t victim, const std::string& where) {
  bool cut = false;
  const std::string tag = ".tmp." + std::to_string(victim);
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.find(tag) != std::string::npos) cut = true;
    if (!e.is_regular_file() || name.empty() || name[0] == '.' || e.path().extension() != ".h5") continue;
    if (e.path().parent_path() != dir) continue;  // hidden folders (none of them a final name)
    const bool rolling = name.size() > 11 && name.compare(name.size() - 11, 11, ".partial.h5") == 0;
    EXPECT_NO_THROW(pilebed::read_checkpoint(e.path().string(), s.stage, rolling)) << where << ": " << e.path()
                                                                                   << " unreadable after a kill";
    if (!rolling && name != s.output) ADD_FAILURE() << where << ": unexpected file " << e.path();
  }
  if (fs::exists(dir / "index.sqlite"))  // (a run killed early may not have made it yet)
    EXPECT_EQ(query(dir / "index.sqlite", "PRAGMA quick_check"), std::vector<std::string>{"ok|"}) << where << ": the index";
  const fs::path out = dir / s.output;
  if (fs::exists(out)) {
    const std::string digest = pilebed::digest_file(out.string());
    const auto rows = query(dir / "index.sqlite", "SELECT COUNT(*) FROM runs WHERE status = 'ok' AND stage = '" +
                                                      s.stage + "' AND output_digest = '" + digest + "'");
    EXPECT_EQ(rows, std::vector<std::string>{"1|"})
        << where << ": the output " << out << " is under its final name, but the index holds no finished run that wrote it";
    EXPECT_TRUE(fs::exists(pilebed::xdmf_path_for(out.string())))
        << where << ": the output " << out << " is under its final name without its sidecar";
  }
  return cut;
}

// One trial: the plans in order (each run killed as planned), then a last run left to finish.
void run_trial(const Spec& s, const Reference& ref, const fs::path& ref_dir, const fs::path& dir,
               const std::vector<Plan>& plans, bool alternate_threads, std::mt19937_64& rng, Tally& tally,
               int trial) {
  fs::create_directories(dir);
  const fs::path log = dir / "runs.log", out = dir / s.output;
  const fs::path rolling = pilebed::rolling_path_for(out.string());
  const double span = static_cast<double>(ref.out_step.at(s.stage) - ref.in_step.at(s.stage));
  ++tally.trials;
  int run = 0;
  bool finished_by_victim = false;
  for (std::size_t k = 0; k <= plans.size(); ++k) {
    const Plan plan = k < plans.size() ? plans[k] : Plan::none;
    const int threads = alternate_threads ? 1 + run % 2 : 1;
    if (alternate_threads && run > 0) ++tally.thread_switches;
    // How far the rolling file has come: the remaining share of the run scales the moment.
    std::int64_t from = -1;
    if (fs::exists(rolling)) {
      try {
        from = pilebed::read_checkpoint(rolling.string(), s.stage, true).world.step;
      } catch (const std::exception&) {
      }
    }
    const double done = from < 0 ? 0.0 : std::clamp((from - ref.in_step.at(s.stage)) / span, 0.0, 1.0);
    const double remaining = tally.full_s * (1 - done);
    double moment = 0;
    if (plan == Plan::random) moment = std::uniform_real_distribution<double>(0.03, 0.97)(rng) * remaining;
    if (plan == Plan::during_write) moment = std::uniform_real_distribution<double>(0.05, 0.5)(rng) * remaining;
    const std::string where = s.stage + " trial " + std::to_string(trial) + " run " + std::to_string(run);
    const Outcome o = run_once(command(s, ref_dir, dir, threads), log, plan, moment, rolling, out);
    ++tally.runs;
    tally.resumed += from >= 0;
    std::printf("[ stage kill ] %-7s trial %d run %d: %d thread%s, %s, plan %s%s -> %s at %.3f s\n", s.stage.c_str(),
                trial, run, threads, threads == 1 ? "" : "s",
                from < 0 ? "from the start" : ("resumed at step " + std::to_string(from)).c_str(), plan_name(plan),
                plan == Plan::random || plan == Plan::during_write ? (" (" + std::to_string(moment) + " s)").c_str() : "",
                o.killed ? "SIGKILL" : "finished", o.at_s);
    std::fflush(stdout);
    ++run;
    if (!o.killed && from < 0) tally.full_s = std::min(tally.full_s, o.at_s);
    if (!o.killed) {
      if (!(WIFEXITED(o.status) && WEXITSTATUS(o.status) == 0)) {
        ADD_FAILURE() << where << ": exit status " << o.status << "\n" << slurp(log);
        return;
      }
      break;
    }
    const bool cut = check_after_kill(s, dir, o.pid, where);
    ++tally.kills;
    tally.in_a_write += cut;
    if (plan == Plan::random) ++tally.random;
    if (plan == Plan::during_write && cut) ++tally.during_write;  // (not if the write ended just before the kill)
    if (plan == Plan::at_output) ++tally.at_output;
    if (fs::exists(out)) {
      finished_by_victim = true;
      break;
    }
  }
  ASSERT_TRUE(fs::exists(out)) << s.stage << " trial " << trial << ": no output";
  // A run that finished by itself removes its rolling files (one killed after its output was in place
  // may leave them: legal, the output is complete).
  if (!finished_by_victim)
    for (const auto& e : fs::directory_iterator(dir)) {
      const std::string name = e.path().filename().string();
      EXPECT_FALSE(name.size() > 11 && name.compare(name.size() - 11, 11, ".partial.h5") == 0)
          << s.stage << " trial " << trial << ": rolling file " << e.path() << " left after the run";
    }
  EXPECT_TRUE(same_contents(ref_dir / s.output, out)) << s.stage << " trial " << trial;
  // The index: every finished run of the stage records what the reference's does, the newest one the
  // file under the final name.
  const std::vector<std::string> ref_ids = ok_runs(ref_dir / "index.sqlite", s.stage), ids = ok_runs(dir / "index.sqlite", s.stage);
  ASSERT_EQ(ref_ids.size(), 1u);
  ASSERT_GE(ids.size(), 1u) << s.stage << " trial " << trial << ": no finished run in the index";
  const std::vector<std::string> want = run_record(ref_dir / "index.sqlite", ref_ids[0]);
  auto rows_of = [&](const std::string& what) {
    return std::count_if(want.begin(), want.end(), [&](const std::string& r) { return r.rfind(what + ": ", 0) == 0; });
  };
  EXPECT_GE(rows_of("metric"), 5) << s.stage;
  EXPECT_GE(rows_of("ledger"), 1) << s.stage;
  if (s.stage == "load") EXPECT_GE(rows_of("capacity"), 2) << s.stage;
  for (const std::string& id : ids) EXPECT_EQ(run_record(dir / "index.sqlite", id), want) << s.stage << " trial " << trial << " run id " << id;
  EXPECT_EQ(query(dir / "index.sqlite", "SELECT output_digest FROM runs WHERE run_id = " + ids.back()),
            std::vector<std::string>{pilebed::digest_file(out.string()) + "|"});
}

}  // namespace

TEST(StageKill, EveryStageSigkilledAndResumedGivesTheUninterruptedBits) {
  for (const Spec& s : specs())
    if (!fs::exists(bin(s.stage))) GTEST_SKIP() << bin(s.stage) << " is not built";
  if (!fs::exists(bin("fit"))) GTEST_SKIP() << "pilebed-fit is not built";
  const Clock::time_point t0 = Clock::now();
  const int asked = env_int("PILEBED_KILLS", 0), want = asked > 0 ? asked : 2;  // random kills per stage
  const std::uint64_t seed = static_cast<std::uint64_t>(env_int("PILEBED_KILL_SEED", 20240613));
  const fs::path ref_dir = scratch() / "reference";
  const Reference ref = make_reference(ref_dir);
  ASSERT_TRUE(ref.ok) << ref.message;
  {
    // The comparison sees one bit: the loaded checkpoint with its time one ulp later is another state.
    const fs::path tampered = scratch() / "tampered.h5";
    fs::copy_file(ref_dir / "loaded.h5", tampered);
    {
      pilebed::h5::File f = pilebed::h5::File::open_rw(tampered.string());
      const pilebed::h5::Group c = f.open_group("pilebed/counters");
      c.write_attr("time", std::nextafter(c.read_attr<double>("time"), 1e300));
      f.close();
    }
    const ::testing::AssertionResult self = same_contents(ref_dir / "loaded.h5", ref_dir / "loaded.h5");
    EXPECT_TRUE(self);
    std::printf("[ stage kill ] a checkpoint compared with itself: %s\n", self.message());
    const ::testing::AssertionResult d = same_contents(ref_dir / "loaded.h5", tampered);
    EXPECT_FALSE(d);
    EXPECT_NE(std::string(d.message()).find("/pilebed/counters@time"), std::string::npos) << d.message();
  }
  std::printf("[ stage kill ] seed %llu, %s; reference (s): deposit %.2f, install %.2f, cure %.2f, load %.2f\n",
              static_cast<unsigned long long>(seed), ("at least " + std::to_string(want) + " random kills per stage").c_str(),
              ref.wall_s.at("deposit"), ref.wall_s.at("install"), ref.wall_s.at("cure"), ref.wall_s.at("load"));
  for (std::size_t i = 0; i < specs().size(); ++i) {
    const Spec& s = specs()[i];
    std::mt19937_64 rng(seed + i);
    Tally t;
    t.full_s = ref.wall_s.at(s.stage);
    const fs::path base = scratch() / s.stage;
    // Trials until every kind of kill has happened (a planned kill misses when the run ends first, which
    // on a shared machine can happen): first one that switches between one and two threads at every
    // resume, then one killed the moment its output appears, then random kills, until one run resumed.
    for (int trial = 0; trial < 8 + want; ++trial) {
      bool alternate = false;
      std::vector<Plan> plans;
      if (t.thread_switches < 2) {
        plans = {Plan::during_write, Plan::random, Plan::random};
        alternate = true;
      } else if (t.at_output < 1) plans = {Plan::at_output};
      else if (t.during_write < 1) plans = {Plan::during_write, Plan::random, Plan::random, Plan::random};
      else if (t.random < want) plans = {Plan::random, Plan::random, Plan::random, Plan::random};
      // On a loaded machine every kill can land before the first rolling checkpoint: more trials then.
      else if (t.resumed < 1) plans = {Plan::random, Plan::random, Plan::random, Plan::random};
      else break;
      run_trial(s, ref, ref_dir, base / ("trial" + std::to_string(trial)), plans, alternate, rng, t, trial);
      if (HasFatalFailure()) return;
    }
    std::printf("[ stage kill ] %-7s %d trials, %d runs (%d resumed from a rolling checkpoint), %d SIGKILLs: %d at random "
                "moments, %d during a rolling write, %d at the output's appearance; %d cut a write short; %d thread "
                "switches\n",
                s.stage.c_str(), t.trials, t.runs, t.resumed, t.kills, t.random,
                t.during_write, t.at_output, t.in_a_write, t.thread_switches);
    std::fflush(stdout);
    EXPECT_GE(t.random, want) << s.stage;
    EXPECT_GE(t.resumed, 1) << s.stage;
    EXPECT_GE(t.during_write, 1) << s.stage << ": no kill cut a rolling write short";
    EXPECT_GE(t.at_output, 1) << s.stage << ": the output's appearance was not caught";
    EXPECT_GE(t.thread_switches, 2) << s.stage;
  }
  std::printf("[ stage kill ] wall time %.1f s\n", since(t0));
  std::error_code ec;
  if (!HasFailure() && env_int("PILEBED_KILL_KEEP", 0) == 0) fs::remove_all(scratch(), ec);
}
