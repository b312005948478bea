#pragma once
// Element–element contact forces, the hot loop of a step (engine.cpp calls it; nothing else should).
//
// Two kernels give the same bits: the scalar one (any CPU) and a four-lane AVX2 one, chosen at run time
// where the CPU has AVX2. The vector kernel does the scalar one's operations, in its order, on four contacts
// at once: IEEE add, subtract, multiply, divide and square root round the same in a vector lane as in a
// scalar register, no fused multiply-add is formed (-ffp-contract=off, and AVX2 alone has none), and the
// branches of the scalar kernel (touching or apart, sticking or sliding, driven or not) become selects
// between outcomes computed both ways. A contact apart with nothing to release, which the scalar kernel
// passes over, the vector one leaves out of its law and its adds (the contacts kept are packed four to a
// group). The build stays free of -march flags: the binary runs anywhere, and the results do not depend on
// which kernel ran (test: SimdKernel.*).
#include <cstdint>
#include <vector>

#include "core/engine/world.hpp"

namespace pilebed {

// Two elements as the force pass tests them (and the ledger books them): the centre offset b − a, the sum of
// the radii and the squared distance; apart where d² ≥ (ra + rb)², so a NaN counts as touching. The vector
// kernel does the same operations four lanes at a time.
struct ElementGap {
  double dx, dy, rs, d2;
  bool apart() const { return d2 >= rs * rs; }
};
inline ElementGap element_gap(const ElemHot& a, const ElemHot& b) {
  const double dx = b.x - a.x, dy = b.y - a.y;
  return {dx, dy, a.r + b.r, dx * dx + dy * dy};
}

// An element and a wall capsule as the force pass tests them: the offset from the element's centre to the
// nearest point of the wall's centre line (at parameter u along it), the sum of the radii and the squared
// distance; apart where d² ≥ (r + half thickness)² or where the centre lies on the line (no normal).
struct SegmentGap {
  double dx, dy, rs, d2, u;
  bool apart() const { return d2 >= rs * rs || !(d2 > 0); }
};
inline SegmentGap segment_gap(const ElemHot& a, const Segment& sg) {
  const double ex = sg.world_bx - sg.world_ax, ey = sg.world_by - sg.world_ay;
  const double u = segment_param(sg.world_ax, sg.world_ay, sg.world_bx, sg.world_by, a.x, a.y);
  const double dx = sg.world_ax + u * ex - a.x, dy = sg.world_ay + u * ey - a.y;
  return {dx, dy, a.r + sg.half_t, dx * dx + dy * dy, u};
}

// Contacts [k0, k1) of the element–element range, scalar: each contact's force, history and books, and its
// force added into its two elements' sums (World::esum) in list order, which is key order. [k0, k1) is one
// chunk of w.scatter (or within one): a side its spill bit marks goes to `aside` instead, for add_aside()
// once the pass is over (the vector kernel hands it its tail below four too).
// Returns 1 if one exceeded the overlap limit.
int pair_forces_scalar(World& w, double dt_hist, std::int64_t k0, std::int64_t k1, std::vector<SpillEntry>* aside);

// The same, four contacts at a time (a remainder below four goes to the scalar kernel). Only where
// vector_kernel_available(); elsewhere it runs the scalar kernel.
int pair_forces_avx2(World& w, double dt_hist, std::int64_t k0, std::int64_t k1, std::vector<SpillEntry>* aside);

// A chunk's contributions put aside, added into the element sums in their order.
void add_aside(World& w, const std::vector<SpillEntry>& aside);

// Whether this CPU runs the AVX2 kernel.
bool vector_kernel_available();

// Whether the step uses the vector kernels where available (default on): this force kernel and the AVX2 body
// pass (body_pass.hpp). For tests and benchmarks: off forces the scalar ones. Process-wide; not state (it
// changes no bit).
void set_vector_kernel(bool on);
bool vector_kernel_enabled();

}  // namespace pilebed
