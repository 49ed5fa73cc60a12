// Scalar definitions of the transfer engine (docs/reference.md, "Transfer semantics"). transfer(),
// transfer_stats() and explain() all go through these functions, so they agree bit for bit.
//
// Source Q-values are finite (the store and the importers refuse NaN and infinities), so the
// order below is total on every value the engine sees.
#pragma once

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <span>
#include <vector>

namespace qmigrate::detail {

// The order of Q-values: numeric, with -0.0 before +0.0 (IEEE 754 totalOrder on finite
// values). With it min and max of a multiset do not depend on the order of the elements,
// also when both zeros occur.
inline bool total_less(double a, double b) {
  return a < b || (a == b && std::signbit(a) && !std::signbit(b));
}
inline double total_min(double a, double b) { return total_less(b, a) ? b : a; }
inline double total_max(double a, double b) { return total_less(a, b) ? b : a; }

// The same order as signed integers, for finite values and infinities (not NaN): a key's sign
// bit is the value's, and a negative value's other bits are flipped, so that -0.0 (key -1)
// comes before +0.0 (key 0). Min and max over keys compile to conditional moves, where
// total_min and total_max branch (a branch on random Q-values mispredicts every other time).
inline int64_t total_order_key(double v) {
  const auto bits = std::bit_cast<int64_t>(v);
  return bits ^ ((bits >> 63) & INT64_MAX);
}
inline double from_total_order_key(int64_t key) {
  return std::bit_cast<double>(key ^ ((key >> 63) & INT64_MAX));
}

// The least of some values and the greatest of others, in that order (add(min_value,
// max_value) per element: an image's min_q and max_q, or one value twice), kept as keys.
class TotalOrderRange {
 public:
  TotalOrderRange() = default;
  // Started from a first element: the loop then skips it (a pass per pair compares it with
  // nothing).
  TotalOrderRange(double min_value, double max_value)
      : lo_(total_order_key(min_value)), hi_(total_order_key(max_value)) {}
  void add(double min_value, double max_value) {
    lo_ = std::min(lo_, total_order_key(min_value));
    hi_ = std::max(hi_, total_order_key(max_value));
  }
  double min() const { return from_total_order_key(lo_); }
  double max() const { return from_total_order_key(hi_); }

 private:
  int64_t lo_ = INT64_MAX;
  int64_t hi_ = INT64_MIN;
};

// (a + b) / 2 without overflow: when a + b is not finite, a/2 + b/2. For a == b it is a exactly,
// so a one-valued interval keeps its value (the identity relation reproduces the table).
inline double midpoint(double a, double b) {
  const double sum = a + b;
  return std::isfinite(sum) ? sum / 2 : a / 2 + b / 2;
}

// v clamped to [lo, hi]. REQUIRES: lo <= hi.
inline double clamp_to(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

// A few partials in place, with the interface of std::vector that BasicExactSum uses (the
// partials of n values are at most n).
class InlinePartials {
 public:
  static constexpr size_t kCapacity = 16;
  size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  double& operator[](size_t i) { return values_[i]; }
  double operator[](size_t i) const { return values_[i]; }
  void resize(size_t n) { size_ = n; }  // only to shrink
  void push_back(double x) { values_[size_++] = x; }
  void clear() { size_ = 0; }

 private:
  std::array<double, kCapacity> values_;
  size_t size_ = 0;
};

// Exactly rounded sum of finite doubles: Shewchuk's adaptive-precision summation with the
// final half-way correction of CPython's math.fsum (J. R. Shewchuk, "Adaptive Precision
// Floating-Point Arithmetic and Fast Robust Geometric Predicates", 1997; CPython
// Modules/mathmodule.c, math_fsum). The partials are non-overlapping and their exact sum is
// the exact sum of everything added, so the result does not depend on the order of add().
// Partials: std::vector<double> (ExactSum), or InlinePartials for at most kCapacity values.
template <class Partials>
class BasicExactSum {
 public:
  void add(double x);
  // The sum rounded to nearest; -0.0 when every value added was -0.0 (the IEEE sign of an
  // exact zero sum), +0.0 for another zero sum or none.
  double result() const;
  // True when an intermediate partial left the double range; result() is then meaningless.
  bool overflowed() const { return overflow_; }
  // Back to the empty sum, keeping the partials' storage.
  void clear() {
    partials_.clear();
    overflow_ = false;
    only_negative_zeros_ = true;
  }

 private:
  Partials partials_;
  bool overflow_ = false;
  bool only_negative_zeros_ = true;
};
using ExactSum = BasicExactSum<std::vector<double>>;

// fsum(values) / n (the estimate `mean`). Where the exact sum exceeds the double range the
// values are scaled by 2^-k (2^k > n) first and the quotient by 2^k after: the result is as if
// the exponent range were unbounded.
// REQUIRES: values non-empty, finite.
double exact_mean(std::span<const double> values);

// The median in the order above; for an even count the midpoint of the two middle values.
// Reorders `values`. REQUIRES: non-empty, finite.
double median(std::vector<double>& values);

}  // namespace qmigrate::detail
