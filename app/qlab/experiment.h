// The experiment runner of qlab (header-only, so tests/qlab can run small experiments):
// R independent seeded runs of one learning set-up ("variant") in parallel on a TBB arena,
// per-episode aggregation over the runs, the summary metrics of docs/experiments.md, the CSV
// and the gnuplot plots.
//
// Determinism: run r of every variant gets the seed run_seed(base_seed, r) (common random
// numbers: the variants of one experiment see the same world seeds, so their differences are
// paired), and a run uses only its own RNGs, so the results do not depend on the thread count
// or on the scheduling.
#pragma once

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iomanip>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>
#include <nlohmann/json.hpp>

#include "stats.h"

namespace qlab {

// SplitMix64 (Steele, Lea, Flood 2014): decorrelates consecutive seeds.
inline uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}
inline uint64_t run_seed(uint64_t base_seed, uint64_t run) {
  return splitmix64(base_seed * 0x100000001B3ull + run);
}
// A derived seed for one purpose within a run (world, agent, evaluation ...).
inline uint64_t sub_seed(uint64_t seed, uint64_t purpose) {
  return splitmix64(seed ^ (purpose << 56));
}
// The seed of episode e: a function of the run seed and the episode only, so that every
// variant (and a reference policy) sees the same world draws in episode e of run r.
inline uint64_t episode_seed(uint64_t seed, uint64_t episode) {
  return splitmix64(seed ^ splitmix64(episode + 1));
}

// What one run of one variant produces, one entry per episode.
struct RunCurves {
  std::vector<double> reward;  // the episode's return (undiscounted sum of rewards)
  std::vector<double> regret;  // reference return - achieved return, per episode
  double final_greedy = 0;     // mean return of the final table's greedy policy (evaluation)
  // Further per-run numbers (same names in every run); aggregate() puts their mean and CI
  // into VariantResult::per_run.
  std::vector<std::pair<std::string, double>> measures;
};

// Progress on stderr, only when stderr is a terminal. Thread-safe.
class Progress {
 public:
  Progress(std::string label, uint64_t total, bool enabled)
      : label_(std::move(label)), total_(total), enabled_(enabled && isatty(2)) {}
  void add(uint64_t n) {
    if (!enabled_) return;
    const uint64_t done = done_.fetch_add(n) + n;
    const int percent = total_ ? static_cast<int>(100 * done / total_) : 100;
    int last = last_percent_.load();
    if (percent > last && last_percent_.compare_exchange_strong(last, percent)) {
      std::lock_guard lock(mutex_);
      std::fprintf(stderr, "\r%s: %3d%%", label_.c_str(), percent);
      if (percent >= 100) std::fprintf(stderr, "\n");
      std::fflush(stderr);
    }
  }

 private:
  std::string label_;
  uint64_t total_;
  bool enabled_;
  std::atomic<uint64_t> done_{0};
  std::atomic<int> last_percent_{-1};
  std::mutex mutex_;
};

// Runs `run(r, run_seed(base_seed, r))` for r in [0, runs) on `threads` workers (0: all
// cores) and returns the results in run order. Exceptions propagate.
inline std::vector<RunCurves> run_parallel(
    size_t runs, int threads, uint64_t base_seed,
    const std::function<RunCurves(size_t run, uint64_t seed)>& run) {
  std::vector<RunCurves> out(runs);
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, runs, 1), [&](const auto& range) {
      for (size_t r = range.begin(); r != range.end(); ++r) out[r] = run(r, run_seed(base_seed, r));
    });
  });
  return out;
}

// A variant aggregated over its runs.
struct VariantResult {
  std::string name;
  std::vector<RunCurves> runs;
  // Per episode, over the runs.
  std::vector<double> mean_reward, ci_reward;
  std::vector<double> smoothed_reward;  // moving average of mean_reward
  std::vector<double> mean_cum_regret, ci_cum_regret;
  // Summary metrics over the runs (docs/experiments.md).
  MeanCi early_reward;    // mean reward over the first 10% of the episodes
  MeanCi final_reward;    // mean reward over the last 10% of the episodes
  MeanCi episodes_to_90;  // episodes until the smoothed reward reaches 90% of its final value
  MeanCi total_regret;    // cumulative regret at the last episode
  MeanCi final_greedy;    // the learned table's greedy policy at the end
  // RunCurves::measures over the runs, in the runs' order.
  std::vector<std::pair<std::string, MeanCi>> per_run;
  double wall_seconds = 0;

  // The per-run measure `name`. Throws std::logic_error when the runs did not measure it.
  const MeanCi& measure(std::string_view measure_name) const {
    for (const auto& [n, m] : per_run)
      if (n == measure_name) return m;
    throw std::logic_error("no per-run measure " + std::string(measure_name));
  }
};

