#pragma once
// The shared benchmark bed (bench/README.md of the shared folder): discs from a
// CSV (x,y,r,vx,vy,omega), plane walls at x = 0, x = width and y = 0, the
// study's bearing-layer contact values, dt = 1e-5 s, skin 0.02 m.
#include <string>

#include "core/engine/world.hpp"

namespace pilebed {

struct BenchBedOptions {
  double density = 2640;   // kg/m³
  double width = 37.0;     // m, right wall
  bool clumps = false;     // pair touching discs into rigid two-disc clumps
};

// Reads the bed; InputError names the file, the line and the field.
World load_bench_bed(const std::string& csv_path, const BenchBedOptions& opt = {});

// The world's state in stable-id and key order, so that neither slots nor threads show: every body's pose,
// velocity and gathered force, every contact's key, history, books and force. pilebed-bench prints it after
// its runs; the golden test (tests/test_golden.cpp) holds it after a fixed number of steps.
std::string bench_state_digest(const World& w);

}  // namespace pilebed
