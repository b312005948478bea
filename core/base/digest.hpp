#pragma once
// Digests for lineage (SPEC §1, §5): "xxh64:" and 16 hex digits of XXH64 with seed 0, computed by
// Debian's libxxhash. 64 bits suffice: a digest names a file or a scene, it does not defend against
// forgery.
#include <cstddef>
#include <string>

namespace pilebed {

// Of a file's bytes; InputError naming the file when it cannot be read.
std::string digest_file(const std::string& path);
// Of a buffer.
std::string digest_bytes(const void* data, std::size_t n);

// The same digest over a sequence of buffers, as if they were one: for content read piece by piece.
class Digester {
 public:
  Digester();
  ~Digester();
  Digester(const Digester&) = delete;
  Digester& operator=(const Digester&) = delete;
  void add(const void* data, std::size_t n);
  void add(const std::string& s) { add(s.data(), s.size()); }
  std::string hex() const;  // "xxh64:..." of everything added so far

 private:
  void* state_;
};

}  // namespace pilebed
