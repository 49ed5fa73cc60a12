// Fusion of the sources' Q-intervals and the initial estimate (docs/reference.md,
// "Transfer semantics" and "Errata to the paper";
// paper eq. 12-16, 19-21). Pure functions of their arguments, shared by transfer() and
// explain().
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <span>
#include <vector>

#include "qmigrate/transfer.h"
#include "transfer/numeric.h"

namespace qmigrate::detail {

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// One source's Q-interval for a target pair (eq. 15-16): [min, max] of its Q-values over the
// image. lo = hi = NaN when the image is empty (the source does not cover the pair).
struct SourceInterval {
  double lo = kNaN;
  double hi = kNaN;
  bool covers() const { return !std::isnan(lo); }
};

struct FusedInterval {
  double lo = kNaN;  // NaN when no source covers the pair
  double hi = kNaN;
  uint32_t sources = 0;   // covering sources
  bool conflict = false;  // kIntersect only: max lo_i > min hi_i
};

// Fuses the covering sources' intervals, in command-line order.
// kIntersect (eq. 12, the knowledge join; "Errata to the paper" on eq. 19): [max lo_i, min hi_i];
// when that is empty it is a conflict and `on_conflict` gives the interval: kHull [min lo_i, max
// hi_i], or kNarrowest the covering source with the smallest hi - lo, the first on ties. kHull (eq.
// 19): [min lo_i, max hi_i]. Min and max use total_min/total_max, so the result does not depend on
// the order of the sources (except narrowest's tie rule).
FusedInterval fuse(std::span<const SourceInterval> intervals, Fusion fusion,
                   ConflictPolicy on_conflict);

// True for the estimates that need only the fused interval (midrange, min, max).
inline bool estimate_from_interval_only(Estimate estimate) {
  return estimate == Estimate::kMidrange || estimate == Estimate::kMin ||
         estimate == Estimate::kMax;
}

// midrange (eq. 13-14, 17, 21: the centre of the fused interval), min, max.
// REQUIRES: estimate_from_interval_only(estimate); lo <= hi. Inline: it runs once per pair.
inline double estimate_from_interval(Estimate estimate, double lo, double hi) {
  switch (estimate) {
    case Estimate::kMin:
      return lo;
    case Estimate::kMax:
      return hi;
    default:
      return midpoint(lo, hi);
  }
}

// mean or median of the multiset union of the covering sources' image values, clamped to
// [lo, hi]. Reorders `values`. REQUIRES: !estimate_from_interval_only(estimate); values
// non-empty; lo <= hi.
double estimate_from_values(Estimate estimate, std::vector<double>& values, double lo, double hi);

}  // namespace qmigrate::detail
