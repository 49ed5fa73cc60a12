// Fusion of the sources' Q-intervals and the initial estimate (docs/reference.md,
// "Transfer semantics" and "Errata to the paper";
// paper eq. 12-16, 19-21). Pure functions of their arguments, shared by transfer() and
// explain().
#pragma once

#include <algorithm>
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
// 19): [min lo_i, max hi_i]. Min and max are in the total order (over its integer keys, which
// compile to conditional moves: random Q-values mispredicted every branch of total_min and
// total_max), so the result does not depend on the order of the sources (except narrowest's tie
// rule). Inline: it runs once per pair of a migration from several sources.
inline FusedInterval fuse(std::span<const SourceInterval> intervals, Fusion fusion,
                          ConflictPolicy on_conflict) {
  FusedInterval fused;
  int64_t meet_lo = 0, meet_hi = 0, hull_lo = 0, hull_hi = 0;
  for (const SourceInterval& interval : intervals) {
    if (!interval.covers()) continue;
    const int64_t lo = total_order_key(interval.lo), hi = total_order_key(interval.hi);
    if (fused.sources++ == 0) {
      meet_lo = hull_lo = lo;
      meet_hi = hull_hi = hi;
    } else {
      meet_lo = std::max(meet_lo, lo);
      meet_hi = std::min(meet_hi, hi);
      hull_lo = std::min(hull_lo, lo);
      hull_hi = std::max(hull_hi, hi);
    }
  }
  if (fused.sources == 0) return fused;
  if (fusion == Fusion::kHull) {
    fused.lo = from_total_order_key(hull_lo);
    fused.hi = from_total_order_key(hull_hi);
    return fused;
  }
  const double lo = from_total_order_key(meet_lo), hi = from_total_order_key(meet_hi);
  if (!(lo > hi)) {  // eq. 12: the intersection is not empty (compared as doubles: [+0, -0] is)
    fused.lo = lo;
    fused.hi = hi;
    return fused;
  }
  fused.conflict = true;
  if (on_conflict == ConflictPolicy::kHull) {
    fused.lo = from_total_order_key(hull_lo);
    fused.hi = from_total_order_key(hull_hi);
    return fused;
  }
  bool first = true;
  double narrowest = 0;
  for (const SourceInterval& interval : intervals) {
    if (!interval.covers()) continue;
    const double width = interval.hi - interval.lo;
    if (first || width < narrowest) {
      first = false;
      narrowest = width;
      fused.lo = interval.lo;
      fused.hi = interval.hi;
    }
  }
  return fused;
}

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
