#include "transfer/numeric.h"

#include <algorithm>
#include <bit>
#include <cassert>

namespace qmigrate::detail {

template <class Partials>
void BasicExactSum<Partials>::add(double x) {
  assert(std::isfinite(x));
  if (!(x == 0 && std::signbit(x))) only_negative_zeros_ = false;
  // Shewchuk's grow-expansion: add x to the partials, keeping them non-overlapping.
  size_t kept = 0;
  for (size_t i = 0; i < partials_.size(); ++i) {
    double y = partials_[i];
    if (std::fabs(x) < std::fabs(y)) std::swap(x, y);
    const double high = x + y;
    const double low = y - (high - x);
    if (low != 0) partials_[kept++] = low;
    x = high;
  }
  if (!std::isfinite(x)) overflow_ = true;
  partials_.resize(kept);
  if (x != 0) partials_.push_back(x);
}

template <class Partials>
double BasicExactSum<Partials>::result() const {
  if (partials_.empty()) return only_negative_zeros_ ? -0.0 : 0.0;
  // Sum from the largest partial down until the rounding becomes inexact (CPython math_fsum).
  size_t n = partials_.size();
  double high = partials_[--n];
  double low = 0;
  while (n > 0) {
    const double x = high;
    const double y = partials_[--n];
    high = x + y;
    const double y_rounded = high - x;
    low = y - y_rounded;
    if (low != 0) break;
  }
  // Half-way case: round-half-even may have gone the wrong way if the next partial has the
  // same sign as the error `low`; then the true sum is beyond the half-way point.
  if (n > 0 && ((low < 0 && partials_[n - 1] < 0) || (low > 0 && partials_[n - 1] > 0))) {
    const double y = low * 2;
    const double x = high + y;
    const double y_rounded = x - high;
    if (y == y_rounded) high = x;
  }
  return high;
}

template class BasicExactSum<std::vector<double>>;
template class BasicExactSum<InlinePartials>;

namespace {

// fsum(values) / n in `sum` (emptied first).
template <class Sum>
double mean_with(Sum& sum, std::span<const double> values) {
  const double count = double(values.size());
  sum.clear();
  for (double v : values) sum.add(v);
  if (!sum.overflowed()) {
    const double total = sum.result();
    if (std::isfinite(total)) return total / count;
  }
  // The sum leaves the double range: scale by 2^-k with 2^k > n, so that the scaled sum fits;
  // the scaling is exact (no value that matters at this magnitude is subnormal).
  const int k = int(std::bit_width(values.size()));
  sum.clear();
  for (double v : values) sum.add(std::ldexp(v, -k));
  return std::ldexp(sum.result() / count, k);
}

}  // namespace

double exact_mean(std::span<const double> values) {
  assert(!values.empty());
  // One or two values (a pair covered by one or two point sources): the exactly rounded sum of
  // two doubles is their floating-point sum, so this is what the general path below computes,
  // bit for bit, without its partials.
  if (values.size() == 1) return values[0];
  if (values.size() == 2) {
    const double total = values[0] + values[1];
    if (std::isfinite(total)) return total / 2;
  }
  // A few values: the partials in place. Else one sum per thread, cleared per call, so that its
  // partials keep their storage: a heap allocation per pair was an eighth of the CPU of a
  // migration with --estimate mean.
  if (values.size() <= InlinePartials::kCapacity) {
    BasicExactSum<InlinePartials> sum;
    return mean_with(sum, values);
  }
  thread_local ExactSum sum;
  return mean_with(sum, values);
}

double median(std::vector<double>& values) {
  assert(!values.empty());
  const size_t middle = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + std::ptrdiff_t(middle), values.end(),
                   total_less);
  const double upper = values[middle];
  if (values.size() % 2 == 1) return upper;
  const double lower =
      *std::max_element(values.begin(), values.begin() + std::ptrdiff_t(middle), total_less);
  return midpoint(lower, upper);
}

}  // namespace qmigrate::detail
