#include "transfer/fusion.h"

#include <cassert>

namespace qmigrate::detail {

double estimate_from_values(Estimate estimate, std::vector<double>& values, double lo, double hi) {
  assert(!values.empty());
  const double value = estimate == Estimate::kMean ? exact_mean(values) : median(values);
  return clamp_to(value, lo, hi);
}

}  // namespace qmigrate::detail
