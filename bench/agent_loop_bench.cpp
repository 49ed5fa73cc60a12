// A control loop as one process, for whole-process timing and A/B comparisons of the agent's
// act + learn step between library versions: N steps on a crossroad@2-sized table (4,194,304
// pairs), with next states a small change of the current one (as in the simulator) or
// uniformly random (every step a cache miss). Uses only the API that every qmigrate version
// has (create, act, learn with a terminal flag), so the same source builds against old ones.
//
//   build/bench/agent_loop_bench [softmax|greedy|epsilon] [steps] [local|random]
//   /usr/bin/time -v build/bench/agent_loop_bench softmax 20000000 local
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>

#include "qmigrate/agent.h"
#include "qmigrate/schema.h"
#include "qmigrate/table.h"

int main(int argc, char** argv) {
  const std::string policy_name = argc > 1 ? argv[1] : "softmax";
  const uint64_t steps = argc > 2 ? std::strtoull(argv[2], nullptr, 10) : 20000000;
  const bool local = argc > 3 ? std::string(argv[3]) != "random" : true;

  qmigrate::QTable table;
  table.schema = qmigrate::Schema::load_file(std::filesystem::path(QMIGRATE_SOURCE_DIR) /
                                             "schemas" / "crossroad-2.json");
  table.q.assign(table.schema.pair_count(), 0.0);
  std::mt19937_64 fill(1);
  for (double& q : table.q) q = -static_cast<double>(fill() % 1000) / 100.0;

  qmigrate::AgentOptions options;
  options.policy = policy_name == "greedy"    ? qmigrate::Policy::kGreedy
                   : policy_name == "epsilon" ? qmigrate::Policy::kEpsilonGreedy
                                              : qmigrate::Policy::kSoftmax;
  options.temperature = qmigrate::kCrossroadTemperature;
  qmigrate::Agent agent = qmigrate::Agent::create(std::move(table), options, "crossroad@2");
  const uint64_t states = agent.schema().state_count();

  uint64_t x = 88172645463325252ull;  // xorshift: the environment's randomness
  uint64_t s = 12345;
  uint64_t action_sum = 0;
  agent.begin_episode();
  for (uint64_t i = 0; i < steps; ++i) {
    const uint64_t a = agent.act(s);
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    const uint64_t s2 = local ? (s + (x & 7) * 2 + ((x >> 3) & 1)) % states : x % states;
    agent.learn(s, a, -static_cast<double>(x & 3), s2, false);
    action_sum += a;
    s = s2;
  }
  agent.end_episode();
  std::printf("%llu steps, action sum %llu\n", static_cast<unsigned long long>(steps),
              static_cast<unsigned long long>(action_sum));
  return 0;
}
