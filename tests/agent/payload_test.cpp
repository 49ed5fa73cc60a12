// The learner's per-pair arrays as payload chunks next to a small learner record: what is
// stored, what only_changed_chunks rewrites, damaged or missing chunks, and records of the
// previous format (sparse visit counts inside the archive) that must still restore.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <bit>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "agent/learner_payload.h"
#include "agent/learner_state.h"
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
using testing::same_bits;
using testing_common::failure_of;

using AgentPayload = testing::ChainStoreTest;

std::vector<uint32_t> all_visits(const Agent& a) {
  std::vector<uint32_t> v;
  for (uint64_t s = 0; s < a.state_count(); ++s) {
    for (uint64_t x = 0; x < a.action_count(); ++x) v.push_back(a.visits(s, x));
  }
  return v;
}

std::vector<std::string> payload_keys(const Store& store) {
  std::vector<std::string> keys;
  for (const RecordInfo& r : store.records()) {
    if (r.kind == agent::kPayloadRecordKind) keys.push_back(r.key);
  }
  return keys;
}

TEST_F(AgentPayload, VisitCountsAreChunksAndTheRecordStaysSmall) {
  Store store = store_with_start();
  Agent agent = Agent::load(store, "chain@1", {});
  for (int i = 0; i < 200; ++i) run_episode(agent, env_);
  const SaveReport report = agent.save(store, "t", "agent/chain");
  EXPECT_EQ(report.payload_chunks_written, 1u);
  EXPECT_EQ(payload_keys(store), std::vector<std::string>{"agent/chain#visits.0"});
  const StoredRecord chunk = *store.get_record("agent/chain#visits.0");
  EXPECT_EQ(chunk.version, agent::kPayloadRecordVersion);
  EXPECT_EQ(chunk.bytes.size(), 14u * 4u);  // 14 pairs of uint32: too small to compress
  const agent::LearnerState state = agent::decode(store.get_record("agent/chain")->bytes, "test");
  EXPECT_TRUE(state.visited_pairs.empty());
  ASSERT_EQ(state.arrays.size(), 1u);
  EXPECT_EQ(state.arrays[0].name, "visits");
  EXPECT_EQ(state.arrays[0].elements, 14u);
  EXPECT_EQ(all_visits(Agent::restore(store, "t", "agent/chain")), all_visits(agent));
  EXPECT_TRUE(store.verify().ok());
}

TEST_F(AgentPayload, DamagedOrMissingChunksAreCorruptionNamingTheRecord) {
  Store store = store_with_start();
  Agent agent = Agent::load(store, "chain@1", {});
  for (int i = 0; i < 5; ++i) run_episode(agent, env_);
  agent.save(store, "t", "r");
  const StoredRecord good = *store.get_record("r#visits.0");

  StoredRecord other = good;
  other.bytes[0] ^= std::byte{1};  // a well-stored chunk with other contents
  store.put_record("r#visits.0", other);
  auto f = failure_of([&] { Agent::restore(store, "t", "r"); });
  EXPECT_EQ(f.kind, Error::Kind::kCorruption);
  EXPECT_THAT(f.message, HasSubstr("record 'r'"));
  EXPECT_THAT(f.message, HasSubstr("does not match its checksum"));

  other = good;
  other.kind = "something.else";
  store.put_record("r#visits.0", other);
  EXPECT_EQ(failure_of([&] { Agent::restore(store, "t", "r"); }).kind, Error::Kind::kCorruption);

  store.remove_records({"r#visits.0"});
  f = failure_of([&] { Agent::restore(store, "t", "r"); });
  EXPECT_EQ(f.kind, Error::Kind::kCorruption);
  EXPECT_THAT(f.message, HasSubstr("'r#visits.0' is missing"));

  store.put_record("r#visits.0", good);
  EXPECT_EQ(all_visits(Agent::restore(store, "t", "r")), all_visits(agent));
}

