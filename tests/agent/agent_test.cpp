// Agent: options, observations, action selection, the update rule, learning a chain.
#include "qmigrate/agent.h"
#include "common/expect_error.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "qmigrate/error.h"
#include "toy.h"

namespace qmigrate {
namespace {

using testing::Chain;
using ::testing::HasSubstr;

// Three state features, two actions, like a small crossroad.
const char* kSmall = R"({
  "name": "small", "version": 3,
  "state": [
    {"name": "occ_v", "type": "int", "min": 1, "max": 4},
    {"name": "occ_h", "type": "int", "min": 0, "max": 2},
    {"name": "green", "type": "enum", "values": ["V", "H"]}
  ],
  "action": [{"name": "act", "type": "enum", "values": ["C", "N", "W"]}]
})";

QTable table_of(const char* json, double fill = 0.0) {
  QTable t{Schema::from_json(json, "small.json"), {}, {}, {}, {}};
  t.q.assign(t.schema.pair_count(), fill);
  return t;
}

// A table whose state 0 has the given action values (3 actions).
Agent agent_with_row(std::vector<double> row, AgentOptions options) {
  QTable t = table_of(kSmall);
  for (size_t a = 0; a < row.size(); ++a) t.q[a] = row[a];
  return Agent::create(std::move(t), options);
}

using testing_common::kind_of;
using testing_common::message_of;

// --- Options and schedules

TEST(AgentOptions, DefaultsAreThePapers) {
  const AgentOptions o;
  EXPECT_EQ(o.policy, Policy::kSoftmax);
  EXPECT_EQ(o.alpha, 0.1);
  EXPECT_EQ(o.gamma, 0.9);
  EXPECT_EQ(kPaperAlpha, 0.1);
  EXPECT_EQ(kPaperGamma, 0.9);
  EXPECT_FALSE(o.uncertainty_step.enabled);
  EXPECT_NO_THROW(validate(o));
}

