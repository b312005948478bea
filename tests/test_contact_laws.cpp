// The contact laws as evaluators (core/engine/contact_law.hpp): the Hertz–Mindlin normal law against
// Hertz's closed form of an elastic impact (contact time ∝ v^(−1/5)), its energy ledger through the
// impact, its restitution the same at every speed, its selection by a material set (the scene's
// "materials") and its checkpoint round trip; a bed of linear and Hertz pairs gives the same bits on
// both kernels and on one and two threads.
#include <omp.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <string>
#include <vector>

#include "core/base/error.hpp"
#include "core/engine/bench_bed.hpp"
#include "core/engine/pair_forces.hpp"
#include "core/io/checkpoint.hpp"
#include "core/model/materials.hpp"
#include "files.hpp"
#include "scenes.hpp"

using namespace pilebed;
using namespace pilebed::testing;

namespace {

ContactParams hertz(double E, double en, double ks, double cs, double mu) {
  ContactParams p;
  p.law = ContactLaw::hertz;
  p.E = E;
  p.en = en;
  p.ks = ks;
  p.cs = cs;
  p.mu = mu;
  return p;
}

// Hertz's elastic impact at relative speed v (Johnson, Contact Mechanics §11.4): the peak overlap from
// ½ m* v² = (8/15) E* √R* δ_max^(5/2), and the contact time 2 (δ_max / v) ∫₀¹ dx / √(1 − x^(5/2)), the
// integral √π Γ(7/5) / Γ(9/10) = 1.4716…; together t_c = 2.868 (m*² / (R* E*² v))^(1/5).
double hertz_contact_time(double m_eff, double r_eff, double E, double v) {
  const double dmax = std::pow(15.0 * m_eff * v * v / (16.0 * E * std::sqrt(r_eff)), 0.4);
  const double integral = std::sqrt(std::numbers::pi) * std::tgamma(1.4) / std::tgamma(0.9);
  return 2 * integral * dmax / v;
}

struct ImpactResult {
  double t_contact = 0;   // s, steps with a nonzero force times dt
  double restitution = 0; // separation speed over approach speed
  double worst_energy = 0;  // largest |E_kin + E_strain + D_visc − E_kin,0| / E_kin,0 over the steps
};

// Two equal discs of radius r (or one disc against a plane, wall = true) approaching at v; steps of
// t_est / 4000 until they have parted.
ImpactResult impact(const ContactParams& p, double v, bool wall, double t_est) {
  const double r = 0.05, rho = 2000;
  World w = one_material(p, t_est / 4000);
  w.params.gy = 0;
  ImpactResult out;
  if (wall) {
    add_disc(w, r + 1e-6, 0, r, rho);
    w.add_plane({0, 0, 0, 1, 0, 0});
    w.bvx[0] = -v;
  } else {
    add_disc(w, 0, 0, r, rho);
    add_disc(w, 2 * r + 1e-6, 0, r, rho);
    w.bvx[0] = 0.5 * v;
    w.bvx[1] = -0.5 * v;
  }
  prepare(w);
  reset_ledger(w);
  const double e0 = evaluate_ledger(w).e_kin;
  std::int64_t in_contact = 0;
  for (int i = 0; i < 12000; ++i) {
    step_once(w);
    if (!w.contacts.empty() && (w.cforce[0].fx != 0 || w.cforce[0].fy != 0)) ++in_contact;
    const Ledger& L = evaluate_ledger(w);
    out.worst_energy = std::max(out.worst_energy, std::fabs(L.e_kin + L.e_strain + L.d_visc + L.d_fric - e0) / e0);
  }
  out.t_contact = static_cast<double>(in_contact) * w.params.dt;
  out.restitution = wall ? w.bvx[0] / v : (w.bvx[1] - w.bvx[0]) / v;
  return out;
}

}  // namespace

// Elastic (e = 1): the contact time of the closed form at four speeds a factor 30 apart, hence its
// v^(−1/5) law; the speed after the impact is the speed before; kinetic plus strain energy stays the
// initial kinetic energy through the impact, which holds the strain energy (8/15) E* √R* δ^(5/2) to the
// work of the force.
TEST(HertzImpact, ContactTimeFollowsTheClosedFormAtEverySpeed) {
  const double E = 1e8, r = 0.05, m = disc_mass(r, 2000);
  const ContactParams p = hertz(E, 1.0, 0, 0, 0);
  for (const bool wall : {false, true}) {
    const double m_eff = wall ? m : m / 2, r_eff = wall ? r : r / 2;
    std::vector<double> tc;
    for (const double v : {0.1, 0.3, 1.0, 3.0}) {
      const double t_cf = hertz_contact_time(m_eff, r_eff, E, v);
      const ImpactResult x = impact(p, v, wall, t_cf);
      EXPECT_NEAR(x.t_contact, t_cf, 2e-3 * t_cf) << (wall ? "disc-wall" : "disc-disc") << " at " << v << " m/s";
      EXPECT_NEAR(x.t_contact, 2.868 * std::pow(m_eff * m_eff / (r_eff * E * E * v), 0.2), 3e-3 * t_cf);
      EXPECT_NEAR(x.restitution, 1.0, 1e-4) << v;
      EXPECT_LT(x.worst_energy, 1e-4) << v;
      tc.push_back(x.t_contact);
    }
    // t_c ∝ v^(−1/5): the times at 0.1 and 3 m/s are 30^(1/5) = 1.974 apart.
    EXPECT_NEAR(tc.front() / tc.back(), std::pow(30.0, 0.2), 5e-3);
  }
}

