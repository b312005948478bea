// The typed sections of a stage file's metadata (core/phases/stage_meta.hpp) against the JSON the stages
// wrote before they had types, spelled out here by hand: the same text (so the files' bytes do not
// change), the same values read back, and a missing key named.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "core/phases/stage_meta.hpp"

using namespace pilebed;
using nlohmann::json;

TEST(StageMeta, PlugRecordIsTheDrivingRecordsPlugEntry) {
  const PlugRecord p{4, "centre", 1.25, 7.0, 0.34, 0.179, "partially plugged"};
  const json hand = {{"pile", 4}, {"role", "centre"}, {"plug_length", 1.25}, {"depth", 7.0},
                     {"ifr_last_D", 0.34}, {"plr", 0.179}, {"mode", "partially plugged"}};
  EXPECT_EQ(json(p).dump(), hand.dump());
  const PlugRecord q = hand.get<PlugRecord>();
  EXPECT_EQ(q.pile, 4);
  EXPECT_EQ(q.role, "centre");
  EXPECT_EQ(q.plr, 0.179);
  EXPECT_EQ(q.mode, "partially plugged");
}

TEST(StageMeta, InstallKeepsItsIntegersAndAddsThePlugOnlyOnceDriven) {
  InstallMeta m;
  m.speed = 3.5;
  m.speed_nominal = 3.5;
  m.dt = 2e-5;
  m.steps = 202276;
  m.start_step = 1217000;
  m.record_every_steps = 1429;
  m.surface_y = 20.1;
  m.tip_y_start = 20.2;
  m.tip_y_target = 13.1;
  m.distance = 7.1;
  const json hand = {{"speed", 3.5}, {"speed_nominal", 3.5}, {"dt", 2e-5}, {"steps", 202276},
                     {"start_step", 1217000}, {"record_every_steps", 1429}, {"surface_y", 20.1},
                     {"tip_y_start", 20.2}, {"tip_y_target", 13.1}, {"distance", 7.1}};
  EXPECT_EQ(json(m).dump(), hand.dump());
  EXPECT_TRUE(json(m).at("steps").is_number_integer());

  // At the end of driving the section gains "final" (forces, written apart) and "plug": read back with both.
  json done = hand;
  done["final"] = json::array({{{"pile", 0}}});
  done["plug"] = json::array({json(PlugRecord{0, "single", 2.0, 7.0, 0.3, 0.29, "partially plugged"})});
  const InstallMeta r = done.get<InstallMeta>();
  EXPECT_EQ(r.steps, 202276);
  EXPECT_EQ(r.tip_y_target, 13.1);
  ASSERT_EQ(r.plug.size(), 1u);
  EXPECT_EQ(r.plug[0].plug_length, 2.0);
  EXPECT_TRUE(hand.get<InstallMeta>().plug.empty());

  json broken = hand;
  broken.erase("tip_y_target");
  try {
    (void)broken.get<InstallMeta>();
    FAIL() << "a section without tip_y_target was read";
  } catch (const json::out_of_range& e) {
    EXPECT_NE(std::string(e.what()).find("tip_y_target"), std::string::npos) << e.what();
  }
}

TEST(StageMeta, PlugOpenHoldsOnlyFrozenAndTotal) {
  EXPECT_EQ(json(PlugMeta{}).dump(), json({{"frozen", false}, {"total", 0}}).dump());
  const PlugMeta f{true, 0.0, 3, {{11, 12}, {20}, {}}};
  const json hand = {{"frozen", true}, {"height", 0.0}, {"total", 3},
                     {"bodies", json::array({json::array({11, 12}), json::array({20}), json::array()})}};
  EXPECT_EQ(json(f).dump(), hand.dump());
  const PlugMeta r = hand.get<PlugMeta>();
  EXPECT_TRUE(r.frozen);
  EXPECT_EQ(r.total, 3);
  ASSERT_EQ(r.bodies.size(), 3u);
  EXPECT_EQ(r.bodies[0][1], 12);
  EXPECT_TRUE(json({{"frozen", false}, {"total", 0}}).get<PlugMeta>().bodies.empty());
}

TEST(StageMeta, FarFieldBoxIsThreeNumbers) {
  const FarFieldMeta f{8.0, 1234, 9.35, 10.65, 13.0};
  const json hand = {{"distance", 8.0}, {"frozen", 1234}, {"box", {9.35, 10.65, 13.0}}};
  EXPECT_EQ(json(f).dump(), hand.dump());
  const FarFieldMeta r = hand.get<FarFieldMeta>();
  EXPECT_EQ(r.frozen, 1234);
  EXPECT_EQ(r.x1, 10.65);
  EXPECT_EQ(r.y0, 13.0);
  EXPECT_THROW((void)json({{"distance", 8.0}, {"frozen", 1}, {"box", {1.0, 2.0}}}).get<FarFieldMeta>(),
               json::out_of_range);
}
