// A tiny controller on the installed qmigrate: a corridor of 6 cells, reward -1 per step and
// +10 at the far end. It creates a store, stores an untrained table of its schema, learns for
// some episodes with the paper's softmax schedule, saves, restarts from the store and checks
// that the restarted agent goes on exactly like the one that kept running.
#include <cstdint>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <string>
#include <system_error>

#include <unistd.h>

#include "qmigrate/agent.h"
#include "qmigrate/error.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"

namespace {

const char* kSchema = R"({
  "name": "corridor", "version": 1, "description": "consumer test",
  "state": [{"name": "pos", "type": "int", "min": 0, "max": 5}],
  "action": [{"name": "move", "type": "enum", "values": ["L", "R"]}]
})";

// One episode of the corridor; returns the summed reward.
double run_episode(qmigrate::Agent& agent) {
  agent.begin_episode();
  int64_t pos = 0;
  for (int step = 0; step < 100; ++step) {
    const uint64_t s = agent.parse_state("pos=" + std::to_string(pos));
    const uint64_t a = agent.act(s);
    pos += agent.format_action(a) == "move=R" ? 1 : (pos > 0 ? -1 : 0);
    const bool terminal = pos == 5;
    agent.learn(s, a, terminal ? 10.0 : -1.0, agent.parse_state("pos=" + std::to_string(pos)),
                terminal);
    if (terminal) break;
  }
  const double reward = agent.episode_reward();
  agent.end_episode();
  return reward;
}

int run(const std::filesystem::path& dir) {
  qmigrate::Store store =
      qmigrate::Store::open(dir / "controller.db", qmigrate::Store::Access::kReadWrite);
  qmigrate::QTable start;
  start.schema = qmigrate::Schema::from_json(kSchema, "consumer schema");
  start.q.assign(start.schema.pair_count(), 0.0);
  store.write(start.schema.id(), start, "{}");

  qmigrate::AgentOptions options;  // softmax, alpha 0.1, gamma 0.9
  options.temperature = qmigrate::kFarmTemperature;
  options.seed = 42;
  qmigrate::Agent agent = qmigrate::Agent::load(store, "corridor@1", options);
  for (int e = 0; e < 40; ++e) run_episode(agent);
  agent.save(store, "corridor@1-trained", "agent/corridor");

  qmigrate::Agent restarted =
      qmigrate::Agent::restore(store, "corridor@1-trained", "agent/corridor");
  double reward = 0, restarted_reward = 0;
  for (int e = 0; e < 20; ++e) {
    reward = run_episode(agent);
    restarted_reward = run_episode(restarted);
  }
  if (restarted.table().q != agent.table().q || reward != restarted_reward) {
    std::fprintf(stderr, "consumer: the restarted agent diverged\n");
    return 1;
  }
  std::printf("qmigrate consumer: ok, %llu episodes, last reward %.1f, greedy at pos=0: %s\n",
              static_cast<unsigned long long>(restarted.episodes()), restarted_reward,
              restarted.format_action(restarted.greedy_action(0)).c_str());
  return 0;
}

}  // namespace

int main() {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("qmigrate-consumer-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  int status = 1;
  try {
    status = run(dir);
  } catch (const qmigrate::Error& e) {
    std::fprintf(stderr, "consumer: %s\n", e.what());
  }
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return status;
}
