// The C interface: statuses and messages instead of exceptions, handles, the agent calls.
#include "qmigrate/c_api.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <random>
#include <string>

#include "qmigrate/store.h"

namespace {

using ::testing::HasSubstr;

const char* kChain = R"({"name":"chain","version":1,
  "state":[{"name":"pos","type":"int","min":0,"max":4}],
  "action":[{"name":"move","type":"enum","values":["L","R"]}]})";

class CApi : public ::testing::Test {
 protected:
  void SetUp() override {
    std::random_device rd;
    dir_ = std::filesystem::temp_directory_path() / ("qmigrate-capi-" + std::to_string(rd()));
    std::filesystem::create_directories(dir_);
    ASSERT_EQ(qmigrate_store_open((dir_ / "c.db").c_str(), 1, &store_), QMIGRATE_OK);
    ASSERT_EQ(qmigrate_store_create_table(store_, kChain, "chain@1", 0.0, 0), QMIGRATE_OK);
    qmigrate_agent_options_default(&options_);
    ASSERT_EQ(qmigrate_agent_load(store_, "chain@1", &options_, &agent_), QMIGRATE_OK);
  }
  void TearDown() override {
    qmigrate_agent_free(agent_);
    qmigrate_store_close(store_);
    std::filesystem::remove_all(dir_);
  }

  std::filesystem::path dir_;
  qmigrate_store* store_ = nullptr;
  qmigrate_agent* agent_ = nullptr;
  qmigrate_agent_options options_{};
};

TEST_F(CApi, ErrorsAreStatusesWithAMessage) {
  uint64_t a = 99;
  EXPECT_EQ(qmigrate_agent_act(agent_, 5, nullptr, &a), QMIGRATE_INVALID);
  EXPECT_EQ(a, 99u);  // out-parameters are written only on success
  EXPECT_THAT(qmigrate_last_error(), HasSubstr("state 5 is out of range"));
  EXPECT_EQ(qmigrate_agent_learn(agent_, 0, 0, NAN, 1, QMIGRATE_CONTINUES), QMIGRATE_INVALID);
  EXPECT_EQ(qmigrate_agent_end_episode(agent_), QMIGRATE_INVALID);
  EXPECT_EQ(qmigrate_agent_act(nullptr, 0, nullptr, &a), QMIGRATE_INVALID);
  EXPECT_THAT(qmigrate_last_error(), HasSubstr("agent is NULL"));
  EXPECT_EQ(qmigrate_agent_learn(agent_, 0, 0, 1.0, 1, static_cast<qmigrate_transition>(3)),
            QMIGRATE_INVALID);
  qmigrate_agent* other = nullptr;
  EXPECT_EQ(qmigrate_agent_load(store_, "missing", &options_, &other), QMIGRATE_NOT_FOUND);
  EXPECT_EQ(other, nullptr);
  EXPECT_EQ(qmigrate_agent_restore(store_, "chain@1", "no-record", nullptr, &other),
            QMIGRATE_NOT_FOUND);
  qmigrate_store* none = nullptr;
  EXPECT_EQ(qmigrate_store_open((dir_ / "absent.db").c_str(), 0, &none), QMIGRATE_NOT_FOUND);
  options_.alpha = 0.0;
  EXPECT_EQ(qmigrate_agent_load(store_, "chain@1", &options_, &other), QMIGRATE_INVALID);
  EXPECT_THAT(qmigrate_last_error(), HasSubstr("alpha"));
  EXPECT_STREQ(qmigrate_status_name(QMIGRATE_CORRUPTION), "corruption");
}

