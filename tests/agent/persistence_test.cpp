// Agent::save / Agent::restore: the table with its lineage, the learner record, a bit-identical
// resume, and damaged or mismatched records.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <bit>
#include <cstring>
#include <functional>
#include <nlohmann/json.hpp>
#include <vector>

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
using testing::TempDir;

using testing_common::kind_of;
using testing_common::message_of;

using AgentPersistence = testing::ChainStoreTest;
using testing::same_bits;

TEST_F(AgentPersistence, SaveWritesTableLineageAndRecord) {
  Store store = store_with_start();
  AgentOptions o;
  o.seed = 11;
  Agent agent = Agent::load(store, "chain@1", o);
  EXPECT_EQ(agent.from_table(), "chain@1");
  for (int i = 0; i < 12; ++i) run_episode(agent, env_);
  agent.save(store, "chain@1-trained", "agent/chain");

  const std::optional<TableInfo> info = store.find("chain@1-trained");
  ASSERT_TRUE(info);
  const nlohmann::json lineage = nlohmann::json::parse(info->lineage_json);
  EXPECT_EQ(lineage["kind"], "training");
  EXPECT_EQ(lineage["trained_episodes"], 12);
  EXPECT_EQ(lineage["from_table"], "chain@1");
  EXPECT_EQ(lineage["summary"], "trained 12 episodes from chain@1");
  EXPECT_EQ(lineage["learner_record"], "agent/chain");
  EXPECT_EQ(lineage["options"]["policy"], "softmax");
  EXPECT_EQ(lineage["options"]["seed"], 11);
  EXPECT_THAT(lineage["tool"].get<std::string>(), HasSubstr("qmigrate "));
  EXPECT_TRUE(lineage.contains("time"));

  const QTable stored = store.read("chain@1-trained");
  EXPECT_TRUE(same_bits(stored.q, agent.table().q));
  const std::optional<StoredRecord> record = store.get_record("agent/chain");
  ASSERT_TRUE(record);
  EXPECT_EQ(record->kind, kLearnerRecordKind);
  EXPECT_EQ(record->version, kLearnerRecordVersion);
  // The start table is never changed.
  EXPECT_TRUE(same_bits(store.read("chain@1").q, env_.zero_table().q));
}

TEST_F(AgentPersistence, RestoreRoundTripsTheLearnerState) {
  Store store = store_with_start();
  AgentOptions o;
  o.policy = Policy::kEpsilonGreedy;
  o.epsilon = 0.25;
  o.temperature = kCrossroadTemperature;
  o.alpha = 0.3;
  o.gamma = 0.8;
  o.seed = 99;
  o.uncertainty_step.enabled = true;
  o.uncertainty_step.width_scale = 2.5;
  Agent agent = Agent::load(store, "chain@1", o);
  for (int i = 0; i < 5; ++i) run_episode(agent, env_);
  agent.save(store, "t", "r");

  const Agent back = Agent::restore(store, "t", "r");
  EXPECT_EQ(back.options().policy, Policy::kEpsilonGreedy);
  EXPECT_EQ(back.options().epsilon, 0.25);
  EXPECT_EQ(back.options().temperature.scale, 5.0);
  EXPECT_EQ(back.options().alpha, 0.3);
  EXPECT_EQ(back.options().gamma, 0.8);
  EXPECT_EQ(back.options().seed, 99u);
  EXPECT_TRUE(back.options().uncertainty_step.enabled);
  EXPECT_EQ(back.options().uncertainty_step.width_scale, 2.5);
  EXPECT_EQ(back.episodes(), 5u);
  EXPECT_EQ(back.steps(), agent.steps());
  EXPECT_EQ(back.from_table(), "chain@1");
  EXPECT_TRUE(same_bits(back.table().q, agent.table().q));
  for (uint64_t s = 0; s < env_.length; ++s) {
    for (uint64_t a = 0; a < 2; ++a) EXPECT_EQ(back.visits(s, a), agent.visits(s, a));
  }
  // A second save of the restored agent keeps counting from the original start.
  Agent more = back;
  run_episode(more, env_);
  more.save(store, "t2", "r2");
  const nlohmann::json lineage = nlohmann::json::parse(store.find("t2")->lineage_json);
  EXPECT_EQ(lineage["summary"], "trained 6 episodes from chain@1");
}

