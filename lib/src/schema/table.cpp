#include "qmigrate/table.h"

#include <string>

#include "qmigrate/error.h"

namespace qmigrate {

void validate(const QTable& table, std::string_view what) {
  const uint64_t pairs = table.schema.pair_count();
  if (table.q.size() != pairs) {
    throw Error(Error::Kind::kInvalid,
                std::string(what) + " holds " + std::to_string(table.q.size()) +
                    " Q-values, but its schema has " + std::to_string(pairs) + " pairs");
  }
  const bool full = !table.compact() && table.migrated();
  const bool sized =
      full ? table.lo.size() == pairs && table.hi.size() == pairs && table.sources.size() == pairs
           : table.lo.empty() && table.hi.empty() && table.sources.empty();
  if (!sized) {
    throw Error(Error::Kind::kInvalid,
                std::string(what) + " has lo, hi or sources arrays of the wrong size for its " +
                    std::to_string(pairs) + " pairs (all three hold one entry per pair, or none)");
  }
}

void expand(QTable& table) {
  if (!table.compact()) return;
  table.lo = table.q;
  table.hi = table.q;
  table.sources.assign(table.q.size(), table.exact_sources);
  table.exact_sources = 0;
}

}  // namespace qmigrate
