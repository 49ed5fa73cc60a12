// A brute-force evaluator of the transfer semantics (docs/reference.md) that follows the definition
// literally, written independently of the engine: given every target pair's image under every
// source (computed by the caller, from Relation::accepts or from hand-built sets), it takes min and
// max, fuses and estimates. The mean uses its own exact big-integer accumulator, not the engine's
// fsum.
#pragma once

#include <gtest/gtest.h>
#include <rapidcheck.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "qmigrate/transfer.h"

namespace qmigrate::test {

// Ordering of the definition: numeric, -0.0 before +0.0.
inline bool ref_less(double a, double b) {
  if (a != b) return a < b;
  return std::signbit(a) && !std::signbit(b);
}

// (a + b) / 2, or a/2 + b/2 when a + b overflows.
inline double ref_mid(double a, double b) {
  double s = a + b;
  if (std::isinf(s)) return a / 2 + b / 2;
  return s / 2;
}

// The exact sum of finite doubles as a fixed-point big integer (unit 2^-1074), rounded once to
// the nearest double (ties to even) at the end.
class ExactAccumulator {
 public:
  void add(double x) {
    if (x == 0) {
      if (!std::signbit(x)) all_negative_zero_ = false;
      return;
    }
    all_negative_zero_ = false;
    int exponent;
    const double fraction = std::frexp(std::fabs(x), &exponent);  // |x| = fraction * 2^exponent
    auto mantissa = static_cast<uint64_t>(std::ldexp(fraction, 53));
    int shift = exponent - 53 + 1074;  // bit position of the mantissa's lowest bit
    while (shift < 0) {                // subnormals: the low bits are zero
      mantissa >>= 1;
      ++shift;
    }
    const int64_t sign = x < 0 ? -1 : 1;
    size_t limb = size_t(shift) / 32;
    __extension__ typedef unsigned __int128 u128;  // GCC/Clang; the exact sum needs 117 bits
    u128 wide = static_cast<u128>(mantissa) << (shift % 32);
    while (wide != 0) {
      limbs_[limb++] += sign * int64_t(uint64_t(wide) & 0xffffffffu);
      wide >>= 32;
    }
  }

  // The exactly rounded value of sum * 2^-extra_shift.
  double value(int extra_shift = 0) const {
    std::vector<int64_t> n(limbs_.begin(), limbs_.end());
    // Normalize to digits 0..2^32-1 with the sign in the last limb.
    for (size_t i = 0; i + 1 < n.size(); ++i) {
      int64_t carry = n[i] >> 32;  // arithmetic shift: floor division
      n[i] -= carry << 32;
      n[i + 1] += carry;
    }
    bool negative = n.back() < 0;
    if (negative) {  // negate the two's complement number
      for (auto& d : n) d = -d;
      for (size_t i = 0; i + 1 < n.size(); ++i) {
        int64_t carry = n[i] >> 32;
        n[i] -= carry << 32;
        n[i + 1] += carry;
      }
    }
    auto bit = [&](int64_t position) -> int {
      if (position < 0) return 0;
      return int((uint64_t(n[size_t(position / 32)]) >> (position % 32)) & 1);
    };
    int64_t top = -1;
    for (int64_t p = int64_t(n.size()) * 32 - 1; p >= 0; --p)
      if (bit(p)) {
        top = p;
        break;
      }
    if (top < 0) return all_negative_zero_ ? -0.0 : 0.0;
    // Keep 53 significant bits (fewer where the result is subnormal), round half to even.
    int64_t lowest_kept = std::max<int64_t>(top - 52, extra_shift);
    uint64_t mantissa = 0;
    for (int64_t p = top; p >= lowest_kept; --p) mantissa = (mantissa << 1) | uint64_t(bit(p));
    int half = bit(lowest_kept - 1);
    bool sticky = false;
    for (int64_t p = lowest_kept - 2; p >= 0 && !sticky; --p) sticky = bit(p) != 0;
    if (half && (sticky || (mantissa & 1))) ++mantissa;
    double result = std::ldexp(double(mantissa), int(lowest_kept - 1074 - extra_shift));
    return negative ? -result : result;
  }

