#pragma once
// Scratch folders and file contents for the tests that damage or compare files.
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>

#include "core/io/h5.hpp"

namespace pilebed::testing {

// A folder under the system's temporary folder, removed with its contents at scope exit.
struct TempDir {
  std::filesystem::path p;
  explicit TempDir(const std::string& prefix) {
    p = std::filesystem::temp_directory_path() / (prefix + std::to_string(::getpid()));
    std::filesystem::create_directories(p);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(p, ec);
  }
  std::string operator/(const std::string& n) const { return (p / n).string(); }
};

inline std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Every content digest under `root` of a file, by object path: what two files of the same state share.
inline std::map<std::string, std::string> content_digests(const std::string& path, const std::string& root) {
  const h5::File f = h5::File::open_read(path);
  std::map<std::string, std::string> out;
  const std::string tail = std::string("@") + h5::kDigestAttr;
  for (const std::string& p : f.list_contents()) {
    if (p.rfind(root, 0) != 0 || p.size() < tail.size() || p.compare(p.size() - tail.size(), tail.size(), tail) != 0)
      continue;
    const std::string obj = p.substr(0, p.size() - tail.size());
    const h5::Object o = obj == "/" ? static_cast<const h5::Object&>(f) : f.open(obj.substr(1));
    out[obj] = o.read_attr_string(h5::kDigestAttr);
  }
  return out;
}

}  // namespace pilebed::testing
