// A Q-table in memory: a schema and its dense |S| x |A| float64 values (row-major, entry
// (s, a) at s * |A| + a). A migrated table also keeps, per pair, the fused Q-interval
// [lo, hi] (NaN where no source covers the pair) and the number of covering sources.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>
#include <vector>

#include "qmigrate/schema.h"

namespace qmigrate {

struct QTable {
  Schema schema;
  std::vector<double> q;
  // Empty for a trained or imported table; pair_count() entries each for a migrated one
  // (unless it is exact, below).
  std::vector<double> lo;
  std::vector<double> hi;
  std::vector<uint32_t> sources;
  // An exact migration in compact form: every pair is covered by `exact_sources` sources and
  // its interval is the single value q (lo == hi == q bit for bit), so lo, hi and sources are
  // left empty; lo_at(), hi_at() and sources_at() still answer. 0: not compact. Only
  // transfer() with TransferOptions::exact_only makes one; expand() gives the full form.
  uint32_t exact_sources = 0;

  bool migrated() const { return !lo.empty() || exact_sources != 0; }
  bool compact() const { return exact_sources != 0; }
  // A migrated table's interval and source count at `pair`, in either form.
  double lo_at(size_t pair) const { return compact() ? q[pair] : lo[pair]; }
  double hi_at(size_t pair) const { return compact() ? q[pair] : hi[pair]; }
  uint32_t sources_at(size_t pair) const { return compact() ? exact_sources : sources[pair]; }
};

// Checks that the arrays fit the schema: q has pair_count() entries, and for a migrated table
// lo, hi and sources as many (else all three empty, also in compact form). Throws Error
// (kInvalid) that starts with `what` ("source 1 (crossroad@1)", "table 'crossroad@2'").
void validate(const QTable& table, std::string_view what);

// Gives a compact table its lo, hi and sources arrays (a no-op for any other table).
void expand(QTable& table);

}  // namespace qmigrate