 private:
  std::vector<int64_t> limbs_ = std::vector<int64_t>(72, 0);
  bool all_negative_zero_ = true;
};

inline double ref_mean(const std::vector<double>& values) {
  ExactAccumulator acc;
  for (double v : values) acc.add(v);
  double sum = acc.value();
  double n = double(values.size());
  if (!std::isinf(sum)) return sum / n;
  int k = 0;  // the sum scaled by 2^-k, 2^k > n, exactly rounded
  while ((uint64_t{1} << k) <= values.size()) ++k;
  return std::ldexp(acc.value(k) / n, k);
}

inline double ref_median(std::vector<double> values) {
  std::sort(values.begin(), values.end(), ref_less);
  size_t n = values.size();
  if (n % 2 == 1) return values[n / 2];
  return ref_mid(values[n / 2 - 1], values[n / 2]);
}

struct RefResult {
  std::vector<double> q, lo, hi;
  std::vector<uint32_t> sources;
  TransferStats stats;
};

// images[s][t]: source s's image of target pair t (source pair indices); values[s]: its table.
inline RefResult reference_transfer(const std::vector<std::vector<std::vector<uint64_t>>>& images,
                                    const std::vector<std::vector<double>>& values, uint64_t pairs,
                                    const TransferOptions& options) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  RefResult out;
  out.stats.pairs = pairs;
  out.stats.covered_by_source.assign(images.size(), 0);
  double uncertainty_sum = 0;
  for (uint64_t t = 0; t < pairs; ++t) {
    std::vector<double> los, his, all;
    for (size_t s = 0; s < images.size(); ++s) {
      const auto& image = images[s][t];
      if (image.empty()) continue;
      double lo = values[s][image[0]], hi = lo;
      for (uint64_t j : image) {
        double v = values[s][j];
        if (ref_less(v, lo)) lo = v;
        if (ref_less(hi, v)) hi = v;
        all.push_back(v);
      }
      los.push_back(lo);
      his.push_back(hi);
      out.stats.covered_by_source[s]++;
    }
    if (los.empty()) {
      out.q.push_back(options.default_value);
      out.lo.push_back(nan);
      out.hi.push_back(nan);
      out.sources.push_back(0);
      continue;
    }
    double hull_lo = los[0], hull_hi = his[0], meet_lo = los[0], meet_hi = his[0];
    for (size_t i = 1; i < los.size(); ++i) {
      if (ref_less(los[i], hull_lo)) hull_lo = los[i];
      if (ref_less(hull_hi, his[i])) hull_hi = his[i];
      if (ref_less(meet_lo, los[i])) meet_lo = los[i];
      if (ref_less(his[i], meet_hi)) meet_hi = his[i];
    }
    double lo, hi;
    if (options.fuse == Fusion::kHull) {
      lo = hull_lo;
      hi = hull_hi;
    } else if (meet_lo <= meet_hi) {
      lo = meet_lo;
      hi = meet_hi;
    } else {
      out.stats.conflicts++;
      if (options.on_conflict == ConflictPolicy::kHull) {
        lo = hull_lo;
        hi = hull_hi;
      } else {
        size_t best = 0;
        for (size_t i = 1; i < los.size(); ++i)
          if (his[i] - los[i] < his[best] - los[best]) best = i;
        lo = los[best];
        hi = his[best];
      }
    }
    double q = 0;
    switch (options.estimate) {
      case Estimate::kMidrange:
        q = ref_mid(lo, hi);
        break;
      case Estimate::kMin:
        q = lo;
        break;
      case Estimate::kMax:
        q = hi;
        break;
      case Estimate::kMean:
        q = ref_mean(all);
        break;
      case Estimate::kMedian:
        q = ref_median(all);
        break;
    }
    if (options.estimate == Estimate::kMean || options.estimate == Estimate::kMedian)
      q = std::clamp(q, lo, hi);
    out.q.push_back(q);
    out.lo.push_back(lo);
    out.hi.push_back(hi);
    out.sources.push_back(uint32_t(los.size()));
    out.stats.covered++;
    uncertainty_sum += hi - lo;
    out.stats.uncertainty_max = std::max(out.stats.uncertainty_max, hi - lo);
  }
  out.stats.uncertainty_mean =
      out.stats.covered ? uncertainty_sum / double(out.stats.covered) : 0.0;
  return out;
}

// rc::gen::inRange scales its range with the test size (small cases first); this one draws
// from the whole range at every size, so that multi-source and larger cases are frequent.
template <class T>
rc::Gen<T> full_range(T min, T max) {
  return rc::gen::resize(100, rc::gen::inRange<T>(min, max));
}

inline bool same_bits(double a, double b) {
  return std::bit_cast<uint64_t>(a) == std::bit_cast<uint64_t>(b);
}

// The index of the first pair whose field differs bitwise, or -1.
inline int64_t first_difference(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return 0;
  for (size_t i = 0; i < a.size(); ++i)
    if (!same_bits(a[i], b[i])) return int64_t(i);
  return -1;
}

// Whether every pair is covered by every source with lo == hi == q bit for bit.
inline bool is_exact(const RefResult& r, size_t source_count) {
  for (size_t t = 0; t < r.q.size(); ++t)
    if (r.sources[t] != source_count || !same_bits(r.lo[t], r.q[t]) || !same_bits(r.hi[t], r.q[t]))
      return false;
  return true;
}

// Every fusion, conflict policy (hull fusion has none of its own) and estimate, with
// `default_value` for uncovered pairs.
inline std::vector<TransferOptions> all_option_combinations(double default_value) {
  std::vector<TransferOptions> all;
  for (Fusion fuse : {Fusion::kIntersect, Fusion::kHull})
    for (ConflictPolicy policy : {ConflictPolicy::kHull, ConflictPolicy::kNarrowest}) {
      if (fuse == Fusion::kHull && policy == ConflictPolicy::kNarrowest) continue;
      for (Estimate estimate : {Estimate::kMidrange, Estimate::kMin, Estimate::kMax,
                                Estimate::kMean, Estimate::kMedian}) {
        TransferOptions options;
        options.fuse = fuse;
        options.on_conflict = policy;
        options.estimate = estimate;
        options.default_value = default_value;
        all.push_back(options);
      }
    }
  return all;
}

}  // namespace qmigrate::test
