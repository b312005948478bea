#include "core/phases/stage_meta.hpp"

namespace pilebed {

using nlohmann::json;

void to_json(json& j, const InstallMeta& m) {
  j = {{"speed", m.speed}, {"speed_nominal", m.speed_nominal}, {"dt", m.dt}, {"steps", m.steps},
       {"start_step", m.start_step}, {"record_every_steps", m.record_every_steps}, {"surface_y", m.surface_y},
       {"tip_y_start", m.tip_y_start}, {"tip_y_target", m.tip_y_target}, {"distance", m.distance}};
  if (!m.plug.empty()) j["plug"] = m.plug;
}

void from_json(const json& j, InstallMeta& m) {
  j.at("speed").get_to(m.speed);
  j.at("speed_nominal").get_to(m.speed_nominal);
  j.at("dt").get_to(m.dt);
  j.at("steps").get_to(m.steps);
  j.at("start_step").get_to(m.start_step);
  j.at("record_every_steps").get_to(m.record_every_steps);
  j.at("surface_y").get_to(m.surface_y);
  j.at("tip_y_start").get_to(m.tip_y_start);
  j.at("tip_y_target").get_to(m.tip_y_target);
  j.at("distance").get_to(m.distance);
  m.plug.clear();
  if (j.contains("plug")) j.at("plug").get_to(m.plug);
}

void to_json(json& j, const PlugMeta& p) {
  if (p.frozen)
    j = {{"frozen", true}, {"height", p.height}, {"total", p.total}, {"bodies", p.bodies}};
  else
    j = {{"frozen", false}, {"total", p.total}};
}

void from_json(const json& j, PlugMeta& p) {
  j.at("frozen").get_to(p.frozen);
  j.at("total").get_to(p.total);
  p.height = p.frozen ? j.at("height").get<double>() : 0.0;
  p.bodies.clear();
  if (p.frozen) j.at("bodies").get_to(p.bodies);
}

void to_json(json& j, const FarFieldMeta& f) {
  j = {{"distance", f.distance}, {"frozen", f.frozen}, {"box", {f.x0, f.x1, f.y0}}};
}

void from_json(const json& j, FarFieldMeta& f) {
  j.at("distance").get_to(f.distance);
  j.at("frozen").get_to(f.frozen);
  const json& b = j.at("box");
  b.at(0).get_to(f.x0);
  b.at(1).get_to(f.x1);
  b.at(2).get_to(f.y0);
}

}  // namespace pilebed
