#include "store/values.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <limits>

#include "store/format.h"

namespace qmigrate::detail {

ValueRules value_rules(const nlohmann::json& lineage) {
  ValueRules rules;
  rules.max_sources = store_format::kMaxSources;
  const auto sources = lineage.find("sources");
  if (sources != lineage.end() && sources->is_array()) {
    rules.max_sources =
        static_cast<uint32_t>(std::min<size_t>(sources->size(), store_format::kMaxSources));
  }
  const auto kind = lineage.find("kind");
  rules.q_within_interval = kind != lineage.end() && kind->is_string() && *kind == "migration";
  return rules;
}

namespace {

std::string number(double value) {
  char text[32];
  std::snprintf(text, sizeof text, "%.17g", value);
  return text;
}

enum class Violation {
  kNone,
  kQNotFinite,
  kTooManySources,
  kUncoveredWithInterval,
  kCoveredWithoutInterval,
  kHalfNan,
  kInvalidInterval,
  kQOutsideInterval,
};

// Per pair, on the hot path: comparisons only.
Violation violation_at(const ValueBlock& b, const ValueRules& rules, size_t i) {
  const bool has_q = !b.q.empty();
  if (has_q && !std::isfinite(b.q[i])) return Violation::kQNotFinite;
  const bool lo_nan = !b.lo.empty() && std::isnan(b.lo[i]);
  const bool hi_nan = !b.hi.empty() && std::isnan(b.hi[i]);
  if (!b.sources.empty()) {
    if (b.sources[i] > rules.max_sources) return Violation::kTooManySources;
    const bool covered = b.sources[i] > 0;
    if (!covered && ((!b.lo.empty() && !lo_nan) || (!b.hi.empty() && !hi_nan)))
      return Violation::kUncoveredWithInterval;
    if (covered && (lo_nan || hi_nan)) return Violation::kCoveredWithoutInterval;
  }
  if (!b.lo.empty() && !b.hi.empty()) {
    if (lo_nan != hi_nan) return Violation::kHalfNan;
    if (!lo_nan) {
      const double lo = b.lo[i];
      const double hi = b.hi[i];
      if (!std::isfinite(lo) || !std::isfinite(hi) || lo > hi) return Violation::kInvalidInterval;
      if (has_q && rules.q_within_interval && (b.q[i] < lo || b.q[i] > hi))
        return Violation::kQOutsideInterval;
    }
  }
  return Violation::kNone;
}

std::string describe(const ValueBlock& b, const ValueRules& rules, size_t i) {
  const auto interval = [&] {
    std::string text = "[";  // appended: GCC 12 warns (-Wrestrict) falsely on "[" + std::string
    text += number(b.lo[i]);
    text += ", ";
    text += number(b.hi[i]);
    text += ']';
    return text;
  };
  switch (violation_at(b, rules, i)) {
    case Violation::kQNotFinite:
      return "a non-finite q value (" + number(b.q[i]) + ")";
    case Violation::kTooManySources:
      return "a source count of " + std::to_string(b.sources[i]) + ", more than the " +
             std::to_string(rules.max_sources) + " sources of its lineage";
    case Violation::kUncoveredWithInterval:
      return "no covering source but an interval bound that is not NaN";
    case Violation::kCoveredWithoutInterval:
      return "a NaN interval bound although " + std::to_string(b.sources[i]) + " sources cover it";
    case Violation::kHalfNan:
      return "one interval bound NaN and the other not";
    case Violation::kInvalidInterval:
      return "an invalid interval " + interval();
    case Violation::kQOutsideInterval:
      return "q " + number(b.q[i]) + " outside its interval " + interval();
    case Violation::kNone:
      break;
  }
  return "no problem";
}

// Whether q[begin, end) is all finite, with no comparison, so that it vectorizes on SSE2 (an
// all-ones exponent plus 1 carries into the sign bit).
bool all_finite(std::span<const double> q, size_t begin, size_t end) {
  constexpr uint64_t kExponent = 0x7ff0000000000000;
  constexpr uint64_t kExponentOne = 0x0010000000000000;
  uint64_t carry = 0;
  for (size_t i = begin; i < end; ++i)
    carry |= (std::bit_cast<uint64_t>(q[i]) & kExponent) + kExponentOne;
  return (carry >> 63) == 0;
}

// Whether the block holds q alone (a plain table; the writer checks a compact one so), whose
// only rule is a finite q. The partial field sets between this and all_fields() are scanned
// pair by pair: a branch-free scalar test of them was about 8% slower (bench/store_bench).
bool q_alone(const ValueBlock& b) {
  return !b.q.empty() && b.lo.empty() && b.hi.empty() && b.sources.empty();
}

// Whether pairs [begin, end) of a block with every field keep the rules (as violation_at finds
// none): comparisons of doubles only, which vectorize on SSE2 (a NaN fails every <=, and
// |x| <= DBL_MAX is finiteness), with the counts' tests folded into one flag.
bool all_fields_keep_rules(const ValueBlock& b, const ValueRules& rules, size_t begin, size_t end) {
  constexpr double kMax = std::numeric_limits<double>::max();
  const double* q = b.q.data();
  const double* lo = b.lo.data();
  const double* hi = b.hi.data();
  const uint32_t* sources = b.sources.data();
  const bool within = rules.q_within_interval;
  // Bitwise & and |, not && and ||: the vectorizer takes no branch.
  int64_t bad = 0;
  for (size_t i = begin; i < end; ++i) {
    const double l = lo[i], h = hi[i], v = q[i];
    const int64_t interval = (std::fabs(l) <= kMax) & (std::fabs(h) <= kMax) & (l <= h) &
                             (((l <= v) & (v <= h)) | !within);
    const int64_t no_interval = (l != l) & (h != h);
    const int64_t covered = sources[i] != 0;
    const int64_t ok = (std::fabs(v) <= kMax) & (sources[i] <= rules.max_sources) &
                       ((covered & interval) | (~covered & 1 & no_interval));
    bad |= ok ^ 1;
  }
  return bad == 0;
}

bool all_fields(const ValueBlock& b) {
  return !b.q.empty() && !b.lo.empty() && !b.hi.empty() && !b.sources.empty();
}

}  // namespace

std::optional<std::string> check_values(const ValueBlock& block, const ValueRules& rules,
                                        const Schema& schema) {
  constexpr size_t kNone = SIZE_MAX;
  // A run of 4096 pairs is first tested whole where it can be cheaply (q alone, or every
  // field); the first violation is then found pair by pair.
  const bool fast = q_alone(block);
  const bool full = all_fields(block);
  const size_t first_bad = tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, block.size, size_t{1} << 16), kNone,
      [&](const tbb::blocked_range<size_t>& range, size_t found) {
        constexpr size_t kStep = 4096;
        for (size_t begin = range.begin(); begin < range.end() && begin < found; begin += kStep) {
          const size_t end = std::min(begin + kStep, range.end());
          if (fast && all_finite(block.q, begin, end)) continue;
          if (full && all_fields_keep_rules(block, rules, begin, end)) continue;
          for (size_t i = begin; i != end; ++i) {
            if (violation_at(block, rules, i) != Violation::kNone) return std::min(i, found);
          }
        }
        return found;
      },
      [](size_t a, size_t b) { return std::min(a, b); });
  if (first_bad == kNone) return std::nullopt;
  return "pair (" + schema.format_pair(block.first_pair + first_bad) + ") has " +
         describe(block, rules, first_bad);
}

}  // namespace qmigrate::detail
