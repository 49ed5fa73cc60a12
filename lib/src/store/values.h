// The invariants of a table's values that the writer guarantees and every read checks: finite
// q; lo and hi NaN exactly where no source covers a pair (sources == 0), finite and lo <= hi
// elsewhere; source counts within the lineage's number of sources; and, for a migration, the
// estimate q within [lo, hi] of every covered pair (every --estimate clamps to it).
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "qmigrate/schema.h"
#include "qmigrate/store.h"

namespace qmigrate::detail {

struct ValueRules {
  uint32_t max_sources = 0;
  bool q_within_interval = false;
};

// The rules a table's lineage implies: a lineage whose "sources" is an array bounds the counts
// by its length, else by store_format::kMaxSources; "kind": "migration" bounds q by [lo, hi].
// REQUIRES: `lineage` is a JSON object.
ValueRules value_rules(const nlohmann::json& lineage);

// The values of pairs [first_pair, first_pair + size) (the public PairBlock); a span is empty
// when its field was not read (or the table has none), and then the rules that need it are
// skipped.
using ValueBlock = PairBlock;

// The first violation in the block, as "pair (x=1, ..., act=C) has ..." (without the place), or
// nullopt when every value keeps the rules. Runs on TBB for large blocks.
std::optional<std::string> check_values(const ValueBlock& block, const ValueRules& rules,
                                        const Schema& schema);

}  // namespace qmigrate::detail
