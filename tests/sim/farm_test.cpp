// Dynamics of the farm harvesting robots (paper Example 11, Figure 1, Table 1, Section 7.1).
#include "qmigrate/sim/farm.h"

#include <random>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "qmigrate/error.h"
#include "qmigrate/schema.h"
#include "sim/farm_helpers.h"

namespace qmigrate::sim {
namespace {

using testing::small_farm_options;

constexpr uint64_t A(FarmAction a) { return uint64_t(a); }
constexpr uint64_t R(RelativeAction a) { return uint64_t(a); }

FarmOptions open_farm_options() {  // no puddles
  FarmOptions o = small_farm_options();
  o.puddle_density = 0.0;
  return o;
}

// The first cell of a kind, scanning rows.
Position find(const Farm& farm, Cell kind) {
  for (int y = 1; y <= farm.size(); ++y)
    for (int x = 1; x <= farm.size(); ++x)
      if (farm.cell({x, y}) == kind) return {x, y};
  ADD_FAILURE() << "no cell of kind " << int(kind);
  return {};
}

void place(Farm& farm, Position p, Heading h = Heading::kNorth, Load load = Load::kNone) {
  FarmState s;
  s.position = p;
  s.heading = h;
  s.load = load;
  farm.set_state(s);
}

TEST(FarmTest, RejectsBadOptions) {
  auto with = [](auto change) {
    FarmOptions o;
    change(o);
    return o;
  };
  EXPECT_THROW(Farm(with([](auto& o) { o.size = 2; })), Error);
  EXPECT_THROW(Farm(with([](auto& o) { o.size = 201; })), Error);
  EXPECT_THROW(Farm(with([](auto& o) { o.crops_per_kind = 0; })), Error);
  EXPECT_THROW(Farm(with([](auto& o) { o.size = 3, o.crops_per_kind = 2; })), Error);
  EXPECT_THROW(Farm(with([](auto& o) { o.puddle_density = -0.5; })), Error);
  EXPECT_THROW(Farm(with([](auto& o) { o.puddle_density = 1.0; })), Error);
  EXPECT_NO_THROW(Farm(with([](auto& o) { o.size = 3, o.crops_per_kind = 1; })));
  FarmState off_grid;
  off_grid.position = {0, 1};
  Farm farm;
  EXPECT_THROW(farm.set_state(off_grid), Error);
}

TEST(FarmTest, LayoutHasGoalsBedsAndPuddlesFromTheLayoutSeed) {
  const Farm farm;  // the experiment's 50x50 farm
  EXPECT_EQ(farm.goal(Crop::kTomato), (Position{1, 50}));
  EXPECT_EQ(farm.goal(Crop::kCucumber), (Position{50, 50}));
  EXPECT_EQ(farm.goal(Crop::kWatermelon), (Position{50, 1}));
  EXPECT_EQ(farm.cell({1, 50}), Cell::kGoalTomato);
  EXPECT_EQ(farm.cell({50, 50}), Cell::kGoalCucumber);
  EXPECT_EQ(farm.cell({50, 1}), Cell::kGoalWatermelon);
  std::vector<int> count(9);
  for (int y = 1; y <= 50; ++y)
    for (int x = 1; x <= 50; ++x) ++count[size_t(farm.cell({x, y}))];
  EXPECT_EQ(count[size_t(Cell::kTomato)], 10);
  EXPECT_EQ(count[size_t(Cell::kCucumber)], 10);
  EXPECT_EQ(count[size_t(Cell::kGreenWatermelon)], 5);
  EXPECT_EQ(count[size_t(Cell::kYellowWatermelon)], 5);
  EXPECT_EQ(count[size_t(Cell::kPuddle)], 247);  // 10% of 2500 - 3 - 30
  EXPECT_EQ(farm.state_count(Robot::k1), 2500u * 5);
  EXPECT_EQ(farm.state_count(Robot::k2), 2500u * 16);
  EXPECT_EQ(farm.state_count(Robot::k3), 99u * 99 * 20);
  EXPECT_LT(farm.state_count(Robot::k3) * Farm::action_count(Robot::k3), 2'000'000u);

  auto cells = [](const Farm& f) {
    std::vector<Cell> all;
    for (int y = 1; y <= f.size(); ++y)
      for (int x = 1; x <= f.size(); ++x) all.push_back(f.cell({x, y}));
    return all;
  };
  FarmOptions o;
  o.seed = 77;  // another episode seed, the same farm
  EXPECT_EQ(cells(Farm(o)), cells(farm));
  o.layout_seed = 2;
  EXPECT_NE(cells(Farm(o)), cells(farm));
}

TEST(FarmTest, ResetStartsOnSoilWithAnEmptyGripperFromTheSeed) {
  Farm a(small_farm_options()), b(small_farm_options());
  std::set<std::pair<int, int>> starts;
  for (int i = 0; i < 50; ++i) {
    a.reset();
    b.reset();
    EXPECT_EQ(a.cell(a.state().position), Cell::kSoil);
    EXPECT_EQ(a.state().load, Load::kNone);
    EXPECT_EQ(a.state().steps, 0u);
    EXPECT_EQ(a.state().position, b.state().position);
    EXPECT_EQ(a.state().heading, b.state().heading);
    starts.insert({a.state().position.x, a.state().position.y});
  }
  EXPECT_GT(starts.size(), 5u);
}

TEST(FarmTest, AbsoluteMovesAndWalls) {
  Farm farm(open_farm_options());
  place(farm, {3, 3});
  StepResult r = farm.step(Robot::k1, A(FarmAction::kNorth));
  EXPECT_EQ(farm.state().position, (Position{3, 4}));
  EXPECT_EQ(r.reward, -1.0);
  EXPECT_FALSE(r.done);
  farm.step(Robot::k1, A(FarmAction::kEast));
  EXPECT_EQ(farm.state().position, (Position{4, 4}));
  farm.step(Robot::k1, A(FarmAction::kSouth));
  EXPECT_EQ(farm.state().position, (Position{4, 3}));
  farm.step(Robot::k1, A(FarmAction::kWest));
  EXPECT_EQ(farm.state().position, (Position{3, 3}));
  r = farm.step(Robot::k1, A(FarmAction::kNothing));
  EXPECT_EQ(farm.state().position, (Position{3, 3}));
  EXPECT_EQ(r.reward, -1.0);
  EXPECT_EQ(farm.state().steps, 5u);
  // Walls: the robot stays, an ordinary step.
  place(farm, {1, 1});
  for (FarmAction a : {FarmAction::kWest, FarmAction::kSouth}) {
    r = farm.step(Robot::k1, A(a));
    EXPECT_EQ(farm.state().position, (Position{1, 1}));
    EXPECT_EQ(r.reward, -1.0);
  }
  place(farm, {6, 6});
  for (FarmAction a : {FarmAction::kEast, FarmAction::kNorth}) {
    farm.step(Robot::k1, A(a));
    EXPECT_EQ(farm.state().position, (Position{6, 6}));
  }
}

TEST(FarmTest, EnteringAPuddleCostsTen) {
  Farm farm(small_farm_options());
  // A puddle with a non-puddle neighbour to the west or east.
  for (int y = 1; y <= farm.size(); ++y)
    for (int x = 2; x <= farm.size(); ++x) {
      if (farm.cell({x, y}) != Cell::kPuddle || farm.cell({x - 1, y}) == Cell::kPuddle) continue;
      place(farm, {x - 1, y});
      StepResult r = farm.step(Robot::k1, A(FarmAction::kEast));
      EXPECT_EQ(farm.state().position, (Position{x, y}));
      EXPECT_EQ(r.reward, -10.0);
      r = farm.step(Robot::k1, A(FarmAction::kNothing));  // staying is not entering
      EXPECT_EQ(r.reward, -1.0);
      r = farm.step(Robot::k1, A(FarmAction::kWest));  // leaving
      EXPECT_EQ(r.reward, -1.0);
      return;
    }
  FAIL() << "no puddle found";
}

TEST(FarmTest, PickupAndDropoff) {
  Farm farm(open_farm_options());
  const Position bed = find(farm, Cell::kCucumber);
  // A wrong pickup: nothing to pick up here.
  place(farm, find(farm, Cell::kSoil));
  EXPECT_EQ(farm.step(Robot::k1, A(FarmAction::kPickup)).reward, -10.0);
  EXPECT_EQ(farm.state().load, Load::kNone);
  // A wrong dropoff: nothing in the gripper.
  EXPECT_EQ(farm.step(Robot::k1, A(FarmAction::kDropoff)).reward, -10.0);
  // The right pickup, then a second one with full hands.
  place(farm, bed);
  StepResult r = farm.step(Robot::k1, A(FarmAction::kPickup));
  EXPECT_EQ(r.reward, -1.0);
  EXPECT_EQ(farm.state().load, Load::kCucumber);
  EXPECT_EQ(farm.step(Robot::k1, A(FarmAction::kPickup)).reward, -10.0);
  EXPECT_EQ(farm.state().load, Load::kCucumber);
  // A dropoff on the wrong goal keeps the crop; on soil too.
  EXPECT_EQ(farm.step(Robot::k1, A(FarmAction::kDropoff)).reward, -10.0);
  place(farm, farm.goal(Crop::kTomato), Heading::kNorth, Load::kCucumber);
  r = farm.step(Robot::k1, A(FarmAction::kDropoff));
  EXPECT_EQ(r.reward, -10.0);
  EXPECT_FALSE(r.done);
  EXPECT_EQ(farm.state().load, Load::kCucumber);
  // The right goal: +100, the episode ends.
  place(farm, farm.goal(Crop::kCucumber), Heading::kNorth, Load::kCucumber);
  r = farm.step(Robot::k1, A(FarmAction::kDropoff));
  EXPECT_EQ(r.reward, 100.0);
  EXPECT_TRUE(r.done);
  EXPECT_FALSE(r.truncated);
  EXPECT_TRUE(farm.done());
  EXPECT_EQ(farm.state().load, Load::kNone);
  // Both watermelon colours belong to G3.
  for (Load melon : {Load::kGreenWatermelon, Load::kYellowWatermelon}) {
    place(farm, farm.goal(Crop::kWatermelon), Heading::kEast, melon);
    EXPECT_EQ(farm.step(Robot::k2, R(RelativeAction::kDropoff)).reward, 100.0);
  }
}

TEST(FarmTest, BedsYieldTheirCrop) {
  Farm farm(open_farm_options());
  const std::pair<Cell, Load> beds[] = {{Cell::kTomato, Load::kTomato},
                                        {Cell::kCucumber, Load::kCucumber},
                                        {Cell::kGreenWatermelon, Load::kGreenWatermelon},
                                        {Cell::kYellowWatermelon, Load::kYellowWatermelon}};
  for (auto [cell, load] : beds) {
    place(farm, find(farm, cell));
    farm.step(Robot::k3, R(RelativeAction::kPickup));
    EXPECT_EQ(farm.state().load, load);
    // The bed still yields (for the next episode).
    EXPECT_EQ(farm.cell(farm.state().position), cell);
  }
}

TEST(FarmTest, EpisodeIsTruncatedAfterMaxSteps) {
  FarmOptions o = open_farm_options();
  o.max_steps = 3;
  Farm farm(o);
  EXPECT_FALSE(farm.step(Robot::k2, R(RelativeAction::kLeft)).done);
  EXPECT_FALSE(farm.step(Robot::k2, R(RelativeAction::kLeft)).done);
  const StepResult r = farm.step(Robot::k2, R(RelativeAction::kLeft));
  EXPECT_TRUE(r.done);
  EXPECT_TRUE(r.truncated);
}

TEST(FarmTest, RelativeMovesFollowTheCompass) {
  struct Case {
    Heading heading;
    RelativeAction action;
    Heading heading_after;
    Position to;  // from (3, 3)
  };
  using H = Heading;
  using RA = RelativeAction;
  const Case cases[] = {
      {H::kNorth, RA::kForward, H::kNorth, {3, 4}},
      {H::kNorth, RA::kBackward, H::kNorth, {3, 2}},
      {H::kNorth, RA::kLeft, H::kWest, {3, 3}},
      {H::kNorth, RA::kRight, H::kEast, {3, 3}},
      {H::kNorth, RA::kLeftForward, H::kWest, {2, 3}},
      {H::kNorth, RA::kRightForward, H::kEast, {4, 3}},
      {H::kSouth, RA::kForward, H::kSouth, {3, 2}},
      {H::kSouth, RA::kLeftForward, H::kEast, {4, 3}},  // paper eq. (7): (S, LF) -> E
      {H::kSouth, RA::kRightForward, H::kWest, {2, 3}},
      {H::kEast, RA::kBackward, H::kEast, {2, 3}},
      {H::kEast, RA::kLeftForward, H::kNorth, {3, 4}},
      {H::kWest, RA::kForward, H::kWest, {2, 3}},  // paper eq. (7): (W, F) -> W
      {H::kWest, RA::kRightForward, H::kNorth, {3, 4}},
      {H::kWest, RA::kNothing, H::kWest, {3, 3}},
  };
  for (Robot robot : {Robot::k2, Robot::k3}) {
    for (const Case& c : cases) {
      Farm farm(open_farm_options());
      place(farm, {3, 3}, c.heading);
      const StepResult r = farm.step(robot, R(c.action));
      EXPECT_EQ(farm.state().position, c.to) << int(c.heading) << " " << int(c.action);
      EXPECT_EQ(farm.state().heading, c.heading_after) << int(c.heading) << " " << int(c.action);
      EXPECT_EQ(r.reward, -1.0);
    }
  }
}

// Every relative action from every heading moves like robot 1's corresponding absolute move.
TEST(FarmTest, RelativeMovesEqualAbsoluteMoves) {
  const Farm reference(small_farm_options());
  for (int y = 1; y <= reference.size(); ++y)
    for (int x = 1; x <= reference.size(); ++x)
      for (uint8_t h = 0; h < 4; ++h)
        for (uint64_t a = 0; a < 9; ++a) {
          Farm robot1(small_farm_options()), robot2(small_farm_options());
          place(robot1, {x, y}, Heading(h));
          place(robot2, {x, y}, Heading(h));
          const StepResult r2 = robot2.step(Robot::k2, a);
          const StepResult r1 = robot1.step(Robot::k1, testing::abstract_action(a, Heading(h)));
          ASSERT_EQ(robot1.state().position, robot2.state().position);
          ASSERT_EQ(r1.reward, r2.reward);
        }
}

// The homomorphism in practice: the three robots, each on its own copy of the same world,
// driven by corresponding actions, see the same rewards, ends and abstract states.
TEST(FarmTest, ThreeRobotsInLockStep) {
  FarmOptions o = small_farm_options();
  o.max_steps = 200;
  Farm farms[3] = {Farm(o), Farm(o), Farm(o)};
  std::mt19937_64 rng(5);
  int deliveries = 0, penalties = 0;
  for (int step = 0; step < 20000; ++step) {
    if (farms[0].done()) {
      for (Farm& f : farms) f.reset();
    }
    // Random abstract actions; robots 2 and 3 sometimes do 0 by turning (each its own way).
    const auto abstract = FarmAction(rng() % 7);
    const bool turn = rng() % 5 == 0;
    StepResult results[3];
    results[0] = farms[0].step(Robot::k1, A(abstract));
    for (int r = 1; r < 3; ++r) {
      const Heading h = farms[r].state().heading;
      const uint64_t action = turn && abstract == FarmAction::kNothing
                                  ? R(rng() % 2 ? RelativeAction::kLeft : RelativeAction::kRight)
                                  : testing::relative_action(abstract, h);
      results[r] = farms[r].step(Robot(r + 1), action);
    }
    for (int r = 0; r < 3; ++r) {
      ASSERT_EQ(results[r].reward, results[0].reward) << "robot " << r + 1 << " step " << step;
      ASSERT_EQ(results[r].done, results[0].done);
      ASSERT_EQ(testing::abstract_state(farms[r], Robot(r + 1), results[r].state),
                testing::abstract_state(farms[0], Robot::k1, results[0].state));
      ASSERT_EQ(farms[r].state().position, farms[0].state().position);
    }
    deliveries += results[0].reward == 100.0;
    penalties += results[0].reward == -10.0;
  }
  EXPECT_GT(penalties, 0);
  EXPECT_GT(deliveries, 0);
}

// Table 1 through each robot's sensor, decoded with the robot's schema.
TEST(FarmTest, SensorReadingsOfTableOne) {
  Farm farm(small_farm_options());
  const Schema schemas[3] = {Schema::from_json(farm.schema_json(Robot::k1), "robot1"),
                             Schema::from_json(farm.schema_json(Robot::k2), "robot2"),
                             Schema::from_json(farm.schema_json(Robot::k3), "robot3")};
  struct Reading {
    Load load;
    const char* color_weight;
    const char* camera;
  };
  const Reading table[] = {{Load::kTomato, "RL", "SG"},
                           {Load::kCucumber, "GL", "T"},
                           {Load::kGreenWatermelon, "GH", "BG"},
                           {Load::kYellowWatermelon, "YH", "BG"},
                           {Load::kNone, "0", "0"}};
  for (const Reading& t : table) {
    place(farm, {2, 5}, Heading::kEast, t.load);
    EXPECT_EQ(schemas[0].format_state(farm.observe(Robot::k1)),
              std::string("x=2,y=5,k=") + t.color_weight);
    EXPECT_EQ(schemas[1].format_state(farm.observe(Robot::k2)),
              std::string("x=2,y=5,d=E,c=") + t.camera);
    // b1 = x + y = 7, b2 = size + 1 - x + y = 10.
    EXPECT_EQ(schemas[2].format_state(farm.observe(Robot::k3)),
              std::string("b1=7,b2=10,d=E,k=") + t.color_weight);
  }
}

// Every robot's observation index decodes with its schema to the world's features.
TEST(FarmTest, ObservationsDecodeWithTheSchemas) {
  for (int size : {3, 6, 50}) {
    FarmOptions o = small_farm_options(size);
    o.crops_per_kind = 1;
    Farm farm(o);
    const Schema s1 = Schema::from_json(farm.schema_json(Robot::k1), "robot1");
    const Schema s2 = Schema::from_json(farm.schema_json(Robot::k2), "robot2");
    const Schema s3 = Schema::from_json(farm.schema_json(Robot::k3), "robot3");
    EXPECT_EQ(s1.state_count(), farm.state_count(Robot::k1));
    EXPECT_EQ(s2.state_count(), farm.state_count(Robot::k2));
    EXPECT_EQ(s3.state_count(), farm.state_count(Robot::k3));
    EXPECT_EQ(s1.action_count(), Farm::action_count(Robot::k1));
    EXPECT_EQ(s2.action_count(), Farm::action_count(Robot::k2));
    EXPECT_EQ(s3.action_count(), Farm::action_count(Robot::k3));
    std::vector<uint64_t> d1(3), d2(4), d3(4);
    const char* camera[] = {"SG", "T", "BG", "BG", "0"};
    for (int y = 1; y <= size; y += size > 6 ? 7 : 1)
      for (int x = 1; x <= size; x += size > 6 ? 5 : 1)
        for (uint8_t h = 0; h < 4; ++h)
          for (uint8_t k = 0; k < 5; ++k) {
            place(farm, {x, y}, Heading(h), Load(k));
            s1.decode_state(farm.observe(Robot::k1), d1);
            s2.decode_state(farm.observe(Robot::k2), d2);
            s3.decode_state(farm.observe(Robot::k3), d3);
            EXPECT_EQ(s1.features()[0].value_of(d1[0]), x);
            EXPECT_EQ(s1.features()[1].value_of(d1[1]), y);
            EXPECT_EQ(d1[2], k);
            EXPECT_EQ(s2.features()[0].value_of(d2[0]), x);
            EXPECT_EQ(s2.features()[1].value_of(d2[1]), y);
            EXPECT_EQ(s2.features()[2].value_text(d2[2]), std::string(1, "NSEW"[h]));
            EXPECT_EQ(s2.features()[3].value_text(d2[3]), camera[k]);
            EXPECT_EQ(s3.features()[0].value_of(d3[0]), x + y);
            EXPECT_EQ(s3.features()[1].value_of(d3[1]), size + 1 - x + y);
            EXPECT_EQ(d3[2], h);
            EXPECT_EQ(d3[3], k);
            // decode() inverts encode() up to what the sensor cannot see.
            for (Robot r : {Robot::k1, Robot::k2, Robot::k3}) {
              const auto back = farm.decode(r, farm.observe(r));
              ASSERT_TRUE(back.has_value());
              EXPECT_EQ(back->position, (Position{x, y}));
              EXPECT_EQ(farm.encode(r, *back), farm.observe(r));
            }
          }
  }
}

TEST(FarmTest, BeaconDistancesIdentifyTheCell) {
  const Farm farm(small_farm_options(10));
  EXPECT_EQ(farm.beacon(1), (Position{0, 0}));
  EXPECT_EQ(farm.beacon(2), (Position{11, 0}));
  uint64_t cells = 0;
  for (uint64_t s = 0; s < farm.state_count(Robot::k3); s += 20)
    cells += farm.decode(Robot::k3, s).has_value();
  EXPECT_EQ(cells, 100u);  // exactly one (b1, b2) per cell; the paper's 2 <= b <= 20
}

}  // namespace
}  // namespace qmigrate::sim
