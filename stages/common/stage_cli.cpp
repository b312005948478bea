#include "stages/common/stage_cli.hpp"

#include <fcntl.h>
#include <omp.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>

#include "core/engine/engine.hpp"
#include "core/base/core_share.hpp"
#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/base/progress.hpp"
#include "pilebed/version.hpp"

namespace pilebed {

double now_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

RunLog::RunLog(const std::string& path, std::string stage, double t0, bool append)
    : stage_(std::move(stage)), t0_(t0) {
  f_ = std::fopen(path.c_str(), append ? "a" : "w");
  if (!f_) throw InputError(path, "--log", "a writable run log path");
}

RunLog::~RunLog() {
  if (f_) std::fclose(f_);
}

void RunLog::operator()(const std::string& line) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "[%s %8.1fs] ", stage_.c_str(), now_seconds() - t0_);
  std::cerr << buf << line << "\n";
  std::fprintf(f_, "%s %s%s\n", iso8601_utc_now().c_str(), buf, line.c_str());
  std::fflush(f_);
}

namespace {

// "<dir>/.<name>.finishing/": where finish() prepares the output before it appears under its name.
std::filesystem::path finishing_dir_for(const std::string& out) {
  const std::filesystem::path p(out);
  return p.parent_path() / ("." + p.filename().string() + ".finishing");
}

void rename_into_place(const std::string& from, const std::string& to) {
  if (std::rename(from.c_str(), to.c_str()) != 0)
    throw Error(to + ": cannot rename the finished file into place: " + std::strerror(errno));
}

// The renames as durable as the atomic writes themselves (some file systems refuse a folder fsync).
void fsync_folder(const std::filesystem::path& dir) {
  const int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

}  // namespace

std::unique_ptr<OutputLock> lock_output(const std::string& stage, const std::string& out, bool wait,
                                        bool* removed_finishing) {
  auto lock = std::make_unique<OutputLock>(out, stage, wait, [&](const std::string& holder) {
    std::cerr << "[" << stage << "] waiting for the run that holds " << out << ": " << holder << "\n";
  });
  std::error_code ec;
  const std::filesystem::path finishing = finishing_dir_for(out);
  const bool there = std::filesystem::exists(std::filesystem::symlink_status(finishing, ec));
  if (there) {
    std::filesystem::remove_all(finishing, ec);
    if (ec) throw Error(finishing.string() + ": cannot remove what an interrupted run left: " + ec.message());
  }
  if (removed_finishing) *removed_finishing = there;
  return lock;
}

std::string output_file_of(const std::string& out) {
  std::error_code ec;
  std::filesystem::path p = std::filesystem::weakly_canonical(std::filesystem::absolute(out), ec);
  if (ec) p = std::filesystem::absolute(out).lexically_normal();
  return p.string();
}

void add_stage_options(CLI::App& app, StageOptions& opt, bool needs_input) {
  app.add_option("--scene", opt.scene_path, "scene file (JSON); default: the study-scale scene");
  app.add_option("--set", opt.overrides, "override a scene value: section.key=value (repeatable)");
  if (needs_input) app.add_option("--in", opt.in, "input checkpoint (the previous stage's output)")->required();
  app.add_option("--out", opt.out, "output checkpoint (.h5)")->required();
  auto* index = app.add_option("--index", opt.index, "SQLite index to record this run in");
  app.add_option("--record", opt.record,
                 "record this run in a file of its own instead, for pilebed-merge to fold into the index (a "
                 "cluster job: no shared index written over the network)")
      ->excludes(index);
  app.add_option("--case", opt.case_name, "case name for the index (single_open, three_open, three_closed)");
  app.add_option("--scale", opt.scale, "scale label for the index (default: the scene's name)");
  app.add_option("--log", opt.log, "run log (default: <out without .h5>.log)");
  app.add_option("--threads", opt.threads, "OpenMP threads (results do not depend on it); with --share-cores, the most this stage takes")->check(CLI::NonNegativeNumber);
  app.add_option("--share-cores", opt.share_cores,
                 "share the machine's cores with the other stages that name this folder: each takes its share, "
                 "recounted every few seconds (results do not depend on it)");
  app.add_option("--seed", opt.seed, "random seed (default: the scene's)");
  app.add_flag("--resume", opt.resume, "continue from the rolling checkpoint of an interrupted run");
  app.add_flag("--wait", opt.wait,
               "another run writing the same --out: wait for it to end, then run (without: refused at once, exit 2, "
               "naming it)");
  app.add_option("--checkpoint-every-s", opt.checkpoint_seconds, "rolling checkpoint interval, wall seconds (0: off)")
      ->capture_default_str();
  app.add_option("--checkpoint-every-steps", opt.checkpoint_steps, "rolling checkpoint interval, steps (0: off)")
      ->capture_default_str();
  app.add_option("--study", opt.study.study, "record this run as a variant of a study (the knob's name, e.g. load_rate)");
  app.add_option("--variant", opt.study.variant, "the variant's name within --study (e.g. v0.15)");
  app.add_option("--study-value", opt.study.value, "the knob's value of this variant (ordering, halving and doubling)");
  app.add_flag("--study-reference", opt.study.reference, "this variant is the study's most accurate setting");
  app.set_version_flag("--version", std::string(kProgramVersion) + " (" + kGitRevision + ")");
}

namespace {
// The run the last StageRun left failed: the error that stopped it is known only in run_stage_main's
// handler, after the StageRun (and its index connection) is gone.
struct FailedRun {
  std::string path;
  bool record = false;
  std::int64_t run_id = 0;
};
thread_local std::optional<FailedRun> g_failed_run;

void record_failure_message(const std::string& message) {
  if (!g_failed_run) return;
  const FailedRun f = *g_failed_run;
  g_failed_run.reset();
  try {
    Index ix(f.path, f.record ? Index::Mode::record : Index::Mode::read_write);
    ix.set_run_message(f.run_id, message);
  } catch (...) {
    // The run stays failed with the generic message; the error itself is on stderr.
  }
}
}  // namespace

int run_stage_main(const std::string& stage, const std::function<int()>& body) {
  const std::string who = "pilebed-" + stage + ": ";
  try {
    return body();
  } catch (const InputError& e) {
    std::cerr << who << e.what() << "\n";
    record_failure_message(e.what());
    return kExitInput;
  } catch (const SimulationError& e) {
    std::cerr << who << e.what() << "\n";
    record_failure_message(e.what());
    return kExitSimulation;
  } catch (const Error& e) {
    std::cerr << who << e.what() << "\n";
    record_failure_message(e.what());
    return kExitIo;
  } catch (const std::exception& e) {
    std::cerr << who << "internal error: " << e.what() << "\n";
    record_failure_message(std::string("internal error: ") + e.what());
    return kExitInternal;
  }
}

int parse_stage_cli(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? kExitOk : kExitInput;
  }
  return -1;
}