// The resume test: N episodes uninterrupted versus k episodes, save, restore into a
// fresh Agent, N - k more. Q-tables, visit counts and every action must agree bit for bit.
void check_resume(AgentOptions options, int total, int stop_at, int stop_step_in_episode,
                  Store& store, Chain env) {
  Agent uninterrupted = Agent::create(env.zero_table(), options, "chain@1");
  std::vector<uint64_t> expected_actions;
  for (int e = 0; e < total; ++e) {
    std::vector<uint64_t> actions;
    run_episode(uninterrupted, env, &actions);
    if (e >= stop_at)
      expected_actions.insert(expected_actions.end(), actions.begin(), actions.end());
  }

  std::vector<uint64_t> resumed_actions;
  {
    Agent first = Agent::create(env.zero_table(), options, "chain@1");
    for (int e = 0; e < stop_at; ++e) run_episode(first, env);
    if (stop_step_in_episode < 0) {
      first.save(store, "trained", "learner", {.replace = true});
    } else {
      // Stop in the middle of episode `stop_at`: the environment's own state (the position)
      // is the controller's business; the agent's state is saved mid-episode.
      env.reset();
      first.begin_episode();
      uint64_t s = env.pos;
      for (int i = 0; i < stop_step_in_episode; ++i) {
        const uint64_t a = first.act(s);
        resumed_actions.push_back(a);
        const Chain::Step st = env.step(a);
        first.learn(s, a, st.reward, st.next, st.terminal);
        s = st.next;
        ASSERT_FALSE(st.terminal || st.cut) << "choose an earlier stop step";
      }
      first.save(store, "trained", "learner", {.replace = true});
    }
  }  // the first controller is gone

  Agent resumed = Agent::restore(store, "trained", "learner");
  int e = stop_at;
  if (stop_step_in_episode >= 0) {
    ASSERT_TRUE(resumed.in_episode());
    uint64_t s = env.pos;
    for (;;) {
      const uint64_t a = resumed.act(s);
      resumed_actions.push_back(a);
      const Chain::Step st = env.step(a);
      resumed.learn(s, a, st.reward, st.next, st.terminal);
      s = st.next;
      if (st.terminal || st.cut) break;
    }
    resumed.end_episode();
    ++e;
  }
  for (; e < total; ++e) run_episode(resumed, env, &resumed_actions);

  EXPECT_EQ(resumed.episodes(), uninterrupted.episodes());
  EXPECT_EQ(resumed.steps(), uninterrupted.steps());
  EXPECT_EQ(resumed_actions, expected_actions);
  EXPECT_TRUE(same_bits(resumed.table().q, uninterrupted.table().q));
  for (uint64_t s = 0; s < env.length; ++s) {
    for (uint64_t a = 0; a < 2; ++a) ASSERT_EQ(resumed.visits(s, a), uninterrupted.visits(s, a));
  }
  // And the futures agree too: the same next draws.
  for (int i = 0; i < 100; ++i)
    ASSERT_EQ(resumed.act(uint64_t(i) % env.length), uninterrupted.act(uint64_t(i) % env.length));
}

TEST_F(AgentPersistence, ResumeIsBitIdenticalSoftmax) {
  Store store = open();
  AgentOptions o;
  o.temperature = kCrossroadTemperature;
  o.seed = 2026;
  check_resume(o, 60, 23, -1, store, env_);
}

TEST_F(AgentPersistence, ResumeIsBitIdenticalEpsilonGreedyWithUncertaintyStep) {
  Store store = open();
  AgentOptions o;
  o.policy = Policy::kEpsilonGreedy;
  o.epsilon = 0.2;
  o.uncertainty_step.enabled = true;  // no effect on this unmigrated table, but stored
  o.seed = 3;
  check_resume(o, 40, 17, -1, store, env_);
}

TEST_F(AgentPersistence, ResumeIsBitIdenticalFromTheMiddleOfAnEpisode) {
  Store store = open();
  AgentOptions o;
  o.seed = 8;
  check_resume(o, 30, 12, 2, store, env_);
}

TEST_F(AgentPersistence, ResumeOfAMigratedStartKeepsItsInterval) {
  // A migrated start: lo, hi, sources travel with the saved table so that the uncertainty step
  // continues identically after a restart.
  Store store = open();
  QTable start = env_.zero_table();
  const size_t n = start.q.size();
  start.lo.assign(n, -1.0);
  start.hi.assign(n, 1.0);
  start.sources.assign(n, 1);
  start.sources[3] = 0;
  start.lo[3] = start.hi[3] = std::numeric_limits<double>::quiet_NaN();
  start.hi[5] = 3.0;
  store.write("migrated", start, "{}");
  AgentOptions o;
  o.uncertainty_step.enabled = true;
  o.seed = 17;
  Agent straight = Agent::load(store, "migrated", o);
  Agent first = Agent::load(store, "migrated", o);
  for (int e = 0; e < 8; ++e) {
    run_episode(straight, env_);
    run_episode(first, env_);
  }
  first.save(store, "trained", "learner");
  Agent resumed = Agent::restore(store, "trained", "learner");
  EXPECT_TRUE(resumed.table().migrated());
  EXPECT_TRUE(same_bits(resumed.table().lo, start.lo));
  for (int e = 0; e < 8; ++e) {
    run_episode(straight, env_);
    run_episode(resumed, env_);
  }
  EXPECT_TRUE(same_bits(resumed.table().q, straight.table().q));
  EXPECT_EQ(resumed.step_size(1, 1), straight.step_size(1, 1));
}

