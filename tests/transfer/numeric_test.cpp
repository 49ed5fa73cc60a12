// The scalar definitions: exact summation, mean, median, order of signed zeros, fusion.
#include <gtest/gtest.h>
#include <rapidcheck/gtest.h>

#include <algorithm>
#include <bit>
#include <limits>
#include <random>

#include "reference.h"
#include "transfer/fusion.h"
#include "transfer/numeric.h"

namespace qmigrate {
namespace {

using detail::ExactSum;

double fsum(std::initializer_list<double> values) {
  ExactSum sum;
  for (double v : values) sum.add(v);
  return sum.result();
}

// Cases from CPython's test_math.testFsum.
TEST(ExactSum, MatchesPythonFsum) {
  EXPECT_EQ(fsum({}), 0.0);
  EXPECT_EQ(fsum({1e100, 1.0, -1e100, 1e-100, 1e50, -1.0, -1e50}), 1e-100);
  EXPECT_EQ(fsum({0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1}), 1.0);
  EXPECT_EQ(fsum({1e16, 1.0, 1e-16}), 10000000000000002.0);
  EXPECT_EQ(fsum({2.0 * 0x1p-1074, -0x1p-1074}), 0x1p-1074);
  // Half-way cases that a naive final rounding gets wrong.
  EXPECT_EQ(fsum({1.0, 0x1p-53, 0x1p-106}), 1.0000000000000002);
  EXPECT_EQ(fsum({1.0, -0x1p-54, -0x1p-108}), 0.99999999999999989);
  EXPECT_EQ(fsum({0x1p1023, -0x1p971, 0x1p969}), 8.9884656743115775e+307);
}

TEST(ExactSum, KeepsTheSignOfZero) {
  EXPECT_TRUE(std::signbit(fsum({-0.0, -0.0})));
  EXPECT_FALSE(std::signbit(fsum({-0.0, 0.0})));
  EXPECT_FALSE(std::signbit(fsum({1.0, -1.0})));
}

TEST(ExactSum, FlagsIntermediateOverflow) {
  ExactSum sum;
  sum.add(1.7976931348623157e308);
  sum.add(1.7976931348623157e308);
  EXPECT_TRUE(sum.overflowed());
  const double mean = detail::exact_mean(
      std::vector<double>{1.7976931348623157e308, 1.7976931348623157e308, -1.7976931348623157e308});
  EXPECT_EQ(mean, 1.7976931348623157e308 / 3);
}

RC_GTEST_PROP(ExactSum, EqualsBigIntegerReferenceInAnyOrder, ()) {
  auto values = *rc::gen::container<std::vector<double>>(rc::gen::oneOf(
      rc::gen::map(rc::gen::arbitrary<int64_t>(),
                   [](int64_t v) { return std::ldexp(double(v), -40); }),
      rc::gen::map(
          rc::gen::pair(rc::gen::inRange(-1000, 1000), rc::gen::inRange(-300, 300)),
          [](std::pair<int, int> p) { return std::ldexp(p.first * 1.2345678901234567, p.second); }),
      rc::gen::element(0.0, -0.0, 1e308, -1e308, 0x1p-1074, 1.0)));
  test::ExactAccumulator reference;
  for (double v : values) reference.add(v);
  const double want = reference.value();
  if (!std::isfinite(want)) return;
  ExactSum sum;
  std::mt19937 rng(*rc::gen::arbitrary<uint32_t>());
  std::shuffle(values.begin(), values.end(), rng);
  for (double v : values) sum.add(v);
  if (sum.overflowed()) return;  // a partial left the range; exact_mean takes the halved route
  RC_ASSERT(test::same_bits(sum.result(), want));
}

RC_GTEST_PROP(ExactMean, EqualsReference, ()) {
  const auto values = *rc::gen::nonEmpty(rc::gen::container<std::vector<double>>(rc::gen::oneOf(
      rc::gen::map(rc::gen::inRange(-1000000, 1000000), [](int v) { return v * 0.1; }),
      rc::gen::element(0.0, -0.0, 1.5e308, -1.5e308, 1.7976931348623157e308))));
  RC_ASSERT(test::same_bits(detail::exact_mean(values), test::ref_mean(values)));
}

// One and two values (the pairs of one or two point sources) take their own path: any finite
// doubles, subnormal, zeros of both signs and sums beyond the double range included.
RC_GTEST_PROP(ExactMean, OfOneOrTwoValuesEqualsReference, ()) {
  const auto finite = rc::gen::oneOf(
      rc::gen::suchThat(rc::gen::arbitrary<double>(), [](double v) { return std::isfinite(v); }),
      rc::gen::element(0.0, -0.0, 0x1p-1074, -0x1p-1074, 0x1p-1022, 1.7976931348623157e308,
                       -1.7976931348623157e308));
  std::vector<double> values = {*finite};
  if (*rc::gen::arbitrary<bool>()) values.push_back(*finite);
  RC_ASSERT(test::same_bits(detail::exact_mean(values), test::ref_mean(values)));
}

RC_GTEST_PROP(Median, EqualsSortedReference, ()) {
  const auto values = *rc::gen::nonEmpty(rc::gen::container<std::vector<double>>(
      rc::gen::oneOf(rc::gen::map(rc::gen::inRange(-20, 20), [](int v) { return v * 0.5; }),
                     rc::gen::element(0.0, -0.0, 1.5e308))));
  auto copy = values;
  RC_ASSERT(test::same_bits(detail::median(copy), test::ref_median(values)));
}

TEST(Order, NegativeZeroBeforePositiveZero) {
  EXPECT_TRUE(std::signbit(detail::total_min(0.0, -0.0)));
  EXPECT_TRUE(std::signbit(detail::total_min(-0.0, 0.0)));
  EXPECT_FALSE(std::signbit(detail::total_max(-0.0, 0.0)));
  EXPECT_FALSE(std::signbit(detail::total_max(0.0, -0.0)));
  EXPECT_EQ(detail::midpoint(1.5e308, 1.5e308), 1.5e308);
  EXPECT_EQ(detail::midpoint(-1.0, 3.0), 1.0);
}

// The integer keys order every non-NaN double as total_less does, and give it back bit for bit.
TEST(Order, KeysOrderAsTotalLess) {
  const double inf = std::numeric_limits<double>::infinity();
  const double tiny = std::numeric_limits<double>::denorm_min();
  const std::vector<double> values = {-inf, -1.5e308, -2.0, -1.0, -tiny,   -0.0,
                                      0.0,  tiny,     1.0,  2.0,  1.5e308, inf};
  for (double a : values) {
    EXPECT_EQ(std::bit_cast<uint64_t>(detail::from_total_order_key(detail::total_order_key(a))),
              std::bit_cast<uint64_t>(a));
    for (double b : values)
      EXPECT_EQ(detail::total_order_key(a) < detail::total_order_key(b), detail::total_less(a, b))
          << a << " " << b;
  }
}

RC_GTEST_PROP(Order, KeysOrderAsTotalLessOnAnyFiniteValues, (double a, double b)) {
  RC_PRE(std::isfinite(a) && std::isfinite(b));
  RC_ASSERT((detail::total_order_key(a) < detail::total_order_key(b)) == detail::total_less(a, b));
  RC_ASSERT(std::bit_cast<uint64_t>(detail::from_total_order_key(detail::total_order_key(a))) ==
            std::bit_cast<uint64_t>(a));
}

detail::SourceInterval iv(double lo, double hi) { return {lo, hi}; }

TEST(Fuse, IntersectHullAndConflicts) {
  const detail::SourceInterval none;
  std::vector<detail::SourceInterval> a{iv(0, 10), none, iv(2, 12)};
  auto f = detail::fuse(a, Fusion::kIntersect, ConflictPolicy::kHull);
  EXPECT_EQ(f.lo, 2);
  EXPECT_EQ(f.hi, 10);
  EXPECT_EQ(f.sources, 2u);
  EXPECT_FALSE(f.conflict);
  f = detail::fuse(a, Fusion::kHull, ConflictPolicy::kHull);
  EXPECT_EQ(f.lo, 0);
  EXPECT_EQ(f.hi, 12);

  std::vector<detail::SourceInterval> b{iv(0, 4), iv(5, 7), iv(6, 8)};
  f = detail::fuse(b, Fusion::kIntersect, ConflictPolicy::kHull);
  EXPECT_TRUE(f.conflict);
  EXPECT_EQ(f.lo, 0);
  EXPECT_EQ(f.hi, 8);
  f = detail::fuse(b, Fusion::kIntersect, ConflictPolicy::kNarrowest);
  EXPECT_TRUE(f.conflict);
  EXPECT_EQ(f.lo, 5);  // widths 4, 2, 2: the first of the narrowest
  EXPECT_EQ(f.hi, 7);

  std::vector<detail::SourceInterval> c{none, none};
  f = detail::fuse(c, Fusion::kIntersect, ConflictPolicy::kHull);
  EXPECT_EQ(f.sources, 0u);
  EXPECT_TRUE(std::isnan(f.lo) && std::isnan(f.hi));
}

TEST(Estimates, ClampMeanAndMedianToTheInterval) {
  std::vector<double> values{0, 0, 0, 10};
  EXPECT_EQ(detail::estimate_from_values(Estimate::kMean, values, 3, 5), 3);
  values = {0, 10, 10, 10};
  EXPECT_EQ(detail::estimate_from_values(Estimate::kMedian, values, 3, 5), 5);
  values = {1, 2, 3, 4};
  EXPECT_EQ(detail::estimate_from_values(Estimate::kMedian, values, 0, 5), 2.5);
  EXPECT_EQ(detail::estimate_from_interval(Estimate::kMidrange, 1, 2), 1.5);
  EXPECT_EQ(detail::estimate_from_interval(Estimate::kMin, 1, 2), 1);
  EXPECT_EQ(detail::estimate_from_interval(Estimate::kMax, 1, 2), 2);
}

TEST(Names, RoundTrip) {
  for (Fusion f : {Fusion::kIntersect, Fusion::kHull}) EXPECT_EQ(parse_fusion(to_string(f)), f);
  for (ConflictPolicy p : {ConflictPolicy::kHull, ConflictPolicy::kNarrowest})
    EXPECT_EQ(parse_conflict_policy(to_string(p)), p);
  for (Estimate e :
       {Estimate::kMidrange, Estimate::kMin, Estimate::kMax, Estimate::kMean, Estimate::kMedian})
    EXPECT_EQ(parse_estimate(to_string(e)), e);
  EXPECT_EQ(to_string(Estimate::kMidrange), "midrange");
  EXPECT_FALSE(parse_estimate("average").has_value());
  EXPECT_FALSE(parse_fusion("").has_value());
}

}  // namespace
}  // namespace qmigrate