PileInput read_pile_input(const std::string& path, const std::string& expected_stage) {
  Checkpoint in = read_checkpoint(path, expected_stage);
  PileInput out{std::move(in.world), StageState{}, PileLayout{}};
  out.state.meta = in.state.meta.is_object() ? in.state.meta : nlohmann::json::object();
  if (!out.state.meta.contains("piles"))
    throw InputError(path, "/pilebed/stage/meta", "the pile layout (key \"piles\") that pilebed-install writes");
  out.layout = layout_from_json(out.state.meta["piles"], out.world, path);
  return out;
}

StageRun::StageRun(std::string stage, const StageOptions& opt) : stage_(std::move(stage)), opt_(opt) {
  t0_ = now_seconds();
  scene_ = opt_.scene_path.empty() ? default_scene(opt_.overrides) : load_scene(opt_.scene_path, opt_.overrides);
  seed_ = opt_.seed.value_or(scene_.seed);
  if (opt_.threads > 0) omp_set_num_threads(opt_.threads);
  if (!opt_.share_cores.empty())
    core_share::join(opt_.share_cores, opt_.threads, [this](const std::string& line) {
      if (log_) log(line);
    });
  // Check the output folder before any work (no partial outputs, no wasted hours).
  const std::filesystem::path out(opt_.out);
  const std::filesystem::path dir = out.has_parent_path() ? out.parent_path() : std::filesystem::path(".");
  if (!std::filesystem::is_directory(dir)) throw InputError(opt_.out, "--out", "a path in an existing folder");
  if (::access(dir.c_str(), W_OK) != 0) throw InputError(opt_.out, "--out", "a path in a writable folder");
  // One writer per output, before anything of the output's is touched (log, rolling checkpoints, index).
  bool removed_finishing = false;
  lock_ = lock_output(stage_, opt_.out, opt_.wait, &removed_finishing);
  if (!opt_.in.empty()) {
    if (!std::filesystem::exists(opt_.in)) throw InputError(opt_.in, "--in", "an existing checkpoint file");
    input_digest_ = digest_file(opt_.in);
  }
  std::string logpath = opt_.log;
  if (logpath.empty()) {
    std::filesystem::path p = out;
    p.replace_extension(".log");
    logpath = p.string();
  }
  log_ = std::make_unique<RunLog>(logpath, stage_, t0_, opt_.resume);
  if (!opt_.study.study.empty() && opt_.index.empty() && opt_.record.empty())
    throw InputError(opt_.out, "--study", "--index or --record beside it (a study's variants are rows of an index)");
  if (!opt_.index.empty() || !opt_.record.empty()) {
    index_ = opt_.record.empty() ? std::make_unique<Index>(opt_.index, Index::Mode::read_write)
                                 : std::make_unique<Index>(opt_.record, Index::Mode::record);
    RunRecord r;
    if (!opt_.case_name.empty())
      r.case_record = CaseRecord{opt_.case_name, opt_.scale.empty() ? scene_.name : opt_.scale, ""};
    r.stage = stage_;
    if (!input_digest_.empty()) r.parent_run_id = index_->find_run_by_output(input_digest_);
    r.input_digest = input_digest_;
    r.output_path = opt_.out;
    r.output_file = output_file_of(opt_.out);
    r.threads = omp_get_max_threads();
    r.program_version = kProgramVersion;
    r.git_revision = kGitRevision;
    r.seed = static_cast<std::int64_t>(seed_);
    r.scene_digest = scene_.digest;
    if (opt_.study.study.empty() != opt_.study.variant.empty())
      throw InputError(opt_.index.empty() ? opt_.record : opt_.index, "--study/--variant", "both or neither");
    Index::Transaction tx(*index_);  // the run, its parameters and its study tag land together or not at all
    run_id_ = index_->begin_run(r);
    std::vector<Parameter> params;
    for (auto& [sec, val] : scene_.canonical.items()) {
      if (val.is_object()) {
        for (auto& [k, v] : val.items()) params.push_back({sec + "." + k, v.dump(), ""});
      } else {
        params.push_back({sec, val.dump(), ""});
      }
    }
    index_->add_parameters(run_id_, params);
    if (!opt_.study.study.empty()) index_->add_study_run(run_id_, opt_.study);
    tx.commit();
  }
  log("start: scene " + (opt_.scene_path.empty() ? std::string("(defaults)") : opt_.scene_path) + " (" + scene_.name +
      ", " + scene_.digest + "), seed " + std::to_string(seed_) + ", " + core_share::describe() +
      (opt_.in.empty() ? "" : ", input " + opt_.in) + (opt_.resume ? ", resume requested" : ""));
  if (removed_finishing) log("removed " + finishing_dir_for(opt_.out).string() + ", left by an interrupted run");
}

