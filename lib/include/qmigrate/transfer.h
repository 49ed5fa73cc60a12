// The transfer engine (docs/reference.md, "Transfer semantics"; paper Sections 5-6): for every pair
// of the target schema, each source's image under its relation, the Q-interval [min, max] over it
// (eq. 15-16), the fusion of the covering sources' intervals (eq. 12, see "Errata to the paper"
// there) and the initial estimate (eq. 13/21).
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "qmigrate/progress.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/table.h"

namespace qmigrate {

enum class Fusion { kIntersect, kHull };
enum class ConflictPolicy { kHull, kNarrowest };
enum class Estimate { kMidrange, kMin, kMax, kMean, kMedian };

struct TransferOptions {
  // How the covering sources' intervals are combined. Default: kIntersect.
  Fusion fuse = Fusion::kIntersect;
  // The interval of a pair whose intersection is empty. Default: kNarrowest, the policy that
  // measured best on the farm case study (docs/results.md: 27% less total regret than kHull);
  // the command line's --on-conflict has the same default, so both give the same table.
  ConflictPolicy on_conflict = ConflictPolicy::kNarrowest;
  // The start value q from the fused interval or the image values. Default: kMidrange.
  Estimate estimate = Estimate::kMidrange;
  // q of a pair that no source covers. REQUIRES: finite. Default: 0.0.
  double default_value = 0.0;
  // Worker threads; 0 means all cores. Default: 0.
  int threads = 0;
  // transfer() only: when the migration is exact (every pair covered by every source, with
  // lo == hi == q bit for bit), return it in compact form (QTable::exact_sources; no lo, hi
  // and sources arrays: a third of the memory and of the output to write). Otherwise, or
  // when false, the full form. Default: false.
  bool exact_only = false;
  ProgressFn progress;
};

// One source: a stored table and the relation from its schema to the target schema.
// The table and relation are borrowed and must outlive the call.
struct TransferSource {
  const QTable* table = nullptr;
  const Relation* relation = nullptr;
};

struct TransferStats {
  uint64_t pairs = 0;
  uint64_t covered = 0;         // pairs covered by at least one source
  uint64_t conflicts = 0;       // pairs whose intersection was empty (kIntersect only)
  double uncertainty_mean = 0;  // mean of hi - lo over covered pairs (0 if none)
  double uncertainty_max = 0;
  std::vector<uint64_t> covered_by_source;  // per source, in the order given
};

struct TransferResult {
  QTable table;  // migrated: q, lo, hi, sources (or compact, see TransferOptions::exact_only)
  TransferStats stats;
};

// Migrates the sources to `target`. Sources are fused in the order given (command-line order,
// which matters only for kNarrowest's tie rule). Per pair: q, lo, hi, sources (docs/reference.md,
// "Transfer semantics");
// an uncovered pair has q = default_value and lo = hi = the quiet NaN 0x7ff8000000000000.
// Min and max order -0.0 before +0.0, so results do not depend on enumeration order; the mean
// is an exactly rounded sum (Shewchuk/fsum) divided by the count, bit-reproducible; results and
// statistics do not depend on `threads`.
// REQUIRES: the relations were loaded with these schemas; source Q-values are finite (the store
// and the importers guarantee it).
// Throws Error (kInvalid) when there is no source, a relation's from/to does not match its
// source's schema id or the target id, a table's size differs from its schema's pair count,
// default_value is not finite or threads < 0; Error (kEvaluation) when a predicate fails.
TransferResult transfer(const Schema& target, std::span<const TransferSource> sources,
                        const TransferOptions& options);

// The same statistics without keeping the per-pair arrays (the dry run of `check --from`).
TransferStats transfer_stats(const Schema& target, std::span<const TransferSource> sources,
                             const TransferOptions& options);

// Everything about one target pair (the `explain` command), computed by the definition
// (Relation::accepts) with the same fusion and estimate functions as transfer(). Throws like
// transfer(), and Error (kInvalid) when pair >= target.pair_count().
struct SourceExplanation {
  std::vector<uint64_t> image;  // source pair indices, ascending
  std::vector<double> values;   // their Q-values
  bool covers = false;
  double lo = 0, hi = 0;  // meaningful when covers
};
struct PairExplanation {
  uint64_t pair = 0;
  std::vector<SourceExplanation> sources;
  uint32_t covering = 0;
  bool conflict = false;
  double lo = 0, hi = 0, q = 0;  // lo = hi = NaN when uncovered
};
PairExplanation explain(const Schema& target, std::span<const TransferSource> sources,
                        uint64_t pair, const TransferOptions& options);
// The same for sources whose tables are not in memory: each gives its schema, its relation and
// a reader of its Q-values, called at most once with the source's image (ascending, not empty)
// and returning their values in that order (Store::read_pairs reads only their chunks). Throws
// like explain(), and Error (kInvalid) when a reader returns another number of values.
struct ExplainSource {
  const Schema* schema = nullptr;
  const Relation* relation = nullptr;
  std::function<std::vector<double>(std::span<const uint64_t> pairs)> values;
};
PairExplanation explain(const Schema& target, std::span<const ExplainSource> sources, uint64_t pair,
                        const TransferOptions& options);

// The option names of the command line (docs/reference.md, "migrate"): "intersect", "hull"; "hull",
// "narrowest"; "midrange", "min", "max", "mean", "median".
std::string_view to_string(Fusion);
std::string_view to_string(ConflictPolicy);
std::string_view to_string(Estimate);
// The inverses; nullopt for a name that is not one of them.
std::optional<Fusion> parse_fusion(std::string_view name);
std::optional<ConflictPolicy> parse_conflict_policy(std::string_view name);
std::optional<Estimate> parse_estimate(std::string_view name);

}  // namespace qmigrate