inline VariantResult aggregate(std::string name, std::vector<RunCurves> runs, size_t window,
                               double early_fraction = 0.1) {
  VariantResult v;
  v.name = std::move(name);
  v.runs = std::move(runs);
  if (v.runs.empty()) return v;
  const size_t episodes = v.runs.front().reward.size();
  const size_t n = v.runs.size();
  // runs x episodes: the rewards and the cumulative regrets.
  Eigen::MatrixXd reward(static_cast<Eigen::Index>(n), static_cast<Eigen::Index>(episodes));
  Eigen::MatrixXd cum_regret(reward.rows(), reward.cols());
  std::vector<std::vector<double>> cum(n);
  for (size_t r = 0; r < n; ++r) {
    if (v.runs[r].reward.size() != episodes || v.runs[r].regret.size() != episodes)
      throw std::logic_error("runs of one variant must have the same number of episodes");
    cum[r] = cumulative(v.runs[r].regret);
    const auto row = static_cast<Eigen::Index>(r);
    reward.row(row) = Eigen::Map<const Eigen::RowVectorXd>(v.runs[r].reward.data(),
                                                           static_cast<Eigen::Index>(episodes));
    cum_regret.row(row) =
        Eigen::Map<const Eigen::RowVectorXd>(cum[r].data(), static_cast<Eigen::Index>(episodes));
  }
  auto to_vector = [](const Eigen::RowVectorXd& x) {
    return std::vector<double>(x.data(), x.data() + x.size());
  };
  const ColumnMeanCi per_episode_reward = column_mean_ci(reward);
  const ColumnMeanCi per_episode_regret = column_mean_ci(cum_regret);
  v.mean_reward = to_vector(per_episode_reward.mean);
  v.ci_reward = to_vector(per_episode_reward.ci95);
  v.mean_cum_regret = to_vector(per_episode_regret.mean);
  v.ci_cum_regret = to_vector(per_episode_regret.ci95);
  v.smoothed_reward = moving_average(v.mean_reward, window);
  std::vector<double> early(n), final(n), to90(n), total(n), greedy(n);
  for (size_t r = 0; r < n; ++r) {
    early[r] = mean_of_first(v.runs[r].reward, early_fraction);
    final[r] = mean_of_last(v.runs[r].reward, early_fraction);
    to90[r] = static_cast<double>(episodes_to_90(v.runs[r].reward, window));
    total[r] = cum[r].empty() ? 0.0 : cum[r].back();
    greedy[r] = v.runs[r].final_greedy;
  }
  v.early_reward = mean_ci(early);
  v.final_reward = mean_ci(final);
  v.episodes_to_90 = mean_ci(to90);
  v.total_regret = mean_ci(total);
  v.final_greedy = mean_ci(greedy);
  for (size_t m = 0; m < v.runs.front().measures.size(); ++m) {
    std::vector<double> xs;
    for (const auto& run : v.runs)
      if (m < run.measures.size()) xs.push_back(run.measures[m].second);
    v.per_run.emplace_back(v.runs.front().measures[m].first, mean_ci(xs));
  }
  return v;
}

// Runs every variant `runs` times in parallel (run_parallel) and aggregates each:
// `run(variant, seed)` is one run and returns its RunCurves. Variant needs a `name`.
template <class Variant, class Run>
std::vector<VariantResult> run_variants(const std::vector<Variant>& variants, size_t runs,
                                        int threads, uint64_t base_seed, size_t window, Run&& run) {
  std::vector<VariantResult> out;
  for (const Variant& variant : variants) {
    const auto start = std::chrono::steady_clock::now();
    auto curves = run_parallel(runs, threads, base_seed,
                               [&](size_t, uint64_t seed) { return run(variant, seed); });
    VariantResult v = aggregate(variant.name, std::move(curves), window);
    v.wall_seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    out.push_back(std::move(v));
  }
  return out;
}

// A paired difference of a per-run metric between two variants run on the same seeds
// (b - a), with its 95% t-interval.
inline MeanCi paired_difference(const VariantResult& a, const VariantResult& b,
                                const std::function<double(const RunCurves&)>& metric) {
  const size_t n = std::min(a.runs.size(), b.runs.size());
  std::vector<double> d(n);
  for (size_t r = 0; r < n; ++r) d[r] = metric(b.runs[r]) - metric(a.runs[r]);
  return mean_ci(d);
}

// "%.6g" without locale surprises.
inline std::string format_number(double x, int precision = 6) {
  std::ostringstream s;
  s << std::setprecision(precision) << x;
  return s.str();
}

// The experiment CSV: one row per (episode, variant):
// episode,variant,mean_reward,ci95,smoothed_reward,regret,regret_ci95
// where regret is the mean cumulative regret up to and including that episode.
inline void write_csv(const std::filesystem::path& path, const std::vector<VariantResult>& vs) {
  std::ofstream out(path);
  if (!out) throw std::runtime_error("cannot write " + path.string());
  out << "episode,variant,mean_reward,ci95,smoothed_reward,regret,regret_ci95\n";
  out << std::setprecision(10);
  for (const auto& v : vs)
    for (size_t e = 0; e < v.mean_reward.size(); ++e)
      out << e << ',' << v.name << ',' << v.mean_reward[e] << ',' << v.ci_reward[e] << ','
          << v.smoothed_reward[e] << ',' << v.mean_cum_regret[e] << ',' << v.ci_cum_regret[e]
          << '\n';
  if (!out) throw std::runtime_error("cannot write " + path.string());
}