StageRun::~StageRun() {
  if (!done_) {
    try {
      fail("the stage stopped before finishing");
    } catch (...) {
    }
  }
  core_share::leave();
}

Provenance StageRun::provenance() const { return make_provenance(stage_, scene_.digest, input_digest_, seed_); }

RunOptions StageRun::run_options(std::int64_t total_steps, const std::string& phase) const {
  RunOptions o;
  o.total_steps = total_steps;
  o.checkpoint_every_seconds = opt_.checkpoint_seconds;
  o.checkpoint_every_steps = opt_.checkpoint_steps;
  std::filesystem::path p(opt_.out);
  if (!phase.empty()) p.replace_filename(p.stem().string() + "." + phase + p.extension().string());
  o.checkpoint_path = rolling_path_for(p.string());
  o.label = stage_ + (phase.empty() ? "" : " " + phase);
  return o;
}

void StageRun::log(const std::string& line) { (*log_)(line); }

void StageRun::ran(const RunResult& rr) {
  if (rr.resumed)
    log("resumed at step " + std::to_string(rr.resumed_at) + " (" + fmt("%.1f", rr.earlier_wall_s) +
        " s of wall time before it)");
  log("where the time went: " + describe(rr.times) + "; peak resident memory " + fmt("%.0f", peak_resident_mib()) + " MiB");
  earlier_wall_ += rr.earlier_wall_s;
}