// A chain long enough for several chunks: 1.5Mi states x 2 actions = 3Mi pairs, so 3 chunks of
// visit counts (1Mi uint32 each) and 6 of q.
TEST_F(AgentPayload, OnlyChangedChunksRewritesOnlyTheChunksThatChanged) {
  const Chain big(uint64_t{3} << 19, 10);
  Store store = open();
  Agent agent = Agent::create(big.zero_table(), {}, "big");
  agent.learn(0, 1, 1.0, 1, false);
  SaveReport first = agent.save(store, "t", "r");
  EXPECT_EQ(first.payload_chunks_written, 3u);
  EXPECT_EQ(first.table.chunks_written, 6u);

  // Nothing changed: nothing rewritten.
  SaveReport same = agent.save(store, "t", "r", {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(same.payload_chunks_written, 0u);
  EXPECT_EQ(same.payload_chunks_unchanged, 3u);
  EXPECT_EQ(same.table.chunks_written, 0u);

  // One pair of the last chunk learned: its q chunk and its visit chunk are written.
  const uint64_t last_state = big.length - 2;
  agent.learn(last_state, 0, 2.0, last_state + 1, false);
  SaveReport one = agent.save(store, "t", "r", {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(one.payload_chunks_written, 1u);
  EXPECT_EQ(one.payload_chunks_unchanged, 2u);
  EXPECT_EQ(one.table.chunks_written, 1u);
  EXPECT_EQ(one.table.chunks_unchanged, 5u);

  const Agent back = Agent::restore(store, "t", "r");
  EXPECT_EQ(back.visits(0, 1), 1u);
  EXPECT_EQ(back.visits(last_state, 0), 1u);
  EXPECT_EQ(all_visits(back), all_visits(agent));
  EXPECT_TRUE(same_bits(back.table().q, agent.table().q));

  // Without the option every chunk is written again; the result is the same.
  SaveReport full = agent.save(store, "t", "r", {.replace = true});
  EXPECT_EQ(full.payload_chunks_written, 3u);
  EXPECT_EQ(all_visits(Agent::restore(store, "t", "r")), all_visits(agent));

  // A smaller table saved under the same key leaves no chunk of the larger one behind.
  agent.adopt({"chain@1", env_.zero_table(), "", ""});
  run_episode(agent, env_);
  agent.save(store, "t", "r", {.replace = true, .only_changed_chunks = true});
  EXPECT_EQ(payload_keys(store), std::vector<std::string>{"r#visits.0"});
  EXPECT_EQ(all_visits(Agent::restore(store, "t", "r")), all_visits(agent));
  EXPECT_TRUE(store.verify().ok());
}

TEST_F(AgentPayload, ChunksOfAnotherRecordWithALongerKeyAreNeverRemoved) {
  Store store = store_with_start();
  Agent agent = Agent::load(store, "chain@1", {});
  run_episode(agent, env_);
  agent.save(store, "t1", "a#visits");  // its chunk: "a#visits#visits.0"
  agent.save(store, "t2", "a");
  agent.save(store, "t2", "a", {.replace = true, .only_changed_chunks = true});
  EXPECT_THAT(payload_keys(store),
              ::testing::UnorderedElementsAre("a#visits.0", "a#visits#visits.0"));
  EXPECT_NO_THROW(Agent::restore(store, "t1", "a#visits"));
  EXPECT_NO_THROW(Agent::restore(store, "t2", "a"));
}

// tests/agent/data/learner-v2.json: a record of version 2 (sparse visit counts inside the
// archive) written by the previous qmigrate, with its table's q values, the learner state it
// holds and what the saved agent did next.
TEST_F(AgentPayload, ARecordOfVersionTwoStillRestoresAndContinues) {
  std::ifstream in(QMIGRATE_SOURCE_DIR "/tests/agent/data/learner-v2.json");
  ASSERT_TRUE(in) << "fixture missing";
  const nlohmann::json fixture = nlohmann::json::parse(in);
  QTable table = env_.zero_table();
  const auto q_bits = fixture["q_bits"].get<std::vector<uint64_t>>();
  ASSERT_EQ(q_bits.size(), table.q.size());
  for (size_t i = 0; i < q_bits.size(); ++i) table.q[i] = std::bit_cast<double>(q_bits[i]);
  Store store = open();
  store.write("chain@1-trained", table, "{}");  // the same content hash as when it was saved
  const std::string text = fixture["record"].get<std::string>();
  StoredRecord record{std::string(kLearnerRecordKind), 2, {}};
  record.bytes.resize(text.size());
  std::memcpy(record.bytes.data(), text.data(), text.size());
  ASSERT_EQ(fixture["record_version"], 2);
  store.put_record("learner", record);

  Agent back = Agent::restore(store, "chain@1-trained", "learner");
  EXPECT_EQ(back.episodes(), fixture["episodes"].get<uint64_t>());
  EXPECT_EQ(back.steps(), fixture["steps"].get<uint64_t>());
  EXPECT_EQ(back.skipped_rewards(), fixture["skipped_rewards"].get<uint64_t>());
  EXPECT_EQ(back.options().temperature.clock, TemperatureClock::kSteps);
  EXPECT_EQ(back.options().reward_check.on_bad, BadReward::kClamp);
  EXPECT_EQ(back.options().seed, 2026u);
  EXPECT_EQ(all_visits(back), fixture["visits"].get<std::vector<uint32_t>>());
  std::vector<uint64_t> actions;
  for (int i = 0; i < 3; ++i) run_episode(back, env_, &actions);
  EXPECT_EQ(actions, fixture["next_actions"].get<std::vector<uint64_t>>());
  std::vector<uint64_t> after;
  for (double q : back.table().q) after.push_back(std::bit_cast<uint64_t>(q));
  EXPECT_EQ(after, fixture["q_bits_after"].get<std::vector<uint64_t>>());

  // Saved again, it is a version-3 record with the visit counts as a payload chunk.
  back.save(store, "chain@1-more", "learner-3");
  EXPECT_EQ(store.get_record("learner-3")->version, 3u);
  EXPECT_EQ(all_visits(Agent::restore(store, "chain@1-more", "learner-3")), all_visits(back));
}

}  // namespace
}  // namespace qmigrate
