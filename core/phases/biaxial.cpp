#include "core/phases/biaxial.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>

#include "core/base/error.hpp"
#include "core/base/format.hpp"
#include "core/engine/engine.hpp"
#include "core/io/index.hpp"

namespace pilebed {
namespace {

using nlohmann::json;

std::int64_t round_up(std::int64_t n, std::int64_t k) { return std::max<std::int64_t>(k, (n + k - 1) / k * k); }

// The inward speed of wall i: positive moves it into the sample.
void set_inward(World& w, const BiaxialWalls& walls, int i, double v) {
  const int s = w.body_slot[walls.body[i]];
  w.bvx[s] = i == kWallLeft ? v : i == kWallRight ? -v : 0.0;
  w.bvy[s] = i == kWallBottom ? v : i == kWallTop ? -v : 0.0;
}

// One servo update of wall i: the proportional part G e with the derived gain G (biaxial.hpp), plus, while
// shearing, the integral part, which grows by G e / servo_integral_updates each update and is kept in the
// stage state (meta biaxial.servo_integral, so that a resumed run continues it). Both within ±v_max. The
// consolidation's walls have no steady speed to carry, and a stiff sample (a regular packing, whose
// stiffness is near the bound k_n N) rings under the integral part: proportional only.
void servo(World& w, const BiaxialWalls& walls, const PlatenForces& f, int i, const BiaxialSpec& spec, const BiaxialPlan& p,
           StageState& st, bool integral_part) {
  const double L = (i == kWallBottom || i == kWallTop) ? f.width : f.height;
  const double e = spec.sigma3 - f.force[i] / L;
  const double ge = spec.servo_fraction * L * e / (p.kn * std::max(1, f.contacts[i]) * static_cast<double>(p.servo_every) * p.dt);
  json& vi = st.meta["biaxial"]["servo_integral"];
  if (!vi.is_array()) vi = json::array({0.0, 0.0, 0.0, 0.0});
  double integral = 0;
  // Consolidating, a wall first closes the gaps the cut left at the sample's ragged edges, where no grain
  // is loaded: it may go consolidation_speed times faster; once it presses grains, G e is what moves it.
  const double v_lim = integral_part ? p.v_max : spec.consolidation_speed * p.v_max;
  if (integral_part) {
    integral = std::clamp(vi[i].get<double>() + ge / spec.servo_integral_updates, -p.v_max, p.v_max);
    vi[i] = integral;
  }
  set_inward(w, walls, i, std::clamp(integral + ge, -v_lim, v_lim));
}

void record_consolidation(const World& w, const PlatenForces& f, std::int64_t start, StageState& st) {
  auto& S = st.series;
  S["cons_step"].push_back(static_cast<double>(w.step));
  S["cons_time"].push_back(static_cast<double>(w.step - start) * w.params.dt);
  S["cons_s_xx"].push_back(f.s_xx);
  S["cons_s_yy"].push_back(f.s_yy);
}

// The shear records' running sums over a record interval (wall and contact stresses, sampled at every servo
// update), in the stage state so that a resumed run continues them: a record holds the interval's means,
// over which the sample's inertia (the difference between the two measures) averages out, as the cure
// stage's quasi-static check does.
void accumulate(const World& w, const BiaxialWalls& walls, const PlatenForces& f, StageState& st) {
  const ContactStress lw = love_weber(w, walls, f);
  json& a = st.meta["biaxial"]["interval"];
  if (!a.is_array()) a = json::array({0.0, 0.0, 0.0, 0.0, 0.0, 0.0});
  const double v[] = {1.0, f.s_yy, f.s_xx, lw.s_yy, lw.s_xx, lw.s_xy};
  for (int i = 0; i < 6; ++i) a[i] = a[i].get<double>() + v[i];
}

void record_shear(const World& w, const BiaxialWalls& walls, const BiaxialSpec& spec, const BiaxialPlan& p, double d50,
                  double density, double h0, double w0, std::int64_t shear_start, StageState& st) {
  const SampleStress m = measure_sample(w, walls);
  const PlatenForces& f = m.walls;
  json& a = st.meta["biaxial"]["interval"];
  double mean[6] = {1.0, f.s_yy, f.s_xx, m.s_yy, m.s_xx, m.s_xy};  // the first record: this state alone
  if (a.is_array() && a[0].get<double>() > 0)
    for (int i = 1; i < 6; ++i) mean[i] = a[i].get<double>() / a[0].get<double>();
  a = json::array({0.0, 0.0, 0.0, 0.0, 0.0, 0.0});
  auto& S = st.series;
  const double s1 = mean[1], s3 = mean[2], pm = 0.5 * (s1 + s3);
  S["step"].push_back(static_cast<double>(w.step));
  S["time"].push_back(static_cast<double>(w.step - shear_start) * p.dt);
  S["eps_a"].push_back(1 - f.height / h0);
  S["eps_v"].push_back(1 - (f.width * f.height) / (w0 * h0));
  S["s1"].push_back(s1);
  S["s3"].push_back(s3);
  S["s1_contacts"].push_back(mean[3]);
  S["s3_contacts"].push_back(mean[4]);
  S["s_xy_contacts"].push_back(mean[5]);
  S["s1_now"].push_back(f.s_yy);
  S["s3_now"].push_back(f.s_xx);
  S["q"].push_back(s1 - s3);
  S["p"].push_back(pm);
  S["porosity"].push_back(m.porosity);
  S["coordination"].push_back(m.coordination);
  S["unbalanced"].push_back(m.unbalanced);
  S["inertial_number"].push_back(pm > 0 ? p.strain_rate * d50 * std::sqrt(density / pm) : 0.0);
  S["servo_err"].push_back((s3 - spec.sigma3) / spec.sigma3);
  const double dx = std::fabs(mean[4] - s3) / std::max(std::fabs(s3), 1e-300);
  const double dy = std::fabs(mean[3] - s1) / std::max(std::fabs(s1), 1e-300);
  S["stress_diff"].push_back(std::max(dx, dy));
}

const std::vector<double>& series(const StageState& st, const std::string& name) {
  auto it = st.series.find(name);
  if (it == st.series.end() || it->second.empty()) throw Error("biaxial test: no records in series '" + name + "'");
  return it->second;
}

}  // namespace

BiaxialPlan plan_biaxial(const World& w, const BiaxialWalls& walls, const BiaxialSpec& spec, double d50, double density,
                         double dt, const std::string& file) {
  BiaxialPlan p;
  p.dt = dt;
  p.servo_every = spec.servo_every;
  p.kn = w.pair(w.el.empty() ? 0 : w.el[0].mat, walls.material).kn;
  const double root = std::sqrt(density / spec.sigma3);
  if (spec.strain_rate > 0) {
    p.strain_rate = spec.strain_rate;
  } else {
    if (spec.inertial_number > spec.max_inertial_number && !spec.allow_fast)
      throw InputError(file, "biaxial.inertial_number",
                       "at most biaxial.max_inertial_number (" + fmt("%.3g", spec.max_inertial_number) +
                           ": the quasi-static criterion; biaxial.allow_fast lifts it for rate studies)",
                       fmt("%.3g", spec.inertial_number));
    p.strain_rate = spec.inertial_number / (d50 * root);
  }
  p.inertial_number = p.strain_rate * d50 * root;
  if (p.inertial_number > spec.max_inertial_number && !spec.allow_fast)
    throw InputError(file, "biaxial.strain_rate",
                     "a strain rate whose inertial number at sigma3 is at most biaxial.max_inertial_number (" +
                         fmt("%.3g", spec.max_inertial_number) + "): at most " +
                         fmt("%.4g", spec.max_inertial_number / (d50 * root)) +
                         " 1/s here (biaxial.allow_fast lifts it for rate studies)",
                     fmt("%.4g", p.strain_rate) + " 1/s (I = " + fmt("%.3g", p.inertial_number) + ")");
  const PlatenForces f = measure_walls(w, walls);
  if (!(f.width > 0 && f.height > 0))
    throw Error("biaxial test: the walls enclose no sample (" + fmt("%.4g", f.width) + " m x " + fmt("%.4g", f.height) + " m)");
  p.v_max = p.strain_rate * std::max(f.width, f.height);
  p.consolidation_steps = round_up(std::llround(spec.consolidation_time / dt), p.servo_every);
  p.consolidation_record_steps = round_up(p.consolidation_steps / 200, p.servo_every);
  p.record_every_steps = round_up(std::llround(spec.record_every / (p.strain_rate * dt)), p.servo_every);
  p.shear_steps = round_up(static_cast<std::int64_t>(std::ceil(spec.axial_strain / (p.strain_rate * dt))),
                           p.record_every_steps);
  return p;
}

Phase begin_biaxial(World& w, StageState& st, const BiaxialWalls& walls, const BiaxialSpec& spec, const BiaxialPlan& plan,
                    double d50, double density) {
  w.params.dt = plan.dt;
  prepare(w);
  reset_ledger(w);
  const std::int64_t start = w.step, switch_step = start + plan.consolidation_steps;
  st.series.clear();
  st.meta["biaxial"]["plan"] = {{"dt_s", plan.dt},
                                {"strain_rate_1_s", plan.strain_rate},
                                {"inertial_number_at_sigma3", plan.inertial_number},
                                {"servo_max_speed_m_s", plan.v_max},
                                {"servo_kn_N_m", plan.kn},
                                {"servo_fraction", spec.servo_fraction},
                                {"servo_every", plan.servo_every},
                                {"start_step", start},
                                {"consolidation_steps", plan.consolidation_steps},
                                {"shear_steps", plan.shear_steps},
                                {"record_every_steps", plan.record_every_steps},
                                {"consolidation_record_steps", plan.consolidation_record_steps}};
  const PlatenForces f0 = measure_walls(w, walls);
  for (int i = 0; i < 4; ++i) servo(w, walls, f0, i, spec, plan, st, false);
  record_consolidation(w, f0, start, st);

  Phase ph;
  ph.steps = plan.consolidation_steps + plan.shear_steps;
  ph.record_every = plan.servo_every;
  ph.record_start = start;
  ph.after_step = [walls, spec, plan, d50, density, start, switch_step](World& ww, StageState& s) {
    const PlatenForces f = measure_walls(ww, walls);
    if (ww.step < switch_step) {
      for (int i = 0; i < 4; ++i) servo(ww, walls, f, i, spec, plan, s, false);
      if ((ww.step - start) % plan.consolidation_record_steps == 0) record_consolidation(ww, f, start, s);
      return;
    }
    if (ww.step == switch_step) {
      record_consolidation(ww, f, start, s);
      const SampleStress m = measure_sample(ww, walls);
      // The walls' stresses averaged over the last tenth of the consolidation (a sample still settling
      // rings about σ3; the mean says whether it has reached it).
      const auto& ct = s.series["cons_time"];
      const auto& cx = s.series["cons_s_xx"];
      const auto& cy = s.series["cons_s_yy"];
      double mx = 0, my = 0, n = 0;
      for (std::size_t i = 0; i < ct.size(); ++i)
        if (ct[i] >= 0.9 * ct.back()) {
          mx += cx[i];
          my += cy[i];
          ++n;
        }
      mx /= n;
      my /= n;
      const double err = std::max(std::fabs(mx - spec.sigma3), std::fabs(my - spec.sigma3)) / spec.sigma3;
      s.meta["biaxial"]["shear_start"] = {{"step", ww.step},          {"width_m", f.width},
                                          {"height_m", f.height},     {"porosity", m.porosity},
                                          {"coordination", m.coordination}, {"consolidation_err", err},
                                          {"unbalanced", m.unbalanced}};
      if (err > 0.01)
        throw SimulationError(ww.step, -1, "biaxial test: after " + fmt("%.4g", spec.consolidation_time) +
                              " s of consolidation (biaxial.consolidation_time) the wall stresses are " + fmt("%.4g", mx) +
                              " and " + fmt("%.4g", my) + " Pa on average over its last tenth, " + fmt("%.3g", 100 * err) + "% off sigma3 = " +
                              fmt("%.4g", spec.sigma3) + " Pa (at most 1%): lengthen the consolidation");
      s.meta["biaxial"]["shear_start"]["platen_speed_m_s"] = 0.5 * plan.strain_rate * f.height;
    }
    // The platens: at constant speed after a linear ramp over the first biaxial.ramp_strain (a platen
    // started at full speed jolts the sample; the servo sees the jolt as an error of several per cent).
    const json& ss0 = s.meta["biaxial"]["shear_start"];
    const double v_full = ss0["platen_speed_m_s"].get<double>();
    const double ramp_steps = spec.ramp_strain / (plan.strain_rate * plan.dt);
    const double v = v_full * std::min(1.0, static_cast<double>(ww.step - switch_step) / ramp_steps);
    set_inward(ww, walls, kWallBottom, v);
    set_inward(ww, walls, kWallTop, v);
    for (int i : {int(kWallLeft), int(kWallRight)}) servo(ww, walls, f, i, spec, plan, s, true);
    if (ww.step > switch_step) accumulate(ww, walls, f, s);
    if ((ww.step - switch_step) % plan.record_every_steps == 0) {
      const json& ss = s.meta["biaxial"]["shear_start"];
      record_shear(ww, walls, spec, plan, d50, density, ss["height_m"].get<double>(), ss["width_m"].get<double>(),
                   switch_step, s);
    }
  };
  return ph;
}

BiaxialSummary end_biaxial(World& w, StageState& st, const BiaxialWalls& walls, const BiaxialSpec& spec) {
  for (int i = 0; i < 4; ++i) set_inward(w, walls, i, 0.0);
  BiaxialSummary s;
  const json& ss = st.meta.at("biaxial").at("shear_start");
  s.width0 = ss.at("width_m").get<double>();
  s.height0 = ss.at("height_m").get<double>();
  s.porosity_before_shear = ss.at("porosity").get<double>();
  s.coordination_before_shear = ss.at("coordination").get<double>();
  s.consolidation_err = ss.at("consolidation_err").get<double>();
  const auto& ea = series(st, "eps_a");
  s.result = analyse_biaxial(ea, series(st, "eps_v"), series(st, "s1"), series(st, "s3"));
  s.eps_a_end = ea.back();
  const auto& se = series(st, "servo_err");
  const auto& sd = series(st, "stress_diff");
  const auto& in = series(st, "inertial_number");
  const auto& ub = series(st, "unbalanced");
  double sum = 0, usum = 0;
  for (std::size_t i = 0; i < se.size(); ++i) {
    s.servo_err_max = std::max(s.servo_err_max, std::fabs(se[i]));
    sum += std::fabs(se[i]);
    s.stress_diff_max = std::max(s.stress_diff_max, sd[i]);
    s.inertial_number_max = std::max(s.inertial_number_max, in[i]);
    s.unbalanced_max = std::max(s.unbalanced_max, ub[i]);
    usum += ub[i];
  }
  s.servo_err_mean = sum / static_cast<double>(se.size());
  s.unbalanced_mean = usum / static_cast<double>(ub.size());
  const BiaxialResult& r = s.result;
  st.meta["biaxial"]["result"] = {{"phi_peak_deg", r.phi_peak_deg},
                                  {"phi_cv_deg", r.phi_cv_deg},
                                  {"psi_max_deg", r.psi_max_deg},
                                  {"psi_at_peak_deg", r.psi_at_peak_deg},
                                  {"E50_Pa", r.e50},
                                  {"q_peak_Pa", r.q_peak},
                                  {"eps_a_at_peak", r.eps_a_at_peak},
                                  {"mohr_s_peak_Pa", r.s_peak},
                                  {"mohr_t_peak_Pa", r.t_peak},
                                  {"mohr_s_cv_Pa", r.s_cv},
                                  {"mohr_t_cv_Pa", r.t_cv},
                                  {"sigma3_Pa", spec.sigma3},
                                  {"servo_err_max", s.servo_err_max},
                                  {"stress_diff_max", s.stress_diff_max},
                                  {"inertial_number_max", s.inertial_number_max}};
  return s;
}

std::vector<Metric> biaxial_metrics(const BiaxialSummary& s, const BiaxialSpec& spec, const BiaxialPlan& plan, double d50,
                                    std::int64_t grains) {
  const BiaxialResult& r = s.result;
  return {{"sigma3", spec.sigma3, "Pa"},
          {"phi_peak_deg", r.phi_peak_deg, "deg"},
          {"phi_cv_deg", r.phi_cv_deg, "deg"},
          {"psi_max_deg", r.psi_max_deg, "deg"},
          {"psi_at_peak_deg", r.psi_at_peak_deg, "deg"},
          {"E50", r.e50, "Pa"},
          {"q_peak", r.q_peak, "Pa"},
          {"eps_a_at_peak", r.eps_a_at_peak, "-"},
          {"mohr_s_peak", r.s_peak, "Pa"},
          {"mohr_t_peak", r.t_peak, "Pa"},
          {"mohr_s_cv", r.s_cv, "Pa"},
          {"mohr_t_cv", r.t_cv, "Pa"},
          {"porosity_before_shear", s.porosity_before_shear, "-"},
          {"coordination_before_shear", s.coordination_before_shear, "-"},
          {"width0", s.width0, "m"},
          {"height0", s.height0, "m"},
          {"consolidation_err", s.consolidation_err, "-"},
          {"servo_err_max", s.servo_err_max, "-"},
          {"servo_err_mean", s.servo_err_mean, "-"},
          {"stress_diff_max", s.stress_diff_max, "-"},
          {"strain_rate", plan.strain_rate, "1/s"},
          {"inertial_number_max", s.inertial_number_max, "-"},
          {"unbalanced_mean", s.unbalanced_mean, "-"},
          {"unbalanced_max", s.unbalanced_max, "-"},
          {"eps_a_end", s.eps_a_end, "-"},
          {"d50", d50, "m"},
          {"grains", static_cast<double>(grains), "-"}};
}

}  // namespace pilebed

