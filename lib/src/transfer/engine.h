// Internal: the transfer engine's core, on tabulated value sets (relation/value_sets.h) and
// plain arrays, without schemas or relations, so that it is testable on hand-built sets.
//
// The cost is linear in the target pairs and in the distinct keys, with no hashing, no per-key
// heap allocation and no lock on the per-pair path (docs/performance.md, "The engine"):
//  - a rule's value set depends only on its projection (tabulated once by the relation module);
//  - a source's interval (eq. 15-16) depends only on its "key": the combination of its rules'
//    set ids (mixed radix), or, when that product exceeds the target pairs, the projection of
//    the pair onto the new features its rules read (never more than the target pairs);
//  - rules with one fixed set of several tuples (`any`, or a `where` that reads no new feature)
//    are folded into a reduced min-table and max-table of the source once (min/max over
//    reshaped blocks with Eigen when the fixed tuples are whole axes), so a key's min/max
//    enumerates only the other rules' products; when those tuples are few and the other
//    rules' images single tuples, they are folded per pair instead (no table to build);
//  - where an image is the product of several rules' multi-tuple sets (a window on two or three
//    axes) and the estimate needs only the interval, rules are folded by set id one after
//    another into min/max tables over (their set ids, the remaining features), so a pair reads
//    only the product of the rules left unfolded;
//  - when keys repeat (fewer than pair_count / min_reuse of them), or when the values read per
//    key are min_reuse times fewer than those read per pair (large images: a capped sensor),
//    every key's interval is computed once, in parallel, into a dense array indexed by the key;
//    otherwise (an identity-like relation) each pair computes its own, which is cheaper than any
//    table;
//  - the row path: when each source's interval comes from a table or is one source value, its
//    index is head_index + tail_index[i], the tail being a suffix of the target features no
//    rule reads together with the others (computed once), the head once per row, plus, for a
//    rule that does read both (of a tabled or single-tuple source), its flattened weight at
//    its projection's head part (per row) plus tail part (per tail pair), or (an untabled
//    multi-tuple source) its set there joined to the tail pair's offsets; an untabled
//    image of several tuples (a coarser new feature) is the min and max over the sums of a row's
//    list of head offsets and a tail pair's list of tail offsets (computed once); a row of an
//    exact-only pass from one source of single tuples is a gather of source values (a copy
//    where the tail's indices are consecutive); otherwise
//  - the per-pair pass walks the target pairs in blocks on all threads with an odometer that
//    keeps every rule's projection up to date, reads or computes each source's interval, fuses
//    (eq. 12/19) and estimates (eq. 13/21), writing each output element once (the first touch
//    of the output pages is therefore parallel too);
//  - mean and median need the image values themselves: from one source, once per key or per
//    index of the folded tables, read by the row path beside the interval; from several whose
//    images are single values, on the row path from the covering intervals; otherwise once per
//    distinct tuple of the sources' keys (or per projection onto every read feature, if fewer)
//    in a dense lock-free memo, and per pair when those do not repeat.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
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
  // The pair of element 0 of each array (EngineStream's windows; 0 for run_engine).
  uint64_t first_pair = 0;
  // Exact-only output (q set, lo, hi and sources null): when every source's images are single
  // tuples, the pass writes q only and checks that every pair is covered by every source with
  // lo == hi == q bit for bit; when one is not (or the images are not single tuples), it calls
  // widen() for the full arrays and runs the pass into them (or, when the others are exact and
  // only a few per block are uncovered, fills them from q). Empty: no exact-only output.
  std::function<EngineOutput()> widen;
};