inline nlohmann::json to_json(const MeanCi& m) {
  return {{"mean", m.mean}, {"ci95", m.ci95}, {"n", m.n}};
}

inline nlohmann::json summary_json(const VariantResult& v) {
  nlohmann::json j = {{"variant", v.name},
                      {"runs", v.runs.size()},
                      {"episodes", v.mean_reward.size()},
                      {"early_reward", to_json(v.early_reward)},
                      {"final_reward", to_json(v.final_reward)},
                      {"episodes_to_90", to_json(v.episodes_to_90)},
                      {"total_regret", to_json(v.total_regret)},
                      {"final_greedy", to_json(v.final_greedy)},
                      {"wall_seconds", v.wall_seconds}};
  if (!v.per_run.empty()) {
    j["per_run"] = nlohmann::json::object();
    for (const auto& [name, m] : v.per_run) j["per_run"][name] = to_json(m);
  }
  return j;
}

// Picks pngcairo when gnuplot has it, else png. Cached.
inline std::string gnuplot_terminal() {
  static const std::string terminal = [] {
    FILE* p = popen("gnuplot -e 'set terminal' 2>&1", "r");
    if (!p) return std::string("png");
    std::string text;
    char buf[4096];
    while (size_t n = std::fread(buf, 1, sizeof buf, p)) text.append(buf, n);
    pclose(p);
    return text.find("pngcairo") != std::string::npos ? std::string("pngcairo")
                                                      : std::string("png");
  }();
  return terminal;
}

struct PlotSpec {
  std::string title;
  std::string ylabel;
  bool regret = false;  // plot the cumulative regret instead of the smoothed reward
  bool bands = true;    // 95% CI band around each curve
  bool logx = false;
};

// Writes <stem>.dat (one gnuplot data block per variant) and <stem>.gp and runs gnuplot to
// make <stem>.png. Returns false (with a message on stderr) when gnuplot fails or is missing;
// the data and script are kept either way so the plot can be remade by hand.
inline bool plot(const std::filesystem::path& stem, const std::vector<VariantResult>& vs,
                 const PlotSpec& spec, size_t window) {
  const std::string dat = stem.string() + ".dat", gp = stem.string() + ".gp",
                    png = stem.string() + ".png";
  {
    std::ofstream d(dat);
    d << std::setprecision(8);
    for (size_t i = 0; i < vs.size(); ++i) {
      const auto& v = vs[i];
      d << "# " << v.name << "\n# episode value ci95\n";
      const std::vector<double> smoothed_ci = moving_average(v.ci_reward, window);
      const size_t n = v.mean_reward.size();
      // Thin long curves to at most ~2000 points per variant: the plot cannot show more.
      const size_t stride = std::max<size_t>(1, n / 2000);
      for (size_t e = 0; e < n; e += stride) {
        const double y = spec.regret ? v.mean_cum_regret[e] : v.smoothed_reward[e];
        const double c = spec.regret ? v.ci_cum_regret[e] : smoothed_ci[e];
        d << e + 1 << ' ' << y << ' ' << c << '\n';
      }
      d << "\n\n";
    }
  }
  {
    std::ofstream g(gp);
    const std::string terminal = gnuplot_terminal();
    g << "set terminal " << terminal
      << (terminal == "pngcairo" ? " size 1000,620 font 'Sans,11'" : " size 1000,620") << "\n"
      << "set output '" << png << "'\n"
      << "set title \"" << spec.title << "\"\n"
      << "set xlabel 'episode'\nset ylabel \"" << spec.ylabel << "\"\n"
      << "set key " << (spec.regret ? "top left" : "bottom right") << " box opaque\n"
      << "set grid\n";
    if (spec.logx) g << "set logscale x\n";
    g << "set style fill transparent solid 0.2 noborder\n";
    g << "plot ";
    for (size_t i = 0; i < vs.size(); ++i) {
      if (i) g << ", \\\n     ";
      const int lc = static_cast<int>(i + 1);
      if (spec.bands)
        g << "'" << dat << "' index " << i << " using 1:($2-$3):($2+$3) with filledcurves lc " << lc
          << " notitle, \\\n     ";
      g << "'" << dat << "' index " << i << " using 1:2 with lines lw 2 lc " << lc << " title '"
        << vs[i].name << "'";
    }
    g << "\n";
  }
  const std::string cmd = "gnuplot '" + gp + "' 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) {
    std::fprintf(stderr, "qlab: cannot run gnuplot for %s\n", png.c_str());
    return false;
  }
  std::string text;
  char buf[4096];
  while (size_t n = std::fread(buf, 1, sizeof buf, p)) text.append(buf, n);
  const int rc = pclose(p);
  if (rc != 0) {
    std::fprintf(stderr, "qlab: gnuplot failed for %s: %s\n", gp.c_str(), text.c_str());
    return false;
  }
  return true;
}

// Wall-clock stopwatch.
class Stopwatch {
 public:
  double seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

 private:
  std::chrono::steady_clock::time_point start_ = std::chrono::steady_clock::now();
};

}  // namespace qlab