TEST(AgentOptions, InvalidValuesAreRefusedByName) {
  const auto refuse = [](auto change, const char* name) {
    AgentOptions o;
    change(o);
    EXPECT_THAT(message_of([&] { validate(o); }), HasSubstr(name));
    EXPECT_EQ(kind_of([&] { validate(o); }), Error::Kind::kInvalid);
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  refuse([](AgentOptions& o) { o.epsilon = 1.5; }, "epsilon");
  refuse([](AgentOptions& o) { o.epsilon = -0.1; }, "epsilon");
  refuse([&](AgentOptions& o) { o.alpha = nan; }, "alpha");
  refuse([](AgentOptions& o) { o.alpha = 0.0; }, "alpha");
  refuse([](AgentOptions& o) { o.gamma = 1.01; }, "gamma");
  refuse([](AgentOptions& o) { o.temperature.floor = 0.0; }, "temperature floor");
  refuse([](AgentOptions& o) { o.temperature.scale = -1.0; }, "temperature scale");
  refuse([](AgentOptions& o) { o.temperature.decay = -1.0; }, "temperature decay");
  refuse([](AgentOptions& o) { o.uncertainty_step.width_scale = -1.0; }, "width_scale");
  refuse([](AgentOptions& o) { o.policy = static_cast<Policy>(7); }, "policy");
}

TEST(TemperatureSchedule, PaperSchedules) {
  EXPECT_DOUBLE_EQ(kFarmTemperature.tau(0), 1.5);
  EXPECT_DOUBLE_EQ(kFarmTemperature.tau(10), std::exp(-1.0) + 0.5);
  EXPECT_DOUBLE_EQ(kFarmTemperature.tau(100), std::exp(-10.0) + 0.5);
  EXPECT_DOUBLE_EQ(kCrossroadTemperature.tau(0), 5.5);
  EXPECT_DOUBLE_EQ(kCrossroadTemperature.tau(10), 5.0 * std::exp(-1.0) + 0.5);
  EXPECT_NEAR(kCrossroadTemperature.tau(40000), 0.5, 1e-300);
  EXPECT_DOUBLE_EQ(constant_temperature(2.0).tau(0), 2.0);
  EXPECT_DOUBLE_EQ(constant_temperature(2.0).tau(1000), 2.0);
}

TEST(TemperatureSchedule, EpisodeCounterDrivesTheAgentsTemperature) {
  AgentOptions o;
  o.temperature = kCrossroadTemperature;
  Agent agent = Agent::create(table_of(kSmall), o);
  EXPECT_DOUBLE_EQ(agent.temperature(), 5.5);
  for (int i = 0; i < 10; ++i) {
    agent.begin_episode();
    EXPECT_TRUE(agent.in_episode());
    EXPECT_DOUBLE_EQ(agent.temperature(), kCrossroadTemperature.tau(uint64_t(i)));
    agent.end_episode();
  }
  EXPECT_EQ(agent.episodes(), 10u);
  EXPECT_DOUBLE_EQ(agent.temperature(), 5.0 * std::exp(-1.0) + 0.5);
}

// --- Tables

TEST(AgentCreate, RefusesBadTables) {
  QTable short_table = table_of(kSmall);
  short_table.q.pop_back();
  EXPECT_EQ(kind_of([&] { Agent::create(short_table, {}); }), Error::Kind::kInvalid);
  QTable nan_table = table_of(kSmall);
  nan_table.q[5] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(message_of([&] { Agent::create(nan_table, {}, "t1"); }),
              HasSubstr("non-finite q value at pair occ_v=1,occ_h=0,green=H,act=W"));
  QTable half_migrated = table_of(kSmall);
  half_migrated.lo.assign(half_migrated.q.size(), 0.0);
  EXPECT_EQ(kind_of([&] { Agent::create(half_migrated, {}); }), Error::Kind::kInvalid);
}

// --- Observations

TEST(AgentObservations, ByNameByTextAndByDigits) {
  const Agent agent = Agent::create(table_of(kSmall), {});
  // occ_v=3 (digit 2), occ_h=1, green=H (1): (2 * 3 + 1) * 2 + 1 = 15
  EXPECT_EQ(agent.encode_state({{"occ_v", "3"}, {"occ_h", "1"}, {"green", "H"}}), 15u);
  EXPECT_EQ(agent.encode_state({{"green", "H"}, {"occ_v", "3"}, {"occ_h", "1"}}), 15u);
  EXPECT_EQ(agent.parse_state("occ_v=3,occ_h=1,green=H"), 15u);
  const std::vector<uint64_t> digits{2, 1, 1};
  EXPECT_EQ(agent.encode_state_digits(digits), 15u);
  const FeatureValues expected{{"occ_v", "3"}, {"occ_h", "1"}, {"green", "H"}};
  EXPECT_EQ(agent.decode_state(15), expected);
  EXPECT_EQ(agent.format_state(15), "occ_v=3,occ_h=1,green=H");
  EXPECT_EQ(agent.format_action(1), "act=N");
  EXPECT_EQ(agent.decode_action(2), (FeatureValues{{"act", "W"}}));
  for (uint64_t s = 0; s < agent.schema().state_count(); ++s) {
    EXPECT_EQ(agent.encode_state(agent.decode_state(s)), s);
    EXPECT_EQ(agent.parse_state(agent.format_state(s)), s);
  }
}

TEST(AgentObservations, BadObservationsAreInvalid) {
  const Agent agent = Agent::create(table_of(kSmall), {});
  const auto msg = [&](const FeatureValues& v) {
    EXPECT_EQ(kind_of([&] { agent.encode_state(v); }), Error::Kind::kInvalid);
    return message_of([&] { agent.encode_state(v); });
  };
  EXPECT_THAT(msg({{"occ_v", "3"}, {"occ_h", "1"}}), HasSubstr("'green' is missing"));
  EXPECT_THAT(msg({{"occ_v", "3"}, {"occ_h", "1"}, {"green", "H"}, {"occ_v", "2"}}),
              HasSubstr("'occ_v' is given twice"));
  EXPECT_THAT(msg({{"occ_v", "3"}, {"occ_h", "1"}, {"green", "X"}}),
              HasSubstr("'X' is not in the domain of feature 'green'"));
  EXPECT_THAT(msg({{"occ_v", "5"}, {"occ_h", "1"}, {"green", "H"}}),
              HasSubstr("'5' is not in the domain"));
  EXPECT_THAT(msg({{"speed", "1"}}), HasSubstr("no feature 'speed'"));
  EXPECT_THAT(msg({{"act", "C"}}), HasSubstr("'act' is an action feature"));
  const std::vector<uint64_t> two{0, 0};
  EXPECT_EQ(kind_of([&] { agent.encode_state_digits(two); }), Error::Kind::kInvalid);
  const std::vector<uint64_t> out{4, 0, 0};
  EXPECT_THAT(message_of([&] { agent.encode_state_digits(out); }),
              HasSubstr("outside feature 'occ_v'"));
  EXPECT_EQ(kind_of([&] { agent.parse_state("occ_v=3,green=H"); }), Error::Kind::kInvalid);
}

// --- Action selection

TEST(AgentGreedy, ArgmaxWithoutTies) {
  AgentOptions o;
  o.policy = Policy::kGreedy;
  Agent agent = agent_with_row({1.0, 3.0, 2.0}, o);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(agent.act(0), 1u);
}

TEST(AgentGreedy, TiesAreBrokenUniformlyAndReproducibly) {
  AgentOptions o;
  o.policy = Policy::kGreedy;
  o.seed = 42;
  Agent a = agent_with_row({5.0, 1.0, 5.0}, o);
  Agent b = agent_with_row({5.0, 1.0, 5.0}, o);
  o.seed = 43;
  Agent c = agent_with_row({5.0, 1.0, 5.0}, o);
  const int n = 20000;
  int counts[3] = {0, 0, 0};
  int differ = 0;
  for (int i = 0; i < n; ++i) {
    const uint64_t x = a.act(0);
    ASSERT_EQ(x, b.act(0));  // the same seed gives the same choices
    if (c.act(0) != x) ++differ;
    ++counts[x];
  }
  EXPECT_EQ(counts[1], 0);
  EXPECT_NEAR(counts[0], n / 2, 4 * std::sqrt(n * 0.25));  // 4 sigma
  EXPECT_GT(differ, n / 4);                                // another seed, other choices
}

TEST(AgentGreedy, AUniqueMaximumDrawsNothing) {
  AgentOptions o;
  o.policy = Policy::kGreedy;
  QTable t = table_of(kSmall);
  t.q = std::vector<double>(t.q.size(), 0.0);  // every state has a three-way tie ...
  t.q[0] = 1.0;                                // ... except state 0
  Agent a = Agent::create(t, o);
  Agent b = Agent::create(t, o);
  for (int i = 0; i < 10; ++i) EXPECT_EQ(a.act(0), 0u);
  for (int i = 0; i < 100; ++i) EXPECT_EQ(a.act(1), b.act(1));
}

TEST(AgentEpsilonGreedy, ExploresWithProbabilityEpsilon) {
  AgentOptions o;
  o.policy = Policy::kEpsilonGreedy;
  o.epsilon = 0.3;
  o.seed = 7;
  Agent agent = agent_with_row({0.0, 2.0, 1.0}, o);
  const int n = 100000;
  int counts[3] = {0, 0, 0};
  for (int i = 0; i < n; ++i) ++counts[agent.act(0)];
  // P(greedy) = 1 - eps + eps/3 = 0.8; each other action eps/3 = 0.1.
  const double sigma = std::sqrt(n * 0.1 * 0.9);
  EXPECT_NEAR(counts[1], 0.8 * n, 4 * std::sqrt(n * 0.8 * 0.2));
  EXPECT_NEAR(counts[0], 0.1 * n, 4 * sigma);
  EXPECT_NEAR(counts[2], 0.1 * n, 4 * sigma);
}

TEST(AgentEpsilonGreedy, EpsilonZeroIsGreedyAndOneIsUniform) {
  AgentOptions o;
  o.policy = Policy::kEpsilonGreedy;
  o.epsilon = 0.0;
  Agent greedy = agent_with_row({0.0, 2.0, 1.0}, o);
  for (int i = 0; i < 1000; ++i) EXPECT_EQ(greedy.act(0), 1u);
  o.epsilon = 1.0;
  Agent uniform = agent_with_row({0.0, 2.0, 1.0}, o);
  const int n = 30000;
  int counts[3] = {0, 0, 0};
  for (int i = 0; i < n; ++i) ++counts[uniform.act(0)];
  for (int c : counts) EXPECT_NEAR(c, n / 3, 4 * std::sqrt(n * (1.0 / 3) * (2.0 / 3)));
}

TEST(AgentSoftmax, ProbabilitiesAreBoltzmann) {
  AgentOptions o;
  o.temperature = constant_temperature(0.7);
  const std::vector<double> q{1.0, 2.0, 0.5};
  Agent agent = agent_with_row(q, o);
  const std::vector<double> p = agent.action_probabilities(0);
  double z = 0;
  for (double x : q) z += std::exp(x / 0.7);
  for (size_t a = 0; a < 3; ++a) EXPECT_NEAR(p[a], std::exp(q[a] / 0.7) / z, 1e-15);

  const int n = 200000;
  int counts[3] = {0, 0, 0};
  for (int i = 0; i < n; ++i) ++counts[agent.act(0)];
  for (size_t a = 0; a < 3; ++a) {
    EXPECT_NEAR(counts[a], p[a] * n, 4 * std::sqrt(n * p[a] * (1 - p[a]))) << "action " << a;
  }
}

TEST(AgentSoftmax, LargeValuesDoNotOverflow) {
  AgentOptions o;
  o.temperature = constant_temperature(0.5);
  Agent agent = agent_with_row({1000.0, 1000.5, -1e6}, o);
  const std::vector<double> p = agent.action_probabilities(0);
  EXPECT_NEAR(p[0], 1.0 / (1.0 + std::exp(1.0)), 1e-12);
  EXPECT_NEAR(p[1], std::exp(1.0) / (1.0 + std::exp(1.0)), 1e-12);
  EXPECT_EQ(p[2], 0.0);
  for (int i = 0; i < 10000; ++i) EXPECT_NE(agent.act(0), 2u);
}

TEST(AgentSoftmax, FollowsTheSchedule) {
  // tau(0) = 1.5, tau(50) ~ 0.5: the greedy action gets more likely as episodes pass.
  Agent agent = agent_with_row({0.0, 1.0, 0.0}, {});
  const double early = agent.action_probabilities(0)[1];
  for (int i = 0; i < 50; ++i) {
    agent.begin_episode();
    agent.end_episode();
  }
  const double late = agent.action_probabilities(0)[1];
  EXPECT_NEAR(early, std::exp(1 / 1.5) / (2 + std::exp(1 / 1.5)), 1e-12);
  const double tau = kFarmTemperature.tau(50);
  EXPECT_NEAR(late, std::exp(1 / tau) / (2 + std::exp(1 / tau)), 1e-12);
  EXPECT_GT(late, early);
}

TEST(AgentSampling, SequenceIsFixedBySeed) {
  // The portable samplers depend only on mt19937_64's output, which the standard fixes: this
  // sequence is the same with every standard library.
  AgentOptions o;
  o.temperature = constant_temperature(1.0);
  o.seed = 2024;
  Agent a = agent_with_row({0.0, 0.5, 1.0}, o);
  std::vector<uint64_t> first;
  for (int i = 0; i < 32; ++i) first.push_back(a.act(0));
  Agent b = agent_with_row({0.0, 0.5, 1.0}, o);
  std::vector<uint64_t> second;
  for (int i = 0; i < 32; ++i) second.push_back(b.act(0));
  EXPECT_EQ(first, second);
  // Hand-check the first draw against the engine: u = (x >> 11) * 2^-53 scaled by z.
  std::mt19937_64 engine(2024);
  const double u = static_cast<double>(engine() >> 11) * 0x1.0p-53;
  const double w[3] = {std::exp(-1.0), std::exp(-0.5), 1.0};
  const double z = w[0] + w[1] + w[2];
  const uint64_t expected = u * z < w[0] ? 0 : (u * z < w[0] + w[1] ? 1 : 2);
  EXPECT_EQ(first[0], expected);
}

// --- Learning

TEST(AgentLearn, UpdateRuleByHand) {
  AgentOptions o;  // alpha 0.1, gamma 0.9
  QTable t = table_of(kSmall);
  // state 1: actions (0, 4, 3) -> max 4; state 0 action 2 starts at 2.
  t.q[0 * 3 + 2] = 2.0;
  t.q[1 * 3 + 0] = 0.0;
  t.q[1 * 3 + 1] = 4.0;
  t.q[1 * 3 + 2] = 3.0;
  Agent agent = Agent::create(t, o);
  EXPECT_EQ(agent.step_size(0, 2), 0.1);
  agent.learn(0, 2, 1.0, 1, false);
  // 2 + 0.1 * (1 + 0.9 * 4 - 2) = 2.26
  EXPECT_DOUBLE_EQ(agent.q(0, 2), 2.26);
  EXPECT_EQ(agent.visits(0, 2), 1u);
  EXPECT_EQ(agent.visits(0, 1), 0u);
  // Terminal: no bootstrap. 2.26 + 0.1 * (-1 - 2.26) = 1.934
  agent.learn(0, 2, -1.0, 1, true);
  EXPECT_DOUBLE_EQ(agent.q(0, 2), 1.934);
  EXPECT_EQ(agent.visits(0, 2), 2u);
  EXPECT_EQ(agent.steps(), 2u);
  // A self-loop bootstraps from the values before the update: max Q(0, .) = 1.934.
  agent.learn(0, 2, 0.0, 0, false);
  EXPECT_DOUBLE_EQ(agent.q(0, 2), 1.934 + 0.1 * (0.9 * 1.934 - 1.934));
  // The other entries are untouched.
  EXPECT_EQ(agent.q(1, 1), 4.0);
}

TEST(AgentLearn, EpisodeRewardIsSummedPerEpisode) {
  Agent agent = Agent::create(table_of(kSmall), {});
  agent.begin_episode();
  agent.learn(0, 0, 1.5, 1, false);
  agent.learn(1, 0, -0.5, 0, true);
  EXPECT_DOUBLE_EQ(agent.episode_reward(), 1.0);
  agent.end_episode();
  agent.begin_episode();
  EXPECT_EQ(agent.episode_reward(), 0.0);
}

TEST(AgentLearn, LearnsAChainWithinAFewHundredEpisodes) {
  // Optimal: always R; from cell 0 of a 6-cell chain the return is -1 * (1 + .9 + .9^2 + .9^3)
  // + .9^4 * 10.
  Chain env(6);
  AgentOptions o;
  o.seed = 5;
  Agent agent = Agent::create(env.zero_table(), o, "chain@1");
  double last_rewards = 0;
  for (int episode = 0; episode < 300; ++episode) {
    const double r = testing::run_episode(agent, env);
    if (episode >= 250) last_rewards += r;
  }
  for (uint64_t s = 0; s + 1 < env.length; ++s) {
    EXPECT_GT(agent.q(s, 1), agent.q(s, 0)) << "state " << s;
  }
  EXPECT_NEAR(agent.q(4, 1), 10.0, 0.5);
  const double optimal_q0 = -1 - 0.9 - 0.81 - 0.729 + 0.6561 * 10;
  EXPECT_NEAR(agent.q(0, 1), optimal_q0, 1.0);
  // The softmax at tau ~ 0.5 is near-greedy: the best episode reward is 10 - 4 = 6.
  EXPECT_GT(last_rewards / 50, 4.0);
}

// --- The uncertainty step (optional; off by default)

QTable migrated_chain() {
  Chain env(4);
  QTable t = env.zero_table();
  const size_t n = t.q.size();  // 8 pairs
  t.lo.assign(n, 0.0);
  t.hi.assign(n, 0.0);
  t.sources.assign(n, 1);
  t.hi[0] = 2.0;  // width 2 (the table's widest)
  t.hi[1] = 1.0;  // width 1
  // pair 2 exact; pair 3 uncovered
  t.sources[3] = 0;
  t.lo[3] = t.hi[3] = std::numeric_limits<double>::quiet_NaN();
  return t;
}

TEST(AgentUncertaintyStep, OffByDefault) {
  const Agent agent = Agent::create(migrated_chain(), {});
  for (uint64_t p = 0; p < 8; ++p) EXPECT_EQ(agent.step_size(p / 2, p % 2), 0.1);
}

TEST(AgentUncertaintyStep, TrustsNarrowIntervals) {
  AgentOptions o;
  o.uncertainty_step.enabled = true;  // width scale: the widest interval, 2
  Agent agent = Agent::create(migrated_chain(), o);
  EXPECT_EQ(agent.step_size(0, 0), 1.0);  // width 2 / 2
  EXPECT_EQ(agent.step_size(0, 1), 0.5);  // width 1 / 2
  EXPECT_EQ(agent.step_size(1, 0), 0.1);  // exact: alpha
  EXPECT_EQ(agent.step_size(1, 1), 1.0);  // uncovered
  agent.learn(1, 1, 3.0, 0, true);
  EXPECT_EQ(agent.q(1, 1), 3.0);  // the first update replaces an untrusted start value
  EXPECT_EQ(agent.step_size(1, 1), 0.5);
  agent.learn(0, 1, 0.0, 0, true);
  EXPECT_EQ(agent.step_size(0, 1), 0.25);
  for (int i = 0; i < 10; ++i) agent.learn(0, 1, 0.0, 0, true);
  EXPECT_EQ(agent.step_size(0, 1), 0.1);  // back at alpha after a few visits

  o.uncertainty_step.width_scale = 4.0;
  const Agent scaled = Agent::create(migrated_chain(), o);
  EXPECT_EQ(scaled.step_size(0, 0), 0.5);
  EXPECT_EQ(scaled.step_size(0, 1), 0.25);
}

TEST(AgentUncertaintyStep, NoEffectOnATableThatIsNotMigrated) {
  AgentOptions o;
  o.uncertainty_step.enabled = true;
  const Agent agent = Agent::create(Chain(4).zero_table(), o);
  EXPECT_EQ(agent.step_size(0, 0), 0.1);
}

}  // namespace
}  // namespace qmigrate
