#include "transfer_flags.h"

#include <charconv>
#include <cmath>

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

}  // namespace

TransferOptions TransferFlags::options() const {
  TransferOptions o;
  o.fuse = fuse == "hull" ? Fusion::kHull : Fusion::kIntersect;
  o.on_conflict = on_conflict == "narrowest" ? ConflictPolicy::kNarrowest : ConflictPolicy::kHull;
  if (estimate == "min") {
    o.estimate = Estimate::kMin;
  } else if (estimate == "max") {
    o.estimate = Estimate::kMax;
  } else if (estimate == "mean") {
    o.estimate = Estimate::kMean;
  } else if (estimate == "median") {
    o.estimate = Estimate::kMedian;
  } else {
    o.estimate = Estimate::kMidrange;
  }
  double v = 0;
  parse_finite(default_value, v);
  o.default_value = v;
  return o;
}

nlohmann::json TransferFlags::to_json() const {
  return {{"fuse", fuse},
          {"on_conflict", on_conflict},
          {"estimate", estimate},
          {"default", options().default_value}};
}

void add_transfer_flags(CLI::App& sub, TransferFlags& flags) {
  sub.add_option("--fuse", flags.fuse,
                 "How the covering sources' intervals combine: intersect (max lo, min hi) or hull "
                 "(min lo, max hi)")
      ->check(CLI::IsMember({"intersect", "hull"}))
      ->default_str("intersect");
  sub.add_option("--on-conflict", flags.on_conflict,
                 "Interval of a pair whose intersection is empty: hull, or narrowest (the covering "
                 "source with the "
                 "smallest hi - lo)")
      ->check(CLI::IsMember({"hull", "narrowest"}))
      ->default_str("hull");
  sub.add_option(
         "--estimate", flags.estimate,
         "Initial q from the interval or the image values: midrange, min, max, mean or median")
      ->check(CLI::IsMember({"midrange", "min", "max", "mean", "median"}))
      ->default_str("midrange");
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

}  // namespace qmigrate::cli

namespace qmigrate::cli {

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
