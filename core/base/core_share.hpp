#pragma once
// The cores of one machine shared among the stages a workflow runs side by side (pipeline.mk's THREADS=auto):
// never more threads at work than cores, and no core left idle while a stage could use it.
//
// Every member process keeps a file in the pool's folder, named by its start time and process id, and holds
// an exclusive lock (flock) on it for as long as it lives; the kernel drops the lock when the process ends,
// however it ends, so a file whose lock can be taken belongs to no one and is removed. A member's share of
// the `cores` is cores / members, the remainder going to the oldest members, at least one thread each. Each
// member recounts every few seconds (poll) and sets OpenMP's thread count to its share: a stage left alone by
// its neighbours takes their cores at its next recount, and gives them back when a new one joins.
//
// Results never depend on it: the engine gives the same bits on any thread count, so changing the count
// between two stretches of steps changes no result (tests: the tiny workflow on make -j2 gives the capacities
// of make -j1).
#include <functional>
#include <string>

namespace pilebed::core_share {

struct Share {
  int threads = 1;  // this member's share
  int members = 1;  // live members, this one included
  int cores = 1;
};

// The share of the member file `self` (a name in `dir`) among the live members of `dir`: files whose lock can
// be taken are stale and removed on the way. Member files are named m.<start ns, 20 digits>.<pid>; other
// names are ignored. max_threads caps the share (0: no cap).
Share count_share(const std::string& dir, const std::string& self, int cores, int max_threads);

// A member file of this process in `dir` (created if missing), locked for the life of the returned
// descriptor; returns its name. Throws InputError naming `dir` when the folder cannot be made or written.
std::string make_member(const std::string& dir, int& fd);

// Joins the pool in `dir` with the machine's cores (OpenMP's count of processors), at most max_threads
// (0: no cap), and sets the thread count to this process's share at once. `log` receives a line for each
// change of the thread count (empty: none). Joining twice replaces the first membership.
void join(const std::string& dir, int max_threads, std::function<void(const std::string&)> log = {});
// Leaves the pool: the member file is removed and its lock released (a killed member's file is cleared by
// the next recount of another).
void leave();
bool joined();
// Cheap unless a recount is due (one clock read; due every `kRecountSeconds`): recounts and sets the thread
// count to this process's share.
void poll();
inline constexpr double kRecountSeconds = 2.0;
// The thread count over the time since join, time-weighted (OpenMP's count when not joined).
double mean_threads();
// "2 threads (1 stage sharing 2 cores)", or "threads 2" when not joined: for a stage's start line.
std::string describe();

}  // namespace pilebed::core_share
