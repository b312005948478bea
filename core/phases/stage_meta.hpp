#pragma once
// Typed sections of a stage file's metadata (/pilebed/stage/meta, results_schema/stage_meta.md): what one
// stage writes and a later one (or its own main) reads back, as structs instead of JSON read by key. Each
// converts to and from exactly the JSON the section has always held (the same keys, the same number
// types, absent keys absent), so the files' bytes do not change; reading a section that lacks a required
// key is a json::out_of_range naming the key.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace pilebed {

// meta["install"]["plug"][i]: the soil plug of one pipe at the end of driving.
struct PlugRecord {
  int pile = 0;
  std::string role;           // PipeRole as text
  double plug_length = 0;     // m: soil column inside above the tip
  double depth = 0;           // m: penetration
  double ifr_last_D = 0;      // incremental filling ratio over the last diameter of driving
  double plr = 0;             // plug length ratio
  std::string mode;           // plug_mode(ifr_last_D): "plugged", "partially plugged", "coring"
};

// meta["install"]: the driving of the piles (written as driving starts; `plug` at its end).
struct InstallMeta {
  double speed = 0, speed_nominal = 0, dt = 0;  // m/s (as driven, as asked), s
  std::int64_t steps = 0, start_step = 0, record_every_steps = 0;
  double surface_y = 0, tip_y_start = 0, tip_y_target = 0, distance = 0;  // m
  std::vector<PlugRecord> plug;  // per pipe (layout order); empty until the end of driving
};

// meta["plug"]: curing's plug, open or frozen (freeze_plug: the stable ids frozen, per pipe).
struct PlugMeta {
  bool frozen = false;
  double height = 0;                     // m (frozen only); 0: up to the pipe top
  int total = 0;                         // bodies frozen
  std::vector<std::vector<int>> bodies;  // frozen only
};

// meta["far_field"][stage]: what numerics.freeze_far_field froze for one stage.
struct FarFieldMeta {
  double distance = 0;  // m
  int frozen = 0;       // bodies
  double x0 = 0, x1 = 0, y0 = 0;  // the row's box the distance is measured from ("box": [x0, x1, y0])
};

// Every key always present: the library's member-wise conversion (a missing key: json::out_of_range naming it).
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE(PlugRecord, pile, role, plug_length, depth, ifr_last_D, plr, mode)
// Writes every key but "final" and, while it is empty, "plug": those sections' other writers keep theirs
// (json::update of the section, not a replacement).
void to_json(nlohmann::json& j, const InstallMeta& m);
void from_json(const nlohmann::json& j, InstallMeta& m);
void to_json(nlohmann::json& j, const PlugMeta& p);
void from_json(const nlohmann::json& j, PlugMeta& p);
void to_json(nlohmann::json& j, const FarFieldMeta& f);
void from_json(const nlohmann::json& j, FarFieldMeta& f);

}  // namespace pilebed
