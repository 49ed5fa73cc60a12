#include "store/values.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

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

}  // namespace

std::optional<std::string> check_values(const ValueBlock& block, const ValueRules& rules,
                                        const Schema& schema) {
  constexpr size_t kNone = SIZE_MAX;
  const size_t first_bad = tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, block.size, size_t{1} << 16), kNone,
      [&](const tbb::blocked_range<size_t>& range, size_t found) {
        for (size_t i = range.begin(); i != range.end() && i < found; ++i) {
          if (violation_at(block, rules, i) != Violation::kNone) return i;
        }
        return found;
      },
      [](size_t a, size_t b) { return std::min(a, b); });
  if (first_bad == kNone) return std::nullopt;
  return "pair (" + schema.format_pair(block.first_pair + first_bad) + ") has " +
         describe(block, rules, first_bad);
}

}  // namespace qmigrate::detail
