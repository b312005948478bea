#include "core/base/core_share.hpp"

#include <fcntl.h>
#include <omp.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <mutex>
#include <vector>

#include "core/base/error.hpp"

namespace pilebed::core_share {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

bool member_name(const std::string& n) { return n.size() > 23 && n.compare(0, 2, "m.") == 0 && n[22] == '.'; }

// The process's membership (OpenMP's thread count is the process's too).
struct Membership {
  std::mutex mu;
  bool on = false;
  std::string dir, name;
  int fd = -1;
  int max_threads = 0;
  Share share;
  std::function<void(const std::string&)> log;
  Clock::time_point joined_at, last_recount, last_change;
  double thread_seconds = 0;  // up to last_change
};
Membership& self() {
  static Membership m;
  return m;
}

double since(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double>(b - a).count(); }

std::string plural(int n, const char* one, const char* many) { return std::to_string(n) + " " + (n == 1 ? one : many); }

std::string describe_share(const Share& s) {
  return plural(s.threads, "thread", "threads") + " (" + plural(s.members, "stage", "stages") + " sharing " +
         plural(s.cores, "core", "cores") + ")";
}

// Recounts and applies the share; the caller holds the mutex.
void recount_locked(Membership& m, Clock::time_point now) {
  m.last_recount = now;
  const Share s = count_share(m.dir, m.name, std::max(1, omp_get_num_procs()), m.max_threads);
  if (s.threads != m.share.threads) {
    m.thread_seconds += m.share.threads * since(m.last_change, now);
    m.last_change = now;
    omp_set_num_threads(s.threads);
    if (m.log) m.log("threads: " + std::to_string(m.share.threads) + " -> " + describe_share(s));
  }
  m.share = s;
}

}  // namespace

Share count_share(const std::string& dir, const std::string& self_name, int cores, int max_threads) {
  std::vector<std::string> live;
  std::error_code ec;
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    if (!member_name(n) || n == self_name) continue;
    const int fd = ::open(e.path().c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) continue;  // gone meanwhile
    if (::flock(fd, LOCK_EX | LOCK_NB) == 0) {
      // Nobody holds it: the member has ended. Removed while locked, so that no one counts it meanwhile.
      fs::remove(e.path(), ec);
    } else {
      live.push_back(n);
    }
    ::close(fd);
  }
  live.push_back(self_name);
  std::sort(live.begin(), live.end());  // oldest first: the names begin with the start time
  const int k = static_cast<int>(live.size());
  const int rank = static_cast<int>(std::find(live.begin(), live.end(), self_name) - live.begin());
  Share s;
  s.cores = std::max(1, cores);
  s.members = k;
  s.threads = std::max(1, s.cores / k + (rank < s.cores % k ? 1 : 0));
  if (max_threads > 0) s.threads = std::min(s.threads, max_threads);
  return s;
}

std::string make_member(const std::string& dir, int& fd) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (!fs::is_directory(dir)) throw InputError(dir, "--share-cores", "a folder that exists or can be made");
  const auto ns = std::chrono::duration_cast<std::chrono::nanoseconds>(
                      std::chrono::system_clock::now().time_since_epoch()).count();
  char name[64];
  std::snprintf(name, sizeof name, "m.%020lld.%ld", static_cast<long long>(ns), static_cast<long>(::getpid()));
  // Made and locked under a name no recount reads, then renamed into place: a member is never seen unlocked.
  const fs::path tmp = fs::path(dir) / (std::string("new.") + name), path = fs::path(dir) / name;
  fd = ::open(tmp.c_str(), O_RDWR | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw InputError(dir, "--share-cores", "a writable folder", std::strerror(errno));
  if (::flock(fd, LOCK_EX) != 0 || ::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    fd = -1;
    fs::remove(tmp, ec);
    throw InputError(dir, "--share-cores", "a folder that allows locked files", why);
  }
  return name;
}

void join(const std::string& dir, int max_threads, std::function<void(const std::string&)> log) {
  leave();
  Membership& m = self();
  std::lock_guard<std::mutex> g(m.mu);
  m.name = make_member(dir, m.fd);
  m.dir = dir;
  m.max_threads = max_threads;
  m.on = true;
  const Clock::time_point now = Clock::now();
  m.joined_at = m.last_change = now;
  m.thread_seconds = 0;
  m.share = Share{};
  m.share.threads = 0;  // so that the first recount applies its count (unlogged: the stage's start line says it)
  recount_locked(m, now);
  m.log = std::move(log);
}

void leave() {
  Membership& m = self();
  std::lock_guard<std::mutex> g(m.mu);
  if (!m.on) return;
  std::error_code ec;
  fs::remove(fs::path(m.dir) / m.name, ec);
  ::close(m.fd);
  m.fd = -1;
  m.on = false;
  m.log = {};
}

bool joined() { return self().on; }

void poll() {
  Membership& m = self();
  if (!m.on) return;
  const Clock::time_point now = Clock::now();
  if (since(m.last_recount, now) < kRecountSeconds) return;
  std::lock_guard<std::mutex> g(m.mu);
  if (m.on) recount_locked(m, now);
}

double mean_threads() {
  Membership& m = self();
  std::lock_guard<std::mutex> g(m.mu);
  if (!m.on) return omp_get_max_threads();
  const Clock::time_point now = Clock::now();
  const double total = since(m.joined_at, now);
  const double ts = m.thread_seconds + m.share.threads * since(m.last_change, now);
  return total > 0 ? ts / total : m.share.threads;
}

std::string describe() {
  Membership& m = self();
  std::lock_guard<std::mutex> g(m.mu);
  return m.on ? describe_share(m.share) : "threads " + std::to_string(omp_get_max_threads());
}

}  // namespace pilebed::core_share
