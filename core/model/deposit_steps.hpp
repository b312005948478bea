#pragma once
// The steps of deposition (deposit.hpp says what the bed is), shared by the files that hold them:
//   deposit_plan.cpp    the plan: scene checks, materials, chamber geometry, the settling table and the
//                       critical step, the heights of the lifts
//   deposit_place.cpp   the body set: the chamber's boundary circles, placing a lift, removing bodies
//   deposit_settle.cpp  settling: the criterion, kinetic damping, the settle loop
//   bed_measure.cpp     measuring a bed: column profiles, the bed's top, measure_bed
//   bed_report.cpp      the reports as JSON and text, and what a pile stage reads back from them
//   deposit.cpp         deposit_bed: the lifts, the trim, the final settle, in that order
// Not a public header: only core/model's deposition files include it.
#include <array>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "core/base/format.hpp"
#include "core/engine/world.hpp"
#include "core/model/deposit.hpp"
#include "core/model/materials.hpp"
#include "core/model/outline.hpp"
#include "core/model/scene.hpp"
#include "core/model/shape_fit.hpp"

namespace pilebed::deposition {

using Vec = Eigen::Vector2d;

// A number in a message or log line, to `digits` significant figures (base/format.hpp's num).
inline std::string fmt(double v, int digits = 4) { return num(v, digits); }

// ---- the plan (deposit_plan.cpp) --------------------------------------------------------------------------
struct TemplateInfo {
  std::array<Vec, 2> c;      // element centres, size 1
  std::array<double, 2> r;   // radii, size 1
  UnionMass mass;            // the mass convention's area, centroid, polar moment (size 1, unit density)
  double union_area = 0;     // geometric area (always the union), size 1
  double bound = 0;          // max over elements of |c_k - centroid| + r_k
};

struct Setup {
  const Scene* scene = nullptr;
  std::string file;  // for messages
  MaterialTable table;
  int m_bearing = -1, m_surface = -1, m_boundary = -1;
  double W = 0, rb = 0, base = 0, wall_top = 0;
  double y_interface = 0, y_surface = 0, overfill = 0;
  double smin = 0, smax = 0, mean_area = 0, gap = 0;
  std::vector<TemplateInfo> tmpl;
  std::vector<double> m_rep;          // representative element mass per material (0: not soil)
  std::vector<ContactParams> settle;  // the settling pair table
  double dt_crit = 0;
  std::int64_t chunk = 0;
  struct Lift {
    int layer = 0;  // 0 bearing, 1 surface
    double target = 0;
  };
  std::vector<Lift> lifts;
};

// Every check of the scene and templates, then the plan of the deposition: InputError naming the scene
// file and field for a value it cannot build from.
Setup make_setup(const Scene& scene, const std::vector<TwoDiscTemplate>& templates);

// chamber.wall_height, or the default (see deposit_plan.cpp).
double wall_height(const Scene& sc);

inline int soil_material(const Setup& s, int layer) { return layer == 0 ? s.m_bearing : s.m_surface; }
inline const char* layer_name(int layer) { return layer == 0 ? "bearing" : "surface"; }

// ---- the body set (deposit_place.cpp) ----------------------------------------------------------------------
// The chamber's fixed boundary circles; returns the number of bodies.
std::int64_t build_chamber(World& w, const Setup& s);
// Places `count` particles (global indices first..first+count-1) in rows above y0; returns the band top.
double place_lift(World& w, const Setup& s, std::uint64_t seed, std::int64_t first, std::int64_t count, int layer,
                  double y0);
// Shifts the ledger's reference by the jump in the state terms since `before` (bodies added or removed).
void rebase_ledger(World& w, const Ledger& before);
// A copy of w without the bodies marked in drop (by stable id).
World without_bodies(const World& w, const std::vector<char>& drop);

// ---- settling (deposit_settle.cpp) -------------------------------------------------------------------------
// Steps until the criterion holds (and at least lr.min_time_s has passed); SimulationError after
// deposit.max_time_per_lift or for a particle that leaves the chamber.
void settle(World& w, const Setup& s, std::int64_t lift_first_id, LiftReport& lr, const std::string& label,
            const std::function<void(const std::string&)>& log);
// One line of the criterion's values, for logs and messages.
std::string measure_line(const SettleMeasure& m);

// ---- measuring (bed_measure.cpp) ---------------------------------------------------------------------------
// Soil state of the bed: the mean top, the highest point, the particle area.
struct BedState {
  double top_mean = 0, top_max = 0, area = 0;
  std::int64_t particles = 0;
};
BedState bed_state(const World& w, const Setup& s);

}  // namespace pilebed::deposition
