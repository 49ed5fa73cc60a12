// Internal: the transfer engine's core, on tabulated value sets (relation/value_sets.h) and
// plain arrays, without schemas or relations, so that it is testable on hand-built sets.
//
// The work is designed not to go through an image per target pair:
//  - a rule's value set depends only on its projection (tabulated once by the relation module);
//  - a source's interval (eq. 15-16) depends only on the combination of set ids, one per rule
//    (its "key"), so each distinct key is computed once, on first use (a memo);
//  - rules with one fixed set of more than one tuple (`any`, or a `where` that reads no new
//    feature) are folded into a reduced min-table and max-table of the source once, so the
//    key's min/max enumerates only the other rules' products;
//  - the fused interval (eq. 12/19) and estimate (eq. 13/21) depend only on the tuple of the
//    sources' keys, so each distinct tuple is computed once too (a second memo);
//  - the per-pair pass then walks the target pairs in blocks on all threads with an odometer
//    that keeps every rule's projection up to date, packs the tuple and looks it up.
// mean and median need the image values themselves: per distinct tuple they enumerate the
// covering sources' images (no reduction).
#pragma once

#include <cstdint>
#include <span>
#include <vector>

#include "qmigrate/schema.h"
#include "qmigrate/transfer.h"
#include "relation/value_sets.h"

namespace qmigrate::detail {

// A schema's pair-index layout: per feature (state features, then action features) the domain
// size and the weight of its digit in the flat pair index (mixed radix, first most significant).
struct PairLayout {
  std::vector<uint64_t> sizes;
  std::vector<uint64_t> strides;
  uint64_t pair_count = 1;

  static PairLayout of(const Schema& schema);
  static PairLayout mixed_radix(std::vector<uint64_t> sizes);
};

// One source as the engine sees it. Borrowed; must outlive the call.
// REQUIRES: `rules` partition the source features (each source feature is in exactly one rule's
// old_features), their sets are ascending offsets within layout->pair_count, and q has
// layout->pair_count finite values.
struct EngineSource {
  std::span<const RuleValueSets> rules;
  std::span<const double> q;
  const PairLayout* layout = nullptr;
};

// Where the per-pair results go (each array target.pair_count long); all null for statistics only.
struct EngineOutput {
  double* q = nullptr;
  double* lo = nullptr;
  double* hi = nullptr;
  uint32_t* sources = nullptr;
};

// Knobs that change how, never what, the engine computes; tests turn them to reach every path.
struct EngineTuning {
  // Memos with at most this many possible keys are dense arrays, larger ones hash maps.
  // (A dense memo costs its whole key space in memory up front, 16-40 bytes per key.)
  uint64_t dense_memo_limit = uint64_t{1} << 18;
  // Pairs per block of the per-pair pass; the statistics are summed per block, then over the
  // blocks in order, so they do not depend on the thread count.
  uint64_t block_pairs = uint64_t{1} << 14;
  // Fold single-set rules into reduced min/max tables.
  bool reduce_fixed_rules = true;
  // Memoize whole pair results per packed tuple of the sources' keys (when the tuple fits in
  // 62 bits and there are at most 32 sources); else fuse per pair.
  bool memoize_pairs = true;
  // A source whose key space exceeds the dense limit and is at least pair_count /
  // memo_min_reuse keys computes its intervals per pair, without a memo (keys hardly repeat).
  // 0 disables that.
  uint64_t memo_min_reuse = 4;
  // Key a source by the projection of the target pair onto all the new features its rules read,
  // instead of by its combination of set ids (the fallback when that product overflows).
  bool force_projection_keys = false;
};

// Computes every target pair (or only the statistics). Validation of user input is the
// caller's (transfer.cpp); violated REQUIREs are assertions. Uses options.threads threads.
TransferStats run_engine(const PairLayout& target, std::span<const EngineSource> sources,
                         const TransferOptions& options, const EngineOutput& output,
                         const EngineTuning& tuning = {});

}  // namespace qmigrate::detail