// Knobs that change how, never what, the engine computes; tests turn them to reach every path.
struct EngineTuning {
  // Pairs per block of the per-pair pass; the statistics are summed per block, then over the
  // blocks in order, so they do not depend on the thread count.
  uint64_t block_pairs = uint64_t{1} << 14;
  // A key space (a source's keys, or the keys of the mean/median memo) is tabulated when it has
  // fewer than pair_count / min_reuse keys; else each pair computes its own. 0: always tabulate.
  uint64_t min_reuse = 4;
  // The longest row of the row path (estimates from the interval, every source tabled or of
  // single-offset images): a suffix of the target features that no rule reads together with
  // the others, whose index parts are computed once. Rows longer than 4096 pairs are also
  // limited to 1/64 of the pairs. 0 disables the row path.
  uint64_t max_row_pairs = uint64_t{1} << 20;
  // Fold single-set rules into reduced min/max tables.
  bool reduce_fixed_rules = true;
  // Reduce whole-axis fixed rules as min/max over reshaped blocks (Eigen) rather than by the
  // general gather over the fixed tuples.
  bool block_reduction = true;
  // Fold per pair instead of into tables when the fixed tuples are at most this many and the
  // other rules' sets single tuples: each interval is then the min and max over that many source
  // values where a pair reads them, with no table to build and first-touch (the tables cost a
  // pass over the source and 16 / (fixed tuples) bytes per source pair). 0: always tables, as
  // for mean and median from one source (their per-image estimates index the tables).
  uint64_t max_fold_per_pair = 8;
  // Fold rules' sets by set id (SourcePlan::choose_keyed_folds) wherever it is allowed (an
  // estimate from the interval, two rules of several tuples, tables small enough), as many as
  // allowed, not only where it saves reads. Needs reduce_fixed_rules.
  bool force_keyed_fold = false;
  // At most this many rules of a source are folded by set id (0: none).
  size_t max_keyed_folds = SIZE_MAX;
  // The entries of a fold by set id that a task folds together, as arrays (1 to 256).
  uint64_t fold_tile = 256;
  // Key every source by its projection onto the new features its rules read, instead of by its
  // combination of set ids (the fallback when that product exceeds the target pairs).
  bool force_projection_keys = false;
  // Key the mean/median memo by the projection onto every read feature, instead of by the tuple
  // of the sources' keys (the fallback when that tuple space is larger).
  bool force_projection_value_keys = false;
  // Exact-only output: a block whose pairs are exact but for at most this many that no source
  // covers is widened from q (lo = hi = q, NaN where uncovered) instead of computed again in
  // full; a block with more is computed again (8 bytes per uncovered pair are kept meanwhile).
  uint64_t max_holes_per_block = 1024;
};

// Computes every target pair (or only the statistics). Validation of user input is the
// caller's (transfer.cpp); violated REQUIREs are assertions. Uses options.threads threads.
// With exact-only output, `*exact` (when given) tells whether the q-only output stood.
TransferStats run_engine(const PairLayout& target, std::span<const EngineSource> sources,
                         const TransferOptions& options, const EngineOutput& output,
                         const EngineTuning& tuning = {}, bool* exact = nullptr);

// The engine window by window, for a consumer that takes the table block by block (the store's
// streamed write): the source plans are built once, then each fill() computes one window of
// pairs. The windows may come in any order; together they cover every pair once.
class EngineStream {
 public:
  // Borrows its arguments; they must outlive the stream. Builds the plans (options.threads).
  EngineStream(const PairLayout& target, std::span<const EngineSource> sources,
               const TransferOptions& options, const EngineTuning& tuning = {});
  EngineStream(const EngineStream&) = delete;
  EngineStream& operator=(const EngineStream&) = delete;
  ~EngineStream();

  // Computes pairs [first, first + count) into `output` (each array `count` long; null arrays,
  // or all of them for statistics only, are not written; output.first_pair is ignored). With
  // exact-only output (output.widen), when every source's images are single tuples, q is
  // written first: if every pair of the window is covered by all k sources with lo == hi == q
  // bit for bit, only q was written and k is returned (an exact window); otherwise widen() is
  // called for the arrays to write in full, and 0 is returned.
  // REQUIRES: first is a multiple of tuning.block_pairs, and so is count unless the window ends
  // at the last pair.
  uint32_t fill(uint64_t first, uint64_t count, const EngineOutput& output);

  // The statistics of every pair, once every window was filled (as run_engine's).
  TransferStats stats() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qmigrate::detail
