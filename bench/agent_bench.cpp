// Agent runtime throughput: act + learn steps per second on a crossroad@2-sized table
// (1024 x 1024 x 2 states x 2 actions = 4.2M pairs, 32 MiB of q), and the time to save and
// restore such an agent through the store.
//
//   ninja -C build agent_bench && build/bench/agent_bench
#include <benchmark/benchmark.h>

#include <cstdint>
#include <filesystem>
#include <random>
#include <string>

#include <unistd.h>

#include "qmigrate/agent.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"

namespace {

qmigrate::QTable crossroad_table() {
  qmigrate::QTable t;
  t.schema = qmigrate::Schema::load_file(std::filesystem::path(QMIGRATE_SOURCE_DIR) / "schemas" /
                                         "crossroad-2.json");
  t.q.assign(t.schema.pair_count(), 0.0);
  std::mt19937_64 rng(1);
  for (double& q : t.q) q = -static_cast<double>(rng() % 1000) / 100.0;
  return t;
}

const qmigrate::QTable& table() {
  static const qmigrate::QTable t = crossroad_table();
  return t;
}

// Next state: with `local`, a small change of the current one (cars move one square, the light
// may flip), as in the simulator; otherwise uniformly random (every step a cache miss).
uint64_t next_state(uint64_t s, uint64_t states, uint64_t& x, bool local) {
  x ^= x << 13;
  x ^= x >> 7;
  x ^= x << 17;
  if (!local) return x % states;
  return (s + (x & 7) * 2 + ((x >> 3) & 1)) % states;
}

void run_steps(benchmark::State& state, qmigrate::Policy policy, bool local) {
  qmigrate::AgentOptions options;
  options.policy = policy;
  options.temperature = qmigrate::kCrossroadTemperature;
  qmigrate::Agent agent = qmigrate::Agent::create(table(), options, "crossroad@2");
  const uint64_t states = agent.schema().state_count();
  uint64_t x = 88172645463325252ull;
  uint64_t s = 12345;
  agent.begin_episode();
  for (auto _ : state) {
    const uint64_t a = agent.act(s);
    const uint64_t s2 = next_state(s, states, x, local);
    agent.learn(s, a, -static_cast<double>(x & 3), s2, false);
    s = s2;
  }
  agent.end_episode();
  benchmark::DoNotOptimize(agent.q(s, 0));
  state.SetItemsProcessed(state.iterations());
  state.counters["steps/s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
}

void BM_SoftmaxRandomStates(benchmark::State& s) {
  run_steps(s, qmigrate::Policy::kSoftmax, false);
}
void BM_SoftmaxLocalStates(benchmark::State& s) { run_steps(s, qmigrate::Policy::kSoftmax, true); }
void BM_EpsilonGreedyRandomStates(benchmark::State& s) {
  run_steps(s, qmigrate::Policy::kEpsilonGreedy, false);
}
void BM_GreedyRandomStates(benchmark::State& s) { run_steps(s, qmigrate::Policy::kGreedy, false); }

// save(): the 32 MiB table and the learner record in one transaction; restore(): read, verify,
// decode. Visits: every 16th pair, as after a long run on part of the state space.
void BM_SaveRestore(benchmark::State& state) {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("qmigrate-agent-bench-" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  qmigrate::Agent agent = qmigrate::Agent::create(table(), {}, "crossroad@2");
  for (uint64_t p = 0; p < agent.schema().pair_count(); p += 16) {
    agent.learn(p / 2, p % 2, -1.0, 0, false);
  }
  {
    qmigrate::Store store =
        qmigrate::Store::open(dir / "bench.db", qmigrate::Store::Access::kReadWrite);
    for (auto _ : state) {
      agent.save(store, "trained", "learner", true);
      const qmigrate::Agent back = qmigrate::Agent::restore(store, "trained", "learner");
      benchmark::DoNotOptimize(back.steps());
    }
  }
  std::filesystem::remove_all(dir);
}

BENCHMARK(BM_SoftmaxRandomStates);
BENCHMARK(BM_SoftmaxLocalStates);
BENCHMARK(BM_EpsilonGreedyRandomStates);
BENCHMARK(BM_GreedyRandomStates);
BENCHMARK(BM_SaveRestore)->Unit(benchmark::kMillisecond)->Iterations(3);

}  // namespace

BENCHMARK_MAIN();
