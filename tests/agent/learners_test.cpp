// The learning rules of qmigrate/learners.h: grouping, each update rule's behaviour, the guard,
// proven-tiles' trials, validation, and a bit-identical resume of every rule through the learner
// record.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "agent/learner_rules.h"
#include "common/expect_error.h"
#include "qmigrate/agent.h"
#include "qmigrate/error.h"
#include "qmigrate/keep_best.h"
#include "qmigrate/learners.h"
#include "qmigrate/store.h"
#include "toy.h"

namespace qmigrate {
namespace {

using testing::Chain;
using testing::run_episode;
using testing::TempDir;
using testing_common::kind_of;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

// A migrated start for the 7-cell chain as a coarse old sensor would give it: cells 0-2 saw
// the same old state (L in [-6, -4], R in [-3, -1]), cells 3-5 another (L in [0, 2], R in
// [4, 6]), cell 6 is uncovered. q is the midrange.
QTable migrated_chain(const Chain& env) {
  QTable t = env.zero_table();
  const size_t n = t.q.size();
  t.lo.assign(n, 0.0);
  t.hi.assign(n, 0.0);
  t.sources.assign(n, 1);
  for (uint64_t s = 0; s < 7; ++s) {
    const bool far = s < 3;
    const double lo[2] = {far ? -6.0 : 0.0, far ? -3.0 : 4.0};
    for (uint64_t a = 0; a < 2; ++a) {
      t.lo[s * 2 + a] = lo[a];
      t.hi[s * 2 + a] = lo[a] + 2.0;
      t.q[s * 2 + a] = lo[a] + 1.0;
    }
  }
  for (uint64_t a = 0; a < 2; ++a) {
    t.lo[12 + a] = t.hi[12 + a] = kNaN;
    t.sources[12 + a] = 0;
    t.q[12 + a] = 0.0;
  }
  return t;
}

AgentOptions with_rule(LearningRule rule, uint64_t seed = 1) {
  AgentOptions o;
  o.seed = seed;
  o.learner.rule = rule;
  return o;
}

TEST(LearnerGroups, StatesWithTheSameIntervalsShareAGroupUncoveredOnesDoNot) {
  const Chain env(7);
  uint64_t count = 0;
  const std::vector<uint32_t> g = agent::group_states(migrated_chain(env), count);
  EXPECT_EQ(g, (std::vector<uint32_t>{0, 0, 0, 1, 1, 1, 2}));
  EXPECT_EQ(count, 3u);
  const std::vector<uint32_t> plain = agent::group_states(env.zero_table(), count);
  EXPECT_EQ(plain, (std::vector<uint32_t>{0, 1, 2, 3, 4, 5, 6}));
  EXPECT_EQ(count, 7u);
}

TEST(PriorResidual, OneUpdateMovesTheWholeGroupAndAShrunkResidualOfTheState) {
  const Chain env(7);
  AgentOptions o = with_rule(LearningRule::kPriorResidual);
  o.learner.shrink_visits = 3.0;
  Agent agent = Agent::create(migrated_chain(env), o);
  // Cell 1, action R (start -2), terminal reward 8: target 8.
  agent.learn(1, 1, 8.0, 0, /*terminal=*/true);
  const double prior = -2.0 + 0.1 * (8.0 - -2.0);  // -1
  const double residual = 0.1 * (8.0 - -2.0);      // 1 (relative to the prior before)
  EXPECT_DOUBLE_EQ(agent.q(0, 1), prior);          // same group, not visited: prior only
  EXPECT_DOUBLE_EQ(agent.q(2, 1), prior);
  EXPECT_DOUBLE_EQ(agent.q(1, 1), prior + residual * 1.0 / (1.0 + 3.0));
  EXPECT_DOUBLE_EQ(agent.q(4, 1), 5.0);   // another group: unchanged
  EXPECT_DOUBLE_EQ(agent.q(1, 0), -5.0);  // another action: unchanged
  // The saved table holds the estimates.
  const QTable now = agent.current_table();
  EXPECT_DOUBLE_EQ(now.q[0 * 2 + 1], prior);
  EXPECT_DOUBLE_EQ(now.q[1 * 2 + 1], agent.q(1, 1));
  EXPECT_TRUE(same_bits(now.lo, migrated_chain(env).lo));
}

TEST(PriorResidual, TheBootstrapUsesTheGroupsEstimate) {
  const Chain env(7);
  Agent agent = Agent::create(migrated_chain(env), with_rule(LearningRule::kPriorResidual));
  // From cell 2 by R into cell 3, whose best estimate is its group's R value 5.
  agent.learn(2, 1, -1.0, 3, false);
  const double target = -1.0 + 0.9 * 5.0;
  EXPECT_DOUBLE_EQ(agent.q(0, 1), -2.0 + 0.1 * (target - -2.0));
}

TEST(PriorResidual, ResidualsDominateWithVisits) {
  // Two states of one group with different true values: the prior settles between them and
  // each state's estimate moves to its own value as its visits grow.
  const Chain env(7);
  AgentOptions o = with_rule(LearningRule::kPriorResidual);
  o.learner.shrink_visits = 5.0;
  Agent agent = Agent::create(migrated_chain(env), o);
  for (int i = 0; i < 2000; ++i) {
    agent.learn(0, 1, 10.0, 0, true);
    agent.learn(1, 1, -10.0, 0, true);
  }
  // The prior moves by alpha at every update of the group, so it jitters by about
  // alpha * 20 = 2 around 0; the residuals carry the states' difference of 20.
  EXPECT_NEAR(agent.q(2, 1), 0.0, 2.5);  // the unvisited member sees the prior
  EXPECT_GT(agent.q(0, 1), 8.0);
  EXPECT_LT(agent.q(1, 1), -8.0);
  EXPECT_NEAR(agent.q(0, 1) - agent.q(1, 1), 20.0, 2.5);
}

TEST(HierarchicalRules, OnSingletonGroupsTheyAreQLearning) {
  // A table that is not migrated has nothing to share: each rule must be Q-learning exactly.
  for (LearningRule r :
       {LearningRule::kPriorResidual, LearningRule::kPriorTiles, LearningRule::kGuardedTiles}) {
    Chain env(7, 60);
    Agent plain = Agent::create(env.zero_table(), with_rule(LearningRule::kQLearning, 5));
    Agent rule = Agent::create(env.zero_table(), with_rule(r, 5));
    for (int e = 0; e < 30; ++e) {
      std::vector<uint64_t> x, y;
      run_episode(plain, env, &x);
      run_episode(rule, env, &y);
      ASSERT_EQ(x, y) << to_string(r) << ", episode " << e;
    }
    EXPECT_TRUE(same_bits(rule.current_table().q, plain.table().q)) << to_string(r);
  }
}

// A grid x 0..3, y 0..2 (state = x * 3 + y), actions L, R, migrated from an old sensor that
// saw x only: the states of one x share their intervals (group x), and y is what the new sensor
// adds. q is the midrange x + a.
QTable migrated_grid(int xs = 4, int ys = 3, int group_width = 1) {
  const std::string json =
      R"({"name":"grid","version":1,"state":[{"name":"x","type":"int","min":0,"max":)" +
      std::to_string(xs - 1) + R"(},{"name":"y","type":"int","min":0,"max":)" +
      std::to_string(ys - 1) + R"(}],"action":[{"name":"move","type":"enum","values":["L","R"]}]})";
  QTable t{Schema::from_json(json, "grid.json"), {}, {}, {}, {}};
  const size_t n = t.schema.pair_count();
  t.q.assign(n, 0.0);
  t.lo.assign(n, 0.0);
  t.hi.assign(n, 0.0);
  t.sources.assign(n, 1);
  for (uint64_t p = 0; p < n; ++p) {
    const uint64_t x = p / 2 / static_cast<uint64_t>(ys), a = p % 2;
    const double old = static_cast<double>(x / static_cast<uint64_t>(group_width) + a);
    t.lo[p] = old - 1.0;
    t.hi[p] = old + 1.0;
    t.q[p] = old;
  }
  return t;
}

TEST(PriorTiles, TilesTheFeaturesTheGroupDoesNotDetermine) {
  const QTable t = migrated_grid();
  const detail::RuleState rs = agent::make_rule_state(t, {.rule = LearningRule::kPriorTiles});
  EXPECT_EQ(rs.group_count, 4u);
  EXPECT_EQ(rs.tile_features, (std::vector<uint32_t>{1}));  // y; x is the group's
  EXPECT_EQ(rs.tiles_per_group, 3u);
  EXPECT_EQ(rs.tiles.size(), 4u * 3u * 2u);
}

TEST(PriorTiles, OneUpdateMovesThePriorAndTheStatesTileBySharedSteps) {
  Agent agent = Agent::create(migrated_grid(), with_rule(LearningRule::kPriorTiles));
  // State (x 1, y 2), action R: start 2, terminal reward 8. Two active weights (prior, tile
  // y=2) each move by alpha / 2 * (8 - 2) = 0.3.
  agent.learn(1 * 3 + 2, 1, 8.0, 0, /*terminal=*/true);
  EXPECT_DOUBLE_EQ(agent.q(1 * 3 + 2, 1), 2.0 + 0.6);  // the state: both
  EXPECT_DOUBLE_EQ(agent.q(1 * 3 + 0, 1), 2.0 + 0.3);  // the group's other y: the prior
  EXPECT_DOUBLE_EQ(agent.q(2 * 3 + 2, 1), 3.0);        // another group: its own tiles
  EXPECT_DOUBLE_EQ(agent.q(1 * 3 + 2, 0), 1.0);        // another action
  EXPECT_DOUBLE_EQ(agent.current_table().q[(1 * 3 + 2) * 2 + 1], 2.6);
  EXPECT_DOUBLE_EQ(agent.q_row(1 * 3 + 2)[1], 2.6);
  EXPECT_DOUBLE_EQ(agent.table().q[(1 * 3 + 2) * 2 + 1], 2.0);  // the start stays
}

TEST(PriorTiles, LearnsWhatTheNewFeatureAddsAcrossTheGroup) {
  // Groups of two x values. Reward 1 for R where y == 0, else -1, taught in x 0 only: the tile
  // of y is shared with x 1, so its states, never visited, learn the difference too (tabular
  // learning would leave them at their common start value).
  Agent agent = Agent::create(migrated_grid(4, 3, 2), with_rule(LearningRule::kPriorTiles));
  for (int i = 0; i < 200; ++i)
    for (uint64_t y = 0; y < 3; ++y) agent.learn(0 * 3 + y, 1, y == 0 ? 1.0 : -1.0, 0, true);
  EXPECT_NEAR(agent.q(0 * 3 + 0, 1), 1.0, 1e-2);
  EXPECT_NEAR(agent.q(0 * 3 + 1, 1), -1.0, 1e-2);
  EXPECT_EQ(agent.visits(1 * 3 + 0, 1), 0u);
  EXPECT_NEAR(agent.q(1 * 3 + 0, 1) - agent.q(1 * 3 + 1, 1), 2.0, 1e-2);
  EXPECT_DOUBLE_EQ(agent.q(2 * 3 + 0, 1), 2.0);  // the other group did not move
}

TEST(PriorTiles, TooManyTilesIsInvalid) {
  // 64 x values paired into 32 groups: x and y vary in the groups, 64 + 2 tiles per group and
  // action, 32 * 66 * 2 = 4224 values against at most 4 * 256 pairs.
  const std::string message = testing_common::message_of(
      [] { Agent::create(migrated_grid(64, 2, 2), with_rule(LearningRule::kPriorTiles)); });
  EXPECT_NE(message.find("prior-tiles would need 4224 tile values"), std::string::npos) << message;
}

TEST(GuardedTiles, LearnsPriorTilesEstimatesExactly) {
  Agent tiles = Agent::create(migrated_grid(4, 3, 2), with_rule(LearningRule::kPriorTiles));
  Agent guarded = Agent::create(migrated_grid(4, 3, 2), with_rule(LearningRule::kGuardedTiles));
  for (int i = 0; i < 50; ++i) {
    for (uint64_t s = 0; s < 12; ++s) {
      const double reward = static_cast<double>((s * 7 + static_cast<uint64_t>(i)) % 5) - 2.0;
      tiles.learn(s, i % 2, reward, (s + 3) % 12, s == 11);
      guarded.learn(s, i % 2, reward, (s + 3) % 12, s == 11);
    }
  }
  EXPECT_TRUE(same_bits(guarded.current_table().q, tiles.current_table().q));
  EXPECT_TRUE(same_bits(guarded.table().q, migrated_grid(4, 3, 2).q));  // the start stays
}

// Group x 1 (start L 1, R 2): R earns 10 where y is 1 or 2, L earns 10 where y is 0, the
// other action 0; `rounds` rounds over y.
void teach_refinement(Agent& agent, int rounds) {
  for (int i = 0; i < rounds; ++i) {
    for (uint64_t y = 0; y < 3; ++y) {
      agent.learn(1 * 3 + y, 0, y == 0 ? 10.0 : 0.0, 0, true);
      agent.learn(1 * 3 + y, 1, y == 0 ? 0.0 : 10.0, 0, true);
    }
  }
}

AgentOptions greedy_guarded_tiles(uint32_t min_visits, double z = 2.0) {
  AgentOptions o = with_rule(LearningRule::kGuardedTiles);
  o.policy = Policy::kGreedy;
  o.learner.guard_min_visits = min_visits;
  o.learner.guard_z = z;
  return o;
}

TEST(GuardedTiles, ActsOnTheStartUntilTheRefinementIsConfident) {
  Agent agent = Agent::create(migrated_grid(), greedy_guarded_tiles(100));
  // 90 updates of each action of the group's prior.
  teach_refinement(agent, 30);
  EXPECT_GT(agent.q(1 * 3 + 0, 0), agent.q(1 * 3 + 0, 1));  // estimated: L where y is 0 ...
  EXPECT_EQ(agent.greedy_action(1 * 3 + 0), 1u);            // ... but 90 updates are too few
  teach_refinement(agent, 200);
  EXPECT_EQ(agent.greedy_action(1 * 3 + 0), 0u);  // the tile of y 0 is confident: L
  EXPECT_EQ(agent.greedy_action(1 * 3 + 1), 1u);  // elsewhere the source's R
  EXPECT_EQ(agent.greedy_action(2 * 3 + 0), 1u);  // another group: never updated
  // With a margin no evidence reaches, the start's policy stays.
  Agent strict = Agent::create(migrated_grid(), greedy_guarded_tiles(100, 1e9));
  teach_refinement(strict, 230);
  EXPECT_EQ(strict.greedy_action(1 * 3 + 0), 1u);
}

TEST(GuardedTiles, AGroupWhosePriorLeavesTheSourceKeepsTheSourcesPolicy) {
  // L earns 10 and R 0 in every state of group x 1: the group-level decision changes, which
  // the guard never follows (prior-tiles does).
  Agent agent = Agent::create(migrated_grid(), greedy_guarded_tiles(1));
  AgentOptions o = greedy_guarded_tiles(1);
  o.learner.rule = LearningRule::kPriorTiles;
  Agent tiles = Agent::create(migrated_grid(), o);
  for (int i = 0; i < 100; ++i) {
    for (uint64_t y = 0; y < 3; ++y) {
      for (Agent* a : {&agent, &tiles}) {
        a->learn(1 * 3 + y, 0, 10.0, 0, true);
        a->learn(1 * 3 + y, 1, 0.0, 0, true);
      }
    }
  }
  for (uint64_t y = 0; y < 3; ++y) {
    EXPECT_GT(agent.q(1 * 3 + y, 0), agent.q(1 * 3 + y, 1));
    EXPECT_EQ(agent.greedy_action(1 * 3 + y), 1u) << y;
    EXPECT_EQ(tiles.greedy_action(1 * 3 + y), 0u) << y;
  }
}

TEST(GuardedTiles, NoisyEvidenceDoesNotMoveThePolicy) {
  // Where y is 0, L's rewards alternate +-60 around 10: its estimate is above R's, but the
  // TD errors are too noisy for the guard; without the margin (z = 0) the guard opens.
  const auto teach = [](Agent& agent) {
    for (int i = 0; i < 300; ++i) {
      for (uint64_t y = 0; y < 3; ++y) {
        const double l = y == 0 ? 10.0 + (i % 2 ? 60.0 : -60.0) : 0.0;
        agent.learn(1 * 3 + y, 0, l, 0, true);
        agent.learn(1 * 3 + y, 1, y == 0 ? 0.0 : 10.0, 0, true);
      }
    }
  };
  Agent agent = Agent::create(migrated_grid(), greedy_guarded_tiles(10));
  teach(agent);
  ASSERT_GT(agent.q(1 * 3 + 0, 0), agent.q(1 * 3 + 0, 1));
  EXPECT_EQ(agent.greedy_action(1 * 3 + 0), 1u);
  Agent eager = Agent::create(migrated_grid(), greedy_guarded_tiles(10, 0.0));
  teach(eager);
  EXPECT_EQ(eager.greedy_action(1 * 3 + 0), 0u);
}

TEST(GuardedTiles, SoftmaxFollowsTheActingValues) {
  AgentOptions o = with_rule(LearningRule::kGuardedTiles);
  o.temperature = constant_temperature(1.0);
  Agent agent = Agent::create(migrated_grid(), o);
  agent.learn(1 * 3 + 0, 1, -100.0, 0, true);  // the estimate of R collapses: one update
  const std::vector<double> p = agent.action_probabilities(1 * 3 + 0);
  EXPECT_NEAR(p[1], 1.0 / (1.0 + std::exp(1.0 - 2.0)), 1e-12);  // the start's L 1, R 2
}

TEST(ProvenTiles, LearnsPriorTilesEstimatesExactly) {
  Agent tiles = Agent::create(migrated_grid(4, 3, 2), with_rule(LearningRule::kPriorTiles));
  Agent proven = Agent::create(migrated_grid(4, 3, 2), with_rule(LearningRule::kProvenTiles));
  for (int i = 0; i < 50; ++i) {
    proven.begin_episode();
    for (uint64_t s = 0; s < 12; ++s) {
      const double reward = static_cast<double>((s * 7 + static_cast<uint64_t>(i)) % 5) - 2.0;
      tiles.learn(s, i % 2, reward, (s + 3) % 12, s == 11);
      proven.learn(s, i % 2, reward, (s + 3) % 12, s == 11);
    }
    proven.end_episode();  // trials come and go; the estimates do not depend on them
  }
  EXPECT_TRUE(same_bits(proven.current_table().q, tiles.current_table().q));
  EXPECT_TRUE(same_bits(proven.table().q, migrated_grid(4, 3, 2).q));
}

// The trial protocol on the rule's state: a gap, then alternating champion and challenger
// episodes, and a decision by the returns.
TEST(ProvenTiles, ATrialPromotesAChallengerThatEarnsMore) {
  const QTable start = migrated_grid();
  LearnerOptions o{.rule = LearningRule::kProvenTiles, .trial_episodes = 3, .trial_gap = 2};
  detail::RuleState rs = agent::make_rule_state(start, o);
  std::vector<double> q = start.q;
  const auto row = [&](bool in_episode, uint64_t state) {
    const agent::StepContext c{o, start, 0.1, in_episode};
    const double* r = agent::acting_row(rs, c, state, {});
    return std::vector<double>(r, r + 2);
  };
  const auto estimate = [&](uint64_t state) {
    const double* r = agent::value_row(rs, {o, start, 0.1}, state);
    return std::vector<double>(r, r + 2);
  };
  const auto teach = [&](double l_reward) {  // state (x 1, y 0): L earns l_reward, R 0
    for (int i = 0; i < 100; ++i) {
      ASSERT_TRUE(agent::update(rs, {o, start, 0.1}, q, 1 * 3 + 0, 0, l_reward, 0.1));
      ASSERT_TRUE(agent::update(rs, {o, start, 0.1}, q, 1 * 3 + 0, 1, 0.0, 0.1));
    }
  };
  teach(10.0);
  const std::vector<double> source{1.0, 2.0};  // x 1: L 1, R 2
  ASSERT_GT(estimate(3)[0], estimate(3)[1]);   // the estimates prefer L ...
  EXPECT_EQ(row(false, 3), source);            // ... the agent still acts on the start
  EXPECT_EQ(row(true, 3), source);
  agent::end_episode(rs, o, -1.0);  // the gap: two episodes
  EXPECT_EQ(rs.trial[detail::kTrialRunning], 0.0);
  agent::end_episode(rs, o, -1.0);
  ASSERT_EQ(rs.trial[detail::kTrialRunning], 1.0);
  const std::vector<double> challenger = estimate(3);
  teach(-10.0);  // learning goes on; the challenger is the frozen copy
  ASSERT_LT(estimate(3)[0], estimate(3)[1]);
  const double champion_returns[3] = {0.0, 1.0, 2.0}, challenger_returns[3] = {10.0, 11.0, 12.0};
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(row(true, 3), source) << i;  // even episodes: the champion
    agent::end_episode(rs, o, champion_returns[i]);
    EXPECT_EQ(row(true, 3), challenger) << i;  // odd ones: the challenger
    EXPECT_EQ(row(false, 3), source) << i;     // between episodes always the champion
    agent::end_episode(rs, o, challenger_returns[i]);
  }
  EXPECT_EQ(rs.trial[detail::kTrialRunning], 0.0);
  EXPECT_EQ(rs.trial[detail::kTrialCount], 1.0);
  EXPECT_EQ(rs.trial[detail::kTrialPromotions], 1.0);
  EXPECT_EQ(row(false, 3), challenger);  // the champion now
  EXPECT_EQ(row(true, 3), challenger);
  // The next trial's challenger (the estimates now prefer R) earns no more: it is not
  // promoted, although the values say it is better.
  agent::end_episode(rs, o, 0.0);
  agent::end_episode(rs, o, 0.0);
  for (int i = 0; i < 6; ++i)
    agent::end_episode(rs, o, static_cast<double>(i % 2 == 0 ? i : i - 1));
  EXPECT_EQ(rs.trial[detail::kTrialCount], 2.0);
  EXPECT_EQ(rs.trial[detail::kTrialPromotions], 1.0);
  EXPECT_EQ(row(false, 3), challenger);
}

TEST(ProvenTiles, TheMarginIsGuardZStandardErrorsOfTheDifference) {
  // Champion returns 0, 2 (mean 1, variance 2), challenger 1 + d, 3 + d (mean 2 + d,
  // variance 2): the standard error of the difference is sqrt(2/2 + 2/2) = sqrt(2), so with
  // guard_z 1 a challenger is promoted when 1 + d > sqrt(2).
  const QTable start = migrated_grid();
  for (const double d : {0.40, 0.43}) {
    LearnerOptions o{
        .rule = LearningRule::kProvenTiles, .guard_z = 1.0, .trial_episodes = 2, .trial_gap = 1};
    detail::RuleState rs = agent::make_rule_state(start, o);
    agent::end_episode(rs, o, 0.0);  // the gap
    for (const double r : {0.0, 1.0 + d, 2.0, 3.0 + d}) agent::end_episode(rs, o, r);
    EXPECT_EQ(rs.trial[detail::kTrialPromotions], d > std::sqrt(2.0) - 1.0 ? 1.0 : 0.0) << d;
  }
}

TEST(ProvenTiles, AClearlyWorseChallengerStopsItsTrialEarly) {
  const QTable start = migrated_grid();
  const LearnerOptions o{.rule = LearningRule::kProvenTiles, .trial_episodes = 10, .trial_gap = 1};
  detail::RuleState rs = agent::make_rule_state(start, o);
  agent::end_episode(rs, o, 0.0);  // the gap
  ASSERT_EQ(rs.trial[detail::kTrialRunning], 1.0);
  // Champion 10, 12; challenger 8, 8: worse by 3, within twice the margin, 2 x 2 sqrt(2/2 +
  // 0/2) = 4 (a margin alone would stop it): the trial goes on.
  for (const double r : {10.0, 8.0, 12.0, 8.0}) agent::end_episode(rs, o, r);
  EXPECT_EQ(rs.trial[detail::kTrialRunning], 1.0);
  // Champion 11, challenger 8: still worse by 3, now against 2 x 2 sqrt(1/3) = 2.3: the trial
  // ends, 14 episodes early, without a promotion.
  for (const double r : {11.0, 8.0}) agent::end_episode(rs, o, r);
  EXPECT_EQ(rs.trial[detail::kTrialRunning], 0.0);
  EXPECT_EQ(rs.trial[detail::kTrialCount], 1.0);
  EXPECT_EQ(rs.trial[detail::kTrialPromotions], 0.0);
  agent::end_episode(rs, o, 0.0);  // the next gap, then the next trial
  EXPECT_EQ(rs.trial[detail::kTrialRunning], 1.0);
  EXPECT_EQ(rs.trial[detail::kTrialCount], 2.0);
}

TEST(ProvenTiles, AChallengersEpisodeFarBelowTheChampionsDeepestFinishesOnTheChampion) {
  const QTable start = migrated_grid();
  const LearnerOptions o{.rule = LearningRule::kProvenTiles, .trial_episodes = 5, .trial_gap = 2};
  detail::RuleState rs = agent::make_rule_state(start, o);
  std::vector<double> q = start.q;
  for (int i = 0; i < 100; ++i) {  // the estimates prefer L in state (x 1, y 0), the start R
    ASSERT_TRUE(agent::update(rs, {o, start, 0.1}, q, 3, 0, 10.0, 0.1));
  }
  const auto greedy = [&] {  // in an episode
    const double* r = agent::acting_row(rs, {o, start, 0.1, true}, 3, {});
    return r[0] > r[1] ? 0 : 1;
  };
  // The gap's two episodes: the champion's return so far goes as low as -12 (and ends at -2,
  // a late reward); then the trial's first champion episode.
  for (const double r : {-3.0, -12.0, -2.0}) agent::watch_episode(rs, r);
  agent::end_episode(rs, o, -2.0);
  agent::watch_episode(rs, -10.0);
  agent::end_episode(rs, o, -10.0);
  agent::watch_episode(rs, -11.0);
  agent::end_episode(rs, o, -11.0);
  ASSERT_EQ(greedy(), 0);           // the challenger's episode
  agent::watch_episode(rs, -24.0);  // the floor is twice -12: not below it
  EXPECT_EQ(greedy(), 0);
  agent::watch_episode(rs, -24.5);
  EXPECT_EQ(greedy(), 1);  // cut off: the rest of the episode is the champion's
  agent::end_episode(rs, o, -40.0);
  EXPECT_EQ(rs.trial[detail::kTrialRunning], 0.0);  // and the trial has failed
  EXPECT_EQ(rs.trial[detail::kTrialPromotions], 0.0);
  EXPECT_EQ(rs.trial[detail::kTrialCutOff], 0.0);
  EXPECT_EQ(rs.trial[detail::kTrialDipSeen], 0.0);  // the next gap measures it again
}

TEST(ProvenTiles, AFloorAbovePositiveReturnsIsZero) {
  // Returns that only grow (a reward per step survived): the champion never goes below +1,
  // so a challenger is cut off only below 0.
  const QTable start = migrated_grid();
  const LearnerOptions o{.rule = LearningRule::kProvenTiles, .trial_episodes = 5, .trial_gap = 1};
  detail::RuleState rs = agent::make_rule_state(start, o);
  for (const double r : {1.0, 2.0, 3.0}) agent::watch_episode(rs, r);
  agent::end_episode(rs, o, 3.0);  // the gap; the trial starts
  agent::watch_episode(rs, 1.0);
  agent::end_episode(rs, o, 1.0);  // its first champion episode
  agent::watch_episode(rs, 0.0);   // the challenger's
  EXPECT_EQ(rs.trial[detail::kTrialCutOff], 0.0);
  agent::watch_episode(rs, -0.5);
  EXPECT_EQ(rs.trial[detail::kTrialCutOff], 1.0);
}

// The chain with a start that prefers the wrong way in cells 3-5, by a margin that softmax at
// temperature 1 overrides in a third of the steps: L 5.5 against R 5.
QTable wrong_way_chain(const Chain& env) {
  QTable t = migrated_chain(env);
  for (uint64_t s = 3; s < 6; ++s) t.q[s * 2] = t.q[s * 2 + 1] + 0.5;
  return t;
}

TEST(ProvenTiles, EpisodesDriveTheTrialsAndOnlyBetterReturnsChangeThePolicy) {
  Chain env(7, 40);
  AgentOptions o = with_rule(LearningRule::kProvenTiles, 5);
  o.temperature = constant_temperature(1.0);  // R in cells 3-5 is tried now and then
  o.learner.trial_episodes = 5;
  o.learner.trial_gap = 5;
  Agent agent = Agent::create(wrong_way_chain(env), o);
  AgentOptions strict = o;
  strict.learner.guard_z = 1e9;  // no return difference is enough
  Agent never = Agent::create(wrong_way_chain(env), strict);
  int promoted_at = -1;
  double late = 0.0, late_never = 0.0;
  for (int e = 0; e < 300; ++e) {
    const double r = run_episode(agent, env);
    const double r_never = run_episode(never, env);
    if (e >= 250) {
      late += r / 50.0;
      late_never += r_never / 50.0;
    }
    ASSERT_EQ(never.greedy_action(4), 0u) << e;  // the start's L, for ever
    if (promoted_at < 0 && agent.greedy_action(4) == 1u) promoted_at = e;
  }
  // The estimates learn that L in cells 3-5 leads nowhere, so the first trial's challenger
  // (episodes 5-14 after the gap of 5) arrives more often than the champion and is promoted at
  // the end of that trial, not before.
  EXPECT_EQ(promoted_at, 14);
  EXPECT_GT(late, late_never + 10.0);       // the champion arrives now
  EXPECT_LT(never.q(4, 0), never.q(4, 1));  // where the values alone had said so long ago
}

TEST(LearnerRuntime, SetOptionsToAnotherRuleStartsItFromTheCurrentEstimates) {
  Agent agent = Agent::create(migrated_grid(), with_rule(LearningRule::kPriorTiles));
  agent.learn(1 * 3 + 2, 1, 8.0, 0, true);
  const QTable before = agent.current_table();
  AgentOptions o = agent.options();
  o.learner.rule = LearningRule::kGuarded;
  agent.set_options(o);
  EXPECT_TRUE(same_bits(agent.current_table().q, before.q));
  EXPECT_TRUE(same_bits(agent.table().q, before.q));
  // Guarded starts from these values: the learned and the start rows are the same.
  EXPECT_DOUBLE_EQ(agent.q(1 * 3 + 2, 1), 2.6);
  // Parameters of the same rule keep its state.
  o.learner.guard_z = 1.0;
  agent.learn(0, 1, 5.0, 0, true);
  const double q = agent.q(0, 1);
  agent.set_options(o);
  EXPECT_EQ(agent.q(0, 1), q);
}

TEST(LearnerRuntime, AdoptStartsTheRuleAgainFromTheNewTable) {
  Agent agent = Agent::create(migrated_grid(), with_rule(LearningRule::kPriorTiles));
  agent.learn(1 * 3 + 2, 1, 8.0, 0, true);
  QTable next = migrated_grid();
  for (double& q : next.q) q += 10.0;
  agent.adopt(LoadedTable{"next", next, "", ""});
  EXPECT_TRUE(same_bits(agent.current_table().q, next.q));
  EXPECT_EQ(agent.steps(), 1u);
  agent.learn(1 * 3 + 2, 1, 8.0, 0, true);  // moves from the new start, 12
  EXPECT_DOUBLE_EQ(agent.q(1 * 3 + 2, 1), 12.0 + 0.1 * (8.0 - 12.0));
}

TEST(Guarded, TheGuardComparesOnlyAllowedActions) {
  Agent agent = Agent::create(migrated_grid(), [] {
    AgentOptions o = with_rule(LearningRule::kGuarded);
    o.policy = Policy::kGreedy;
    o.learner.guard_min_visits = 1;
    return o;
  }());
  // In state 0 the start prefers R (1 against 0); L learns to be far better.
  for (int i = 0; i < 20; ++i) agent.learn(0, 0, 50.0, 0, true);
  const uint8_t only_l[] = {1, 0};
  EXPECT_EQ(agent.greedy_action(0, only_l), 0u);
  EXPECT_EQ(agent.greedy_action(0), 1u);  // R was never updated: the guard stays closed
  agent.learn(0, 1, 0.0, 0, true);
  EXPECT_EQ(agent.greedy_action(0), 0u);
}

TEST(Guarded, ActsOnTheStartValuesUntilEveryActionHasEnoughVisits) {
  const Chain env(7);
  AgentOptions o = with_rule(LearningRule::kGuarded);
  o.policy = Policy::kGreedy;
  o.learner.guard_min_visits = 5;
  Agent agent = Agent::create(migrated_chain(env), o);
  // The start says R in cell 4 (5 against 1). Teach L to be far better, R a little worse.
  for (int i = 0; i < 4; ++i) {
    agent.learn(4, 0, 50.0, 0, true);
    agent.learn(4, 1, 0.0, 0, true);
  }
  EXPECT_GT(agent.q(4, 0), agent.q(4, 1));  // learned: L is better ...
  EXPECT_EQ(agent.greedy_action(4), 1u);    // ... but 4 visits are not enough
  agent.learn(4, 0, 50.0, 0, true);
  agent.learn(4, 1, 0.0, 0, true);
  EXPECT_EQ(agent.greedy_action(4), 0u);  // 5 consistent visits each: the guard opens
  EXPECT_EQ(agent.greedy_action(3), 1u);  // the rest of the group still follows the start
}

TEST(Guarded, NoisyEvidenceDoesNotMoveThePolicy) {
  const Chain env(7);
  AgentOptions o = with_rule(LearningRule::kGuarded);
  o.policy = Policy::kGreedy;
  o.learner.guard_min_visits = 5;
  Agent agent = Agent::create(migrated_chain(env), o);
  // L's rewards alternate +-60 around a learned value just above R's: not significant.
  for (int i = 0; i < 40; ++i) {
    agent.learn(4, 0, (i % 2 ? 60.0 : -60.0) + 8.0, 0, true);
    agent.learn(4, 1, 5.0, 0, true);
  }
  ASSERT_NE(agent.q(4, 0), agent.q(4, 1));
  EXPECT_EQ(agent.greedy_action(4), 1u);
  // Without the margin (z = 0) the same evidence is enough whenever L's estimate is higher.
  AgentOptions loose = o;
  loose.learner.guard_z = 0.0;
  Agent eager = Agent::create(migrated_chain(env), loose);
  for (int i = 0; i < 40; ++i) {
    eager.learn(4, 0, (i % 2 ? 60.0 : -60.0) + 8.0, 0, true);
    eager.learn(4, 1, 5.0, 0, true);
  }
  EXPECT_EQ(eager.greedy_action(4), eager.q(4, 0) > eager.q(4, 1) ? 0u : 1u);
}

TEST(Guarded, SoftmaxProbabilitiesFollowTheActingValues) {
  const Chain env(7);
  AgentOptions o = with_rule(LearningRule::kGuarded);
  o.temperature = constant_temperature(1.0);
  Agent agent = Agent::create(migrated_chain(env), o);
  agent.learn(4, 1, -100.0, 0, true);  // learned R collapses, but one visit is not evidence
  const std::vector<double> p = agent.action_probabilities(4);
  EXPECT_NEAR(p[1], 1.0 / (1.0 + std::exp(1.0 - 5.0)), 1e-12);
}

TEST(LearnerOptionsValidation, BadValuesAreInvalid) {
  const Chain env(7);
  AgentOptions o = with_rule(LearningRule::kPriorResidual);
  o.learner.shrink_visits = -1;
  EXPECT_EQ(kind_of([&] { Agent::create(env.zero_table(), o); }), Error::Kind::kInvalid);
  o = with_rule(LearningRule::kGuarded);
  o.learner.guard_min_visits = 0;
  EXPECT_EQ(kind_of([&] { validate(o); }), Error::Kind::kInvalid);
  o.learner.guard_min_visits = 1;
  o.learner.guard_z = std::numeric_limits<double>::infinity();
  EXPECT_EQ(kind_of([&] { validate(o); }), Error::Kind::kInvalid);
  o.learner.guard_z = 1;
  o.learner.rule = static_cast<LearningRule>(9);
  EXPECT_EQ(kind_of([&] { validate(o); }), Error::Kind::kInvalid);
  EXPECT_EQ(parse_learning_rule("guarded"), LearningRule::kGuarded);
  EXPECT_EQ(parse_learning_rule("prior-residual"), LearningRule::kPriorResidual);
  EXPECT_EQ(parse_learning_rule("guarded-tiles"), LearningRule::kGuardedTiles);
  EXPECT_STREQ(to_string(LearningRule::kGuardedTiles), "guarded-tiles");
  o = with_rule(LearningRule::kGuardedTiles);
  o.learner.guard_min_visits = 0;
  EXPECT_EQ(kind_of([&] { validate(o); }), Error::Kind::kInvalid);
  EXPECT_EQ(parse_learning_rule("proven-tiles"), LearningRule::kProvenTiles);
  EXPECT_STREQ(to_string(LearningRule::kProvenTiles), "proven-tiles");
  o = with_rule(LearningRule::kProvenTiles);
  o.learner.trial_episodes = 1;
  EXPECT_EQ(kind_of([&] { validate(o); }), Error::Kind::kInvalid);
  o.learner.trial_episodes = 2;
  o.learner.trial_gap = 0;
  EXPECT_EQ(kind_of([&] { validate(o); }), Error::Kind::kInvalid);
  o.learner.trial_gap = 1;
  EXPECT_NO_THROW(validate(o));
  EXPECT_FALSE(parse_learning_rule("sarsa").has_value());
}

TEST(LearnerRecord, DamagedRuleStateIsReportedNotTrusted) {
  const Chain env(7);
  const LearnerOptions guarded{.rule = LearningRule::kGuarded};
  detail::RuleState rs = agent::make_rule_state(migrated_chain(env), guarded);
  const std::string bytes = agent::encode_rule(guarded, rs);
  EXPECT_NO_THROW(agent::check_rule_layout(bytes, rs, 2));
  EXPECT_THROW(agent::check_rule_layout(bytes.substr(0, bytes.size() - 1), rs, 2), std::string);
  EXPECT_THROW(agent::check_rule_layout(bytes + "x", rs, 2), std::string);
  const detail::RuleState other = agent::make_rule_state(env.zero_table(), guarded);
  EXPECT_THROW(agent::check_rule_layout(bytes, other, 2), std::string);  // 7 groups, not 3
  EXPECT_EQ(agent::decode_rule_options(bytes).rule, LearningRule::kGuarded);
  EXPECT_EQ(agent::decode_rule_options("").rule, LearningRule::kQLearning);  // older records
  // Values the rule never writes.
  EXPECT_NO_THROW(agent::check_rule_values(rs));
  rs.target_var[3] = 1.0;  // pair 3 was never updated
  EXPECT_THROW(agent::check_rule_values(rs), std::string);
  rs.count[3] = 1;
  EXPECT_NO_THROW(agent::check_rule_values(rs));
  rs.target_var[3] = -1.0;
  EXPECT_THROW(agent::check_rule_values(rs), std::string);
  rs.target_var[3] = 0.0;
  rs.start[0] = std::numeric_limits<double>::infinity();
  EXPECT_THROW(agent::check_rule_values(rs), std::string);
}

// A damaged rule array in the store is corruption at restore, and a restore with another rule
// than the saved one starts that rule afresh.
TEST(LearnerRecord, RuleArraysInTheStore) {
  TempDir dir;
  Store store = Store::open(dir.path() / "agent.db", Store::Access::kReadWrite);
  Chain env(7, 40);
  Agent agent = Agent::create(migrated_chain(env), with_rule(LearningRule::kPriorTiles, 3), "s");
  for (int e = 0; e < 5; ++e) run_episode(agent, env);
  agent.save(store, "trained", "learner");
  ASSERT_TRUE(store.get_record("learner#rule_tiles.0").has_value());
  AgentOptions plain = agent.options();
  plain.learner.rule = LearningRule::kQLearning;
  const Agent other = Agent::restore(store, "trained", "learner", plain);
  EXPECT_TRUE(same_bits(other.table().q, agent.current_table().q));  // the saved estimates
  StoredRecord chunk = *store.get_record("learner#rule_tiles.0");
  chunk.bytes[0] = static_cast<std::byte>(static_cast<unsigned>(chunk.bytes[0]) ^ 1u);
  store.put_record("learner#rule_tiles.0", chunk);
  EXPECT_EQ(kind_of([&] { Agent::restore(store, "trained", "learner"); }),
            Error::Kind::kCorruption);
  EXPECT_NO_THROW(Agent::restore(store, "trained", "learner", plain));  // tiles not read
}

// `before` episodes, save, restore, 15 more; against the same episodes uninterrupted.
void check_resume(const AgentOptions& o, const QTable& start, int before = 15) {
  TempDir dir;
  Store store = Store::open(dir.path() / "agent.db", Store::Access::kReadWrite);
  Chain env(7, 40);
  Agent straight = Agent::create(start, o, "start");
  Agent first = Agent::create(start, o, "start");
  for (int e = 0; e < before; ++e) {
    run_episode(straight, env);
    run_episode(first, env);
  }
  first.save(store, "trained", "learner");
  Agent resumed = Agent::restore(store, "trained", "learner");
  EXPECT_EQ(resumed.options().learner.rule, o.learner.rule);
  EXPECT_EQ(resumed.options().learner.shrink_visits, o.learner.shrink_visits);
  EXPECT_EQ(resumed.options().learner.guard_min_visits, o.learner.guard_min_visits);
  for (int e = 0; e < 15; ++e) {
    std::vector<uint64_t> a, b;
    run_episode(straight, env, &a);
    run_episode(resumed, env, &b);
    ASSERT_EQ(a, b) << "episode " << e;
  }
  EXPECT_TRUE(same_bits(resumed.current_table().q, straight.current_table().q));
  for (uint64_t s = 0; s < 7; ++s)
    for (uint64_t a = 0; a < 2; ++a) ASSERT_EQ(resumed.q(s, a), straight.q(s, a));
}

TEST(LearnerRecord, PriorResidualResumesBitIdentically) {
  AgentOptions o = with_rule(LearningRule::kPriorResidual, 11);
  o.learner.shrink_visits = 4.0;
  check_resume(o, migrated_chain(Chain(7)));
}

TEST(LearnerRecord, GuardedResumesBitIdentically) {
  AgentOptions o = with_rule(LearningRule::kGuarded, 12);
  o.learner.guard_min_visits = 3;
  o.temperature = constant_temperature(2.0);
  check_resume(o, migrated_chain(Chain(7)));
}

TEST(LearnerRecord, PriorTilesResumesBitIdentically) {
  check_resume(with_rule(LearningRule::kPriorTiles, 14), migrated_chain(Chain(7)));
}

TEST(LearnerRecord, GuardedTilesResumesBitIdentically) {
  AgentOptions o = with_rule(LearningRule::kGuardedTiles, 15);
  o.learner.guard_min_visits = 2;
  o.learner.guard_z = 0.5;
  o.temperature = constant_temperature(2.0);
  check_resume(o, migrated_chain(Chain(7)));
}

TEST(LearnerRecord, GuardedTilesStateIsCheckedAtRestore) {
  const Chain env(7);
  const LearnerOptions o{.rule = LearningRule::kGuardedTiles};
  detail::RuleState rs = agent::make_rule_state(migrated_chain(env), o);
  // One count and target statistic per part: 3 groups x 2 actions of prior, 7 cells x 2
  // actions of tiles (the cell varies within the groups).
  EXPECT_EQ(rs.count.size(), rs.prior.size() + rs.tiles.size());
  EXPECT_EQ(rs.target_var.size(), rs.count.size());
  const std::string bytes = agent::encode_rule(o, rs);
  EXPECT_EQ(agent::decode_rule_options(bytes).rule, LearningRule::kGuardedTiles);
  EXPECT_NO_THROW(agent::check_rule_layout(bytes, rs, 2));
  EXPECT_NO_THROW(agent::check_rule_values(rs));
  rs.target_var[rs.prior.size() + 1] = 1.0;  // a tile part never updated
  EXPECT_THROW(agent::check_rule_values(rs), std::string);
}

TEST(LearnerRecord, ProvenTilesResumesBitIdentically) {
  // Trials of 2 + 2 episodes after gaps of 2, saved after 10 to 15 episodes: in gaps, before
  // champion and before challenger episodes, whose values differ from the champion's (the
  // start's wrong way) by more than the temperature.
  AgentOptions o = with_rule(LearningRule::kProvenTiles, 16);
  o.temperature = constant_temperature(1.0);
  o.learner.trial_episodes = 2;
  o.learner.trial_gap = 2;
  for (int before = 10; before <= 15; ++before) {
    SCOPED_TRACE(before);
    check_resume(o, wrong_way_chain(Chain(7)), before);
  }
}

TEST(LearnerRecord, ProvenTilesActsTheSameAfterARestoreInEveryPhase) {
  // After each of episodes 10-15 (gaps, champion and challenger turns of the trials): the
  // restored agent's next episode acts on the same values, state by state, bit for bit.
  AgentOptions o = with_rule(LearningRule::kProvenTiles, 16);
  o.temperature = constant_temperature(1.0);
  o.learner.trial_episodes = 2;
  o.learner.trial_gap = 2;
  TempDir dir;
  Store store = Store::open(dir.path() / "agent.db", Store::Access::kReadWrite);
  Chain env(7, 40);
  Agent agent = Agent::create(wrong_way_chain(env), o, "start");
  for (int e = 0; e < 10; ++e) run_episode(agent, env);
  for (int e = 10; e <= 15; ++e) {
    agent.save(store, "trained", "learner", {.replace = true});
    for (const char* array : {"rule_champion", "rule_challenger", "rule_trial"}) {
      ASSERT_TRUE(store.get_record(std::string("learner#") + array + ".0").has_value()) << array;
    }
    Agent resumed = Agent::restore(store, "trained", "learner");
    Agent original = agent;
    original.begin_episode();
    resumed.begin_episode();
    for (uint64_t s = 0; s < 7; ++s) {
      ASSERT_TRUE(same_bits(original.action_probabilities(s), resumed.action_probabilities(s)))
          << "after episode " << e << ", state " << s;
    }
    run_episode(agent, env);
  }
}

TEST(LearnerRecord, ProvenTilesStateIsCheckedAtRestore) {
  const Chain env(7);
  const LearnerOptions o{.rule = LearningRule::kProvenTiles, .trial_episodes = 7, .trial_gap = 9};
  detail::RuleState rs = agent::make_rule_state(migrated_chain(env), o);
  EXPECT_EQ(rs.champion.size(), rs.prior.size() + rs.tiles.size());
  const std::string bytes = agent::encode_rule(o, rs);
  const LearnerOptions back = agent::decode_rule_options(bytes);
  EXPECT_EQ(back, o);
  EXPECT_NO_THROW(agent::check_rule_layout(bytes, rs, 2));
  // A record of format 1 (no trial options) is still read, with the default trial options.
  std::string v1 = bytes.substr(0, 28) + bytes.substr(36);
  v1[0] = 1;
  EXPECT_EQ(agent::decode_rule_options(v1).rule, LearningRule::kProvenTiles);
  EXPECT_EQ(agent::decode_rule_options(v1).trial_gap, LearnerOptions{}.trial_gap);
  EXPECT_NO_THROW(agent::check_rule_layout(v1, rs, 2));
  EXPECT_NO_THROW(agent::check_rule_values(rs));
  rs.trial[detail::kTrialRunning] = 2.0;
  EXPECT_THROW(agent::check_rule_values(rs), std::string);
  rs.trial[detail::kTrialRunning] = 1.0;
  rs.trial[detail::kTrialPhaseEpisodes] = 0.5;
  EXPECT_THROW(agent::check_rule_values(rs), std::string);
  rs.trial[detail::kTrialPhaseEpisodes] = 3.0;
  rs.trial[detail::kTrialChampionM2] = -1.0;
  EXPECT_THROW(agent::check_rule_values(rs), std::string);
  rs.trial[detail::kTrialChampionM2] = 0.0;
  EXPECT_NO_THROW(agent::check_rule_values(rs));
  rs.challenger[0] = kNaN;
  EXPECT_THROW(agent::check_rule_values(rs), std::string);
}

TEST(LearnerRecord, QLearningResumesBitIdentically) {
  check_resume(with_rule(LearningRule::kQLearning, 13), migrated_chain(Chain(7)));
}

TEST(KeepBest, KeepsTheAgentOfTheBestBlockAndRollsBackToIt) {
  const Chain env(7);
  Agent agent = Agent::create(env.zero_table(), with_rule(LearningRule::kQLearning));
  KeepBest keep(KeepBestOptions{2});
  Agent scratch = agent;
  EXPECT_FALSE(keep.roll_back(scratch));
  // Block 1 (returns -5, -3: mean -4), then the agent learns; block 2 is better (mean 1).
  keep.record(agent, -5);
  keep.record(agent, -3);
  EXPECT_EQ(keep.best_mean(), -4);
  agent.learn(0, 1, 7.0, 1, false);
  keep.record(agent, 0);
  keep.record(agent, 2);
  EXPECT_EQ(keep.best_mean(), 1);
  EXPECT_EQ(keep.best_at_episode(), 4u);
  const double best_q = agent.q(0, 1);
  // Block 3 is worse: the best stays the agent as it was after block 2.
  agent.learn(0, 1, -50.0, 1, false);
  keep.record(agent, -9);
  keep.record(agent, -9);
  EXPECT_EQ(keep.best_mean(), 1);
  ASSERT_TRUE(keep.roll_back(agent));
  EXPECT_EQ(agent.q(0, 1), best_q);
  EXPECT_EQ(agent.steps(), 1u);
}

TEST(KeepBest, BadInputIsAnError) {
  EXPECT_EQ(kind_of([] { KeepBest k(KeepBestOptions{0}); }), Error::Kind::kInvalid);
  const Chain env(7);
  const Agent agent = Agent::create(env.zero_table(), AgentOptions{});
  KeepBest keep;
  EXPECT_EQ(kind_of([&] { keep.record(agent, std::nan("")); }), Error::Kind::kInvalid);
  TempDir dir;
  Store store = Store::open(dir.path() / "k.db", Store::Access::kReadWrite);
  EXPECT_EQ(kind_of([&] { keep.save(store, "best", "r", false); }), Error::Kind::kInvalid);
}

TEST(KeepBest, SaveAndRestoreContinueTheSameWay) {
  Chain env(7, 40);
  const AgentOptions o = with_rule(LearningRule::kPriorResidual, 21);
  Agent agent = Agent::create(migrated_chain(env), o, "start");
  KeepBest keep(KeepBestOptions{3});
  for (int e = 0; e < 10; ++e) keep.record(agent, run_episode(agent, env));  // mid-block
  TempDir dir;
  Store store = Store::open(dir.path() / "k.db", Store::Access::kReadWrite);
  keep.save(store, "best", "agent/best", false);
  EXPECT_EQ(kind_of([&] { keep.save(store, "best2", "agent/best", false); }), Error::Kind::kExists);
  KeepBest back = KeepBest::restore(store, "best", "agent/best");
  EXPECT_EQ(back.episodes(), keep.episodes());
  EXPECT_EQ(back.best_mean(), keep.best_mean());
  EXPECT_EQ(back.best_at_episode(), keep.best_at_episode());
  ASSERT_TRUE(back.best().has_value());
  EXPECT_TRUE(same_bits(back.best()->current_table().q, keep.best()->current_table().q));
  Agent copy = agent;
  for (int e = 0; e < 12; ++e) {
    const double r = run_episode(agent, env);
    keep.record(agent, r);
    run_episode(copy, env);
    back.record(copy, r);
    ASSERT_EQ(back.best_mean(), keep.best_mean());
    ASSERT_EQ(back.best_at_episode(), keep.best_at_episode());
  }
  // A damaged counter record is corruption, not a crash.
  StoredRecord bad = *store.get_record("agent/best.keep_best");
  bad.bytes.resize(3);
  store.put_record("agent/best.keep_best", bad);
  EXPECT_EQ(kind_of([&] { KeepBest::restore(store, "best", "agent/best"); }),
            Error::Kind::kCorruption);
}

}  // namespace
}  // namespace qmigrate