// ---- the soil view ------------------------------------------------------------------------------------

namespace pilebed {
namespace {

constexpr const char* kSoilSql = R"sql(
WITH m AS (
  SELECT run_id,
         max(CASE name WHEN 'sigma3' THEN value END) AS sigma3,
         max(CASE name WHEN 'phi_peak_deg' THEN value END) AS phi_peak_deg,
         max(CASE name WHEN 'phi_cv_deg' THEN value END) AS phi_cv_deg,
         max(CASE name WHEN 'psi_max_deg' THEN value END) AS psi_max_deg,
         max(CASE name WHEN 'psi_at_peak_deg' THEN value END) AS psi_at_peak_deg,
         max(CASE name WHEN 'E50' THEN value END) AS e50,
         max(CASE name WHEN 'eps_a_at_peak' THEN value END) AS eps_a_at_peak,
         max(CASE name WHEN 'porosity_before_shear' THEN value END) AS porosity,
         max(CASE name WHEN 'grains' THEN value END) AS grains,
         max(CASE name WHEN 'inertial_number_max' THEN value END) AS inertial_number_max,
         max(CASE name WHEN 'servo_err_max' THEN value END) AS servo_err_max,
         max(CASE name WHEN 'stress_diff_max' THEN value END) AS stress_diff_max,
         max(CASE name WHEN 'mohr_s_peak' THEN value END) AS s_peak,
         max(CASE name WHEN 'mohr_t_peak' THEN value END) AS t_peak,
         max(CASE name WHEN 'mohr_s_cv' THEN value END) AS s_cv,
         max(CASE name WHEN 'mohr_t_cv' THEN value END) AS t_cv
  FROM metrics GROUP BY run_id),
p AS (
  SELECT run_id, max(CASE name WHEN 'biaxial.layer' THEN trim(value, '"') END) AS layer,
         max(CASE name WHEN 'name' THEN trim(value, '"') END) AS scene
  FROM parameters GROUP BY run_id)
SELECT r.run_id, r.parent_run_id AS bed_run_id, r.seed, p.scene, p.layer, m.sigma3 / 1000 AS sigma3_kPa,
       m.phi_peak_deg, m.phi_cv_deg, m.psi_max_deg, m.psi_at_peak_deg, m.e50 / 1e6 AS E50_MPa, m.eps_a_at_peak,
       m.porosity, m.grains, m.inertial_number_max, m.servo_err_max, m.stress_diff_max, r.wall_time_s,
       m.s_peak, m.t_peak, m.s_cv, m.t_cv
FROM runs r JOIN m ON m.run_id = r.run_id JOIN p ON p.run_id = r.run_id
WHERE r.stage = 'biaxial' AND r.status = 'ok'
ORDER BY r.parent_run_id, p.layer, m.sigma3, r.run_id)sql";

Table::Cell cell(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return Table::Cell{std::string(buf, r.ptr), true};
}

double number_of(const Table::Cell& c) { return c.text ? std::stod(*c.text) : std::nan(""); }

}  // namespace

