// Steps per second of the case-study simulators (qmigrate::sim), and the cost of enumerating a
// robot's whole tabular model and of its value iteration.
//   ninja -C build sim_bench && build/bench/sim_bench
// Actions come from a cheap xorshift so that the policy costs little next to the step.
#include <cstdint>

#include <benchmark/benchmark.h>

#include "qmigrate/sim/crossroad.h"
#include "qmigrate/sim/farm.h"

namespace {

using qmigrate::sim::Crossroad;
using qmigrate::sim::CrossroadSensor;
using qmigrate::sim::Farm;
using qmigrate::sim::Robot;

struct XorShift {
  uint64_t x = 0x9E3779B97F4A7C15ull;
  uint64_t operator()() {
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    return x;
  }
};

void BM_CrossroadStep(benchmark::State& state) {
  const auto view = CrossroadSensor(state.range(0));
  Crossroad crossroad;
  XorShift policy;
  const uint64_t actions = Crossroad::action_count(view);
  uint64_t episodes = 0;
  for (auto _ : state) {
    // A switch about every 8th step, so the light changes and episodes end.
    const uint64_t r = policy();
    const uint64_t action = (r & 7) == 0 ? 0 : actions - 1;
    const auto result = crossroad.step(view, action);
    benchmark::DoNotOptimize(result);
    if (result.done) {
      crossroad.reset();
      ++episodes;
    }
  }
  state.SetItemsProcessed(int64_t(state.iterations()));
  state.counters["episodes"] = double(episodes);
  state.SetLabel(view == CrossroadSensor::kDistance ? "crossroad@1" : "crossroad@2");
}
BENCHMARK(BM_CrossroadStep)
    ->Arg(int(CrossroadSensor::kDistance))
    ->Arg(int(CrossroadSensor::kCamera));

void BM_FarmStep(benchmark::State& state) {
  const auto robot = Robot(state.range(0));
  qmigrate::sim::FarmOptions options;  // the experiment's 50x50 farm
  options.size = int(state.range(1));
  Farm farm(options);
  XorShift policy;
  const uint64_t actions = Farm::action_count(robot);
  uint64_t episodes = 0;
  for (auto _ : state) {
    const auto result = farm.step(robot, policy() % actions);
    benchmark::DoNotOptimize(result);
    if (result.done) {
      farm.reset();
      ++episodes;
    }
  }
  state.SetItemsProcessed(int64_t(state.iterations()));
  state.counters["episodes"] = double(episodes);
}
BENCHMARK(BM_FarmStep)->ArgsProduct({{1, 2, 3}, {10, 50}});

// One pass over every (state, action) of robot r's model on the 50x50 farm.
void BM_FarmModelSweep(benchmark::State& state) {
  const auto robot = Robot(state.range(0));
  const Farm farm;
  const uint64_t states = farm.state_count(robot), actions = Farm::action_count(robot);
  for (auto _ : state) {
    double sum = 0.0;
    for (uint64_t s = 0; s < states; ++s)
      for (uint64_t a = 0; a < actions; ++a) sum += farm.transition(robot, s, a).reward;
    benchmark::DoNotOptimize(sum);
  }
  state.SetItemsProcessed(int64_t(state.iterations() * states * actions));
}
BENCHMARK(BM_FarmModelSweep)->Arg(1)->Arg(2)->Arg(3)->Unit(benchmark::kMillisecond);

// Robot r's optimum on the 50x50 farm (qmigrate/sim/value_iteration.h): building the sparse
// model and the sweeps until it converges, what qlab farm computes once for its regret.
void BM_FarmOptimalValues(benchmark::State& state) {
  const auto robot = Robot(state.range(0));
  const Farm farm;
  for (auto _ : state) benchmark::DoNotOptimize(qmigrate::sim::optimal_values(farm, robot));
}
BENCHMARK(BM_FarmOptimalValues)->Arg(1)->Arg(3)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
