// Statistics of learning curves for qlab (header-only, so tests/qlab can test it directly),
// on Eigen: a variant's curves are a runs x episodes matrix, reduced per column.
//
// Confidence intervals are Student-t intervals over independent runs: for R runs with sample
// mean m and sample standard deviation s, the 95% interval is m +- t_{0.975, R-1} s / sqrt(R).
// The t quantile is exact (tabulated) for 1..30 degrees of freedom and the Cornish-Fisher
// expansion of the t quantile around the normal one above that (error < 1e-4).
#pragma once

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstddef>
#include <limits>
#include <numeric>
#include <span>
#include <vector>

#include <Eigen/Core>

namespace qlab {

// The 0.975 quantile of Student's t distribution with `df` degrees of freedom (df >= 1).
inline double t975(size_t df) {
  static constexpr double kTable[31] = {0,     12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365,
                                        2.306, 2.262,  2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
                                        2.120, 2.110,  2.101, 2.093, 2.086, 2.080, 2.074, 2.069,
                                        2.064, 2.060,  2.056, 2.052, 2.048, 2.045, 2.042};
  assert(df >= 1);
  if (df <= 30) return kTable[df];
  const double z = 1.959963984540054;
  const double n = static_cast<double>(df);
  const double z3 = z * z * z, z5 = z3 * z * z, z7 = z5 * z * z;
  return z + (z3 + z) / (4 * n) + (5 * z5 + 16 * z3 + 3 * z) / (96 * n * n) +
         (3 * z7 + 19 * z5 + 17 * z3 - 15 * z) / (384 * n * n * n);
}

struct MeanCi {
  double mean = 0;
  double ci95 = 0;  // half-width of the 95% interval; 0 for fewer than two samples
  double stddev = 0;
  size_t n = 0;
};

// Mean and 95% t-interval half-width of independent samples.
inline MeanCi mean_ci(std::span<const double> xs) {
  MeanCi r;
  r.n = xs.size();
  if (xs.empty()) return r;
  const Eigen::Map<const Eigen::ArrayXd> x(xs.data(), static_cast<Eigen::Index>(xs.size()));
  r.mean = x.mean();
  if (xs.size() < 2) return r;
  r.stddev = std::sqrt((x - r.mean).square().sum() / static_cast<double>(xs.size() - 1));
  r.ci95 = t975(xs.size() - 1) * r.stddev / std::sqrt(static_cast<double>(xs.size()));
  return r;
}

// Per column of `samples` (one row per independent run, one column per episode): the mean
// over the runs and the half-width of its 95% t-interval (0 for fewer than two runs).
struct ColumnMeanCi {
  Eigen::RowVectorXd mean;
  Eigen::RowVectorXd ci95;
};
inline ColumnMeanCi column_mean_ci(const Eigen::MatrixXd& samples) {
  const Eigen::Index runs = samples.rows();
  ColumnMeanCi r;
  r.mean = samples.colwise().mean();
  r.ci95 = Eigen::RowVectorXd::Zero(samples.cols());
  if (runs < 2) return r;
  const Eigen::RowVectorXd variance =
      (samples.rowwise() - r.mean).colwise().squaredNorm() / static_cast<double>(runs - 1);
  r.ci95 = t975(static_cast<size_t>(runs - 1)) * (variance / static_cast<double>(runs)).cwiseSqrt();
  return r;
}

// Trailing moving average: out[i] = mean of xs[max(0, i-window+1) .. i]. The first window-1
// points average what is there (so the curve starts at episode 0, not at episode window-1).
inline std::vector<double> moving_average(std::span<const double> xs, size_t window) {
  assert(window >= 1);
  std::vector<double> out(xs.size());
  double sum = 0;
  for (size_t i = 0; i < xs.size(); ++i) {
    sum += xs[i];
    if (i >= window) sum -= xs[i - window];
    out[i] = sum / static_cast<double>(std::min(i + 1, window));
  }
  return out;
}

// Mean of the first ceil(fraction * n) points (at least one). REQUIRES: !xs.empty().
inline double mean_of_first(std::span<const double> xs, double fraction) {
  assert(!xs.empty());
  size_t k = static_cast<size_t>(std::ceil(fraction * static_cast<double>(xs.size())));
  k = std::clamp<size_t>(k, 1, xs.size());
  return std::accumulate(xs.begin(), xs.begin() + static_cast<std::ptrdiff_t>(k), 0.0) /
         static_cast<double>(k);
}

// Mean of the last ceil(fraction * n) points (at least one). REQUIRES: !xs.empty().
inline double mean_of_last(std::span<const double> xs, double fraction) {
  assert(!xs.empty());
  size_t k = static_cast<size_t>(std::ceil(fraction * static_cast<double>(xs.size())));
  k = std::clamp<size_t>(k, 1, xs.size());
  return std::accumulate(xs.end() - static_cast<std::ptrdiff_t>(k), xs.end(), 0.0) /
         static_cast<double>(k);
}

// The level that counts as "90% of the final value" of a reward curve whose final value is
// `final_value`: final - 0.1 |final|. For a positive final reward that is 0.9 * final; for a
// negative one (the crossroad, -cars waiting) it is 1.1 * final, i.e. within 10% of it.
inline double ninety_percent_level(double final_value, double fraction = 0.9) {
  return final_value - (1.0 - fraction) * std::abs(final_value);
}

// Episodes until a smoothed reward curve first reaches `level`: the number of episodes before
// the first index whose value is >= level (0 if it starts there). Returns xs.size() when the
// curve never reaches it.
inline size_t episodes_to_level(std::span<const double> smoothed, double level) {
  for (size_t i = 0; i < smoothed.size(); ++i)
    if (smoothed[i] >= level) return i;
  return smoothed.size();
}

// Episodes until the smoothed curve reaches 90% of its own final value, where the final value
// is the mean of the smoothed curve over the last `final_fraction` of the episodes.
inline size_t episodes_to_90(std::span<const double> rewards, size_t window,
                             double final_fraction = 0.1) {
  if (rewards.empty()) return 0;
  const std::vector<double> smoothed = moving_average(rewards, window);
  const double final_value = mean_of_last(smoothed, final_fraction);
  return episodes_to_level(smoothed, ninety_percent_level(final_value));
}

// Cumulative sums: out[i] = xs[0] + ... + xs[i].
inline std::vector<double> cumulative(std::span<const double> xs) {
  std::vector<double> out(xs.size());
  double sum = 0;
  for (size_t i = 0; i < xs.size(); ++i) out[i] = (sum += xs[i]);
  return out;
}

// Per-episode regret against a reference: reference[i] - achieved[i] (the reward lost in
// episode i by not acting like the reference). Cumulative regret is cumulative() of this.
inline std::vector<double> episode_regret(std::span<const double> reference,
                                          std::span<const double> achieved) {
  assert(reference.size() == achieved.size());
  std::vector<double> out(achieved.size());
  for (size_t i = 0; i < achieved.size(); ++i) out[i] = reference[i] - achieved[i];
  return out;
}

}  // namespace qlab
