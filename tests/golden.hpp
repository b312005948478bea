#pragma once
// Golden references (tests/fixtures/golden.json): digests of results that must not change without a
// commit that says so. "Same bits" is then a test, not a claim: a change that moves a bit of the bench
// beds or of a stage's output fails here, naming each digest that moved.
//
// To accept a change on purpose, run the golden tests with PILEBED_UPDATE_GOLDEN=1:
//   PILEBED_UPDATE_GOLDEN=1 build/pilebed_tests --gtest_filter='Golden.*:WorkflowTiny.*'
// Each test then rewrites its section of the file, prints every digest that changed (old and new), and
// passes; commit the file with the change that moved them and say why in the commit body.
//
// The file is one JSON object of sections, each an object of name → digest. A test owns its section; the
// rewrite holds an exclusive lock on the file, so tests run side by side (ctest -j) do not lose each
// other's sections.
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include "core/base/digest.hpp"
#include "core/io/h5.hpp"
#include "files.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif

namespace pilebed::testing {

inline std::string golden_path() { return std::string(PILEBED_SOURCE_DIR) + "/tests/fixtures/golden.json"; }

inline bool golden_update_requested() {
  const char* v = std::getenv("PILEBED_UPDATE_GOLDEN");
  return v && std::string(v) == "1";
}

// The digest of a pilebed file's content: every object that carries a content digest (in a checkpoint,
// /pilebed and all under it), by path, with that digest, in path order, after the file's seal is checked.
// This is the state a restart reads. The root's own digest is left out: it covers the provenance, which
// names the moment, the thread count and the build. The stage's settings (/pilebed/stage/meta) name the
// input files by path: they enter with the run's folder `run_dir` taken out of that text, so that the
// digest is the same wherever the pipeline ran.
inline std::string module_digest(const std::string& h5_path, const std::string& run_dir) {
  if (h5::check_seal(h5_path, "/pilebed") != h5::Seal::intact) return "unsealed";
  Digester d;
  for (const auto& [obj, digest] : content_digests(h5_path, "/")) {
    if (obj == "/") continue;
    if (obj != "/pilebed/stage/meta") {
      d.add(obj + "=" + digest + "\n");
      continue;
    }
    std::string meta = h5::File::open_read(h5_path).open_group("pilebed/stage").read_string("meta");
    const std::string prefix = run_dir + "/";
    for (std::size_t at = meta.find(prefix); at != std::string::npos; at = meta.find(prefix, at))
      meta.erase(at, prefix.size());
    d.add(obj + "=" + digest_bytes(meta.data(), meta.size()) + " (run folder taken out)\n");
  }
  return d.hex();
}

// module_digest of every finished output under a run's folder (rolling checkpoints and temporary files
// left out), by path relative to it.
inline std::map<std::string, std::string> module_digests(const std::filesystem::path& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (!e.is_regular_file() || e.path().extension() != ".h5" || name[0] == '.' ||
        name.find(".partial.") != std::string::npos)
      continue;
    out[std::filesystem::relative(e.path(), dir).string()] = module_digest(e.path().string(), dir.string());
  }
  return out;
}

// Compares `got` with section `section` of the golden file; with PILEBED_UPDATE_GOLDEN=1, rewrites the
// section instead and prints what changed. Fails naming every entry that differs, is missing or is new.
inline void check_golden(const std::string& section, const std::map<std::string, std::string>& got) {
  const std::string path = golden_path();
  const bool update = golden_update_requested();
  // The lock (an update only): held from the read to the rename, so concurrent updates of other sections
  // are kept. It lives in the temporary folder, not beside the file in the source tree.
  const int lock =
      update ? ::open((std::filesystem::temp_directory_path() / "pilebed-golden.lock").c_str(), O_CREAT | O_RDWR, 0644)
             : -1;
  if (lock >= 0) ::flock(lock, LOCK_EX);
  nlohmann::json all = nlohmann::json::object();
  {
    std::ifstream in(path);
    if (in) {
      std::stringstream s;
      s << in.rdbuf();
      all = nlohmann::json::parse(s.str(), nullptr, false);
    }
  }
  if (all.is_discarded() || !all.is_object()) {
    if (!update) {
      ADD_FAILURE() << path << ": expected a JSON object of sections; run with PILEBED_UPDATE_GOLDEN=1 to write it";
      return;
    }
    all = nlohmann::json::object();
  }
  std::map<std::string, std::string> want;
  if (all.contains(section) && all[section].is_object())
    for (const auto& [k, v] : all[section].items())
      if (v.is_string()) want[k] = v.get<std::string>();
  std::ostringstream diff;
  int n = 0;
  for (const auto& [k, v] : got) {
    const auto it = want.find(k);
    if (it == want.end()) { diff << "\n  " << section << "/" << k << ": new, " << v; ++n; }
    else if (it->second != v) { diff << "\n  " << section << "/" << k << ": " << it->second << " -> " << v; ++n; }
  }
  for (const auto& [k, v] : want)
    if (!got.count(k)) { diff << "\n  " << section << "/" << k << ": gone (was " << v << ")"; ++n; }
  if (!update) {
    EXPECT_EQ(n, 0) << path << ": " << n << " digest(s) differ from the golden references:" << diff.str()
                    << "\nIf the change is meant, rerun with PILEBED_UPDATE_GOLDEN=1 and commit " << path
                    << " with it.";
    return;
  }
  nlohmann::json sec = nlohmann::json::object();
  for (const auto& [k, v] : got) sec[k] = v;
  all[section] = sec;
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp);
    out << all.dump(2) << "\n";
    EXPECT_TRUE(out.good()) << "could not write " << tmp;
  }
  std::filesystem::rename(tmp, path);
  if (lock >= 0) ::close(lock);
  std::printf("[ golden ] %s: section %s rewritten, %d digest(s) changed%s\n", path.c_str(), section.c_str(), n,
              diff.str().c_str());
}

}  // namespace pilebed::testing
