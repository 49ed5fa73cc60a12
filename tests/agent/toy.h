// Small deterministic environments and helpers for the agent tests.
#pragma once

#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "qmigrate/agent.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"

namespace qmigrate::testing {

// A chain of `length` cells 0..length-1. The agent starts in cell 0; "R" moves right, "L" left
// (bounded at 0). Each step costs -1; reaching the last cell gives +10 and ends the episode.
// An episode is also cut after `max_steps` steps (not terminal: the agent bootstraps).
struct Chain {
  explicit Chain(uint64_t length_, uint64_t max_steps_ = 100)
      : length(length_), max_steps(max_steps_) {}

  std::string schema_json() const {
    return R"({"name":"chain","version":1,"state":[{"name":"pos","type":"int","min":0,"max":)" +
           std::to_string(length - 1) +
           R"(}],"action":[{"name":"move","type":"enum","values":["L","R"]}]})";
  }
  Schema schema() const { return Schema::from_json(schema_json(), "chain.json"); }
  QTable zero_table() const {
    QTable t{schema(), {}, {}, {}, {}};
    t.q.assign(t.schema.pair_count(), 0.0);
    return t;
  }

  void reset() {
    pos = 0;
    steps = 0;
  }
  struct Step {
    double reward;
    uint64_t next;
    bool terminal;
    bool cut;
  };
  Step step(uint64_t action) {
    if (action == 1) {
      ++pos;
    } else if (pos > 0) {
      --pos;
    }
    ++steps;
    const bool terminal = pos == length - 1;
    return {terminal ? 10.0 : -1.0, pos, terminal, !terminal && steps >= max_steps};
  }

  uint64_t length;
  uint64_t max_steps;
  uint64_t pos = 0;
  uint64_t steps = 0;
};

// Runs one episode with learning; appends the actions taken to `actions` when given.
inline double run_episode(Agent& agent, Chain& env, std::vector<uint64_t>* actions = nullptr) {
  env.reset();
  agent.begin_episode();
  uint64_t s = env.pos;
  for (;;) {
    const uint64_t a = agent.act(s);
    if (actions) actions->push_back(a);
    const Chain::Step st = env.step(a);
    agent.learn(s, a, st.reward, st.next, st.terminal);
    s = st.next;
    if (st.terminal || st.cut) break;
  }
  const double reward = agent.episode_reward();
  agent.end_episode();
  return reward;
}

// A fresh directory under the system's temporary directory, removed by the destructor.
class TempDir {
 public:
  TempDir() {
    std::random_device rd;
    path_ = std::filesystem::temp_directory_path() /
            ("qmigrate-agent-test-" + std::to_string(rd()) + std::to_string(rd()));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// Bitwise equality of two Q-tables (0.0 vs -0.0 and NaN payloads count).
inline bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

// The fixture of the agent tests: a 7-cell chain (7 states, 2 actions; episodes cut after 60
// steps) and a store "agent.db" in a fresh directory.
class ChainStoreTest : public ::testing::Test {
 protected:
  Store open(const StoreOptions& options = {}) {
    return Store::open(dir_.path() / "agent.db", Store::Access::kReadWrite, options);
  }
  // A store holding the start table "chain@1" (all zeros).
  Store store_with_start() {
    Store store = open();
    store.write("chain@1", env_.zero_table(), "{}");
    return store;
  }
  // The chain's table with every q = `value`.
  QTable filled(double value) const {
    QTable t = env_.zero_table();
    for (double& q : t.q) q = value;
    return t;
  }

  TempDir dir_;
  Chain env_{7, 60};
};

}  // namespace qmigrate::testing
