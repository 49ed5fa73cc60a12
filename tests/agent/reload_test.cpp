// Live reload: detecting a replaced table and adopting it while the learner state runs on.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

#include "common/expect_error.h"
#include "qmigrate/agent.h"
#include "qmigrate/error.h"
#include "qmigrate/store.h"
#include "toy.h"

namespace qmigrate {
namespace {

using testing::Chain;
using ::testing::HasSubstr;
using testing::run_episode;
using testing::TempDir;
using testing_common::kind_of;

using AgentReload = testing::ChainStoreTest;

TEST_F(AgentReload, AdoptsAReplacedTableMidRunKeepingCountersAndRng) {
  Store store = store_with_start();
  AgentOptions o;
  o.seed = 21;
  Agent agent = Agent::load(store, "chain@1", o);
  for (int e = 0; e < 5; ++e) run_episode(agent, env_);
  agent.begin_episode();
  agent.learn(0, 1, -1.0, 1, false);
  EXPECT_FALSE(agent.table_replaced(store));

  store.write("chain@1", filled(3.0), "{}", {.replace = true});  // qmigrate retrained it
  EXPECT_TRUE(agent.table_replaced(store));
  Agent twin = agent;
  const uint64_t episodes = agent.episodes(), steps = agent.steps();
  const uint32_t visits = agent.visits(0, 1);
  agent.reload(store);
  EXPECT_FALSE(agent.table_replaced(store));
  EXPECT_EQ(agent.q(4, 0), 3.0);
  EXPECT_EQ(agent.episodes(), episodes);
  EXPECT_EQ(agent.steps(), steps);
  EXPECT_TRUE(agent.in_episode());
  EXPECT_EQ(agent.episode_reward(), -1.0);
  EXPECT_EQ(agent.visits(0, 1), visits);  // same schema: the same pairs
  // The two-step form (read in another thread, adopt in the loop) does the same.
  twin.adopt(Agent::read_table(store, "chain@1", twin.options()));
  for (int i = 0; i < 100; ++i) EXPECT_EQ(agent.act(i % 7), twin.act(i % 7));
}

TEST_F(AgentReload, AMigratedTableOfAnotherSchemaStartsItsVisitsAgain) {
  Store store = store_with_start();
  Agent agent = Agent::load(store, "chain@1", {});
  for (int e = 0; e < 3; ++e) run_episode(agent, env_);
  Chain longer(12, 60);
  QTable migrated = longer.zero_table();
  migrated.schema = Schema::from_json(
      R"({"name":"chain","version":2,"state":[{"name":"pos","type":"int","min":0,"max":11}],
          "action":[{"name":"move","type":"enum","values":["L","R"]}]})",
      "chain-2.json");
  store.write("chain@2", migrated, "{}");
  const uint64_t episodes = agent.episodes();
  agent.adopt(Agent::read_table(store, "chain@2", agent.options()));
  EXPECT_EQ(agent.name(), "chain@2");
  EXPECT_EQ(agent.state_count(), 12u);
  EXPECT_EQ(agent.episodes(), episodes);
  for (uint64_t s = 0; s < 12; ++s) EXPECT_EQ(agent.visits(s, 1), 0u);
  const uint64_t steps = agent.steps();
  run_episode(agent, longer);
  uint64_t counted = 0;
  for (uint64_t s = 0; s < 12; ++s) counted += agent.visits(s, 0) + agent.visits(s, 1);
  EXPECT_EQ(counted, agent.steps() - steps);  // only the visits since the adoption
}

TEST_F(AgentReload, ABadTableIsRefusedAndTheAgentRunsOn) {
  Agent agent = Agent::create(env_.zero_table(), {}, "chain@1");
  EXPECT_FALSE(agent.table_replaced(open()));  // made by create(): nothing to compare
  LoadedTable bad{"chain@1", filled(1.0), "", ""};
  bad.table.q[3] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(testing_common::message_of([&] { agent.adopt(bad); }),
              HasSubstr("non-finite q value"));
  LoadedTable short_table{"chain@1", filled(1.0), "", ""};
  short_table.table.q.pop_back();
  EXPECT_EQ(kind_of([&] { agent.adopt(short_table); }), Error::Kind::kInvalid);
  EXPECT_EQ(agent.q(0, 0), 0.0);
  Store store = open();
  EXPECT_EQ(kind_of([&] { Agent::read_table(store, "absent", {}); }), Error::Kind::kNotFound);
}

TEST_F(AgentReload, ARestoredAgentWatchesTheTableItWasRestoredFrom) {
  Store store = open();
  Agent agent = Agent::create(env_.zero_table(), {}, "chain@1");
  run_episode(agent, env_);
  agent.save(store, "trained", "learner");
  Agent back = Agent::restore(store, "trained", "learner");
  EXPECT_FALSE(back.table_replaced(store));
  agent.save(store, "trained", "learner", {.replace = true});  // another process saved over it
  run_episode(agent, env_);
  agent.save(store, "trained", "learner", {.replace = true});
  EXPECT_TRUE(back.table_replaced(store));
}

}  // namespace
}  // namespace qmigrate
