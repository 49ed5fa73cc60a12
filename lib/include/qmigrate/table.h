// A Q-table in memory: a schema and its dense |S| x |A| float64 values (row-major, entry
// (s, a) at s * |A| + a). A migrated table also keeps, per pair, the fused Q-interval
// [lo, hi] (NaN where no source covers the pair) and the number of covering sources.
#pragma once

#include <cstdint>
#include <string_view>
#include <vector>

#include "qmigrate/schema.h"

namespace qmigrate {

struct QTable {
  Schema schema;
  std::vector<double> q;
  // Empty for a trained or imported table; pair_count() entries each for a migrated one.
  std::vector<double> lo;
  std::vector<double> hi;
  std::vector<uint32_t> sources;

  bool migrated() const { return !lo.empty(); }
};

// Checks that the arrays fit the schema: q has pair_count() entries, and for a migrated table
// lo, hi and sources as many (else all three empty). Throws Error (kInvalid) that starts with
// `what` ("source 1 (crossroad@1)", "table 'crossroad@2'").
void validate(const QTable& table, std::string_view what);

}  // namespace qmigrate