TEST_F(AgentPersistence, ExistingNamesNeedReplace) {
  Store store = store_with_start();
  Agent agent = Agent::load(store, "chain@1", {});
  agent.save(store, "t", "r");
  EXPECT_EQ(kind_of([&] { agent.save(store, "t", "r-other"); }), Error::Kind::kExists);
  EXPECT_EQ(kind_of([&] { agent.save(store, "t-other", "r"); }), Error::Kind::kExists);
  // Nothing of a refused save is written: the transaction rolled back.
  EXPECT_FALSE(store.find("t-other"));
  EXPECT_FALSE(store.get_record("r-other"));
  run_episode(agent, env_);
  agent.save(store, "t", "r", {.replace = true});
  EXPECT_EQ(Agent::restore(store, "t", "r").episodes(), 1u);
}

TEST_F(AgentPersistence, WorksWithAReadOnlyStore) {
  {
    Store store = store_with_start();
    Agent agent = Agent::load(store, "chain@1", {});
    run_episode(agent, env_);
    agent.save(store, "t", "r");
  }
  const Store read_only = Store::open(dir_.path() / "agent.db", Store::Access::kReadOnly);
  EXPECT_EQ(Agent::restore(read_only, "t", "r").episodes(), 1u);
  EXPECT_EQ(Agent::load(read_only, "chain@1", {}).episodes(), 0u);
}

// --- Missing, mismatched, newer and damaged records

class AgentRecordErrors : public testing::ChainStoreTest {
 protected:
  void SetUp() override {
    Store store = store_with_start();
    Agent agent = Agent::load(store, "chain@1", {});
    for (int i = 0; i < 3; ++i) run_episode(agent, env_);
    agent.save(store, "t", "r");
    agent.save(store, "u", "r-of-u");
    good_ = *store.get_record("r");
  }
  // Stores `record` under "bad" (with a copy of the payload chunks of "r") and restores table
  // "t" with it.
  Error::Kind restore_with(const StoredRecord& record, std::string* message = nullptr) {
    Store store = open();
    store.put_record("bad", record);
    for (const RecordInfo& info : store.records()) {
      if (info.key.starts_with("r#"))
        store.put_record("bad" + info.key.substr(1), *store.get_record(info.key));
    }
    try {
      Agent::restore(store, "t", "bad");
    } catch (const Error& e) {
      if (message) *message = e.what();
      return e.kind();
    }
    return Error::Kind::kIo;  // stands for "no error" here
  }
  StoredRecord with_text(std::string text) const {
    StoredRecord r = good_;
    r.bytes.resize(text.size());
    std::memcpy(r.bytes.data(), text.data(), text.size());
    return r;
  }
  std::string text() const {
    return std::string(reinterpret_cast<const char*>(good_.bytes.data()), good_.bytes.size());
  }
  StoredRecord good_;
};

TEST_F(AgentRecordErrors, MissingTableOrRecord) {
  Store store = open();
  EXPECT_EQ(kind_of([&] { Agent::restore(store, "t", "nope"); }), Error::Kind::kNotFound);
  EXPECT_EQ(kind_of([&] { Agent::restore(store, "nope", "r"); }), Error::Kind::kNotFound);
  EXPECT_EQ(kind_of([&] { Agent::load(store, "nope", {}); }), Error::Kind::kNotFound);
}

TEST_F(AgentRecordErrors, ARecordOfAnotherTable) {
  Store store = open();
  EXPECT_THAT(message_of([&] { Agent::restore(store, "t", "r-of-u"); }),
              HasSubstr("belongs to table 'u'"));
  EXPECT_EQ(kind_of([&] { Agent::restore(store, "t", "r-of-u"); }), Error::Kind::kInvalid);
}

TEST_F(AgentRecordErrors, ATableReplacedAfterTheRecord) {
  Store store = open();
  QTable other = env_.zero_table();
  other.q[0] = 1.0;
  store.write("t", other, "{}", {.replace = true});
  EXPECT_THAT(message_of([&] { Agent::restore(store, "t", "r"); }),
              HasSubstr("replaced after the record"));
}

TEST_F(AgentRecordErrors, AnotherKindOrANewerVersion) {
  StoredRecord other = good_;
  other.kind = "qlab.run";
  std::string message;
  EXPECT_EQ(restore_with(other, &message), Error::Kind::kInvalid);
  EXPECT_THAT(message, HasSubstr("is a 'qlab.run' record"));
  StoredRecord newer = good_;
  newer.version = kLearnerRecordVersion + 1;
  EXPECT_EQ(restore_with(newer, &message), Error::Kind::kUnsupported);
  EXPECT_THAT(message, HasSubstr("up to version " + std::to_string(kLearnerRecordVersion)));
  StoredRecord zero = good_;
  zero.version = 0;
  EXPECT_EQ(restore_with(zero), Error::Kind::kCorruption);
}

