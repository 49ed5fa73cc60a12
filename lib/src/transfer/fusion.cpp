#include "transfer/fusion.h"

#include <cassert>

namespace qmigrate::detail {

FusedInterval fuse(std::span<const SourceInterval> intervals, Fusion fusion,
                   ConflictPolicy on_conflict) {
  FusedInterval fused;
  double meet_lo = 0, meet_hi = 0, hull_lo = 0, hull_hi = 0;
  for (const SourceInterval& interval : intervals) {
    if (!interval.covers()) continue;
    if (fused.sources++ == 0) {
      meet_lo = hull_lo = interval.lo;
      meet_hi = hull_hi = interval.hi;
    } else {
      meet_lo = total_max(meet_lo, interval.lo);
      meet_hi = total_min(meet_hi, interval.hi);
      hull_lo = total_min(hull_lo, interval.lo);
      hull_hi = total_max(hull_hi, interval.hi);
    }
  }
  if (fused.sources == 0) return fused;
  if (fusion == Fusion::kHull) {
    fused.lo = hull_lo;
    fused.hi = hull_hi;
    return fused;
  }
  if (!(meet_lo > meet_hi)) {  // eq. 12: the intersection is not empty
    fused.lo = meet_lo;
    fused.hi = meet_hi;
    return fused;
  }
  fused.conflict = true;
  if (on_conflict == ConflictPolicy::kHull) {
    fused.lo = hull_lo;
    fused.hi = hull_hi;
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

double estimate_from_values(Estimate estimate, std::vector<double>& values, double lo, double hi) {
  assert(!values.empty());
  const double value = estimate == Estimate::kMean ? exact_mean(values) : median(values);
  return clamp_to(value, lo, hi);
}

}  // namespace qmigrate::detail
