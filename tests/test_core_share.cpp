// Cores shared among stages (core/base/core_share.hpp): the split of the cores among live members, the
// clearing of a member that ended (as the kernel reports it: its lock released), and the thread count a
// joined process takes and retakes.
#include <gtest/gtest.h>
#include <omp.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "core/base/core_share.hpp"
#include "core/base/error.hpp"
#include "files.hpp"

namespace fs = std::filesystem;
using namespace pilebed;
using pilebed::testing::TempDir;

namespace {

struct Member {
  std::string name;
  int fd = -1;
};

Member member(const std::string& dir) {
  Member m;
  m.name = core_share::make_member(dir, m.fd);
  std::this_thread::sleep_for(std::chrono::microseconds(10));  // distinct start times
  return m;
}

int threads_of(const std::string& dir, const Member& m, int cores, int cap = 0) {
  return core_share::count_share(dir, m.name, cores, cap).threads;
}

}  // namespace

TEST(CoreShare, TheCoresAreSplitAmongLiveMembersTheRemainderToTheOldest) {
  TempDir tmp("pilebed_share_split_");
  const std::string dir = tmp.p.string();
  const Member a = member(dir), b = member(dir), c = member(dir);
  // 4 cores over 3 members: 1 each and the one left over to the oldest.
  EXPECT_EQ(threads_of(dir, a, 4), 2);
  EXPECT_EQ(threads_of(dir, b, 4), 1);
  EXPECT_EQ(threads_of(dir, c, 4), 1);
  EXPECT_EQ(core_share::count_share(dir, c.name, 4, 0).members, 3);
  // 7 cores: 3, 2, 2.
  EXPECT_EQ(threads_of(dir, a, 7), 3);
  EXPECT_EQ(threads_of(dir, b, 7), 2);
  EXPECT_EQ(threads_of(dir, c, 7), 2);
  // Fewer cores than members: one thread each, never none.
  EXPECT_EQ(threads_of(dir, c, 2), 1);
  // A cap holds.
  EXPECT_EQ(threads_of(dir, a, 7, 2), 2);
  // Other files in the folder are not members.
  { std::ofstream(tmp / "m.notamember"); std::ofstream(tmp / "README"); }
  EXPECT_EQ(core_share::count_share(dir, a.name, 4, 0).members, 3);
  for (const Member& m : {a, b, c}) ::close(m.fd);
}

TEST(CoreShare, AMemberWhoseLockIsGoneIsClearedAndItsCoresReturn) {
  TempDir tmp("pilebed_share_gone_");
  const std::string dir = tmp.p.string();
  const Member a = member(dir), b = member(dir);
  EXPECT_EQ(threads_of(dir, b, 4), 2);
  ::close(a.fd);  // as a killed process: the file stays, the lock goes
  ASSERT_TRUE(fs::exists(tmp / a.name));
  const core_share::Share s = core_share::count_share(dir, b.name, 4, 0);
  EXPECT_EQ(s.members, 1);
  EXPECT_EQ(s.threads, 4);
  EXPECT_FALSE(fs::exists(tmp / a.name)) << "the ended member's file was not removed";
  ::close(b.fd);
}

// Another process, as stages are: counted while it lives, cleared once it has exited without leaving.
TEST(CoreShare, AnotherProcessCountsWhileItLivesAndNotAfterItsExit) {
  TempDir tmp("pilebed_share_proc_");
  const std::string dir = tmp.p.string();
  int up[2], down[2];
  ASSERT_EQ(::pipe(up), 0);
  ASSERT_EQ(::pipe(down), 0);
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    int fd = -1;
    try {
      core_share::make_member(dir, fd);
    } catch (...) {
      ::_exit(1);
    }
    char x = 1;
    if (::write(up[1], &x, 1) != 1) ::_exit(2);
    if (::read(down[0], &x, 1) != 1) ::_exit(3);
    ::_exit(0);  // no leave(): the file stays behind, unlocked
  }
  char x = 0;
  ASSERT_EQ(::read(up[0], &x, 1), 1);
  const Member me = member(dir);
  EXPECT_EQ(core_share::count_share(dir, me.name, 2, 0).members, 2);
  EXPECT_EQ(threads_of(dir, me, 2), 1);
  ASSERT_EQ(::write(down[1], &x, 1), 1);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
  EXPECT_EQ(core_share::count_share(dir, me.name, 2, 0).members, 1);
  EXPECT_EQ(threads_of(dir, me, 2), 2);
  ::close(me.fd);
  for (int f : {up[0], up[1], down[0], down[1]}) ::close(f);
}

// A joined process takes its share of OpenMP's processors at once, and the cores of a member that ends at
// its next recount; its log hears of the change, and its mean thread count lies between the two.
TEST(CoreShare, AJoinedProcessSetsItsThreadsAndRetakesFreedCores) {
  const int procs = omp_get_num_procs();
  if (procs < 2) GTEST_SKIP() << "one processor: no share to change";
  TempDir tmp("pilebed_share_join_");
  const std::string dir = tmp.p.string();
  const int before = omp_get_max_threads();
  const Member older = member(dir);
  std::vector<std::string> lines;
  core_share::join(dir, 0, [&](const std::string& l) { lines.push_back(l); });
  EXPECT_TRUE(core_share::joined());
  EXPECT_EQ(omp_get_max_threads(), procs / 2);
  EXPECT_NE(core_share::describe().find("2 stages sharing " + std::to_string(procs) + " cores"), std::string::npos)
      << core_share::describe();
  core_share::poll();  // not due yet: nothing changes
  EXPECT_TRUE(lines.empty());
  ::close(older.fd);
  std::this_thread::sleep_for(std::chrono::duration<double>(core_share::kRecountSeconds + 0.2));
  core_share::poll();
  EXPECT_EQ(omp_get_max_threads(), procs);
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0], "threads: " + std::to_string(procs / 2) + " -> " + std::to_string(procs) + " threads (1 stage sharing " +
                          std::to_string(procs) + " cores)");
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  const double mean = core_share::mean_threads();
  EXPECT_GT(mean, procs / 2);
  EXPECT_LT(mean, procs);
  core_share::leave();
  EXPECT_FALSE(core_share::joined());
  EXPECT_TRUE(fs::is_empty(tmp.p)) << "leave() left its member file";
  omp_set_num_threads(before);
}

TEST(CoreShare, AFolderThatCannotBeMadeIsAnInputErrorNamingIt) {
  TempDir tmp("pilebed_share_bad_");
  { std::ofstream(tmp / "file"); }
  int fd = -1;
  try {
    core_share::make_member(tmp / "file/pool", fd);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("file/pool: --share-cores"), std::string::npos) << e.what();
  }
}
