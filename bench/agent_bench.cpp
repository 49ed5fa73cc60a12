// Agent runtime throughput: act + learn steps per second on a crossroad@2-sized table
// (1024 x 1024 x 2 states x 2 actions = 4.2M pairs, 32 MiB of q), and the time to save and
// restore such an agent through the store. With --latency: the distribution of single calls
// (p50, p99, max over 10^6 calls each) instead.
//
//   ninja -C build agent_bench && build/bench/agent_bench
//   build/bench/agent_bench --latency
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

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
      agent.save(store, "trained", "learner", {.replace = true});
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

// --- Latency: every call timed on its own with steady_clock (its own cost, about 20 ns here,
// is included and printed as "clock").

using Clock = std::chrono::steady_clock;
constexpr int kCalls = 1'000'000;

struct Latency {
  double p50, p99, max;
};

Latency summarize(std::vector<double>& ns) {
  std::sort(ns.begin(), ns.end());
  return {ns[ns.size() / 2], ns[ns.size() * 99 / 100], ns.back()};
}

template <class F>
Latency time_calls(F&& call) {
  std::vector<double> ns(kCalls);
  for (int i = 0; i < kCalls; ++i) {
    const auto t0 = Clock::now();
    call(i);
    const auto t1 = Clock::now();
    ns[i] =
        static_cast<double>(std::chrono::duration_cast<std::chrono::nanoseconds>(t1 - t0).count());
  }
  return summarize(ns);
}

void print(const char* what, Latency l) {
  std::printf("%-28s p50 %6.0f ns   p99 %6.0f ns   max %8.0f ns\n", what, l.p50, l.p99, l.max);
}

int latency() {
  print("clock", time_calls([](int) {}));
  const uint8_t allow_first[] = {1, 0};
  for (qmigrate::Policy policy :
       {qmigrate::Policy::kGreedy, qmigrate::Policy::kEpsilonGreedy, qmigrate::Policy::kSoftmax}) {
    qmigrate::AgentOptions options;
    options.policy = policy;
    options.temperature = qmigrate::kCrossroadTemperature;
    qmigrate::Agent agent = qmigrate::Agent::create(table(), options, "crossroad@2");
    const uint64_t states = agent.schema().state_count();
    const char* name = policy == qmigrate::Policy::kGreedy          ? "greedy"
                       : policy == qmigrate::Policy::kEpsilonGreedy ? "epsilon-greedy"
                                                                    : "softmax";
    std::vector<uint64_t> s(kCalls + 1);
    uint64_t x = 88172645463325252ull;
    for (uint64_t& v : s) v = next_state(0, states, x, false);  // random states: cache misses
    uint64_t sink = 0;
    char label[64];
    std::snprintf(label, sizeof label, "act %s", name);
    print(label, time_calls([&](int i) { sink += agent.act(s[i]); }));
    std::snprintf(label, sizeof label, "act %s masked", name);
    print(label, time_calls([&](int i) { sink += agent.act(s[i], allow_first); }));
    if (policy == qmigrate::Policy::kSoftmax) {
      print("learn", time_calls([&](int i) {
              agent.learn(s[i], i & 1, -static_cast<double>(i & 3), s[i + 1], false);
            }));
    }
    benchmark::DoNotOptimize(sink);
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc > 1 && std::strcmp(argv[1], "--latency") == 0) return latency();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