TEST_F(AgentRecordErrors, GarbageAndEmptyBytes) {
  EXPECT_EQ(restore_with(with_text("")), Error::Kind::kCorruption);
  EXPECT_EQ(restore_with(with_text("hello world")), Error::Kind::kCorruption);
  EXPECT_EQ(restore_with(with_text(std::string(1000, '\xff'))), Error::Kind::kCorruption);
  std::string message;
  EXPECT_EQ(restore_with(with_text(text() + " 17"), &message), Error::Kind::kCorruption);
  EXPECT_THAT(message, HasSubstr("trailing bytes"));
}

TEST_F(AgentRecordErrors, EveryTruncationIsCorruption) {
  const std::string full = text();
  for (size_t length = 0; length < full.size(); ++length) {
    const std::string cut = full.substr(0, length);
    // Whitespace at the end is not information: cutting it off leaves a good record.
    if (cut.find_last_not_of(" \n") + 1 < full.find_last_not_of(" \n") + 1) {
      std::vector<std::byte> bytes(cut.size());
      std::memcpy(bytes.data(), cut.data(), cut.size());
      EXPECT_EQ(kind_of([&] { agent::decode(bytes, "test"); }), Error::Kind::kCorruption)
          << "length " << length;
    }
  }
}

TEST_F(AgentRecordErrors, FieldsThatDoNotFitTheTable) {
  const agent::LearnerState good = agent::decode(good_.bytes, "test");
  const auto restore_state = [&](auto change) {
    agent::LearnerState s = good;
    change(s);
    StoredRecord r = good_;
    r.bytes = agent::encode(s);
    return restore_with(r);
  };
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.pair_count = 99; }),
            Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.policy = 9; }), Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.alpha = -1; }), Error::Kind::kCorruption);
  EXPECT_EQ(restore_state(
                [](agent::LearnerState& s) { s.gamma = std::numeric_limits<double>::quiet_NaN(); }),
            Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.rng_state = "1 2 3"; }),
            Error::Kind::kCorruption);
  // The manifest of the visit counts' payload chunks.
  ASSERT_EQ(good.arrays.size(), 1u);
  ASSERT_EQ(good.arrays[0].chunks.size(), 1u);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.arrays[0].elements = 13; }),
            Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.arrays[0].element_size = 8; }),
            Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.arrays[0].chunks.clear(); }),
            Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.arrays[0].chunks[0].checksum ^= 1; }),
            Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.arrays[0].chunks[0].codec = 7; }),
            Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.arrays[0].chunks[0].stored_bytes += 1; }),
            Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.arrays.push_back(s.arrays[0]); }),
            Error::Kind::kCorruption);
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.arrays[0].name = "traces"; }),
            Error::Kind::kUnsupported);  // an array of a newer qmigrate
  EXPECT_EQ(restore_state([](agent::LearnerState& s) { s.schema_id = "chain@2"; }),
            Error::Kind::kInvalid);
  // An untouched re-encoding restores fine.
  EXPECT_EQ(restore_state([](agent::LearnerState&) {}), Error::Kind::kIo);
}

TEST_F(AgentRecordErrors, HugeLengthsAreRefusedBeforeAllocating) {
  // The first field is table_name's length: claim 2^60 bytes.
  agent::LearnerState s = agent::decode(good_.bytes, "test");
  s.table_name = "X";
  std::vector<std::byte> bytes = agent::encode(s);
  std::string forged(reinterpret_cast<const char*>(bytes.data()), bytes.size());
  // The length "1" of "X" stands before the base64 text of "X", "WA==".
  const size_t at = forged.find("1\n\nWA==");
  ASSERT_NE(at, std::string::npos);
  forged.replace(at, 1, "1152921504606846976");
  std::string message;
  EXPECT_EQ(restore_with(with_text(forged), &message), Error::Kind::kCorruption);
  EXPECT_THAT(message, HasSubstr("the length of table_name exceeds the record"));
}

TEST_F(AgentRecordErrors, ChangedBytesNeverCrash) {
  // Any single changed byte either still restores (a value like a count changed within its
  // domain) or is an Error; never a crash or another exception.
  const std::string full = text();
  Store store = open();
  for (size_t i = 0; i < full.size(); i += 23) {
    for (char c : {'0', '9', 'x', ' '}) {
      std::string changed = full;
      changed[i] = c;
      StoredRecord r = with_text(changed);
      store.put_record("bad", r);
      try {
        Agent::restore(store, "t", "bad");
      } catch (const Error&) {
      }
    }
  }
}

}  // namespace
}  // namespace qmigrate
