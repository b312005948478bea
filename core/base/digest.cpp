#include "core/base/digest.hpp"

#include <xxhash.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <vector>

#include "core/base/error.hpp"

namespace pilebed {
namespace {

std::string hex_digest(XXH64_hash_t h) {
  char buf[24];
  std::snprintf(buf, sizeof buf, "xxh64:%016llx", static_cast<unsigned long long>(h));
  return buf;
}

}  // namespace

std::string digest_bytes(const void* data, std::size_t n) { return hex_digest(XXH64(data, n, 0)); }

Digester::Digester() : state_(XXH64_createState()) {
  if (!state_ || XXH64_reset(static_cast<XXH64_state_t*>(state_), 0) == XXH_ERROR)
    throw Error("digest: cannot set up an XXH64 state");
}
Digester::~Digester() { XXH64_freeState(static_cast<XXH64_state_t*>(state_)); }
void Digester::add(const void* data, std::size_t n) {
  if (n > 0) XXH64_update(static_cast<XXH64_state_t*>(state_), data, n);
}
std::string Digester::hex() const { return hex_digest(XXH64_digest(static_cast<const XXH64_state_t*>(state_))); }

std::string digest_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "file", "a readable file", std::strerror(errno));
  Digester d;
  std::vector<char> buf(1 << 20);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    const std::streamsize got = in.gcount();
    if (got > 0) d.add(buf.data(), static_cast<std::size_t>(got));
  }
  if (in.bad()) throw InputError(path, "file", "a readable file", "read error");
  return d.hex();
}

}  // namespace pilebed
