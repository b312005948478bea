// Settling a lift (deposit_steps.hpp): the equilibrium criterion (measure_settle), kinetic damping, and
// the loop that steps a lift until the criterion has held long enough.
#include <chrono>
#include <cmath>
#include <limits>

#include "core/base/core_share.hpp"
#include "core/base/error.hpp"
#include "core/engine/engine.hpp"
#include "core/model/deposit_steps.hpp"

namespace pilebed {
namespace deposition {
namespace {

void check_inside(const World& w, const Setup& s) {
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    if (w.bx[b] < -s.rb || w.bx[b] > s.W + s.rb || w.by[b] < 0)
      throw SimulationError(w.step, static_cast<long long>(id),
                            "particle left the chamber at (" + fmt(w.bx[b], 6) + ", " + fmt(w.by[b], 6) +
                                ") m; the chamber spans x = 0.." + fmt(s.W) + " m above y = " + fmt(s.base) + " m");
  }
}

// Kinetic energy of the dynamic bodies, in stable-id order.
double kinetic_energy(const World& w) {
  double e = 0;
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    e += 0.5 * w.bm[b] * (w.bvx[b] * w.bvx[b] + w.bvy[b] * w.bvy[b]) + 0.5 * w.bI[b] * w.bw[b] * w.bw[b];
  }
  return e;
}

// Stops every dynamic body at a step boundary and books the kinetic energy removed as viscous
// dissipation (into the retired books, which the ledger sums with the live ones). Returns it, J.
double stop_bodies(World& w) {
  const double e = kinetic_energy(w);
  for (std::size_t b = 0; b < w.n_bodies(); ++b) {
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    w.bvx[b] = w.bvy[b] = w.bw[b] = 0;
  }
  w.sync_elements();
  w.retired_visc += e;
  return e;
}

constexpr double kSettleHold = 0.02;  // s
constexpr int kSettleHoldChecks = 3;

}  // namespace

// Steps until the criterion holds (and at least min_time has passed); an error after max_time.
void settle(World& w, const Setup& s, std::int64_t lift_first_id, LiftReport& lr, const std::string& label,
            const std::function<void(const std::string&)>& log) {
  const DepositSpec& dp = s.scene->deposit;
  const std::int64_t s0 = w.step;
  const double dt = w.params.dt;
  double next_log = 0.25;
  const auto t_wall = std::chrono::steady_clock::now();
  double ok_since = -1, ke_prev = -1;
  int ok_checks = 0;
  for (;;) {
    advance(w, s.chunk);
    core_share::poll();  // the cores of stages that ended meanwhile (--share-cores; no bit depends on it)
    check_inside(w, s);
    const SettleMeasure m = measure_settle(w, lift_first_id);
    const double t = static_cast<double>(w.step - s0) * dt;
    // Kinetic damping, once the lift has landed (after the free fall of its band): when the bed's kinetic
    // energy has passed a maximum since the last check, every dynamic body is stopped. Why: contact
    // dashpots damp the motion of one clump against its neighbours, not the slow elastic vibration of the
    // whole bed on its floor (linear velocity profile with height, all clumps in phase, a period of a
    // few hundred ms); its damping ratio is h times the ratio of its frequency to a contact's, a few 1e-3,
    // and measured on the demo bed it took ~13 s of simulated time to decay below 1 mm/s after the
    // surface lift, ~3x more on the study scale (stiffer, lighter contacts). At a maximum of the kinetic
    // energy that vibration passes through its equilibrium configuration, so stopping there removes its
    // energy without moving the bed away from where it comes to rest (Cundall's kinetic damping, as in
    // dynamic relaxation). It acts after the criterion is measured, so a check always sees a chunk of
    // free dynamics; statics, and the criterion, do not depend on it. The energy taken out is booked as
    // viscous dissipation, so the ledger still closes, and reported per lift.
    if (t >= lr.kinetic_damping_from_s) {
      const double ke = kinetic_energy(w);
      if (ke_prev >= 0 && ke < ke_prev) {
        lr.kinetic_damping_J += stop_bodies(w);
        ++lr.kinetic_damping_events;
        ke_prev = 0;
      } else {
        ke_prev = ke;
      }
    }
    const bool ok = m.unbalanced < dp.max_unbalanced && m.mean_speed < dp.max_mean_speed &&
                    m.unbalanced_lift < dp.max_unbalanced && m.mean_speed_lift < dp.max_mean_speed;
    if (ok) {
      if (ok_checks++ == 0) ok_since = t;
    } else {
      ok_checks = 0;
    }
    // A settling bed relaxes in bursts (an arch gives, a clump rolls off a peak): accepting the first
    // quiet check would sometimes stop between two bursts, so the criterion must hold at every check
    // over kSettleHold (and at least kSettleHoldChecks checks).
    if (t >= lr.min_time_s && ok && ok_checks >= kSettleHoldChecks && t - ok_since >= kSettleHold) {
      lr.steps = w.step - s0;
      lr.time_s = t;
      lr.settled = m;
      return;
    }
    if (t > dp.max_time_per_lift)
      throw SimulationError(w.step, -1,
                            label + " not settled after " + fmt(t) + " s of simulated time (deposit.max_time_per_lift = " +
                                fmt(dp.max_time_per_lift) + " s): " + measure_line(m) + "; criterion: unbalanced < " +
                                fmt(dp.max_unbalanced) + " and mean speed < " + fmt(dp.max_mean_speed) +
                                " m/s. Raise deposit.max_time_per_lift or deposit.settle_damping_ratio, or lower the lift");
    if (log && t >= next_log) {
      const double ws = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_wall).count();
      log(label + ": t " + fmt(t, 3) + " s, " + measure_line(m) + " [" + fmt(ws, 3) + " s wall]");
      next_log += 0.25;
    }
  }
}

