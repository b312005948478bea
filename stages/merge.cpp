// pilebed-merge: fold per-job records into the results index (results_schema/index.md, "Records").
// On a cluster every stage job writes its run into a record of its own (`--record`, next to its
// output) instead of the shared index, which SQLite must not have written from several hosts; this
// main, run once by the workflow's merge rule, copies the records' finished runs into the index in one
// transaction. Idempotent: a run the index already holds is not added again.
//
//   pilebed-merge --index runs/paper/index.sqlite RECORD...
//   pilebed-merge --index old.sqlite        (no records: an existing index brought to this build's schema)
#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "core/base/error.hpp"
#include "core/io/index.hpp"
#include "stages/common/stage_cli.hpp"
#include "pilebed/version.hpp"

int main(int argc, char** argv) {
  using namespace pilebed;
  return run_stage_main("merge", [&]() -> int {
    CLI::App app{"Fold per-job records (stages run with --record) into the results index, once each: runs "
                 "already there are not added again, parents are linked by digest.",
                 "pilebed-merge"};
    std::string index_path;
    std::vector<std::string> records;
    app.add_option("--index", index_path, "the SQLite index to merge into (created when missing)")->required();
    app.add_option("records", records,
                   "record files (the --record of each stage job); none: the index is only opened for writing, "
                   "which migrates an existing one to this build's schema");
    app.set_version_flag("--version", std::string(kProgramVersion) + " (" + kGitRevision + ")");
    if (const int rc = parse_stage_cli(app, argc, argv); rc >= 0) return rc;
    // Into an existing index, the merge is one transaction: refused, it leaves the index as it was. A new
    // index is built under a hidden name beside it and renamed into place once complete, so a refused
    // merge leaves no index behind either.
    namespace fs = std::filesystem;
    const fs::path final_path(index_path);
    const bool fresh = !fs::exists(final_path);
    if (records.empty() && fresh)
      throw InputError(index_path, "records", "record files, or an existing index to bring to this build's schema",
                       "no records and no index");
    const fs::path target =
        fresh ? final_path.parent_path() / ("." + final_path.filename().string() + ".merging") : final_path;
    auto remove_target = [&] {
      std::error_code ec;
      for (const char* tail : {"", "-wal", "-shm", "-journal"}) fs::remove(target.string() + tail, ec);
    };
    if (fresh) remove_target();
    Index::MergeSummary s;
    try {
      Index index(target.string(), Index::Mode::read_write);
      s = index.merge_records(records);
    } catch (...) {
      if (fresh) remove_target();
      throw;
    }
    if (fresh) {
      std::error_code ec;
      fs::rename(target, final_path, ec);
      if (ec) throw Error(index_path + ": cannot rename the merged index into place: " + ec.message());
      remove_target();
    }
    std::printf("pilebed-merge: %d record(s) into %s: %d run(s) added, %d already there, %d unfinished attempt(s) "
                "left out\n",
                s.records, index_path.c_str(), s.runs_added, s.runs_present, s.attempts_left_out);
    return kExitOk;
  });
}
