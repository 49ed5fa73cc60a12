// Small deterministic environments and helpers for the agent tests.
#pragma once

#include <cstdint>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "qmigrate/agent.h"
#include "qmigrate/schema.h"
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

}  // namespace qmigrate::testing