Table soil_table(const Index& index, bool fit) {
  Table t = index.query(kSoilSql);
  if (!fit) {
    t.columns.resize(t.columns.size() - 4);  // the Mohr coordinates are for the fit
    for (auto& row : t.rows) row.resize(t.columns.size());
    return t;
  }
  auto col = [&](const char* name) {
    for (std::size_t i = 0; i < t.columns.size(); ++i)
      if (t.columns[i] == name) return i;
    throw Error(std::string("soil view: no column ") + name);
  };
  const std::size_t bed = col("bed_run_id"), seed = col("seed"), scene = col("scene"), layer = col("layer");
  struct Group {
    Table::Cell bed, seed, scene, layer;
    std::vector<double> sp, tp, sc, tc, phi_peak, phi_cv;
  };
  std::map<std::pair<std::string, std::string>, Group> groups;
  std::vector<std::pair<std::string, std::string>> order;
  for (const auto& row : t.rows) {
    const auto key = std::make_pair(row[bed].text.value_or(""), row[layer].text.value_or(""));
    auto [it, fresh] = groups.try_emplace(key);
    if (fresh) {
      order.push_back(key);
      it->second = Group{row[bed], row[seed], row[scene], row[layer], {}, {}, {}, {}, {}, {}};
    }
    Group& g = it->second;
    g.sp.push_back(number_of(row[col("s_peak")]));
    g.tp.push_back(number_of(row[col("t_peak")]));
    g.sc.push_back(number_of(row[col("s_cv")]));
    g.tc.push_back(number_of(row[col("t_cv")]));
    g.phi_peak.push_back(number_of(row[col("phi_peak_deg")]));
    g.phi_cv.push_back(number_of(row[col("phi_cv_deg")]));
  }
  Table out;
  out.columns = {"bed_run_id", "seed", "scene", "layer", "tests", "phi_peak_fit_deg", "c_peak_kPa", "r2_peak",
                 "phi_cv_fit_deg", "c_cv_kPa", "phi_peak_mean_deg", "phi_cv_mean_deg"};
  for (const auto& key : order) {
    const Group& g = groups.at(key);
    const MohrCoulomb a = fit_mohr_coulomb(g.sp, g.tp), b = fit_mohr_coulomb(g.sc, g.tc);
    double mp = 0, mc = 0;
    for (std::size_t i = 0; i < g.phi_peak.size(); ++i) {
      mp += g.phi_peak[i];
      mc += g.phi_cv[i];
    }
    const double n = static_cast<double>(g.phi_peak.size());
    out.rows.push_back({g.bed, g.seed, g.scene, g.layer, cell(n), cell(a.phi_deg), cell(a.c / 1000), cell(a.r2),
                        cell(b.phi_deg), cell(b.c / 1000), cell(mp / n), cell(mc / n)});
  }
  return out;
}

}  // namespace pilebed
