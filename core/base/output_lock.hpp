#pragma once
// One writer per output: a stage holds an exclusive lock tied to its output for as long as it runs, so a
// second run on the same output (a retried job started while the first still runs, two shells, two
// make invocations) is refused at once, naming the holder, or waits for it.
//
// The lock is flock() on `<dir>/.<name>.lock`, beside the output. Its holder writes one line into it
// (stage, host, pid, start time) for the refusal to name. The kernel drops a flock when its process ends,
// however it ends, so a killed holder blocks nobody: the next run takes the lock and overwrites the stale
// line. A holder that ends normally removes the file while it still holds it; a run that waited on the
// removed file sees that the path no longer names the file it locked, and starts over on the new one, so
// two runs never hold "the" lock on two different files.
//
// On a network file system (the Slurm path): Linux's NFS client turns flock() into a whole-file POSIX
// lock held by the server (NFSv4: the protocol's own locks, under the client's lease; NFSv3: the lock
// manager, lockd and statd, which must run on client and server), so the lock holds across nodes. A
// process that dies on a live node has its lock released by that node's kernel at once; a node that dies
// holding one keeps it until the server's lease runs out (NFSv4, typically 90 s) or statd reports the
// reboot (NFSv3). A mount with `local_lock=flock` (or `nolock`) keeps flock local to each node: then it
// guards one node's runs only. A file system that refuses locks (ENOLCK) is reported, not ignored.
#include <functional>
#include <string>

namespace pilebed {

class OutputLock {
 public:
  // Takes the lock of `output` for `stage`. wait false: a lock held by another run throws InputError
  // (output, "--out", ..., "held by <holder line>") at once. wait true: calls on_wait(holder line) once,
  // then blocks until the holder lets go. Error for a lock file that cannot be made or locked.
  OutputLock(const std::string& output, const std::string& stage, bool wait,
             const std::function<void(const std::string&)>& on_wait = {});
  ~OutputLock();  // removes the lock file, then lets go
  OutputLock(const OutputLock&) = delete;
  OutputLock& operator=(const OutputLock&) = delete;

  const std::string& path() const { return path_; }
  // "<stage>, host <host>, pid <pid>, started <ISO-8601 UTC>": what this holder wrote.
  const std::string& holder() const { return holder_; }

  // `<dir>/.<name>.lock` for an output `<dir>/<name>`.
  static std::string path_for(const std::string& output);

 private:
  std::string path_;
  std::string holder_;
  int fd_ = -1;
};

}  // namespace pilebed
