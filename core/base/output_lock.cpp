#include "core/base/output_lock.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <ctime>
#include <filesystem>

#include "core/base/error.hpp"

namespace pilebed {

namespace {

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string host_name() {
  char buf[256] = {};
  if (::gethostname(buf, sizeof buf - 1) != 0) return "?";
  return buf;
}

// The holder's line, as far as it was written (a holder between its lock and its write leaves none yet).
std::string read_holder(int fd) {
  std::string text;
  char buf[512];
  for (off_t at = 0;;) {
    const ssize_t n = ::pread(fd, buf, sizeof buf, at);
    if (n <= 0) break;
    text.append(buf, static_cast<std::size_t>(n));
    at += n;
    if (text.size() > 4096) break;
  }
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r')) text.pop_back();
  return text.empty() ? std::string("a run that has not written its name yet") : text;
}

// Does `path` still name the file open as `fd`? (A holder removes the file before it lets go.)
bool still_there(int fd, const std::string& path) {
  struct stat a{}, b{};
  if (::fstat(fd, &a) != 0 || ::stat(path.c_str(), &b) != 0) return false;
  return a.st_dev == b.st_dev && a.st_ino == b.st_ino;
}

}  // namespace

std::string OutputLock::path_for(const std::string& output) {
  const std::filesystem::path p(output);
  return (p.parent_path() / ("." + p.filename().string() + ".lock")).string();
}

OutputLock::OutputLock(const std::string& output, const std::string& stage, bool wait,
                       const std::function<void(const std::string&)>& on_wait)
    : path_(path_for(output)) {
  bool told = false;
  for (;;) {
    const int fd = ::open(path_.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (fd < 0)
      throw Error(path_ + ": cannot create the lock file of " + output + ": " + std::strerror(errno));
    int rc;
    while ((rc = ::flock(fd, LOCK_EX | LOCK_NB)) != 0 && errno == EINTR) {
    }
    if (rc != 0) {
      const int err = errno;
      if (err != EWOULDBLOCK) {
        ::close(fd);
        throw Error(path_ + ": cannot lock the output " + output + " (one writer per output): " + std::strerror(err) +
                    (err == ENOLCK ? " (a network file system without its lock manager?)" : ""));
      }
      const std::string holder = read_holder(fd);
      if (!wait) {
        ::close(fd);
        throw InputError(output, "--out",
                         "an output no other run is writing (--wait to wait for it; lock " + path_ + ")",
                         "held by " + holder);
      }
      if (!told && on_wait) on_wait(holder);
      told = true;
      while ((rc = ::flock(fd, LOCK_EX)) != 0 && errno == EINTR) {
      }
      if (rc != 0) {
        const int e = errno;
        ::close(fd);
        throw Error(path_ + ": cannot lock the output " + output + ": " + std::strerror(e));
      }
    }
    if (!still_there(fd, path_)) {  // locked a file its holder removed on the way out: take the new one
      ::close(fd);
      continue;
    }
    fd_ = fd;
    break;
  }
  holder_ = "pilebed-" + stage + ", host " + host_name() + ", pid " + std::to_string(::getpid()) + ", started " +
            utc_now();
  const std::string line = holder_ + "\n";
  if (::ftruncate(fd_, 0) != 0 || ::pwrite(fd_, line.data(), line.size(), 0) != static_cast<ssize_t>(line.size())) {
    const int e = errno;
    ::unlink(path_.c_str());
    ::close(fd_);
    throw Error(path_ + ": cannot write the holder into the lock file: " + std::strerror(e));
  }
}

OutputLock::~OutputLock() {
  if (fd_ < 0) return;
  ::unlink(path_.c_str());  // while held: a waiter then finds the path gone and starts over
  ::close(fd_);
}

}  // namespace pilebed
