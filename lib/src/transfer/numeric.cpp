#include "transfer/numeric.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cassert>

namespace qmigrate::detail {

namespace {

// A few partials in place (an image's or a pair's sources' values: the partials of n values are
// at most n), with the interface of std::vector that the algorithms below use.
class InlinePartials {
 public:
  static constexpr size_t kCapacity = 16;
  size_t size() const { return size_; }
  bool empty() const { return size_ == 0; }
  double& operator[](size_t i) { return values_[i]; }
  double operator[](size_t i) const { return values_[i]; }
  void resize(size_t n) { size_ = n; }  // only to shrink
  void push_back(double x) { values_[size_++] = x; }

 private:
  std::array<double, kCapacity> values_;
  size_t size_ = 0;
};

// Shewchuk's grow-expansion: adds x to the partials, keeping them non-overlapping; sets
// `overflow` when the sum leaves the double range.
template <class Partials>
void grow_expansion(Partials& partials, double x, bool& overflow) {
  size_t kept = 0;
  for (size_t i = 0; i < partials.size(); ++i) {
    double y = partials[i];
    if (std::fabs(x) < std::fabs(y)) std::swap(x, y);
    const double high = x + y;
    const double low = y - (high - x);
    if (low != 0) partials[kept++] = low;
    x = high;
  }
  if (!std::isfinite(x)) overflow = true;
  partials.resize(kept);
  if (x != 0) partials.push_back(x);
}

// The partials' sum rounded to nearest (CPython math_fsum); with no partials, -0.0 when every
// value added was -0.0, else +0.0.
template <class Partials>
double rounded_sum(const Partials& partials, bool only_negative_zeros) {
  if (partials.empty()) return only_negative_zeros ? -0.0 : 0.0;
  // Sum from the largest partial down until the rounding becomes inexact.
  size_t n = partials.size();
  double high = partials[--n];
  double low = 0;
  while (n > 0) {
    const double x = high;
    const double y = partials[--n];
    high = x + y;
    const double y_rounded = high - x;
    low = y - y_rounded;
    if (low != 0) break;
  }
  // Half-way case: round-half-even may have gone the wrong way if the next partial has the
  // same sign as the error `low`; then the true sum is beyond the half-way point.
  if (n > 0 && ((low < 0 && partials[n - 1] < 0) || (low > 0 && partials[n - 1] > 0))) {
    const double y = low * 2;
    const double x = high + y;
    const double y_rounded = x - high;
    if (y == y_rounded) high = x;
  }
  return high;
}

}  // namespace

void ExactSum::add(double x) {
  assert(std::isfinite(x));
  if (!(x == 0 && std::signbit(x))) only_negative_zeros_ = false;
  grow_expansion(partials_, x, overflow_);
}

double ExactSum::result() const { return rounded_sum(partials_, only_negative_zeros_); }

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
  const double count = double(values.size());
  if (values.size() <= InlinePartials::kCapacity) {
    // A few values: the same sum with its partials in place, not in the thread's vector.
    InlinePartials partials;
    bool overflow = false;
    bool only_negative_zeros = true;
    for (double v : values) {
      assert(std::isfinite(v));
      if (!(v == 0 && std::signbit(v))) only_negative_zeros = false;
      grow_expansion(partials, v, overflow);
    }
    if (!overflow) {
      const double total = rounded_sum(partials, only_negative_zeros);
      if (std::isfinite(total)) return total / count;
    }
  }
  // One sum per thread, cleared per call, so that its partials keep their storage: a heap
  // allocation per pair was an eighth of the CPU of a migration with --estimate mean.
  thread_local ExactSum sum;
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
