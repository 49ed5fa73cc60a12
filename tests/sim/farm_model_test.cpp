// The farm's tabular model: it agrees with the simulator, and value iteration on it gives the
// three robots the same optimal values through the homomorphisms of Example 11 (Theorem 9,
// Corollary 10: context transferable tasks share their optimal Q-values).
#include <vector>

#include <gtest/gtest.h>

#include "qmigrate/sim/farm.h"
#include "sim/farm_helpers.h"

namespace qmigrate::sim {
namespace {

using testing::small_farm_options;

using testing::optimal_q;

TEST(FarmModelTest, TransitionsAgreeWithTheSimulator) {
  const FarmOptions o = small_farm_options(5);
  const Farm model(o);
  for (Robot robot : {Robot::k1, Robot::k2, Robot::k3}) {
    uint64_t checked = 0;
    for (uint64_t s = 0; s < model.state_count(robot); ++s) {
      const auto from = model.decode(robot, s);
      if (!from) {
        const Transition t = model.transition(robot, s, 0);
        EXPECT_TRUE(t.terminal);
        EXPECT_EQ(t.reward, 0.0);
        continue;
      }
      for (uint64_t a = 0; a < Farm::action_count(robot); ++a) {
        Farm sim(o);
        sim.set_state(*from);
        const StepResult r = sim.step(robot, a);
        const Transition t = model.transition(robot, s, a);
        ASSERT_EQ(t.probability, 1.0);
        ASSERT_EQ(t.next_state, r.state);
        ASSERT_EQ(t.reward, r.reward);
        ASSERT_EQ(t.terminal, r.done);
        ++checked;
      }
    }
    EXPECT_GT(checked, 0u);
  }
}

TEST(FarmModelTest, RobotsShareTheOptimalValuesOfTheAbstractMdp) {
  const Farm farm(small_farm_options(5));
  const std::vector<double> q1 = optimal_q(farm, Robot::k1);
  const std::vector<double> q2 = optimal_q(farm, Robot::k2);
  const std::vector<double> q3 = optimal_q(farm, Robot::k3);
  // A delivery is worth something from everywhere: the values are not trivially equal.
  double best = -1e300, worst = 1e300;
  for (double q : q1) best = std::max(best, q), worst = std::min(worst, q);
  EXPECT_EQ(best, 100.0);  // D with the right crop on its goal
  EXPECT_LT(worst, 50.0);  // a penalty far from a bed and a goal

  const auto abstract_q = [&](const FarmState& s, FarmAction a) {
    return q1[farm.encode(Robot::k1, s) * 7 + uint64_t(a)];
  };
  uint64_t pairs = 0;
  for (Robot robot : {Robot::k2, Robot::k3}) {
    const std::vector<double>& q = robot == Robot::k2 ? q2 : q3;
    for (uint64_t s = 0; s < farm.state_count(robot); ++s) {
      const auto state = farm.decode(robot, s);
      if (!state) continue;
      for (uint64_t a = 0; a < 9; ++a) {
        const FarmAction h = world_action(robot, state->heading, a).action;
        ASSERT_NEAR(q[s * 9 + a], abstract_q(*state, h), 1e-9)
            << "robot " << int(robot) << " state " << s << " action " << a;
        ++pairs;
      }
    }
  }
  EXPECT_EQ(pairs, 25u * 4 * 4 * 9 + 25u * 4 * 5 * 9);  // robot 2: 4 readings c, robot 3: 5 k
  // Robot 1 cannot tell a green from a yellow watermelon apart in value either.
  for (int y = 1; y <= 5; ++y)
    for (int x = 1; x <= 5; ++x)
      for (uint64_t a = 0; a < 7; ++a) {
        FarmState green, yellow;
        green.position = yellow.position = {x, y};
        green.load = Load::kGreenWatermelon;
        yellow.load = Load::kYellowWatermelon;
        ASSERT_DOUBLE_EQ(abstract_q(green, FarmAction(a)), abstract_q(yellow, FarmAction(a)));
      }
}

}  // namespace
}  // namespace qmigrate::sim