TEST_F(CApi, LearnSaveRestoreContinue) {
  ASSERT_EQ(qmigrate_agent_begin_episode(agent_), QMIGRATE_OK);
  for (int i = 0; i < 50; ++i) {
    uint64_t a = 0;
    ASSERT_EQ(qmigrate_agent_act(agent_, i % 5, nullptr, &a), QMIGRATE_OK);
    ASSERT_EQ(qmigrate_agent_learn(agent_, i % 5, a, -1.0, (i + 1) % 5, QMIGRATE_TRUNCATED),
              QMIGRATE_OK);
  }
  EXPECT_EQ(qmigrate_agent_steps(agent_), 50u);
  EXPECT_EQ(qmigrate_agent_episode_reward(agent_), -50.0);
  ASSERT_EQ(qmigrate_agent_save(agent_, store_, "trained", "learner", 0), QMIGRATE_OK);
  EXPECT_EQ(qmigrate_agent_save(agent_, store_, "trained", "learner", 0), QMIGRATE_EXISTS);
  qmigrate_agent_options changed = options_;
  changed.policy = QMIGRATE_GREEDY;
  qmigrate_agent* back = nullptr;
  ASSERT_EQ(qmigrate_agent_restore(store_, "trained", "learner", &changed, &back), QMIGRATE_OK);
  const double* row = nullptr;
  ASSERT_EQ(qmigrate_agent_q_row(back, 2, &row), QMIGRATE_OK);
  const double* original = nullptr;
  ASSERT_EQ(qmigrate_agent_q_row(agent_, 2, &original), QMIGRATE_OK);
  EXPECT_EQ(row[0], original[0]);
  EXPECT_EQ(row[1], original[1]);
  uint64_t greedy = 0, acted = 0;
  ASSERT_EQ(qmigrate_agent_greedy(back, 2, nullptr, &greedy), QMIGRATE_OK);
  if (row[0] != row[1]) {
    ASSERT_EQ(qmigrate_agent_act(back, 2, nullptr, &acted), QMIGRATE_OK);  // greedy now
    EXPECT_EQ(acted, greedy);
  }
  const unsigned char only_right[] = {0, 1};
  ASSERT_EQ(qmigrate_agent_act(back, 2, only_right, &acted), QMIGRATE_OK);
  EXPECT_EQ(acted, 1u);
  double p[2];
  ASSERT_EQ(qmigrate_agent_probabilities(back, 2, p, 2), QMIGRATE_OK);
  EXPECT_NEAR(p[0] + p[1], 1.0, 1e-12);
  EXPECT_EQ(qmigrate_agent_probabilities(back, 2, p, 1), QMIGRATE_INVALID);
  char text[16];
  size_t needed = 0;
  ASSERT_EQ(qmigrate_agent_format_action(back, 1, text, sizeof text, &needed), QMIGRATE_OK);
  EXPECT_STREQ(text, "move=R");
  EXPECT_EQ(needed, 7u);
  EXPECT_EQ(qmigrate_agent_format_action(back, 1, text, 3, &needed), QMIGRATE_INVALID);
  uint64_t s = 0;
  ASSERT_EQ(qmigrate_agent_parse_state(back, "pos=3", &s), QMIGRATE_OK);
  EXPECT_EQ(s, 3u);
  EXPECT_EQ(qmigrate_agent_parse_state(back, "pos=9", &s), QMIGRATE_INVALID);
  EXPECT_EQ(qmigrate_agent_set_temperature(back, 1.0, 0.01, 0.5, 1), QMIGRATE_OK);
  EXPECT_DOUBLE_EQ(qmigrate_agent_temperature(back), std::exp(-0.5) + 0.5);  // 50 steps
  EXPECT_EQ(qmigrate_agent_set_epsilon(back, 1.5), QMIGRATE_INVALID);
  EXPECT_EQ(qmigrate_agent_set_policy(back, static_cast<qmigrate_policy>(3)), QMIGRATE_INVALID);
  qmigrate_agent_free(back);
}

}  // namespace

namespace {

// Another connection holds the write lock: try_save is QMIGRATE_BUSY at once, save after the
// busy timeout; both write nothing, and both succeed once the lock is free.
TEST_F(CApi, TrySaveIsBusyAtOnceUnderAHeldWriteLock) {
  qmigrate_store* mine = nullptr;
  ASSERT_EQ(qmigrate_store_open_with_timeout((dir_ / "c.db").c_str(), 1, 100, &mine), QMIGRATE_OK);
  {
    qmigrate::Store holder =
        qmigrate::Store::open(dir_ / "c.db", qmigrate::Store::Access::kReadWrite);
    qmigrate::Store::Transaction lock(holder);
    holder.put_record("busy", {"test", 1, {}});
    EXPECT_EQ(qmigrate_agent_try_save(agent_, mine, "trained", "learner", 0, 0), QMIGRATE_BUSY);
    EXPECT_THAT(qmigrate_last_error(), HasSubstr("busy"));
    EXPECT_STREQ(qmigrate_status_name(QMIGRATE_BUSY), "busy");
    EXPECT_EQ(qmigrate_agent_save(agent_, mine, "trained", "learner", 0), QMIGRATE_BUSY);
    EXPECT_THAT(qmigrate_last_error(), HasSubstr("waited 100 ms"));
  }  // rolled back
  EXPECT_EQ(qmigrate_agent_try_save(agent_, mine, "trained", "learner", 0, 0), QMIGRATE_OK);
  EXPECT_EQ(qmigrate_agent_try_save(agent_, mine, "trained", "learner", 1, 1), QMIGRATE_OK);
  qmigrate_store* bad = nullptr;
  EXPECT_EQ(qmigrate_store_open_with_timeout((dir_ / "c.db").c_str(), 1, -1, &bad),
            QMIGRATE_INVALID);
  qmigrate_store_close(mine);
}

}  // namespace
