// The command-line names of the transfer options (docs/reference.md, "migrate").
#include "qmigrate/transfer.h"

namespace qmigrate {

std::string_view to_string(Fusion fusion) {
  switch (fusion) {
    case Fusion::kIntersect:
      return "intersect";
    case Fusion::kHull:
      return "hull";
  }
  return "?";
}

std::string_view to_string(ConflictPolicy policy) {
  switch (policy) {
    case ConflictPolicy::kHull:
      return "hull";
    case ConflictPolicy::kNarrowest:
      return "narrowest";
  }
  return "?";
}

std::string_view to_string(Estimate estimate) {
  switch (estimate) {
    case Estimate::kMidrange:
      return "midrange";
    case Estimate::kMin:
      return "min";
    case Estimate::kMax:
      return "max";
    case Estimate::kMean:
      return "mean";
    case Estimate::kMedian:
      return "median";
  }
  return "?";
}

std::optional<Fusion> parse_fusion(std::string_view name) {
  for (Fusion f : {Fusion::kIntersect, Fusion::kHull})
    if (to_string(f) == name) return f;
  return std::nullopt;
}

std::optional<ConflictPolicy> parse_conflict_policy(std::string_view name) {
  for (ConflictPolicy p : {ConflictPolicy::kHull, ConflictPolicy::kNarrowest})
    if (to_string(p) == name) return p;
  return std::nullopt;
}

std::optional<Estimate> parse_estimate(std::string_view name) {
  for (Estimate e :
       {Estimate::kMidrange, Estimate::kMin, Estimate::kMax, Estimate::kMean, Estimate::kMedian})
    if (to_string(e) == name) return e;
  return std::nullopt;
}

}  // namespace qmigrate