std::string measure_line(const SettleMeasure& m) {
  return "unbalanced " + fmt(m.unbalanced, 3) + " (lift " + fmt(m.unbalanced_lift, 3) + "), mean speed " +
         fmt(m.mean_speed, 3) + " m/s (lift " + fmt(m.mean_speed_lift, 3) + "), mean contact force " +
         fmt(m.mean_contact_force, 3) + " N on " + std::to_string(m.force_contacts) + " contacts";
}

}  // namespace deposition

SettleMeasure measure_settle(const World& w, std::int64_t lift_first_id) {
  SettleMeasure m;
  double fsum = 0;
  std::int64_t nf = 0;
  for (std::int32_t k : w.corder) {
    const ContactForce& f = w.cforce[k];
    if (f.fx == 0 && f.fy == 0) continue;
    fsum += std::hypot(f.fx, f.fy);
    ++nf;
  }
  m.force_contacts = nf;
  m.mean_contact_force = nf ? fsum / static_cast<double>(nf) : 0.0;
  double ub = 0, sp = 0, ubl = 0, spl = 0;
  std::int64_t n = 0, nl = 0;
  for (std::size_t id = 0; id < w.body_slot.size(); ++id) {
    const int b = w.body_slot[id];
    if (w.bkind[b] != BodyKind::Dynamic) continue;
    const double fx = w.bfx[b] + w.bm[b] * w.params.gx, fy = w.bfy[b] + w.bm[b] * w.params.gy;
    const double u = std::hypot(fx, fy), v = std::hypot(w.bvx[b], w.bvy[b]);
    ub += u;
    sp += v;
    ++n;
    if (static_cast<std::int64_t>(id) >= lift_first_id) {
      ubl += u;
      spl += v;
      ++nl;
    }
  }
  const double inf = std::numeric_limits<double>::infinity();
  const double fm = m.mean_contact_force;
  m.unbalanced = n ? (fm > 0 ? (ub / n) / fm : inf) : 0.0;
  m.mean_speed = n ? sp / n : 0.0;
  m.unbalanced_lift = nl ? (fm > 0 ? (ubl / nl) / fm : inf) : 0.0;
  m.mean_speed_lift = nl ? spl / nl : 0.0;
  return m;
}

}  // namespace pilebed