// Damped (e = 0.6): the dashpot grows as δ^(1/4), which takes the impact speed out of the equation of
// motion made dimensionless (δ = δ_max x, t = (δ_max / v) τ), so the restitution is the same at every
// speed; the ledger books the kinetic energy lost as viscous dissipation.
TEST(HertzImpact, RestitutionIsTheSameAtEverySpeedAndTheLedgerCloses) {
  const double E = 1e8, r = 0.05, m = disc_mass(r, 2000);
  const ContactParams p = hertz(E, 0.6, 0, 0, 0);
  std::vector<double> e;
  for (const double v : {0.1, 1.0, 3.0}) {
    const ImpactResult x = impact(p, v, false, hertz_contact_time(m / 2, r / 2, E, v));
    EXPECT_LT(x.worst_energy, 1e-3) << v;
    e.push_back(x.restitution);
  }
  for (const double x : e) EXPECT_NEAR(x, e.front(), 1e-3);
  // The restitution of the law's equation of motion, m* δ̈ = −F_n(δ, δ̇), integrated on its own (classical
  // Runge–Kutta, 20,000 steps over the contact): the HM damping's β is the linear spring's, so it comes
  // out near, not at, the e it is set for.
  const double m_eff = m / 2, r_eff = r / 2, beta = -std::log(0.6) / std::sqrt(std::log(0.6) * std::log(0.6) + M_PI * M_PI);
  auto accel = [&](double x, double u) {
    if (x <= 0) return 0.0;
    const double a = std::sqrt(r_eff * x);
    const double f = (4.0 / 3.0) * E * a * x + 2 * std::sqrt(5.0 / 6.0) * beta * std::sqrt(2 * E * a * m_eff) * u;
    return f > 0 ? -f / m_eff : 0.0;
  };
  const double v = 1.0, h = hertz_contact_time(m_eff, r_eff, E, v) / 20000;
  double x = 0, u = v;
  for (int i = 0; i < 200000 && !(x < 0 && u < 0); ++i) {
    const double k1x = u, k1u = accel(x, u);
    const double k2x = u + 0.5 * h * k1u, k2u = accel(x + 0.5 * h * k1x, u + 0.5 * h * k1u);
    const double k3x = u + 0.5 * h * k2u, k3u = accel(x + 0.5 * h * k2x, u + 0.5 * h * k2u);
    const double k4x = u + h * k3u, k4u = accel(x + h * k3x, u + h * k3u);
    x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
    u += h / 6 * (k1u + 2 * k2u + 2 * k3u + k4u);
  }
  EXPECT_NEAR(e.front(), -u / v, 2e-3);
  EXPECT_GT(-u / v, 0.6);
  EXPECT_LT(-u / v, 0.7);
}

