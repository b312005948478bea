// Golden references for the engine: the shared bench beds (discs and clumps, pilebed-bench's beds) after
// 300 steps, on one and two threads and with the scalar kernel, must end in the digests of
// tests/fixtures/golden.json (tests/golden.hpp says how to update them on purpose). The tiny pipeline's
// per-stage digests are held in test_workflow.cpp, which already runs it.
#include <omp.h>

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <string>

#include "core/engine/bench_bed.hpp"
#include "core/engine/engine.hpp"
#include "core/engine/pair_forces.hpp"
#include "golden.hpp"

namespace {

namespace fs = std::filesystem;

// The bench bed where pilebed-bench finds it (the Makefile's BENCH_BED): the shared folder beside the
// repository, else bench/ in it; PILEBED_BENCH_BED names another.
std::string bench_bed() {
  if (const char* e = std::getenv("PILEBED_BENCH_BED")) return e;
  for (const char* rel : {"/../shared/bench/bed47k.csv", "/bench/bed47k.csv"})
    if (fs::exists(std::string(PILEBED_SOURCE_DIR) + rel)) return std::string(PILEBED_SOURCE_DIR) + rel;
  return "";
}

constexpr long kSteps = 300;

std::string run_bench(const std::string& bed, bool clumps, int threads) {
  const int before = omp_get_max_threads();
  omp_set_num_threads(threads);
  pilebed::BenchBedOptions opt;
  opt.clumps = clumps;
  pilebed::World w = pilebed::load_bench_bed(bed, opt);
  pilebed::advance(w, kSteps);
  omp_set_num_threads(before);
  return pilebed::bench_state_digest(w);
}

}  // namespace

// Each bed on one and two threads, and on one with the scalar kernels: one state per bed, the golden one.
TEST(Golden, BenchBedsAfter300StepsOnOneAndTwoThreadsAndBothKernels) {
  const std::string bed = bench_bed();
  if (bed.empty()) GTEST_SKIP() << "the bench bed (bed47k.csv of the shared folder) is missing; PILEBED_BENCH_BED names it";
  std::map<std::string, std::string> got;
  for (const bool clumps : {false, true}) {
    const std::string name = clumps ? "clumps" : "discs";
    const std::string one = run_bench(bed, clumps, 1), two = run_bench(bed, clumps, 2);
    EXPECT_EQ(one, two) << name << ": the state after " << kSteps << " steps depends on the thread count";
    if (pilebed::vector_kernel_available()) {
      pilebed::set_vector_kernel(false);
      const std::string scalar = run_bench(bed, clumps, 1);
      pilebed::set_vector_kernel(true);
      EXPECT_EQ(one, scalar) << name << ": the scalar and the vector kernel end in different states";
    }
    got[name + "_" + std::to_string(kSteps) + "_steps"] = one;
  }
  pilebed::testing::check_golden("bench", got);
}
