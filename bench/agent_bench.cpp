// Agent runtime throughput: act + learn steps per second on a crossroad@2-sized table
// (1024 x 1024 x 2 states x 2 actions = 4.2M pairs, 32 MiB of q), and the time to save and
// restore such an agent through the store. With --latency: the distribution of single calls
// (p50, p99, max over 10^6 calls each) instead.
//
//   ninja -C build agent_bench && build/bench/agent_bench
//   build/bench/agent_bench --latency        act/learn p50/p99/max over 10^6 calls
//   build/bench/agent_bench --persistence    save vs changed chunks, snapshot, reload
//   build/bench/agent_bench --make-migrated DB; /usr/bin/time -v build/bench/agent_bench --load DB
//                                            [--keep-intervals]   peak RSS of a loaded agent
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

// --- Persistence in a control loop (--persistence): save time against the share of changed
// chunks, snapshot time against a memcpy of the same bytes, reload and adopt time. Each figure
// is the median of kRepeats runs.

constexpr int kRepeats = 5;

double median_ms(std::vector<double> ms) {
  std::sort(ms.begin(), ms.end());
  return ms[ms.size() / 2];
}

template <class F>
double time_ms(F&& f) {
  const auto t0 = Clock::now();
  f();
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

// Incompressible content: full-precision random values (every chunk stays raw).
qmigrate::QTable random_table() {
  qmigrate::QTable t = table();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> value(-10.0, 0.0);
  for (double& q : t.q) q = value(rng);
  return t;
}

// Learns on `fraction` of the pairs: a contiguous range of states starting at `first` (as a
// controller that works in one region of its state space), or every 1/fraction-th pair when
// `scattered` (then every chunk changes).
void learn_on(qmigrate::Agent& agent, double fraction, bool scattered, uint64_t first) {
  const uint64_t pairs = agent.schema().pair_count();
  const uint64_t actions = agent.action_count();
  const uint64_t count = static_cast<uint64_t>(fraction * static_cast<double>(pairs));
  if (count == 0) return;
  const uint64_t stride = scattered ? pairs / count : 1;
  for (uint64_t i = 0; i < count; ++i) {
    const uint64_t p = (first * actions + i * stride) % pairs;
    agent.learn(p / actions, p % actions, -1.0, (p / actions + 1) % agent.state_count(), false);
  }
}

void save_rows(const char* content, qmigrate::QTable start, const std::filesystem::path& db) {
  qmigrate::Store store = qmigrate::Store::open(db, qmigrate::Store::Access::kReadWrite);
  qmigrate::Agent agent = qmigrate::Agent::create(std::move(start), {}, "crossroad@2");
  agent.save(store, "trained", "learner", {.replace = true});
  struct Case {
    const char* name;
    double fraction;
    bool scattered;
    bool only_changed;
  };
  const Case cases[] = {
      {"full save (every chunk)", 0.0, false, false},
      {"0% of pairs changed", 0.0, false, true},
      {"1% of pairs, one region", 0.01, false, true},
      {"10% of pairs, one region", 0.10, false, true},
      {"100% of pairs", 1.0, false, true},
      {"1% of pairs, scattered", 0.01, true, true},
  };
  uint64_t region = 0;
  for (const Case& c : cases) {
    std::vector<double> ms;
    qmigrate::SaveReport report;
    for (int r = 0; r < kRepeats; ++r) {
      learn_on(agent, c.fraction, c.scattered, region);
      region = (region + 300007) % agent.state_count();
      ms.push_back(time_ms([&] {
        report = agent.save(store, "trained", "learner",
                            {.replace = true, .only_changed_chunks = c.only_changed});
      }));
    }
    std::printf(
        "save %-12s %-26s %8.1f ms   q chunks written %2llu of %2llu, visit chunks %llu of %llu\n",
        content, c.name, median_ms(ms),
        static_cast<unsigned long long>(report.table.chunks_written),
        static_cast<unsigned long long>(report.table.chunks_written +
                                        report.table.chunks_unchanged),
        static_cast<unsigned long long>(report.payload_chunks_written),
        static_cast<unsigned long long>(report.payload_chunks_written +
                                        report.payload_chunks_unchanged));
  }
}

int persistence() {
  const std::filesystem::path dir =
      std::filesystem::temp_directory_path() / ("qmigrate-agent-bench-" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  save_rows("compressible", table(), dir / "compressible.db");
  save_rows("random", random_table(), dir / "random.db");

  // Snapshot: a copy of Q (32 MiB) and the visit counts (16 MiB) into reused buffers.
  qmigrate::Agent agent = qmigrate::Agent::create(random_table(), {}, "crossroad@2");
  learn_on(agent, 0.1, true, 0);
  qmigrate::AgentSnapshot snapshot;
  const double first = time_ms([&] { snapshot.take(agent); });
  std::vector<double> take, copy;
  std::vector<double> q_copy(agent.table().q.size());
  std::vector<uint32_t> visits_copy(agent.schema().pair_count());
  std::vector<uint32_t> visits(agent.schema().pair_count(), 1);
  for (int r = 0; r < kRepeats; ++r) {
    take.push_back(time_ms([&] { snapshot.take(agent); }));
    copy.push_back(time_ms([&] {
      std::memcpy(q_copy.data(), agent.table().q.data(), q_copy.size() * sizeof(double));
      std::memcpy(visits_copy.data(), visits.data(), visits.size() * sizeof(uint32_t));
    }));
  }
  benchmark::DoNotOptimize(q_copy.data());
  benchmark::DoNotOptimize(visits_copy.data());
  std::printf("snapshot, first take (allocates) %8.1f ms\n", first);
  std::printf("snapshot, later takes            %8.1f ms   memcpy of the same 48 MiB %6.1f ms\n",
              median_ms(take), median_ms(copy));

  // Reload: table_replaced (one query), read_table (q only), adopt (the check of q).
  {
    qmigrate::Store store =
        qmigrate::Store::open(dir / "random.db", qmigrate::Store::Access::kReadWrite);
    qmigrate::Agent live = qmigrate::Agent::load(store, "trained", {});
    std::vector<double> replaced, read, adopt;
    for (int r = 0; r < kRepeats; ++r) {
      bool changed = false;
      replaced.push_back(time_ms([&] { changed = live.table_replaced(store); }));
      benchmark::DoNotOptimize(changed);
      qmigrate::LoadedTable next;
      read.push_back(time_ms([&] { next = qmigrate::Agent::read_table(store, "trained", {}); }));
      adopt.push_back(time_ms([&] { live.adopt(std::move(next)); }));
    }
    std::printf("table_replaced                   %8.3f ms\n", median_ms(replaced));
    std::printf("read_table (another thread)      %8.1f ms\n", median_ms(read));
    std::printf("adopt (in the loop)              %8.1f ms\n", median_ms(adopt));
  }
  std::filesystem::remove_all(dir);
  return 0;
}

// --- Memory of a loaded agent (--load DB [--keep-intervals]): run under /usr/bin/time -v.
// --make-migrated DB writes the 4.2M-pair table "migrated" with lo, hi and sources.

int make_migrated(const char* db) {
  qmigrate::QTable t = table();
  t.lo.resize(t.q.size());
  t.hi.resize(t.q.size());
  t.sources.assign(t.q.size(), 2);
  for (size_t p = 0; p < t.q.size(); ++p) {
    t.lo[p] = t.q[p] - 1.0;
    t.hi[p] = t.q[p] + 1.0;
  }
  qmigrate::Store store = qmigrate::Store::open(db, qmigrate::Store::Access::kReadWrite);
  store.write("migrated", t, "{}", {.replace = true});
  return 0;
}

int load(const char* db, bool keep_intervals) {
  qmigrate::Store store = qmigrate::Store::open(db, qmigrate::Store::Access::kReadOnly);
  qmigrate::AgentOptions options;
  options.keep_intervals = keep_intervals;
  const qmigrate::Agent agent = qmigrate::Agent::load(store, "migrated", options);
  std::printf("loaded %llu pairs, intervals %s\n",
              static_cast<unsigned long long>(agent.schema().pair_count()),
              agent.has_intervals() ? "kept" : "not read");
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc > 1 && std::strcmp(argv[1], "--latency") == 0) return latency();
  if (argc > 1 && std::strcmp(argv[1], "--persistence") == 0) return persistence();
  if (argc > 2 && std::strcmp(argv[1], "--make-migrated") == 0) return make_migrated(argv[2]);
  if (argc > 2 && std::strcmp(argv[1], "--load") == 0)
    return load(argv[2], argc > 3 && std::strcmp(argv[3], "--keep-intervals") == 0);
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