// The law is chosen per material ("law" in a material record, or in a pair's override); an unknown
// name, a field of another law or a missing field of its own is refused naming the field.
TEST(ContactLawSelection, MaterialsChooseTheirLawAndRoundTrip) {
  const auto j = nlohmann::json::parse(R"({
    "source": "explicit",
    "materials": [
      {"name": "sand", "role": "soil", "density": 2650, "stiffness_density": 2650, "element_mass": 1, "poisson": 0.3,
       "friction_deg": 30, "law": "hertz", "E": 5e7, "en": 0.5, "ks": 1e6, "cs": 10},
      {"name": "steel", "role": "wall", "density": 7850, "stiffness_density": 7850, "element_mass": 1, "poisson": 0.3,
       "friction_deg": 20, "kn": 1e8, "ks": 5e7, "cn": 100, "cs": 50}],
    "overrides": {"sand/steel": {"law": "hertz", "E": 1e8, "en": 0.4}}})");
  const MaterialTable t = material_table_from_json(j, "scene.json");
  EXPECT_EQ(t.pair(0, 0).law, ContactLaw::hertz);
  EXPECT_EQ(t.pair(1, 1).law, ContactLaw::linear);
  const ContactParams& sw = t.pair(0, 1);
  EXPECT_EQ(sw.law, ContactLaw::hertz);
  EXPECT_EQ(sw.E, 1e8);
  EXPECT_EQ(sw.en, 0.4);
  EXPECT_EQ(sw.ks, 5e7);  // kept from the wall's default, which the override did not name
  const MaterialTable r = material_table_from_json_text(material_table_to_json(t).dump(2), "round-trip.json");
  EXPECT_EQ(material_table_to_json(r).dump(), material_table_to_json(t).dump());

  auto refused = [&](const std::string& edit, const std::string& field) {
    nlohmann::json k = j;
    k.merge_patch(nlohmann::json::parse(edit));
    try {
      material_table_from_json(k, "scene.json");
      ADD_FAILURE() << edit << ": accepted";
    } catch (const InputError& e) {
      EXPECT_EQ(e.field(), field) << e.what();
    }
  };
  refused(R"({"overrides": {"sand/steel": {"law": "hooke"}}})", "materials.overrides.sand/steel.law");
  refused(R"({"overrides": {"sand/steel": {"law": "hertz", "kn": 1e8}}})", "materials.overrides.sand/steel.kn");
  refused(R"({"overrides": {"sand/steel": {"en": 1.5}}})", "materials.overrides.sand/steel.en");
  nlohmann::json no_e = j;
  no_e["materials"][0].erase("E");
  try {
    material_table_from_json(no_e, "scene.json");
    ADD_FAILURE() << "a Hertz material without E accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.field(), "materials.materials[0].E") << e.what();
  }
}

// A checkpoint keeps each pair's law and its fields; a table of linear pairs is written without them.
TEST(ContactLawSelection, CheckpointKeepsThePairsLaws) {
  TempDir dir("pilebed-laws-");
  World w = dense_bed(6, 4, 0.04, 0.05, 2000, law(1e6, 5e5, 10, 5, 0.4), 1e-5);
  std::vector<ContactParams> table = {w.pair(0, 0), hertz(2e7, 0.7, 4e5, 3, 0.3), hertz(2e7, 0.7, 4e5, 3, 0.3),
                                      hertz(3e7, 0.5, 3e5, 2, 0.5)};
  w.set_materials(2, table);
  for (std::size_t k = 0; k < w.el.size(); k += 2) w.el[k].mat = 1;
  w.sync_elements();
  prepare(w);
  write_checkpoint(dir / "laws.h5", w, make_provenance("install"), {});
  const Checkpoint c = read_checkpoint(dir / "laws.h5", "install");
  ASSERT_EQ(c.world.pair_table.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(c.world.pair_table[i].law, table[i].law) << i;
    for (const ContactField& f : kContactFields) EXPECT_EQ(c.world.pair_table[i].*f.member, table[i].*f.member) << f.name;
  }
  const auto names = h5::File::open_read(dir / "laws.h5").list_contents();
  EXPECT_TRUE(std::count(names.begin(), names.end(), "/pilebed/materials/law")) << "no law column";
  World lin = dense_bed(6, 4, 0.04, 0.05, 2000, law(1e6, 5e5, 10, 5, 0.4), 1e-5);
  prepare(lin);
  write_checkpoint(dir / "linear.h5", lin, make_provenance("install"), {});
  const auto lnames = h5::File::open_read(dir / "linear.h5").list_contents();
  EXPECT_FALSE(std::count(lnames.begin(), lnames.end(), "/pilebed/materials/law"));
  EXPECT_FALSE(std::count(lnames.begin(), lnames.end(), "/pilebed/materials/E"));
}

// A bed of linear and Hertz pairs side by side (half the elements of each material): the vector kernel
// evaluates the groups of four linear pairs with the linear law's four-lane evaluation and the others
// lane by lane; both kernels and both thread counts end in the same state.
TEST(ContactLawSelection, MixedLawsGiveTheSameBitsOnBothKernelsAndThreadCounts) {
  auto run = [](bool vec, int threads) {
    World w = dense_bed(40, 30, 0.04, 0.05, 2000, law(1e6, 5e5, 10, 5, 0.4), 2e-5, true);
    w.set_materials(2, {w.pair(0, 0), hertz(4e7, 0.6, 5e5, 5, 0.4), hertz(4e7, 0.6, 5e5, 5, 0.4),
                        hertz(4e7, 0.5, 5e5, 5, 0.4)});
    for (std::size_t k = 0; k < w.el.size(); k += 3) w.el[k].mat = 1;
    w.sync_elements();
    const int before = omp_get_max_threads();
    omp_set_num_threads(threads);
    set_vector_kernel(vec);
    advance(w, 400);
    set_vector_kernel(true);
    omp_set_num_threads(before);
    EXPECT_GT(w.contacts.size(), 1000u);
    return bench_state_digest(w);
  };
  const std::string ref = run(true, 1);
  EXPECT_EQ(run(false, 1), ref);
  EXPECT_EQ(run(true, 2), ref);
}
