#pragma once
// What a virtual biaxial test measures (pilebed-biaxial): the stresses on the sample two ways, and the
// soil's strength and stiffness from the curves. Compression positive throughout; stresses in Pa (a force
// per metre of thickness over a length of wall).
//
// Two stresses of one state:
//   - the walls': the normal force each wall takes over the length it bounds, σ_yy = (F_bottom + F_top) / 2W,
//     σ_xx = (F_left + F_right) / 2H, W and H between the walls' inner faces (what a laboratory reads);
//   - the contacts' (Love–Weber): σ_ij = −(1/A) Σ_B Σ_{c ∈ B} (x_c − x_B)_i f_j^c over the sample's clumps B
//     and every contact c on them, f^c the force on B and x_B its centroid (A = W H). A contact between two
//     clumps gives l_i f_j with l the branch vector between their centroids and f the force on the second;
//     a wall contact gives its contact point's arm. In equilibrium the two are equal (the sum of each
//     clump's moment tensor is the boundary's); what separates them is Σ_B x_B ⊗ m_B a_B, the sample's
//     inertia: their difference is a measure of how quasi-static the test is.
#include <array>
#include <cstdint>
#include <vector>

#include "core/engine/world.hpp"
#include "core/model/biaxial_sample.hpp"

namespace pilebed {

struct PlatenForces {
  std::array<double, 4> force{};     // normal force the grains press on each wall with, N/m (>= 0 touching)
  std::array<int, 4> contacts{};     // touching contacts on each wall
  double width = 0, height = 0;      // between the side walls' and the platens' inner faces, m
  double s_xx = 0, s_yy = 0;         // wall stresses, Pa
};
// From the walls' contacts only (cheap: a few hundred contacts), every servo update.
PlatenForces measure_walls(const World& w, const BiaxialWalls& walls);

// The Love–Weber average over the sample's contacts (A from the walls' inner faces), Pa.
struct ContactStress {
  double s_xx = 0, s_yy = 0, s_xy = 0;
};
ContactStress love_weber(const World& w, const BiaxialWalls& walls, const PlatenForces& f);

struct SampleStress {
  PlatenForces walls;
  double s_xx = 0, s_yy = 0, s_xy = 0;  // Love–Weber average over the sample's contacts, Pa
  double unbalanced = 0;  // mean over clumps of |net contact force| / mean over touching contacts of |force|
  double porosity = 0;    // 1 − (area of the clumps) / (W H)
  double coordination = 0;  // touching element contacts per clump (a wall contact counts once)
};
SampleStress measure_sample(const World& w, const BiaxialWalls& walls);

// The area of the union of a clump's elements (one disc, or two overlapping ones), m^2.
double clump_area(const World& w, int body_slot);

// The test's answers from its shear records (axial strain ε_a = 1 − H/H0, volumetric ε_v = 1 − WH/(W0 H0),
// σ1 axial and σ3 lateral stress; rows in strain order).
//   φ_peak: asin of the largest (σ1 − σ3)/(σ1 + σ3) (cohesionless, through the origin of Mohr's plane);
//   φ_cv: asin of its mean over the last cv_window of axial strain;
//   ψ: the dilatancy angle, sin ψ = −(dε_v/dε_a) / (2 − dε_v/dε_a) (plane strain: ε_v = ε_1 + ε_3), the slope a
//   least-squares line over a window of slope_window of strain: ψ_max the largest over the test, ψ_at_peak
//   the one centred at the peak stress ratio;
//   E50: the secant modulus q50 / ε_a(q50) at half the peak deviator q = σ1 − σ3 (plane strain).
struct BiaxialResult {
  double phi_peak_deg = 0, phi_cv_deg = 0, psi_max_deg = 0, psi_at_peak_deg = 0;
  double e50 = 0;                     // Pa
  double q_peak = 0, eps_a_at_peak = 0;  // Pa, - (at the peak stress ratio)
  double s_peak = 0, t_peak = 0;      // Mohr's (σ1 + σ3)/2 and (σ1 − σ3)/2 at the peak stress ratio, Pa
  double s_cv = 0, t_cv = 0;          // their means over the cv window, Pa
};
BiaxialResult analyse_biaxial(const std::vector<double>& eps_a, const std::vector<double>& eps_v,
                              const std::vector<double>& s1, const std::vector<double>& s3, double cv_window = 0.05,
                              double slope_window = 0.01);

// The Mohr–Coulomb envelope through points (s, t) of several tests: the least-squares line
// t = s sin φ + c cos φ (the circles' tops lie on it when the circles touch the envelope). Two points or more;
// with one, c = 0 and φ = asin(t/s).
struct MohrCoulomb {
  double phi_deg = 0, c = 0;  // °, Pa
  double r2 = 1;              // of the line fit (1 with two points)
  int points = 0;
};
MohrCoulomb fit_mohr_coulomb(const std::vector<double>& s, const std::vector<double>& t);

}  // namespace pilebed
