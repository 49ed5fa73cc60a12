// Agent as a deployed controller uses it: checked inputs in every build type, restart rules,
// configuration while running, hot-path accessors.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <string_view>
#include <vector>

#include "common/expect_error.h"
#include "qmigrate/agent.h"
#include "qmigrate/error.h"
#include "qmigrate/store.h"
#include "toy.h"

#include <sqlite3.h>

namespace qmigrate {
namespace {

using testing::Chain;
using ::testing::HasSubstr;
using testing::run_episode;
using testing::TempDir;
using testing_common::failure_of;
using testing_common::kind_of;
using testing_common::message_of;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

using testing::same_bits;

class AgentRuntime : public testing::ChainStoreTest {
 protected:
  Agent fresh(AgentOptions o = {}) { return Agent::create(env_.zero_table(), o, "chain@1-live"); }
};

// --- Checked inputs

TEST_F(AgentRuntime, OutOfRangeStatesAndActionsAreInvalidAndNameTheTable) {
  Agent agent = fresh();
  const uint64_t n = agent.state_count();
  for (uint64_t bad : {n, n * 1000, std::numeric_limits<uint64_t>::max()}) {
    const auto f = failure_of([&] { agent.act(bad); });
    EXPECT_EQ(f.kind, Error::Kind::kInvalid);
    EXPECT_THAT(f.message, HasSubstr("chain@1-live"));
    EXPECT_THAT(f.message, HasSubstr("state " + std::to_string(bad) + " is out of range"));
    EXPECT_EQ(kind_of([&] { agent.greedy_action(bad); }), Error::Kind::kInvalid);
    EXPECT_EQ(kind_of([&] { agent.action_probabilities(bad); }), Error::Kind::kInvalid);
    EXPECT_EQ(kind_of([&] { agent.learn(bad, 0, -1.0, 0, false); }), Error::Kind::kInvalid);
    EXPECT_EQ(kind_of([&] { agent.learn(0, 0, -1.0, bad, false); }), Error::Kind::kInvalid);
    EXPECT_EQ(kind_of([&] { agent.q_row(bad); }), Error::Kind::kInvalid);
    EXPECT_EQ(kind_of([&] { agent.format_state(bad); }), Error::Kind::kInvalid);
  }
  // learn(0, 7, ...) with 2 actions would write into another state's values.
  EXPECT_THAT(message_of([&] { agent.learn(0, 7, -1.0, 1, false); }),
              HasSubstr("action 7 is out of range (the schema chain@1 has 2 actions)"));
  EXPECT_EQ(kind_of([&] { agent.q(0, 2); }), Error::Kind::kInvalid);
  EXPECT_EQ(kind_of([&] { agent.visits(0, 2); }), Error::Kind::kInvalid);
  EXPECT_EQ(kind_of([&] { agent.format_action(2); }), Error::Kind::kInvalid);
  // A terminal step does not use its next state, so any value is accepted there.
  EXPECT_NO_THROW(agent.learn(0, 1, -1.0, n * 5, true));
  EXPECT_EQ(agent.steps(), 1u);
  // Nothing else changed.
  EXPECT_EQ(agent.visits(0, 1), 1u);
  for (uint64_t s = 0; s < n; ++s) {
    for (uint64_t a = 0; a < 2; ++a) {
      if (s != 0 || a != 1) {
        EXPECT_EQ(agent.q(s, a), 0.0);
      }
    }
  }
}

TEST_F(AgentRuntime, NonFiniteRewardsAreRefusedAndNeverLearned) {
  Agent agent = fresh();
  agent.begin_episode();
  agent.learn(0, 1, -1.0, 1, false);
  const std::vector<double> before = agent.table().q;
  for (double bad : {kNaN, kInf, -kInf}) {
    const auto f = failure_of([&] { agent.learn(1, 1, bad, 2, false); });
    EXPECT_EQ(f.kind, Error::Kind::kInvalid);
    EXPECT_THAT(f.message, HasSubstr("chain@1-live"));
    EXPECT_THAT(f.message, HasSubstr("nothing was learned"));
  }
  EXPECT_TRUE(same_bits(agent.table().q, before));
  EXPECT_EQ(agent.steps(), 1u);
  EXPECT_EQ(agent.visits(1, 1), 0u);
  EXPECT_EQ(agent.episode_reward(), -1.0);
}

TEST_F(AgentRuntime, RewardsOutsideTheRangeAreClampedByOption) {
  AgentOptions o;
  o.alpha = 1.0;
  o.reward_check = {BadReward::kClamp, -10.0, 10.0};
  Agent agent = fresh(o);
  agent.begin_episode();
  EXPECT_TRUE(agent.learn(0, 1, kInf, 1, true));
  EXPECT_EQ(agent.q(0, 1), 10.0);
  EXPECT_TRUE(agent.learn(0, 0, -1e9, 1, true));
  EXPECT_EQ(agent.q(0, 0), -10.0);
  EXPECT_FALSE(agent.learn(1, 0, kNaN, 2, false));  // skipped, counted
  EXPECT_EQ(agent.q(1, 0), 0.0);
  EXPECT_EQ(agent.skipped_rewards(), 1u);
  EXPECT_EQ(agent.steps(), 2u);
  EXPECT_EQ(agent.episode_reward(), 0.0);
  // A refusing range is a range too.
  o.reward_check = {BadReward::kRefuse, -10.0, 10.0};
  Agent strict = fresh(o);
  EXPECT_EQ(kind_of([&] { strict.learn(0, 0, 11.0, 1, false); }), Error::Kind::kInvalid);
  EXPECT_NO_THROW(strict.learn(0, 0, 10.0, 1, false));
  o.reward_check = {BadReward::kClamp, 1.0, -1.0};
  EXPECT_THAT(message_of([&] { validate(o); }), HasSubstr("reward_check"));
}

TEST_F(AgentRuntime, AnOverflowingUpdateIsRefused) {
  AgentOptions o;
  o.alpha = 1.0;
  o.gamma = 1.0;
  Agent agent = fresh(o);
  agent.begin_episode();
  agent.learn(1, 0, std::numeric_limits<double>::max(), 0, true);
  const auto f = failure_of(
      [&] { agent.learn(0, 0, std::numeric_limits<double>::max(), 1, Transition::kContinues); });
  EXPECT_THAT(f.message, HasSubstr("overflows"));
  EXPECT_EQ(agent.q(0, 0), 0.0);
  EXPECT_EQ(agent.steps(), 1u);
}

TEST_F(AgentRuntime, WhatSaveWritesRestoreAccepts) {
  // A NaN reward used to be learned and saved, and then the record was refused at restart.
  Store store = open();
  Agent agent = fresh();
  agent.begin_episode();
  agent.learn(0, 1, -1.0, 1, false);
  EXPECT_ANY_THROW(agent.learn(1, 1, kNaN, 2, false));
  agent.save(store, "trained", "learner");
  const Agent back = Agent::restore(store, "trained", "learner");
  EXPECT_TRUE(same_bits(back.table().q, agent.table().q));
  EXPECT_EQ(back.episode_reward(), -1.0);
}

TEST_F(AgentRuntime, RestoreErrorsNameTheTableTheUserGave) {
  Store store = open();
  Agent agent = fresh();
  agent.save(store, "trained", "learner");
  Agent back = Agent::restore(store, "trained", "learner");
  EXPECT_EQ(back.name(), "trained");
  EXPECT_EQ(back.from_table(), "chain@1-live");
  EXPECT_THAT(message_of([&] { back.act(99); }), HasSubstr("agent of table trained:"));
}

TEST_F(AgentRuntime, EndWithoutBeginIsInvalidAndCountsNothing) {
  Agent agent = fresh();
  EXPECT_THAT(message_of([&] { agent.end_episode(); }), HasSubstr("without begin_episode()"));
  EXPECT_EQ(agent.episodes(), 0u);
  agent.begin_episode();
  agent.end_episode();
  EXPECT_EQ(kind_of([&] { agent.end_episode(); }), Error::Kind::kInvalid);
  EXPECT_EQ(agent.episodes(), 1u);
}

TEST_F(AgentRuntime, ObservationsFromValuesWithoutAllocation) {
  Agent agent = fresh();
  const std::string_view values[] = {"4"};
  EXPECT_EQ(agent.encode_state_values(values), agent.parse_state("pos=4"));
  const std::string_view bad[] = {"9"};
  EXPECT_THAT(message_of([&] { agent.encode_state_values(bad); }), HasSubstr("'9'"));
  const std::string_view two[] = {"1", "2"};
  EXPECT_EQ(kind_of([&] { agent.encode_state_values(two); }), Error::Kind::kInvalid);
}

// --- Restart subtleties

TEST_F(AgentRuntime, MidEpisodeRestoreThenTheNaturalBeginEpisode) {
  Store store = open();
  AgentOptions o;
  o.seed = 5;
  Agent agent = fresh(o);
  run_episode(agent, env_);
  agent.begin_episode();
  agent.learn(0, 1, -1.0, 1, false);
  agent.save(store, "trained", "learner");

  Agent resumed = Agent::restore(store, "trained", "learner");
  EXPECT_TRUE(resumed.in_episode());
  EXPECT_EQ(resumed.episode_reward(), -1.0);
  // The restarted controller begins its loop afresh: the open episode ends and counts.
  resumed.begin_episode();
  EXPECT_EQ(resumed.episodes(), 2u);
  EXPECT_EQ(resumed.episode_reward(), 0.0);
  EXPECT_TRUE(resumed.in_episode());
  // The same as the agent that never stopped ending its episode and beginning the next.
  agent.end_episode();
  agent.begin_episode();
  run_episode(agent, env_);
  run_episode(resumed, env_);
  EXPECT_TRUE(same_bits(agent.table().q, resumed.table().q));
  EXPECT_EQ(agent.temperature(), resumed.temperature());
}

TEST_F(AgentRuntime, StepClockedTemperatureDecaysWithoutEpisodes) {
  AgentOptions o;
  o.temperature = {5.0, 0.01, 0.5, TemperatureClock::kSteps};
  Agent agent = fresh(o);
  EXPECT_DOUBLE_EQ(agent.temperature(), 5.5);
  for (int i = 0; i < 100; ++i) agent.learn(0, 0, -1.0, 1, false);  // never an episode
  EXPECT_DOUBLE_EQ(agent.temperature(), 5.0 * std::exp(-1.0) + 0.5);
  // The clock survives a restart.
  Store store = open();
  agent.save(store, "trained", "learner");
  const Agent back = Agent::restore(store, "trained", "learner");
  EXPECT_EQ(back.options().temperature.clock, TemperatureClock::kSteps);
  EXPECT_EQ(back.temperature(), agent.temperature());
}

TEST_F(AgentRuntime, TruncationBootstrapsTerminationDoesNot) {
  AgentOptions o;
  o.alpha = 1.0;
  o.gamma = 0.5;
  QTable t = env_.zero_table();
  t.q[2 * 2 + 1] = 8.0;  // Q(2, R)
  Agent a = Agent::create(t, o);
  a.learn(1, 1, -1.0, 2, Transition::kTruncated);
  EXPECT_EQ(a.q(1, 1), -1.0 + 0.5 * 8.0);
  a.learn(1, 0, -1.0, 2, Transition::kTerminal);
  EXPECT_EQ(a.q(1, 0), -1.0);
  a.learn(0, 0, -1.0, 2, Transition::kContinues);
  EXPECT_EQ(a.q(0, 0), 3.0);
}

TEST_F(AgentRuntime, RestoreWithChangedOptionsAppliesThem) {
  Store store = open();
  AgentOptions o;
  o.seed = 3;
  Agent agent = fresh(o);
  run_episode(agent, env_);
  agent.save(store, "trained", "learner");

  AgentOptions changed;
  changed.policy = Policy::kEpsilonGreedy;
  changed.epsilon = 0.25;
  changed.alpha = 0.5;
  changed.gamma = 0.8;
  changed.temperature = constant_temperature(2.0);
  changed.seed = 999;  // ignored: the RNG continues
  Agent back = Agent::restore(store, "trained", "learner", changed);
  EXPECT_EQ(back.options().policy, Policy::kEpsilonGreedy);
  EXPECT_EQ(back.options().epsilon, 0.25);
  EXPECT_EQ(back.options().alpha, 0.5);
  EXPECT_EQ(back.options().gamma, 0.8);
  EXPECT_EQ(back.temperature(), 2.0);
  EXPECT_EQ(back.options().seed, 3u);
  EXPECT_EQ(back.step_size(0, 0), 0.5);
  EXPECT_EQ(back.episodes(), 1u);
  // Same RNG as the one that kept running, with the same options set live.
  agent.set_options(changed);
  for (int i = 0; i < 50; ++i) EXPECT_EQ(agent.act(i % 7), back.act(i % 7));

  AgentOptions bad;
  bad.alpha = 0.0;
  EXPECT_THAT(message_of([&] { Agent::restore(store, "trained", "learner", bad); }),
              HasSubstr("alpha"));
}

TEST_F(AgentRuntime, SettersValidateAndApply) {
  Agent agent = fresh();
  agent.set_alpha(0.3);
  agent.set_gamma(0.7);
  agent.set_epsilon(0.0);
  agent.set_policy(Policy::kEpsilonGreedy);
  agent.set_temperature(constant_temperature(3.0));
  EXPECT_EQ(agent.step_size(0, 0), 0.3);
  EXPECT_EQ(agent.options().gamma, 0.7);
  EXPECT_EQ(agent.temperature(), 3.0);
  agent.learn(0, 1, 1.0, 1, true);
  EXPECT_DOUBLE_EQ(agent.q(0, 1), 0.3);
  EXPECT_EQ(agent.act(0), 1u);  // epsilon 0: greedy
  EXPECT_THAT(message_of([&] { agent.set_alpha(2.0); }), HasSubstr("alpha"));
  EXPECT_THAT(message_of([&] { agent.set_epsilon(kNaN); }), HasSubstr("epsilon"));
  EXPECT_THAT(message_of([&] { agent.set_gamma(-1.0); }), HasSubstr("gamma"));
  EXPECT_EQ(kind_of([&] { agent.set_policy(static_cast<Policy>(7)); }), Error::Kind::kInvalid);
  EXPECT_EQ(agent.step_size(0, 0), 0.3);  // unchanged by the refused ones
  EXPECT_EQ(agent.options().policy, Policy::kEpsilonGreedy);
}

// --- Hot-path accessors

TEST_F(AgentRuntime, RowsAsSpansAndEigenViews) {
  QTable t = env_.zero_table();
  for (size_t p = 0; p < t.q.size(); ++p) t.q[p] = static_cast<double>(p);
  const Agent agent = Agent::create(t, {});
  const std::span<const double> row = agent.q_row(3);
  ASSERT_EQ(row.size(), 2u);
  EXPECT_EQ(row[0], 6.0);
  EXPECT_EQ(row[1], 7.0);
  const QRowView view = agent.q_row_view(3);
  EXPECT_EQ(view.size(), 2);
  EXPECT_EQ(view(1), 7.0);
  Eigen::Index best = 0;
  view.maxCoeff(&best);
  EXPECT_EQ(best, 1);
  const QTableView all = agent.q_table_view();
  EXPECT_EQ(all.rows(), 7);
  EXPECT_EQ(all.cols(), 2);
  EXPECT_EQ(all(3, 0), 6.0);
  EXPECT_EQ(all.row(5).sum(), 10.0 + 11.0);
  EXPECT_EQ(agent.q_values().size(), 14u);
}

TEST_F(AgentRuntime, MasksRestrictEveryPolicy) {
  QTable t = env_.zero_table();
  t.q[0] = 5.0;  // state 0 prefers L
  const uint8_t only_right[] = {0, 1};
  for (Policy p : {Policy::kGreedy, Policy::kEpsilonGreedy, Policy::kSoftmax}) {
    AgentOptions o;
    o.policy = p;
    o.epsilon = 1.0;
    Agent agent = Agent::create(t, o);
    for (int i = 0; i < 100; ++i) EXPECT_EQ(agent.act(0, only_right), 1u);
  }
  Agent agent = Agent::create(t, {});
  EXPECT_EQ(agent.greedy_action(0, only_right), 1u);
  double p[2];
  agent.action_probabilities(0, p, only_right);
  EXPECT_EQ(p[0], 0.0);
  EXPECT_EQ(p[1], 1.0);
  const uint8_t none[] = {0, 0};
  EXPECT_THAT(message_of([&] { agent.act(0, none); }), HasSubstr("allows no action"));
  const uint8_t three[] = {1, 1, 1};
  EXPECT_THAT(message_of([&] { agent.act(0, three); }), HasSubstr("3 entries"));
  // The bootstrap maximum runs over the next state's allowed actions.
  AgentOptions o;
  o.alpha = 1.0;
  o.gamma = 1.0;
  Agent learner = Agent::create(t, o);
  learner.learn(1, 0, 0.0, 0, Transition::kContinues, only_right);
  EXPECT_EQ(learner.q(1, 0), 0.0);
  learner.learn(1, 1, 0.0, 0, Transition::kContinues);
  EXPECT_EQ(learner.q(1, 1), 5.0);
}

TEST_F(AgentRuntime, ProbabilitiesIntoTheCallersBuffer) {
  QTable t = env_.zero_table();
  t.q[0] = 1.0;
  const Agent agent = Agent::create(t, {});
  double p[2];
  agent.action_probabilities(0, p);
  const std::vector<double> expected = agent.action_probabilities(0);
  EXPECT_EQ(p[0], expected[0]);
  EXPECT_EQ(p[1], expected[1]);
  EXPECT_NEAR(p[0] + p[1], 1.0, 1e-15);
  double small[1];
  EXPECT_THAT(message_of([&] { agent.action_probabilities(0, small); }), HasSubstr("1 entries"));
}

TEST_F(AgentRuntime, IntervalsAreKeptOnlyWhenUsed) {
  QTable t = env_.zero_table();
  t.lo.assign(t.q.size(), -1.0);
  t.hi.assign(t.q.size(), 2.0);
  t.sources.assign(t.q.size(), 3);
  const Agent plain = Agent::create(t, {});
  EXPECT_FALSE(plain.has_intervals());
  EXPECT_TRUE(plain.table().lo.empty());
  EXPECT_THAT(message_of([&] { plain.interval(0, 0); }), HasSubstr("keeps no intervals"));
  AgentOptions o;
  o.keep_intervals = true;
  const Agent kept = Agent::create(t, o);
  ASSERT_TRUE(kept.has_intervals());
  const PairInterval i = kept.interval(2, 1);
  EXPECT_EQ(i.lo, -1.0);
  EXPECT_EQ(i.hi, 2.0);
  EXPECT_EQ(i.sources, 3u);
  EXPECT_EQ(kind_of([&] { kept.interval(2, 2); }), Error::Kind::kInvalid);
  o.keep_intervals = false;
  o.uncertainty_step.enabled = true;
  EXPECT_TRUE(Agent::create(t, o).has_intervals());

  // An exact migration in compact form (lo == hi == q, a constant source count).
  QTable compact = env_.zero_table();
  compact.q[5] = 1.5;
  compact.exact_sources = 2;
  EXPECT_FALSE(Agent::create(compact, {}).has_intervals());
  const Agent exact = Agent::create(compact, o);
  ASSERT_TRUE(exact.has_intervals());
  EXPECT_EQ(exact.interval(2, 1).lo, 1.5);
  EXPECT_EQ(exact.interval(2, 1).hi, 1.5);
  EXPECT_EQ(exact.interval(2, 1).sources, 2u);
  EXPECT_EQ(exact.step_size(0, 0), o.alpha);  // an exact transfer learns at alpha
}

// Agent::load, restore and read_table read lo, hi and sources only when the agent uses them:
// with those chunks damaged, an agent without intervals still loads (it never read them).
TEST_F(AgentRuntime, LoadAndRestoreReadTheIntervalsOnlyWhenUsed) {
  QTable t = env_.zero_table();
  t.lo.assign(t.q.size(), -1.0);
  t.hi.assign(t.q.size(), 2.0);
  t.sources.assign(t.q.size(), 3);
  {
    Store store = open();
    store.write("migrated", t, "{}");
    AgentOptions keep;
    keep.keep_intervals = true;
    Agent::load(store, "migrated", keep).save(store, "trained-keep", "keep");
    Agent::load(store, "migrated", {}).save(store, "trained-plain", "plain");
    EXPECT_TRUE(Agent::load(store, "migrated", keep).has_intervals());
  }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir_.path() / "agent.db").c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db,
                         "UPDATE chunks SET data = zeroblob(length(data)) "
                         "WHERE field IN ('lo', 'hi', 'sources')",
                         nullptr, nullptr, nullptr),
            SQLITE_OK);
  sqlite3_close(db);

  Store store = open();
  const Agent plain = Agent::load(store, "migrated", {});
  EXPECT_FALSE(plain.has_intervals());
  EXPECT_FALSE(Agent::read_table(store, "migrated", {}).table.migrated());
  AgentOptions keep;
  keep.keep_intervals = true;
  EXPECT_EQ(kind_of([&] { Agent::load(store, "migrated", keep); }), Error::Kind::kCorruption);
  EXPECT_EQ(kind_of([&] { Agent::restore(store, "trained-keep", "keep"); }),
            Error::Kind::kCorruption);
  // Restored with options that do not use them: not read.
  AgentOptions plain_options;
  EXPECT_FALSE(Agent::restore(store, "trained-keep", "keep", plain_options).has_intervals());
  EXPECT_NO_THROW(Agent::restore(store, "trained-plain", "plain"));
}

}  // namespace
}  // namespace qmigrate
