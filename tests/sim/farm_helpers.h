// Helpers shared by the farm tests.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <vector>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/sim/farm.h"

namespace qmigrate::sim::testing {

// A 6x6 farm with 2 beds per kind and some puddles.
inline FarmOptions small_farm_options(int size = 6) {
  FarmOptions o;
  o.size = size;
  o.crops_per_kind = 2;
  o.puddle_density = 0.25;
  o.layout_seed = 3;
  o.seed = 9;
  o.max_steps = 0;
  return o;
}

// A relative action (robot 2 or 3) that performs the abstract action `a` from `heading`.
// Moves use F, B, LF or RF; 0 uses 0 (L and R also map to 0, see relative_alternatives).
inline uint64_t relative_action(FarmAction a, Heading heading) {
  switch (a) {
    case FarmAction::kNothing:
      return uint64_t(RelativeAction::kNothing);
    case FarmAction::kPickup:
      return uint64_t(RelativeAction::kPickup);
    case FarmAction::kDropoff:
      return uint64_t(RelativeAction::kDropoff);
    default:
      break;
  }
  const auto move = Heading(uint8_t(a));
  if (move == heading) return uint64_t(RelativeAction::kForward);
  if (move == opposite(heading)) return uint64_t(RelativeAction::kBackward);
  if (move == turn_left(heading)) return uint64_t(RelativeAction::kLeftForward);
  return uint64_t(RelativeAction::kRightForward);
}

// The abstract action (robot 1's index) of robot 2's or 3's action from `heading`: the action
// part of the homomorphism h of Example 11.
inline uint64_t abstract_action(uint64_t relative, Heading heading) {
  return uint64_t(world_action(Robot::k2, heading, relative).action);
}

// The abstract state of Example 11, (n, crop) with n = (y - 1) * size + x numbered left to
// right, bottom to top, and crop 0..2 or 3 for nothing; nullopt for no cell.
inline std::optional<std::pair<int, int>> abstract_state(const Farm& farm, Robot robot,
                                                         uint64_t state) {
  const std::optional<FarmState> s = farm.decode(robot, state);
  if (!s) return std::nullopt;
  const int n = (s->position.y - 1) * farm.size() + s->position.x;
  return std::pair<int, int>(n, s->load == Load::kNone ? 3 : int(crop_of(s->load)));
}

// Q* by value iteration on Farm::transition (gamma 0.9, the paper's); q[s * |A| + a].
inline std::vector<double> optimal_q(const Farm& farm, Robot robot, double gamma = 0.9) {
  const uint64_t states = farm.state_count(robot), actions = Farm::action_count(robot);
  std::vector<Transition> model(states * actions);
  for (uint64_t s = 0; s < states; ++s)
    for (uint64_t a = 0; a < actions; ++a) model[s * actions + a] = farm.transition(robot, s, a);
  std::vector<double> v(states, 0.0), q(states * actions, 0.0);
  for (int sweep = 0; sweep < 1000; ++sweep) {
    double change = 0.0;
    for (uint64_t s = 0; s < states; ++s) {
      double best = -1e300;
      for (uint64_t a = 0; a < actions; ++a) {
        const Transition& t = model[s * actions + a];
        const double value = t.reward + (t.terminal ? 0.0 : gamma * v[t.next_state]);
        q[s * actions + a] = value;
        best = std::max(best, value);
      }
      change = std::max(change, std::abs(best - v[s]));
      v[s] = best;
    }
    if (change < 1e-12) break;
  }
  return q;
}

// A 4x4 farm with one bed per kind, the three robots' schemas and the bundled-style relations
// of robots 1 and 2 to robot 3, for the tests of Example 11/12 and Corollary 10.
struct SmallFarmTransfer {
  static constexpr int kSize = 4;
  static FarmOptions options() {
    FarmOptions o = small_farm_options(kSize);
    o.crops_per_kind = 1;
    return o;
  }
  const Farm farm{options()};
  const Schema s1 = Schema::from_json(farm.schema_json(Robot::k1), "robot1");
  const Schema s2 = Schema::from_json(farm.schema_json(Robot::k2), "robot2");
  const Schema s3 = Schema::from_json(farm.schema_json(Robot::k3), "robot3");
  const Relation r13 = Relation::from_json(farm_relation_json(Robot::k1, kSize), "r13", s1, s3);
  const Relation r23 = Relation::from_json(farm_relation_json(Robot::k2, kSize), "r23", s2, s3);
};

}  // namespace qmigrate::sim::testing
