// Value iteration (qmigrate/sim/value_iteration.h) on hand cases and against a plain
// Gauss-Seidel loop, written independently, on a small farm.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "qmigrate/sim/farm.h"
#include "qmigrate/sim/value_iteration.h"

namespace {

using qmigrate::sim::Transition;

// A corridor 0 - 1 - 2 - goal: right costs -1, entering the goal from 2 pays +100 and ends,
// left costs -1 (a wall at 0: stay). The optimal undiscounted return from s is 100 - (2 - s).
TEST(ValueIteration, CorridorHandCase) {
  const auto v =
      qmigrate::sim::optimal_values(3, 2, [](uint64_t s, uint64_t a, std::vector<Transition>& out) {
        if (a == 1 && s == 2) return out.push_back({1.0, 0, 100.0, true});
        out.push_back({1.0, a == 1 ? s + 1 : (s == 0 ? 0 : s - 1), -1.0, false});
      });
  ASSERT_EQ(v.size(), 3u);
  EXPECT_EQ(v[0], 98);
  EXPECT_EQ(v[1], 99);
  EXPECT_EQ(v[2], 100);
}

// One state, one action that ends the episode with +1 with probability 1/2 and otherwise
// returns to the state with 0, discounted by 1/2: V = 1/2 + 1/2 * 1/2 V, so V = 2/3.
TEST(ValueIteration, StochasticDiscountedHandCase) {
  qmigrate::sim::ValueIterationOptions options;
  options.gamma = 0.5;
  options.tolerance = 1e-14;
  const auto v = qmigrate::sim::optimal_values(
      1, 1,
      [](uint64_t, uint64_t, std::vector<Transition>& out) {
        out.push_back({0.5, 0, 1.0, true});
        out.push_back({0.5, 0, 0.0, false});
      },
      options);
  EXPECT_NEAR(v[0], 2.0 / 3.0, 1e-12);
}

// The farm's optimum equals a straightforward Gauss-Seidel value iteration, bit for bit
// (every optimal return is an integer sum of the rewards, so both reach it exactly).
TEST(ValueIteration, FarmMatchesGaussSeidel) {
  qmigrate::sim::FarmOptions options;
  options.size = 8;
  options.crops_per_kind = 2;
  const qmigrate::sim::Farm farm(options);
  for (auto robot : {qmigrate::sim::Robot::k1, qmigrate::sim::Robot::k3}) {
    const uint64_t n = farm.state_count(robot), m = qmigrate::sim::Farm::action_count(robot);
    std::vector<double> expected(n, 0.0);
    for (int sweep = 0; sweep < 100000; ++sweep) {
      double delta = 0;
      for (uint64_t s = 0; s < n; ++s) {
        double best = -1e300;
        for (uint64_t a = 0; a < m; ++a) {
          const Transition t = farm.transition(robot, s, a);
          best = std::max(best, t.reward + (t.terminal ? 0.0 : expected[t.next_state]));
        }
        delta = std::max(delta, std::abs(best - expected[s]));
        expected[s] = best;
      }
      if (delta < 1e-9) break;
    }
    EXPECT_EQ(qmigrate::sim::optimal_values(farm, robot), expected);
  }
}

}  // namespace