void StageRun::finish(const World& w0, const StageState& state, std::int64_t steps, const std::vector<Metric>& metrics,
                      const std::vector<Capacity>& capacities, const std::vector<std::string>& rolling) {
  World& w = const_cast<World&>(w0);
  evaluate_ledger(w);
  // The output appears under its name last, once the run is ok in the index: the checkpoint and its
  // sidecar are written into a hidden folder beside it, the index records them, then the sidecar and
  // the checkpoint are renamed into place. A stage killed before that leaves no output (make runs it
  // again, and it resumes from the rolling file, removed only after); killed after, a complete one.
  const std::filesystem::path out(opt_.out), finishing = finishing_dir_for(opt_.out);
  std::error_code ec;
  std::filesystem::create_directories(finishing, ec);
  if (ec) throw Error(finishing.string() + ": cannot create the folder the output is finished in: " + ec.message());
  const std::string staged = (finishing / out.filename()).string();
  write_checkpoint(staged, w, provenance(), state);
  write_xdmf(staged);
  const double wall = now_seconds() - t0_ + earlier_wall_;
  const Ledger& L = w.ledger;
  char buf[256];
  std::snprintf(buf, sizeof buf, "ledger: W %.6g J, dEpot %.6g, dEkin %.6g, dEstrain %.6g, Dvisc %.6g, Dfric %.6g, err %.3g J (%.3g%%)",
                L.w_bnd, L.e_pot - L.e_pot0, L.e_kin - L.e_kin0, L.e_strain - L.e_strain0, L.d_visc, L.d_fric, L.err_abs,
                100 * L.err_rel);
  log(buf);
  if (index_) {
    Index::Transaction tx(*index_);
    index_->add_ledger(run_id_, {LedgerRow{w.step, w.time, L.e_pot - L.e_pot0, L.e_kin - L.e_kin0, L.e_strain - L.e_strain0,
                                           L.d_visc, L.d_fric, L.w_bnd, L.err_abs, L.err_rel}});
    std::vector<Metric> m = metrics;
    m.push_back({"energy_err_rel", L.err_rel, "-"});
    m.push_back({"energy_err_abs", L.err_abs, "J"});
    m.push_back({"wall_time", wall, "s"});
    if (earlier_wall_ > 0) m.push_back({"wall_time_earlier_attempts", earlier_wall_, "s"});
    m.push_back({"world_elements", static_cast<double>(w.el.size()), "-"});  // every element stepped (element-steps/s)
    if (core_share::joined()) m.push_back({"mean_threads", core_share::mean_threads(), "-"});  // --share-cores
    m.push_back({"dt", w.params.dt, "s"});
    m.push_back({"dt_limit", w.params.dt_safety * critical_dt(w).dt_crit, "s"});
    index_->add_metrics(run_id_, m);
    if (!capacities.empty()) index_->add_capacities(run_id_, capacities);
    RunFinish f;
    f.output_digest = digest_file(staged);
    f.output_path = opt_.out;
    f.wall_time_s = wall;
    f.steps = steps;
    index_->finish_run(run_id_, RunStatus::ok, f);
    tx.commit();
  }
  rename_into_place(xdmf_path_for(staged), xdmf_path_for(opt_.out));
  rename_into_place(staged, opt_.out);
  std::filesystem::remove(finishing, ec);
  fsync_folder(out.parent_path());
  for (const std::string& r : rolling) std::filesystem::remove(r), std::filesystem::remove(xdmf_path_for(r));
  done_ = true;
  if (earlier_wall_ > 0)
    std::snprintf(buf, sizeof buf, "done: %lld steps in %.1f s (%.1f s of them before the resume) -> %s",
                  static_cast<long long>(steps), wall, earlier_wall_, opt_.out.c_str());
  else
    std::snprintf(buf, sizeof buf, "done: %lld steps in %.1f s -> %s", static_cast<long long>(steps), wall, opt_.out.c_str());
  log(buf);
}

void StageRun::fail(const std::string& message) {
  done_ = true;
  if (index_) {
    RunFinish f;
    f.message = message;
    f.wall_time_s = now_seconds() - t0_ + earlier_wall_;
    index_->finish_run(run_id_, RunStatus::failed, f);
    g_failed_run = FailedRun{opt_.record.empty() ? opt_.index : opt_.record, !opt_.record.empty(), run_id_};
  }
}

}  // namespace pilebed
