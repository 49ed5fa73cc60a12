// Dynamics of the crossroad traffic controller (paper Section 7.2) and its two sensors.
#include "qmigrate/sim/crossroad.h"

#include <bit>
#include <vector>

#include <gtest/gtest.h>

#include "qmigrate/error.h"
#include "qmigrate/schema.h"

namespace qmigrate::sim {
namespace {

constexpr auto kV = Lane::kVertical;
constexpr auto kH = Lane::kHorizontal;

// A crossroad without arrivals, so that scripted scenarios are exact.
Crossroad quiet_crossroad() {
  CrossroadOptions options;
  options.arrival_v = 0.0;
  options.arrival_h = 0.0;
  return Crossroad(options);
}

CrossroadState with_cars(uint64_t v, uint64_t h, Lane green) {
  CrossroadState s;
  s.occupancy[0] = v;
  s.occupancy[1] = h;
  s.green = green;
  return s;
}

uint64_t lane(const Crossroad& c, Lane l) { return c.state().occupancy[size_t(l)]; }

TEST(CrossroadTest, RejectsBadOptions) {
  auto with = [](auto change) {
    CrossroadOptions o;
    change(o);
    return o;
  };
  EXPECT_THROW(Crossroad(with([](auto& o) { o.arrival_v = -0.1; })), Error);
  EXPECT_THROW(Crossroad(with([](auto& o) { o.arrival_h = 1.5; })), Error);
  EXPECT_THROW(Crossroad(with([](auto& o) { o.arrival_h = std::nan(""); })), Error);
  EXPECT_THROW(Crossroad(with([](auto& o) { o.lane_length = 9; })), Error);
  EXPECT_THROW(Crossroad(with([](auto& o) { o.lane_length = 64; })), Error);
  EXPECT_THROW(Crossroad(with([](auto& o) { o.switch_steps = -1; })), Error);
  EXPECT_THROW(Crossroad(with([](auto& o) { o.cars_per_episode = 0; })), Error);
  try {
    Crossroad(with([](auto& o) { o.lane_length = 5; }));
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
    EXPECT_NE(std::string(e.what()).find("lane_length"), std::string::npos);
  }
}

TEST(CrossroadTest, RejectsBadState) {
  Crossroad c = quiet_crossroad();
  EXPECT_THROW(c.set_state(with_cars(uint64_t{1} << 10, 0, kV)), Error);
  CrossroadState s;
  s.switch_remaining = 5;
  EXPECT_THROW(c.set_state(s), Error);
}

TEST(CrossroadTest, CarAdvancesOneSquarePerStepAndStopsAtRedLight) {
  Crossroad c = quiet_crossroad();
  c.set_state(with_cars(uint64_t{1} << 7, 0, kH));  // square 8 of the red vertical lane
  for (int square = 7; square >= 1; --square) {
    c.step_world(false);
    EXPECT_EQ(lane(c, kV), uint64_t{1} << (square - 1)) << "square " << square;
  }
  for (int i = 0; i < 5; ++i) c.step_world(false);
  EXPECT_EQ(lane(c, kV), 1u);  // waits at the stop line
  EXPECT_EQ(c.state().cars_passed, 0u);
}

TEST(CrossroadTest, CarsQueueBehindStoppedCars) {
  Crossroad c = quiet_crossroad();
  c.set_state(with_cars(0b1001'0011, 0, kH));  // squares 1, 2, 5, 8; red
  c.step_world(false);
  EXPECT_EQ(lane(c, kV), 0b0100'1011u);  // 1, 2 stay; 5 -> 4; 8 -> 7
  for (int i = 0; i < 10; ++i) c.step_world(false);
  EXPECT_EQ(lane(c, kV), 0b1111u);  // a queue on squares 1..4, nobody lost
}

TEST(CrossroadTest, PassesOnlyOnGreenAndAPlatoonFlows) {
  Crossroad c = quiet_crossroad();
  c.set_state(with_cars(0b111, 0b1, kV));  // vertical green: a platoon on 1..3; H car waits
  StepResult r = c.step_world(false);
  EXPECT_EQ(c.state().cars_passed, 1u);
  EXPECT_EQ(lane(c, kV), 0b11u);  // the platoon moved up as a whole
  EXPECT_EQ(lane(c, kH), 0b1u);   // red: stays on the stop line
  EXPECT_EQ(r.reward, -3.0);
  c.step_world(false);
  c.step_world(false);
  EXPECT_EQ(c.state().cars_passed, 3u);
  EXPECT_EQ(lane(c, kV), 0u);
  EXPECT_EQ(lane(c, kH), 0b1u);
}

TEST(CrossroadTest, SwitchTakesFourStepsWithoutPassingAndIgnoresActions) {
  Crossroad c = quiet_crossroad();
  c.set_state(with_cars(0b11, 0b1, kV));
  StepResult r = c.step(CrossroadSensor::kCamera, Crossroad::kCameraC);
  // `green` shows the target lane from the first step of the switch on.
  EXPECT_EQ(c.state().green, kH);
  EXPECT_EQ(r.state % 2, uint64_t(kH));
  EXPECT_EQ(c.state().switch_remaining, 3);
  for (int i = 0; i < 3; ++i) {
    // Actions during the switch have no effect: the target stays H, the switch is not longer.
    c.step(CrossroadSensor::kCamera, Crossroad::kCameraC);
    EXPECT_EQ(c.state().green, kH);
  }
  EXPECT_EQ(c.state().switch_remaining, 0);
  EXPECT_EQ(c.state().cars_passed, 0u);  // four steps, no car passed in either lane
  EXPECT_EQ(lane(c, kV), 0b11u);
  c.step(CrossroadSensor::kCamera, Crossroad::kCameraN);
  EXPECT_EQ(c.state().cars_passed, 1u);  // the fifth step: horizontal passes
  EXPECT_EQ(lane(c, kH), 0u);
  EXPECT_EQ(lane(c, kV), 0b11u);
}

TEST(CrossroadTest, SwitchStepsIsAnOption) {
  CrossroadOptions o;
  o.arrival_v = o.arrival_h = 0.0;
  o.switch_steps = 2;
  Crossroad c(o);
  c.set_state(with_cars(0, 0b1, kV));
  c.step_world(true);
  c.step_world(false);
  EXPECT_EQ(c.state().cars_passed, 0u);
  c.step_world(false);
  EXPECT_EQ(c.state().cars_passed, 1u);
}

TEST(CrossroadTest, OldActionsGreenTheCurrentLaneIsANoOp) {
  Crossroad c = quiet_crossroad();
  c.set_state(with_cars(0, 0, kV));
  c.step(CrossroadSensor::kDistance, Crossroad::kDistanceGV);  // V is green already
  EXPECT_EQ(c.state().switch_remaining, 0);
  EXPECT_EQ(c.state().green, kV);
  c.step(CrossroadSensor::kDistance, Crossroad::kDistanceN);
  EXPECT_EQ(c.state().switch_remaining, 0);
  c.step(CrossroadSensor::kDistance, Crossroad::kDistanceGH);
  EXPECT_EQ(c.state().green, kH);
  EXPECT_EQ(c.state().switch_remaining, 3);
}

TEST(CrossroadTest, EpisodeEndsWhenHundredCarsHavePassed) {
  CrossroadOptions o;
  o.arrival_v = 1.0;
  o.arrival_h = 0.0;
  Crossroad c(o);
  // Green vertical, a car arrives on square 10 every step: the first one reaches square 1 at the
  // end of step 10 and passes in step 11, then one car passes per step.
  uint64_t steps = 0;
  StepResult r;
  do {
    r = c.step(CrossroadSensor::kCamera, Crossroad::kCameraN);
    ++steps;
    if (!r.done) {
      EXPECT_LT(c.state().cars_passed, 100u);
    }
  } while (!r.done);
  EXPECT_FALSE(r.truncated);
  EXPECT_EQ(c.state().cars_passed, 100u);
  EXPECT_EQ(steps, 11u + 99u);
  c.reset();
  EXPECT_FALSE(c.done());
  EXPECT_EQ(c.state().cars_passed, 0u);
  EXPECT_EQ(lane(c, kV), 0u);
}

TEST(CrossroadTest, StarvedEpisodeIsTruncated) {
  CrossroadOptions o;
  o.arrival_v = o.arrival_h = 0.0;
  o.max_steps = 50;
  Crossroad c(o);
  StepResult r;
  for (int i = 0; i < 50; ++i) r = c.step_world(false);
  EXPECT_TRUE(r.done);
  EXPECT_TRUE(r.truncated);
}

TEST(CrossroadTest, ArrivalsAndTurnedAwayCars) {
  CrossroadOptions o;
  o.arrival_v = 1.0;
  o.arrival_h = 1.0;
  Crossroad c(o);
  c.set_state(with_cars(0, 0, kV));
  for (int i = 0; i < 40; ++i) c.step_world(false);
  EXPECT_EQ(lane(c, kH), 1023u);  // the red lane is full
  EXPECT_GT(c.cars_turned_away(), 0u);
  EXPECT_EQ(c.state().cars_passed, 40u - 10u);
}

TEST(CrossroadTest, RewardIsMinusTheCarsOnTheLanes) {
  CrossroadOptions o;
  o.arrival_v = 0.4;
  o.arrival_h = 0.2;
  o.seed = 7;
  Crossroad c(o);
  int switches = 0;
  for (int i = 0; i < 2000 && !c.done(); ++i) {
    const bool change = i % 13 == 0;
    switches += change;
    StepResult r = c.step_world(change);
    EXPECT_LE(r.reward, 0.0);
    EXPECT_EQ(r.reward, -double(std::popcount(lane(c, kV)) + std::popcount(lane(c, kH))));
  }
  EXPECT_GT(switches, 0);
}

TEST(CrossroadTest, DeterministicGivenTheSeed) {
  auto run = [](uint64_t seed) {
    CrossroadOptions o;
    o.seed = seed;
    Crossroad c(o);
    std::vector<double> trace;
    for (int episode = 0; episode < 3; ++episode) {
      c.reset();
      StepResult r;
      int i = 0;
      do {
        r = c.step(CrossroadSensor::kCamera, i++ % 7 == 0 ? 0 : 1);
        trace.push_back(double(r.state));
        trace.push_back(r.reward);
      } while (!r.done);
    }
    return trace;
  };
  EXPECT_EQ(run(42), run(42));
  EXPECT_NE(run(42), run(43));
  // reseed() restarts the stream.
  CrossroadOptions o;
  o.seed = 5;
  Crossroad a(o), b(o);
  for (int i = 0; i < 100; ++i) a.step_world(false);
  a.reseed(5);
  a.reset();
  for (int i = 0; i < 100; ++i) EXPECT_EQ(a.step_world(false).state, b.step_world(false).state);
}

Schema bundled(const char* file) {
  return Schema::load_file(std::string(QMIGRATE_SOURCE_DIR) + "/schemas/" + file);
}

TEST(CrossroadTest, EncodingsMatchTheBundledSchemas) {
  const Schema old_schema = bundled("crossroad-1.json");
  const Schema new_schema = bundled("crossroad-2.json");
  ASSERT_EQ(old_schema.state_count(), Crossroad::state_count(CrossroadSensor::kDistance));
  ASSERT_EQ(old_schema.action_count(), Crossroad::action_count(CrossroadSensor::kDistance));
  ASSERT_EQ(new_schema.state_count(), Crossroad::state_count(CrossroadSensor::kCamera));
  ASSERT_EQ(new_schema.action_count(), Crossroad::action_count(CrossroadSensor::kCamera));
  for (uint64_t v = 0; v <= 5; ++v)
    for (uint64_t h = 0; h <= 5; ++h)
      for (Lane g : {kV, kH}) {
        const uint64_t digits[] = {v, h, uint64_t(g)};
        EXPECT_EQ(Crossroad::distance_state(v, h, g), old_schema.encode_state(digits));
      }
  for (uint64_t v : {0u, 1u, 17u, 512u, 1023u})
    for (uint64_t h : {0u, 3u, 1000u, 1023u})
      for (Lane g : {kV, kH}) {
        const uint64_t digits[] = {v, h, uint64_t(g)};
        EXPECT_EQ(Crossroad::camera_state(v, h, g), new_schema.encode_state(digits));
      }
  EXPECT_EQ(
      old_schema.format_pair(Crossroad::distance_state(0, 0, kV) * 3 + Crossroad::kDistanceGV),
      "dist_v=0,dist_h=0,green=V,cmd=GV");
  EXPECT_EQ(old_schema.features()[3].value_text(Crossroad::kDistanceGH), "GH");
  EXPECT_EQ(old_schema.features()[3].value_text(Crossroad::kDistanceN), "N");
  EXPECT_EQ(new_schema.features()[3].value_text(Crossroad::kCameraC), "C");
  EXPECT_EQ(new_schema.features()[3].value_text(Crossroad::kCameraN), "N");
}

// The two sensors observe the same world: the bundled relation's dist = lowest_bit(occ & 31),
// the same green, and (through is_change) the same meaning of the actions.
TEST(CrossroadTest, SensorsAgreeThroughTheBundledRelation) {
  const Schema old_schema = bundled("crossroad-1.json");
  const Schema new_schema = bundled("crossroad-2.json");
  auto lowest_bit = [](uint64_t x) { return x == 0 ? 0 : uint64_t(std::countr_zero(x)) + 1; };
  CrossroadOptions o;
  o.arrival_v = 0.5;
  o.arrival_h = 0.3;
  o.seed = 11;
  Crossroad c(o);
  std::vector<uint64_t> old_digits(3), new_digits(3);
  for (int i = 0; i < 5000; ++i) {
    if (c.done()) c.reset();
    c.step_world(i % 9 == 0);
    old_schema.decode_state(c.observe(CrossroadSensor::kDistance), old_digits);
    new_schema.decode_state(c.observe(CrossroadSensor::kCamera), new_digits);
    ASSERT_EQ(old_digits[0], lowest_bit(new_digits[0] & 31));
    ASSERT_EQ(old_digits[1], lowest_bit(new_digits[1] & 31));
    ASSERT_EQ(old_digits[2], new_digits[2]);
    ASSERT_EQ(new_digits[0], lane(c, kV) & 1023);
  }
  // Relation rule for cmd: C with V green <-> GH, C with H green <-> GV, N <-> N or the
  // lane's own G.
  for (Lane g : {kV, kH}) {
    const uint64_t other_g = g == kV ? Crossroad::kDistanceGH : Crossroad::kDistanceGV;
    const uint64_t same_g = g == kV ? Crossroad::kDistanceGV : Crossroad::kDistanceGH;
    EXPECT_TRUE(Crossroad::is_change(CrossroadSensor::kCamera, Crossroad::kCameraC, g));
    EXPECT_TRUE(Crossroad::is_change(CrossroadSensor::kDistance, other_g, g));
    EXPECT_FALSE(Crossroad::is_change(CrossroadSensor::kCamera, Crossroad::kCameraN, g));
    EXPECT_FALSE(Crossroad::is_change(CrossroadSensor::kDistance, same_g, g));
    EXPECT_FALSE(Crossroad::is_change(CrossroadSensor::kDistance, Crossroad::kDistanceN, g));
  }
}

// Corresponding actions of the two views drive identical worlds.
TEST(CrossroadTest, OldAndNewActionsDriveTheSameWorld) {
  CrossroadOptions o;
  o.seed = 3;
  Crossroad old_view(o), new_view(o);
  for (int i = 0; i < 3000; ++i) {
    if (old_view.done()) {
      old_view.reset();
      new_view.reset();
    }
    const bool change = (i * 7919) % 11 == 0;
    const Lane g = new_view.state().green;
    const uint64_t old_action =
        change ? (g == kV ? Crossroad::kDistanceGH : Crossroad::kDistanceGV)
               : (i % 2 ? Crossroad::kDistanceN
                        : (g == kV ? Crossroad::kDistanceGV : Crossroad::kDistanceGH));
    const StepResult a = old_view.step(CrossroadSensor::kDistance, old_action);
    const StepResult b =
        new_view.step(CrossroadSensor::kCamera, change ? Crossroad::kCameraC : Crossroad::kCameraN);
    ASSERT_EQ(a.reward, b.reward);
    ASSERT_EQ(a.done, b.done);
    ASSERT_EQ(old_view.state().occupancy[0], new_view.state().occupancy[0]);
    ASSERT_EQ(old_view.state().occupancy[1], new_view.state().occupancy[1]);
  }
}

}  // namespace
}  // namespace qmigrate::sim
