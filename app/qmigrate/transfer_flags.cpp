#include "transfer_flags.h"

#include <charconv>
#include <cmath>
#include <initializer_list>
#include <optional>
#include <string_view>

#include "output.h"

namespace qmigrate::cli {

namespace {

bool parse_finite(const std::string& text, double& value) {
  const char* first = text.data();
  const char* last = first + text.size();
  if (first != last && *first == '+') ++first;
  const auto r = std::from_chars(first, last, value);
  return first != last && r.ec == std::errc() && r.ptr == last && std::isfinite(value);
}

// A validator that accepts the names `parse` knows; its message lists `all` by name.
template <class Enum>
CLI::Validator one_of(std::optional<Enum> (*parse)(std::string_view),
                      std::initializer_list<Enum> all) {
  std::string names;
  for (Enum e : all) names += (names.empty() ? "" : "|") + std::string(to_string(e));
  return CLI::Validator(
      [parse, names](std::string& text) {
        return parse(text) ? std::string() : "'" + text + "' is not one of " + names;
      },
      names);
}

}  // namespace

TransferOptions TransferFlags::options() const {
  TransferOptions o;
  o.fuse = parse_fusion(fuse).value();
  o.on_conflict = parse_conflict_policy(on_conflict).value();
  o.estimate = parse_estimate(estimate).value();
  double v = 0;
  parse_finite(default_value, v);
  o.default_value = v;
  return o;
}

nlohmann::json options_json(const TransferOptions& o) {
  return {{"fuse", std::string(to_string(o.fuse))},
          {"on_conflict", std::string(to_string(o.on_conflict))},
          {"estimate", std::string(to_string(o.estimate))},
          {"default", o.default_value}};
}

void add_transfer_flags(CLI::App& sub, TransferFlags& flags) {
  sub.add_option("--fuse", flags.fuse,
                 "How the covering sources' intervals combine: intersect (max lo, min hi) or hull "
                 "(min lo, max hi)")
      ->check(one_of(parse_fusion, {Fusion::kIntersect, Fusion::kHull}))
      ->default_str(flags.fuse);
  sub.add_option("--on-conflict", flags.on_conflict,
                 "Interval of a pair whose intersection is empty: narrowest (the covering source "
                 "with the smallest hi - lo), or hull")
      ->check(one_of(parse_conflict_policy, {ConflictPolicy::kNarrowest, ConflictPolicy::kHull}))
      ->default_str(flags.on_conflict);
  sub.add_option(
         "--estimate", flags.estimate,
         "Initial q from the interval or the image values: midrange, min, max, mean or median")
      ->check(one_of(parse_estimate, {Estimate::kMidrange, Estimate::kMin, Estimate::kMax,
                                      Estimate::kMean, Estimate::kMedian}))
      ->default_str(flags.estimate);
  sub.add_option("--default", flags.default_value,
                 "q of a pair that no source covers (a finite number)")
      ->check(CLI::Validator(
          [](std::string& text) {
            double v = 0;
            return parse_finite(text, v) ? std::string() : "'" + text + "' is not a finite number";
          },
          "NUMBER"))
      ->default_str("0");
}

nlohmann::json stats_json(const TransferStats& stats) {
  return {{"pairs", stats.pairs},
          {"covered", stats.covered},
          {"conflicts", stats.conflicts},
          {"uncertainty_mean", json_number(stats.uncertainty_mean)},
          {"uncertainty_max", json_number(stats.uncertainty_max)},
          {"covered_by_source", stats.covered_by_source}};
}

std::string stats_text(const TransferStats& stats) {
  return std::to_string(stats.pairs) + " pairs, " + percent(stats.covered, stats.pairs) +
         " covered, " + std::to_string(stats.conflicts) +
         (stats.conflicts == 1 ? " conflict" : " conflicts") + ", uncertainty mean " +
         human(stats.uncertainty_mean) + " max " + human(stats.uncertainty_max);
}

}  // namespace qmigrate::cli
