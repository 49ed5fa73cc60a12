#include "transfer/engine.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <cassert>
#include <memory>
#include <mutex>
#include <optional>

#include "common/huge_pages.h"
#include "transfer/fusion.h"

namespace qmigrate::detail {

PairLayout PairLayout::of(const Schema& schema) {
  PairLayout layout;
  for (size_t f = 0; f < schema.features().size(); ++f) {
    layout.sizes.push_back(schema.features()[f].size());
    layout.strides.push_back(schema.pair_stride(f));
  }
  layout.pair_count = schema.pair_count();
  return layout;
}

PairLayout PairLayout::mixed_radix(std::vector<uint64_t> sizes) {
  PairLayout layout;
  layout.strides.assign(sizes.size(), 1);
  for (size_t f = sizes.size(); f-- > 0;) {
    layout.strides[f] = layout.pair_count;
    layout.pair_count *= sizes[f];
  }
  layout.sizes = std::move(sizes);
  return layout;
}

namespace {

constexpr uint64_t kMaxKeySpace = uint64_t{1} << 62;
// The row path's bound on a row's list of image heads and on the average length of a tail
// pair's list: larger images are enumerated pair by pair without a list.
constexpr uint64_t kMaxRowImage = uint64_t{1} << 16;
// The row path's bound on the list a row builds where rules straddle the split (its tail pairs'
// lists multiplied by the straddling rules' sets, rebuilt at every row on every thread): 32 MiB.
// Beyond it the per-pair path enumerates without a list, in bounded memory and, for such large
// images, in less time (`(new.a == 0) == (old.b == new.b)` over 4,096 values of b, 1Mi pairs:
// 11.8 s and 340 MiB instead of 34.2 s and 1.3 GiB, bench/where_bench.sh).
constexpr uint64_t kMaxRowList = uint64_t{1} << 22;

// a * b, or kMaxKeySpace + 1 when that exceeds kMaxKeySpace.
uint64_t saturating_product(uint64_t a, uint64_t b) {
  if (a != 0 && b > kMaxKeySpace / a) return kMaxKeySpace + 1;
  return a * b;
}

// True when a key space of key_count keys is worth a table for pair_count pairs.
bool worth_a_table(uint64_t key_count, uint64_t pair_count, const EngineTuning& tuning) {
  return key_count <= pair_count && saturating_product(key_count, tuning.min_reuse) < pair_count;
}

// An interval in a table: plain doubles, so that the table is not initialized serially.
struct Bounds {
  double lo, hi;
};

// The row path's per-pair index parts of one source over a row's tail pairs i (at(i) and
// empty(i), for the pairs of the current block): the row plan's, or a row's own where rules read
// features on both sides of the split (their weights added in, into Scratch::row_index).
struct TailView {
  const uint64_t* index = nullptr;
  const uint8_t* empties = nullptr;
  uint64_t first = 0;  // the tail pair of index[0]
  uint64_t at(uint64_t i) const { return index[i - first]; }
  bool empty(uint64_t i) const { return empties[i - first] != 0; }
};

// The same for a source whose images hold several tuples: tail pair i's list of tail offsets.
struct MultiTailView {
  const uint64_t* begins = nullptr;  // tail pair first + k's list starts at begins[k]
  const uint64_t* offsets = nullptr;
  const uint8_t* empties = nullptr;
  uint64_t first = 0;
  std::span<const uint64_t> at(uint64_t i) const {
    return {offsets + begins[i - first], offsets + begins[i - first + 1]};
  }
  bool empty(uint64_t i) const { return empties[i - first] != 0; }
};

// The per-task scratch of the per-pair pass and the table fills (allocated once per task).
struct Scratch {
  std::vector<uint32_t> ids;        // set id per rule, all sources
  std::vector<uint64_t> digits;     // target digits
  std::vector<uint64_t> keys;       // per source (the row path: its head index)
  std::vector<uint8_t> head_empty;  // per source, the row path: a head set is empty
  std::vector<double> values;       // image values (mean/median)
  std::vector<SourceInterval> intervals;
  std::vector<std::vector<uint64_t>> head_offsets;  // per source, the row path's image heads
  std::vector<TailView> tails;                      // per source, the row path's current row
  std::vector<MultiTailView> multi_tails;           // per multi-tuple source, the same
  std::vector<std::vector<uint64_t>> row_index;     // per source with straddling rules
  std::vector<std::vector<uint64_t>> row_offsets;   // per such multi-tuple source
  std::vector<std::vector<uint8_t>> row_empty;
  std::vector<uint64_t>* holes = nullptr;  // the current block's (exact-only pass)
};

// Everything about one source that the per-pair pass needs: its key space, its reduction and,
// when keys repeat, the dense table of its intervals per key.
class SourcePlan {
 public:
  // image_estimates: build_estimates() will be called (its folded estimates are indexed by the
  // tables' compact index, so the rules are not folded per pair).
  // intervals_only: the estimate needs no image values (min, max, midrange), so rules' sets
  // may be folded by set id (choose_keyed_folds).
  SourcePlan(const EngineSource& source, const PairLayout& target, const EngineTuning& tuning,
             bool image_estimates, bool intervals_only)
      : source_(source), target_(target) {
    choose_key(tuning);
    if (tuning.reduce_fixed_rules)
      build_reduction(tuning, image_estimates ? 0 : tuning.max_fold_per_pair, intervals_only);
    if (residual_.empty() && reduced_.empty()) {  // no reduction: the residual is every rule
      for (size_t r = 0; r < source.rules.size(); ++r) residual_.push_back(r);
    }
    singletons_ = true;
    for (size_t r : residual_)
      for (const auto set : residual_sets(r)) singletons_ = singletons_ && set.size() <= 1;
    if (worth_a_table(key_count_, target.pair_count, tuning) || images_worth_a_table(tuning))
      build_table();
  }

  size_t rule_count() const { return source_.rules.size(); }
  bool projection_keys() const { return projection_keys_; }
  uint64_t key_count() const { return key_count_; }
  uint64_t radix(size_t rule) const { return radix_[rule]; }
  const std::vector<uint64_t>& key_strides() const { return key_strides_; }
  bool tabled() const { return table_ != nullptr; }
  const Bounds* table() const { return table_.get(); }
  // Every residual set has at most one tuple (the image is one offset into min_q/max_q).
  bool singletons() const { return singletons_; }
  // Every image has at most one tuple: each interval is a single value (or uncovered).
  bool points() const { return singletons_ && unfolded(); }
  // No rule is folded: min_q() and max_q() are the source's values.
  bool unfolded() const { return reduced_.empty(); }
  // Null when the folded rules are folded per pair (range_at() reads the source instead).
  const double* min_q() const { return min_q_; }
  const double* max_q() const { return max_q_; }
  // The interval of the singleton image whose residual tuple is at `offset` (into min_q/max_q,
  // or into the source when folded per pair: min and max over its fixed tuples' values).
  [[gnu::always_inline]] SourceInterval range_at(uint64_t offset) const {
    if (fixed_.empty()) return SourceInterval{min_q_[offset], max_q_[offset]};
    const double* q = source_.q.data() + offset;
    TotalOrderRange range(q[fixed_[0]], q[fixed_[0]]);
    for (size_t k = 1; k < fixed_.size(); ++k) range.add(q[fixed_[k]], q[fixed_[k]]);
    return SourceInterval{range.min(), range.max()};
  }
  // What rule r with set id `id` adds to a pair's row index (see PairPass::plan_rows): its
  // digit in the set-id key when tabled, else its tuple's offset in min_q/max_q (0 for a
  // folded rule); and whether its set is empty (the pair is uncovered).
  uint64_t row_weight(size_t r, uint32_t id) const {
    if (tabled()) return projection_keys_ ? 0 : id * radix_[r];
    if (!reduced_.empty() && reduced_[r]) return 0;
    const auto set = residual_sets(r)[id];
    return set.empty() ? 0 : set[0];
  }
  bool row_empty(size_t r, uint32_t id) const {
    if (tabled() || (!reduced_.empty() && reduced_[r])) return false;
    return residual_sets(r)[id].empty();
  }
  // Untabled: the offsets into min_q/max_q that rule r with set id `id` adds to an image's
  // tuples (its residual set; one 0 for a folded rule), and the largest number over its ids.
  std::span<const uint64_t> row_offsets(size_t r, uint32_t id) const {
    static constexpr uint64_t kFolded[1] = {0};
    if (!reduced_.empty() && reduced_[r]) return kFolded;
    return residual_sets(r)[id];
  }
  uint64_t max_row_offsets(size_t r) const {
    if (!reduced_.empty() && reduced_[r]) return 1;
    uint64_t most = 0;
    for (const auto set : residual_sets(r)) most = std::max<uint64_t>(most, set.size());
    return most;
  }

  // A migration from this source alone with an estimate from the image values (mean, median):
  // the estimate of every image the row path can index, computed once, for it to read beside the
  // interval (the per-pair walk would find the same value in its memo): per key when tabled, per
  // compact index of the folded tables (min_q/max_q) when the other sets are single tuples, else
  // none (a point's estimate is its value, and the per-pair walk takes the rest).
  void build_estimates(Estimate estimate) {
    if (tabled()) {
      estimates_ = std::make_unique_for_overwrite<double[]>(key_count_);
      advise_huge_pages(estimates_.get(), key_count_ * sizeof(double));
      for_each_key([&, values = std::vector<double>()](uint64_t key, const uint32_t* ids) mutable {
        const Bounds& b = table_[key];
        values.clear();
        if (SourceInterval{b.lo, b.hi}.covers()) append_values(ids, values);
        estimates_[key] =
            values.empty() ? kNaN : estimate_from_values(estimate, values, b.lo, b.hi);
      });
    } else if (singletons_ && !reduced_.empty()) {
      // The image at compact index c: its residual tuple and every fixed tuple, as in
      // reduce_by_gather (the mean and the median do not depend on the values' order).
      estimates_ = std::make_unique_for_overwrite<double[]>(compact_count_);
      advise_huge_pages(estimates_.get(), compact_count_ * sizeof(double));
      for_each_image_of_compact(
          [&, values = std::vector<double>()](uint64_t c, uint64_t base,
                                              std::span<const uint64_t> fixed) mutable {
            values.resize(fixed.size());
            for (size_t k = 0; k < fixed.size(); ++k) values[k] = source_.q[base + fixed[k]];
            estimates_[c] = estimate_from_values(estimate, values, min_q_[c], max_q_[c]);
          });
    }
  }
  // The row path's index (a key, or a compact index) to its image's estimate, after
  // build_estimates(); else null.
  const double* estimates() const { return estimates_.get(); }

  // The interval of a key from the table. REQUIRES: tabled().
  SourceInterval lookup(uint64_t key) const {
    const Bounds& b = table_[key];
    return SourceInterval{b.lo, b.hi};
  }

  // The interval of the image whose rules' set ids are ids[0..rule_count) (eq. 15-16).
  SourceInterval interval(const uint32_t* ids) const {
    SourceInterval interval;
    if (singletons_) {
      uint64_t offset = 0;
      for (size_t r : residual_) {
        const auto set = residual_sets(r)[ids[r]];
        if (set.empty()) return interval;
        offset += set[0];
      }
      return range_at(offset);
    }
    for (size_t r : residual_)
      if (residual_sets(r)[ids[r]].empty()) return interval;
    TotalOrderRange range;  // the values are finite
    for_each_residual_offset(ids, 0, 0,
                             [&](uint64_t offset) { range.add(min_q_[offset], max_q_[offset]); });
    return SourceInterval{range.min(), range.max()};
  }

  // Appends the Q-values of the image (all of them, with repetitions in the multiset).
  void append_values(const uint32_t* ids, std::vector<double>& values) const {
    for (size_t r = 0; r < rule_count(); ++r)
      if (source_.rules[r].sets[ids[r]].empty()) return;
    for_each_offset(ids, 0, 0, [&](uint64_t offset) { values.push_back(source_.q[offset]); });
  }

  // The rules' set ids of a key. `digits` is scratch of the target's feature count.
  void ids_of_key(uint64_t key, uint32_t* ids, std::vector<uint64_t>& digits) const {
    const auto& rules = source_.rules;
    if (!projection_keys_) {
      for (size_t r = 0; r < rules.size(); ++r)
        ids[r] = uint32_t(key / radix_[r] % rules[r].sets.size());
      return;
    }
    std::fill(digits.begin(), digits.end(), 0);
    for (size_t f : key_features_) digits[f] = key / key_strides_[f] % target_.sizes[f];
    for (size_t r = 0; r < rules.size(); ++r)
      ids[r] = rules[r].set_of_projection[rules[r].projection_of(digits.data())];
  }

 private:
  // The key: mixed radix over the rules' set counts (the last rule fastest), or the projection
  // onto every new feature some rule reads when that is smaller (or forced).
  void choose_key(const EngineTuning& tuning) {
    const auto& rules = source_.rules;
    radix_.assign(rules.size(), 1);
    uint64_t product = 1;
    for (size_t r = rules.size(); r-- > 0;) {
      assert(!rules[r].sets.empty() &&
             rules[r].set_of_projection.size() == rules[r].projection_count);
      radix_[r] = product;
      product = saturating_product(product, rules[r].sets.size());
    }
    std::vector<bool> read(target_.sizes.size(), false);
    for (const auto& rule : rules)
      for (size_t f : rule.new_features) read[f] = true;
    uint64_t projections = 1;
    key_strides_.assign(target_.sizes.size(), 0);
    for (size_t f = target_.sizes.size(); f-- > 0;) {
      if (!read[f]) continue;
      key_features_.insert(key_features_.begin(), f);
      key_strides_[f] = projections;
      projections *= target_.sizes[f];
    }
    projection_keys_ = tuning.force_projection_keys || product > projections;
    key_count_ = projection_keys_ ? projections : product;
  }

  // Whether a table of keys that repeat too little for worth_a_table() still pays because the
  // images are large: the values read once per key (the sum of the image sizes over every key,
  // and one per key), min_reuse times over, are fewer than those read once per pair. A capped
  // sensor, `min(old.b, K) == min(new.b, K)`, maps half of a large feature's values to one set
  // of the other half: per pair that is a min/max over half the feature at half the pairs.
  // Counted for set-id keys of residual rules that read disjoint new features (the pairs' sum is
  // then a product over the rules), at most one key per pair (the table's 16 bytes a key are at
  // most the bytes of an inexact output's two arrays).
  bool images_worth_a_table(const EngineTuning& tuning) const {
    if (singletons_ || projection_keys_ || key_count_ > target_.pair_count) return false;
    std::vector<bool> read(target_.sizes.size(), false);
    long double per_key = 1, per_pair = static_cast<long double>(target_.pair_count);
    for (size_t r : residual_) {
      const RuleValueSets& rule = source_.rules[r];
      for (size_t f : rule.new_features) {
        if (read[f]) return false;
        read[f] = true;
      }
      const ValueSetList& sets = residual_sets(r);
      uint64_t over_sets = 0, over_projections = 0;
      for (const auto set : sets) over_sets += set.size();
      for (const uint32_t id : rule.set_of_projection) over_projections += sets[id].size();
      per_key *= static_cast<long double>(over_sets);
      // The pairs at each projection of the rule are pair_count / projection_count.
      per_pair *= static_cast<long double>(over_projections) /
                  static_cast<long double>(rule.projection_count);
    }
    const long double table = per_key + static_cast<long double>(key_count_);
    return table * static_cast<long double>(std::max<uint64_t>(tuning.min_reuse, 1)) < per_pair;
  }

  const ValueSetList& residual_sets(size_t rule) const {
    return compact_sets_.empty() ? source_.rules[rule].sets : compact_sets_[rule];
  }

  // Calls f(offset) for every sum of one offset from each rule's set (the Cartesian product of
  // the image, docs/reference.md, "Relations"), rules r.. of all rules; the caller checked no set
  // is empty.
  template <class F>
  void for_each_offset(const uint32_t* ids, size_t r, uint64_t base, F&& f) const {
    if (r == rule_count()) {
      f(base);
      return;
    }
    for (const uint64_t offset : source_.rules[r].sets[ids[r]])
      for_each_offset(ids, r + 1, base + offset, f);
  }

  // The same over the residual rules (k-th onwards) in the compact index of the reduced tables.
  template <class F>
  void for_each_residual_offset(const uint32_t* ids, size_t k, uint64_t base, F&& f) const {
    if (k == residual_.size()) {
      f(base);
      return;
    }
    for (const uint64_t offset : residual_sets(residual_[k])[ids[residual_[k]]])
      for_each_residual_offset(ids, k + 1, base + offset, f);
  }

  // Every key's interval, in parallel.
  void build_table() {
    table_ = std::make_unique_for_overwrite<Bounds[]>(key_count_);
    advise_huge_pages(table_.get(), key_count_ * sizeof(Bounds));
    for_each_key([&](uint64_t key, const uint32_t* ids) {
      const SourceInterval computed = interval(ids);
      table_[key] = Bounds{computed.lo, computed.hi};
    });
  }

  // Calls f(key, ids) for every key with its rules' set ids, in parallel (a copy of f per task);
  // set-id keys advance with an odometer over the ids.
  template <class F>
  void for_each_key(const F& f) const {
    const size_t rules = rule_count();
    tbb::parallel_for(tbb::blocked_range<uint64_t>(0, key_count_, 1024),
                      [&](const tbb::blocked_range<uint64_t>& range) {
                        F task_f = f;
                        std::vector<uint32_t> ids(rules);
                        std::vector<uint64_t> digits(target_.sizes.size());
                        ids_of_key(range.begin(), ids.data(), digits);
                        for (uint64_t key = range.begin(); key != range.end(); ++key) {
                          if (projection_keys_) ids_of_key(key, ids.data(), digits);
                          task_f(key, ids.data());
                          if (projection_keys_) continue;
                          for (size_t r = rules; r-- > 0;) {  // the next key's ids
                            if (++ids[r] < source_.rules[r].sets.size()) break;
                            ids[r] = 0;
                          }
                        }
                      });
  }

  // Folds the rules with one fixed set of several tuples into min/max tables over the other
  // ("residual") source features, indexed compactly (mixed radix over the residual features),
  // or, when there are at most max_per_pair fixed tuples and the residual sets are single
  // tuples, per pair (range_at() over the fixed offsets; the residual offsets stay the source's).
  void build_reduction(const EngineTuning& tuning, uint64_t max_per_pair, bool intervals_only) {
    const auto& rules = source_.rules;
    const PairLayout& layout = *source_.layout;
    std::vector<bool> reduced(rules.size(), false);
    bool any = false;
    for (size_t r = 0; r < rules.size(); ++r) {
      reduced[r] = rules[r].sets.size() == 1 && rules[r].sets[0].size() > 1;
      any = any || reduced[r];
    }
    const std::vector<size_t> keyed =
        intervals_only ? choose_keyed_folds(reduced, tuning) : std::vector<size_t>{};
    if (!any && keyed.empty()) return;
    std::vector<bool> is_keyed(rules.size(), false);
    for (size_t r : keyed) is_keyed[r] = true;
    reduced_ = reduced;
    for (size_t r = 0; r < rules.size(); ++r)
      if (!reduced[r]) residual_.push_back(r);
    bool singletons = true;
    for (size_t r : residual_)
      for (const auto set : rules[r].sets) singletons = singletons && set.size() <= 1;
    if (std::vector<uint64_t> fixed = fixed_offsets();
        keyed.empty() && singletons && fixed.size() <= max_per_pair) {
      fixed_ = std::move(fixed);
      min_q_ = max_q_ = nullptr;
      return;
    }

    std::vector<bool> residual_feature(layout.sizes.size(), false);
    for (size_t r : residual_)
      if (!is_keyed[r])
        for (size_t f : rules[r].old_features) residual_feature[f] = true;
    residual_features_.clear();
    for (size_t f = 0; f < layout.sizes.size(); ++f)
      if (residual_feature[f]) residual_features_.push_back(f);
    std::vector<uint64_t> compact_stride(layout.sizes.size(), 0);
    uint64_t compact_count = 1;
    for (size_t f = layout.sizes.size(); f-- > 0;) {
      if (!residual_feature[f]) continue;
      compact_stride[f] = compact_count;
      compact_count *= layout.sizes[f];
    }
    // The keyed rules' set ids are the compact index's first digits (the last keyed rule's
    // fastest), above the other residual rules' tuple.
    std::vector<uint64_t> id_weight(rules.size(), 0);
    for (size_t k = keyed.size(); k-- > 0;) {
      id_weight[keyed[k]] = compact_count;
      compact_count *= rules[keyed[k]].sets.size();
    }
    compact_count_ = compact_count;
    // Re-express the residual rules' offsets in the compact index.
    compact_sets_.resize(rules.size());
    for (size_t r : residual_) {
      if (is_keyed[r]) {
        for (uint64_t id = 0; id < rules[r].sets.size(); ++id)
          compact_sets_[r].push_back(rules[r].sets[id].empty()
                                         ? std::vector<uint64_t>{}
                                         : std::vector<uint64_t>{id * id_weight[r]});
        continue;
      }
      for (const auto& set : rules[r].sets) {
        std::vector<uint64_t> compact;
        compact.reserve(set.size());
        for (uint64_t offset : set) {
          uint64_t c = 0;
          for (size_t f : rules[r].old_features)
            c += offset / layout.strides[f] % layout.sizes[f] * compact_stride[f];
          compact.push_back(c);
        }
        compact_sets_[r].push_back(compact);
      }
    }
    // Not initialized: the reduction writes every entry, in parallel (the first touch too).
    min_table_ = std::make_unique_for_overwrite<double[]>(compact_count);
    max_table_ = std::make_unique_for_overwrite<double[]>(compact_count);
    advise_huge_pages(min_table_.get(), compact_count * sizeof(double));
    advise_huge_pages(max_table_.get(), compact_count * sizeof(double));
    min_q_ = min_table_.get();
    max_q_ = max_table_.get();
    if (!keyed.empty()) {
      reduce_keyed(keyed, tuning.fold_tile);
      return;
    }
    if (tuning.block_reduction && reduce_whole_axes(residual_feature)) return;
    reduce_by_gather();
  }

  // Rules whose sets hold several tuples, beside other rules of several tuples, are worth
  // folding by set id when an estimate needs only the interval, as numpy folds a window one axis
  // at a time: the first keyed rule's sets are folded into a table over (its set id, the other
  // features), that table's entries by the second keyed rule's sets into one over (both ids, the
  // remaining features), and so on (reduce_keyed). Each image is then the product of the other
  // rules' sets, read from the last table. A window on three axes, `abs(old.x - new.x) <= 20`
  // and the same for y and z, reads 41 values per pair after two folds (one after three) instead
  // of 41^3, and each table costs 41 reads per entry. Rules are taken by their average set, largest
  // first, as long as each table has at most one entry per target pair or per four source pairs;
  // the number of them is the one that reads least (per pair, in the tables' folds and by their
  // first touch), taken when that is at most half the reads without a fold (any allowed number when
  // forced).
  std::vector<size_t> choose_keyed_folds(const std::vector<bool>& fixed,
                                         const EngineTuning& tuning) const {
    const auto& rules = source_.rules;
    const PairLayout& layout = *source_.layout;
    size_t several = 0;  // rules (not fixed) with a set of several tuples
    for (size_t r = 0; r < rules.size(); ++r)
      if (!fixed[r] && std::any_of(rules[r].sets.begin(), rules[r].sets.end(),
                                   [](const auto set) { return set.size() > 1; }))
        ++several;
    if (several < 2) return {};
    std::vector<long double> mean_size(rules.size(), 1);  // over the projections
    long double per_pair = 1, fixed_tuples = 1;
    for (size_t r = 0; r < rules.size(); ++r) {
      if (fixed[r]) {
        per_pair *= static_cast<long double>(rules[r].sets[0].size());
        fixed_tuples *= static_cast<long double>(rules[r].sets[0].size());
        continue;
      }
      if (rules[r].set_of_projection.empty()) continue;
      uint64_t over_projections = 0;
      for (const uint32_t id : rules[r].set_of_projection)
        over_projections += rules[r].sets[id].size();
      mean_size[r] = static_cast<long double>(over_projections) /
                     static_cast<long double>(rules[r].set_of_projection.size());
      per_pair *= std::max<long double>(mean_size[r], 1);
    }
    std::vector<size_t> order;
    for (size_t r = 0; r < rules.size(); ++r)
      if (!fixed[r] && mean_size[r] >= 2) order.push_back(r);
    std::stable_sort(order.begin(), order.end(),
                     [&](size_t a, size_t b) { return mean_size[a] > mean_size[b]; });
    if (order.size() > tuning.max_keyed_folds) order.resize(tuning.max_keyed_folds);
    // The tuples of the features that no keyed rule has folded yet (fixed rules' aside).
    uint64_t rest = 1;
    for (size_t r = 0; r < rules.size(); ++r)
      if (!fixed[r])
        for (size_t f : rules[r].old_features) rest = saturating_product(rest, layout.sizes[f]);
    // 16 bytes an entry: at most the output's bytes per target pair, or half the source's.
    const uint64_t max_entries = std::max(target_.pair_count, layout.pair_count / 4);
    const auto pairs = static_cast<long double>(target_.pair_count);
    const long double before = pairs * per_pair;
    long double folds = 0, folded_mean = 1;
    uint64_t ids = 1;  // the combinations of the keyed rules' set ids so far
    size_t best = 0, allowed = 0;
    long double best_reads = before;
    for (size_t k = 0; k < order.size(); ++k) {
      const RuleValueSets& rule = rules[order[k]];
      for (size_t f : rule.old_features) rest /= layout.sizes[f];
      const uint64_t entries = saturating_product(saturating_product(ids, rule.sets.size()), rest);
      if (entries > max_entries) break;
      long double over_sets = 0;
      for (const auto set : rule.sets) over_sets += static_cast<long double>(set.size());
      folds += static_cast<long double>(ids) * static_cast<long double>(rest) * over_sets *
                   (k == 0 ? fixed_tuples : 1) +
               static_cast<long double>(entries);
      folded_mean *= mean_size[order[k]];
      ids = saturating_product(ids, rule.sets.size());
      allowed = k + 1;
      const long double reads = pairs * per_pair / folded_mean + folds;
      if (reads < best_reads) {
        best_reads = reads;
        best = k + 1;
      }
    }
    if (tuning.force_keyed_fold)
      best = allowed;
    else if (2 * best_reads > before)
      best = 0;
    order.resize(best);
    return order;
  }

  // The most entries of a fold by set id that a task folds together (reduce_keyed).
  static constexpr uint64_t kMaxFoldTile = 256;

  // One fold of reduce_keyed: entry e = (before * sets.size() + id) * rest + t of (lo, hi) is the
  // min and max over s in sets[id] and f in fixed of the previous table (from_lo, from_hi) at
  // before * previous_rest + s + f + (t's tuple of `features` in previous_stride). The last
  // `run` tuples of the rest (of the features after every one the fold reads) are consecutive
  // in both tables.
  struct KeyedFold {
    std::span<const uint64_t> sizes;   // the source features'
    std::span<const size_t> features;  // the rest's, ascending
    std::span<const uint64_t> previous_stride;
    uint64_t previous_rest, before_count, rest, run, tile;
    const ValueSetList& sets;
    std::span<const uint64_t> fixed;
    const double *from_lo, *from_hi;
    double *lo, *hi;
  };

  // A task folds a tile of consecutive entries for every set id in turn, so that consecutive
  // ids' overlapping sets (a window's) find the previous table's rows of the tile in the cache.
  static void fold_by_tiles(const KeyedFold& fold) {
    const uint64_t set_count = fold.sets.size(), runs = fold.rest / fold.run;
    const uint64_t tiles_per_run = (fold.run + fold.tile - 1) / fold.tile;
    tbb::parallel_for(tbb::blocked_range<uint64_t>(0, fold.before_count * runs * tiles_per_run, 1),
                      [&](const tbb::blocked_range<uint64_t>& range) {
                        std::array<int64_t, kMaxFoldTile> lo_key, hi_key;
                        for (uint64_t task = range.begin(); task != range.end(); ++task) {
                          const uint64_t before = task / tiles_per_run / runs;
                          const uint64_t first = task / tiles_per_run % runs * fold.run +
                                                 task % tiles_per_run * fold.tile;
                          const uint64_t length = std::min(fold.tile, fold.run - first % fold.run);
                          uint64_t base = before * fold.previous_rest, t = first;
                          for (size_t i = fold.features.size(); i-- > 0;) {
                            const size_t f = fold.features[i];
                            base += t % fold.sizes[f] * fold.previous_stride[f];
                            t /= fold.sizes[f];
                          }
                          for (uint64_t id = 0; id < set_count; ++id) {
                            const uint64_t e = (before * set_count + id) * fold.rest + first;
                            const auto set = fold.sets[id];
                            if (set.empty()) {  // never read: the pair is uncovered
                              std::fill_n(fold.lo + e, length, kNaN);
                              std::fill_n(fold.hi + e, length, kNaN);
                              continue;
                            }
                            std::fill_n(lo_key.begin(), length, INT64_MAX);
                            std::fill_n(hi_key.begin(), length, INT64_MIN);
                            for (const uint64_t s : set)
                              for (const uint64_t f : fold.fixed) {
                                const double* from_lo = fold.from_lo + base + s + f;
                                const double* from_hi = fold.from_hi + base + s + f;
                                for (uint64_t j = 0; j < length; ++j) {
                                  lo_key[j] = std::min(lo_key[j], total_order_key(from_lo[j]));
                                  hi_key[j] = std::max(hi_key[j], total_order_key(from_hi[j]));
                                }
                              }
                            for (uint64_t j = 0; j < length; ++j) {
                              fold.lo[e + j] = from_total_order_key(lo_key[j]);
                              fold.hi[e + j] = from_total_order_key(hi_key[j]);
                            }
                          }
                        }
                      });
  }

  // The folds by set id (choose_keyed_folds) of rules keyed[0], keyed[1], ... in turn. Fold k's
  // table holds, at index (the set ids of keyed[0..k], the last fastest) * rest + t, the min and
  // max of the previous fold's entries (for k = 0, of the source values, the fixed tuples
  // included) over keyed[k]'s set, at tuple t of the features no keyed rule up to k reads (fixed
  // rules' aside; mixed radix in layout order, the last fastest). The last fold's table is the
  // compact index's (min_table_, max_table_).
  void reduce_keyed(const std::vector<size_t>& keyed, uint64_t max_tile) {
    const PairLayout& layout = *source_.layout;
    const auto& rules = source_.rules;
    const std::vector<uint64_t> fixed = fixed_offsets();
    std::vector<bool> unfolded(layout.sizes.size(), false);
    for (size_t r = 0; r < rules.size(); ++r)
      if (reduced_.empty() || !reduced_[r])
        for (size_t f : rules[r].old_features) unfolded[f] = true;
    // The previous fold's table and each feature's stride in its index (the source's first).
    std::vector<uint64_t> previous_stride = layout.strides;
    uint64_t previous_rest = 0;  // the previous table's tuples per combination of ids
    std::unique_ptr<double[]> previous_min, previous_max;
    uint64_t ids = 1;
    for (size_t k = 0; k < keyed.size(); ++k) {
      const RuleValueSets& rule = rules[keyed[k]];
      for (size_t f : rule.old_features) unfolded[f] = false;
      // This fold's rest: the unfolded features, their sizes and strides in this table's index.
      std::vector<size_t> features;
      for (size_t f = 0; f < layout.sizes.size(); ++f)
        if (unfolded[f]) features.push_back(f);
      std::vector<uint64_t> stride(layout.sizes.size(), 0);
      uint64_t rest = 1;
      for (size_t i = features.size(); i-- > 0;) {
        stride[features[i]] = rest;
        rest *= layout.sizes[features[i]];
      }
      // The rule's sets as offsets in the previous table's index (the source's at first: as
      // they are).
      ValueSetList moved_sets;
      if (k > 0) {
        for (const auto set : rule.sets) {
          std::vector<uint64_t> moved;
          moved.reserve(set.size());
          for (uint64_t offset : set) {
            uint64_t m = 0;
            for (size_t f : rule.old_features)
              m += offset / layout.strides[f] % layout.sizes[f] * previous_stride[f];
            moved.push_back(m);
          }
          moved_sets.push_back(moved);
        }
      }
      const ValueSetList& sets = k == 0 ? rule.sets : moved_sets;
      const uint64_t entries = ids * rule.sets.size() * rest;
      const bool last = k + 1 == keyed.size();
      std::unique_ptr<double[]> min_table, max_table;
      if (!last) {
        min_table = std::make_unique_for_overwrite<double[]>(entries);
        max_table = std::make_unique_for_overwrite<double[]>(entries);
        advise_huge_pages(min_table.get(), entries * sizeof(double));
        advise_huge_pages(max_table.get(), entries * sizeof(double));
      }
      double* const lo = last ? min_table_.get() : min_table.get();
      double* const hi = last ? max_table_.get() : max_table.get();
      assert(!last || entries == compact_count_);
      size_t last_read = 0;  // the last feature this fold reads (the fixed rules' at first)
      for (size_t f : rule.old_features) last_read = std::max(last_read, f);
      if (k == 0)
        for (size_t r = 0; r < rules.size(); ++r)
          if (!reduced_.empty() && reduced_[r])
            for (size_t f : rules[r].old_features) last_read = std::max(last_read, f);
      uint64_t run = 1;
      for (size_t i = features.size(); i-- > 0 && features[i] > last_read;)
        run *= layout.sizes[features[i]];
      const std::vector<uint64_t> no_fixed{0};
      fold_by_tiles(KeyedFold{layout.sizes, features, previous_stride, previous_rest, ids, rest,
                              run, std::clamp<uint64_t>(std::min(run, max_tile), 1, kMaxFoldTile),
                              sets, k == 0 ? fixed : no_fixed,
                              k == 0 ? source_.q.data() : previous_min.get(),
                              k == 0 ? source_.q.data() : previous_max.get(), lo, hi});
      previous_min = std::move(min_table);
      previous_max = std::move(max_table);
      previous_stride = std::move(stride);
      previous_rest = rest;
      ids *= rule.sets.size();
    }
  }

  // When the fixed tuples are every tuple of one run of consecutive source features, the source
  // is an (outer x mid x inner) array and the reduction is min/max over its middle axis: rows of
  // an (outer x mid*inner) row-major matrix, folded block by block with Eigen's cwiseMin/Max.
  // Returns false (nothing done) when the fixed tuples are not of that shape.
  bool reduce_whole_axes(const std::vector<bool>& residual_feature) {
    const PairLayout& layout = *source_.layout;
    const size_t n = layout.sizes.size();
    size_t run_begin = 0;
    while (run_begin < n && residual_feature[run_begin]) ++run_begin;
    size_t run_end = run_begin;
    while (run_end < n && !residual_feature[run_end]) ++run_end;
    for (size_t f = run_end; f < n; ++f)
      if (!residual_feature[f]) return false;  // the reduced features are not one run
    uint64_t outer = 1, mid = 1, inner = 1;
    for (size_t f = 0; f < n; ++f)
      (f < run_begin ? outer : f < run_end ? mid : inner) *= layout.sizes[f];
    uint64_t fixed_tuples = 1;
    for (size_t r = 0; r < reduced_.size(); ++r)
      if (reduced_[r]) fixed_tuples *= source_.rules[r].sets[0].size();
    if (fixed_tuples != mid) return false;  // not every tuple of the run (sets are distinct)

    using Matrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    using Map = Eigen::Map<const Matrix>;
    using MutableMap = Eigen::Map<Matrix>;
    const uint64_t rows_per_task = std::max<uint64_t>(1, (uint64_t{1} << 12) / inner);
    tbb::parallel_for(tbb::blocked_range<uint64_t>(0, outer, rows_per_task),
                      [&](const tbb::blocked_range<uint64_t>& range) {
                        const auto rows = Eigen::Index(range.size());
                        const auto cols = Eigen::Index(inner);
                        const Map q(source_.q.data() + range.begin() * mid * inner, rows,
                                    Eigen::Index(mid) * cols);
                        MutableMap lo(min_table_.get() + range.begin() * inner, rows, cols);
                        MutableMap hi(max_table_.get() + range.begin() * inner, rows, cols);
                        lo = q.leftCols(cols);
                        hi = lo;
                        for (uint64_t k = 1; k < mid; ++k) {
                          lo = lo.cwiseMin(q.middleCols(Eigen::Index(k) * cols, cols));
                          hi = hi.cwiseMax(q.middleCols(Eigen::Index(k) * cols, cols));
                        }
                        // cwiseMin/Max order -0.0 and +0.0 arbitrarily; a zero extreme is redone in
                        // the total order (a nonzero one is exact: equal nonzero doubles have equal
                        // bits).
                        for (Eigen::Index i = 0; i < rows; ++i)
                          for (Eigen::Index j = 0; j < cols; ++j) {
                            if (lo(i, j) != 0 && hi(i, j) != 0) continue;
                            double l = q(i, j), h = l;
                            for (uint64_t k = 1; k < mid; ++k) {
                              const double v = q(i, Eigen::Index(k) * cols + j);
                              l = total_min(l, v);
                              h = total_max(h, v);
                            }
                            lo(i, j) = l;
                            hi(i, j) = h;
                          }
                      });
    return true;
  }

  // The reduced rules' joint offsets in the source: the product of their sets.
  std::vector<uint64_t> fixed_offsets() const {
    std::vector<uint64_t> fixed{0};
    for (size_t r = 0; r < reduced_.size(); ++r) {
      if (!reduced_[r]) continue;
      std::vector<uint64_t> next;
      for (uint64_t base : fixed)
        for (uint64_t offset : source_.rules[r].sets[0]) next.push_back(base + offset);
      fixed = std::move(next);
    }
    return fixed;
  }

  // Calls f(c, base, fixed) for every compact index c, in parallel (a copy of f per task): the
  // image there is the source offsets base + fixed[k], base being the residual tuple's offset
  // (the fixed features at 0) and `fixed` the reduced rules' joint offsets.
  template <class F>
  void for_each_image_of_compact(const F& f) const {
    const std::vector<uint64_t> fixed = fixed_offsets();
    const PairLayout& layout = *source_.layout;
    tbb::parallel_for(tbb::blocked_range<uint64_t>(0, compact_count_, 256),
                      [&](const tbb::blocked_range<uint64_t>& range) {
                        F task_f = f;
                        for (uint64_t c = range.begin(); c != range.end(); ++c) {
                          uint64_t base = 0, rest = c;
                          for (size_t i = residual_features_.size(); i-- > 0;) {
                            const size_t feature = residual_features_[i];
                            base += rest % layout.sizes[feature] * layout.strides[feature];
                            rest /= layout.sizes[feature];
                          }
                          task_f(c, base, std::span<const uint64_t>(fixed));
                        }
                      });
  }

  // The general reduction: per residual index, min/max over the fixed tuples' offsets.
  void reduce_by_gather() {
    const double* q = source_.q.data();
    for_each_image_of_compact([&](uint64_t c, uint64_t base, std::span<const uint64_t> fixed) {
      TotalOrderRange values(q[base + fixed[0]], q[base + fixed[0]]);
      for (size_t k = 1; k < fixed.size(); ++k) values.add(q[base + fixed[k]], q[base + fixed[k]]);
      min_table_[c] = values.min();
      max_table_[c] = values.max();
    });
  }

  const EngineSource& source_;
  const PairLayout& target_;
  std::vector<uint64_t> radix_;
  bool projection_keys_ = false;
  uint64_t key_count_ = 1;
  std::vector<size_t> key_features_;   // the target features the rules read, ascending
  std::vector<uint64_t> key_strides_;  // per target feature (0 if unread): weight in the projection
  // Reduction: reduced_ empty when no rule is folded; then residual_ is every rule, and the
  // residual offsets are source offsets into q.
  std::vector<bool> reduced_;
  std::vector<size_t> residual_;
  std::vector<ValueSetList> compact_sets_;  // per rule (residual rules only), compact index
  std::vector<size_t> residual_features_;   // the source features the residual rules read
  uint64_t compact_count_ = 0;              // the compact index's size
  std::unique_ptr<double[]> min_table_, max_table_;
  std::vector<uint64_t> fixed_;  // folded per pair: the fixed tuples' offsets (else empty)
  const double* min_q_ = source_.q.data();
  const double* max_q_ = source_.q.data();
  bool singletons_ = false;  // every residual set has at most one tuple
  std::unique_ptr<Bounds[]> table_;
  std::unique_ptr<double[]> estimates_;
};

// A dense map from keys 0..key_count-1 to values computed on first use, without locks: the
// values are deterministic functions of their keys, so when two threads race on one key both
// compute the same value and either may be kept.
class DenseMemo {
 public:
  explicit DenseMemo(uint64_t key_count)
      : values_(std::make_unique_for_overwrite<double[]>(key_count)),
        state_(std::make_unique<std::atomic<uint8_t>[]>(key_count)) {}

  template <class F>
  double get(uint64_t key, F&& compute) {
    std::atomic<uint8_t>& state = state_[key];
    if (state.load(std::memory_order_acquire) == kReady) return values_[key];
    const double value = compute();
    uint8_t expected = kEmpty;
    if (state.compare_exchange_strong(expected, kWriting, std::memory_order_acq_rel)) {
      values_[key] = value;
      state.store(kReady, std::memory_order_release);
    }
    return value;
  }

 private:
  static constexpr uint8_t kEmpty = 0, kWriting = 1, kReady = 2;
  std::unique_ptr<double[]> values_;
  std::unique_ptr<std::atomic<uint8_t>[]> state_;
};

struct BlockStats {
  uint64_t covered = 0;
  uint64_t conflicts = 0;
  double uncertainty_sum = 0;
  double uncertainty_max = 0;

  void add(const FusedInterval& fused) {
    ++covered;
    conflicts += fused.conflict ? 1 : 0;
    const double uncertainty = fused.hi - fused.lo;
    uncertainty_sum += uncertainty;
    if (uncertainty > uncertainty_max) uncertainty_max = uncertainty;
  }
};

// The statistics of a pass, per block; a block that is run again overwrites its own, so the
// exact-only and the full pass of a stream share one.
struct BlockTallies {
  BlockTallies(uint64_t block_count, size_t sources)
      : source_count(sources), stats(block_count), covered_by(block_count * sources) {}

  // Summed over the blocks in order (independent of the thread count and of the window order).
  TransferStats sum(uint64_t pair_count) const {
    TransferStats total;
    total.pairs = pair_count;
    total.covered_by_source.assign(source_count, 0);
    double uncertainty_sum = 0;
    for (uint64_t block = 0; block < stats.size(); ++block) {
      const BlockStats& b = stats[block];
      total.covered += b.covered;
      total.conflicts += b.conflicts;
      uncertainty_sum += b.uncertainty_sum;
      if (b.uncertainty_max > total.uncertainty_max) total.uncertainty_max = b.uncertainty_max;
      for (size_t s = 0; s < source_count; ++s)
        total.covered_by_source[s] += covered_by[block * source_count + s];
    }
    total.uncertainty_mean = total.covered > 0 ? uncertainty_sum / double(total.covered) : 0.0;
    return total;
  }

  size_t source_count;
  std::vector<BlockStats> stats;
  std::vector<uint64_t> covered_by;  // block * source_count + s
};

// A projection maintained by the odometer: a rule's (set_of_projection gives its set id) or a
// projection key's (set_of_projection == nullptr: the value is the projection).
struct Projection {
  const uint32_t* set_of_projection = nullptr;
  uint64_t value(uint64_t projection) const {
    return set_of_projection ? set_of_projection[projection] : projection;
  }
};

// The odometer's plan: the projections it maintains and, per target feature, the
// (projection, weight) pairs its digit moves.
struct Odometer {
  std::vector<Projection> projections;
  std::vector<std::vector<std::pair<size_t, uint64_t>>> moves;

  size_t add(const uint32_t* set_of_projection) {
    projections.push_back(Projection{set_of_projection});
    return projections.size() - 1;
  }
};

// Calls on_pair(pair, projections) for pair = begin..end-1, keeping every projection up to date
// with an odometer over the target digits (the last feature fastest).
template <class OnPair>
void walk_pairs(const PairLayout& target, const Odometer& odometer, uint64_t begin, uint64_t end,
                std::vector<uint64_t>& digits, std::vector<uint64_t>& projection,
                OnPair&& on_pair) {
  const size_t feature_count = target.sizes.size();
  const auto& moves = odometer.moves;
  uint64_t rest = begin;
  for (size_t f = feature_count; f-- > 0;) {
    digits[f] = rest % target.sizes[f];
    rest /= target.sizes[f];
  }
  std::fill(projection.begin(), projection.end(), 0);
  for (size_t f = 0; f < feature_count; ++f)
    for (const auto& [slot, weight] : moves[f]) projection[slot] += digits[f] * weight;
  for (uint64_t pair = begin; pair != end; ++pair) {
    on_pair(pair, projection.data());
    for (size_t f = feature_count; f-- > 0;) {
      if (++digits[f] < target.sizes[f]) {
        for (const auto& [slot, weight] : moves[f]) projection[slot] += weight;
        break;
      }
      digits[f] = 0;
      for (const auto& [slot, weight] : moves[f])
        projection[slot] -= (target.sizes[f] - 1) * weight;
    }
  }
}

// The fused interval of one covering source is its own interval (eq. 12 and 19 agree).
FusedInterval fuse_intervals(std::span<const SourceInterval> intervals,
                             const TransferOptions& options) {
  if (intervals.size() == 1) {
    FusedInterval fused;
    if (!intervals[0].covers()) return fused;
    fused.lo = intervals[0].lo;
    fused.hi = intervals[0].hi;
    fused.sources = 1;
    return fused;
  }
  return fuse(intervals, options.fuse, options.on_conflict);
}

// The per-pair pass over all target pairs, in blocks, once the source plans are built.
class PairPass {
 public:
  // exact_only: the pass writes q alone and checks that every pair is exact (exact()).
  PairPass(const PairLayout& target, std::span<const std::unique_ptr<SourcePlan>> plans,
           std::span<const EngineSource> sources, const TransferOptions& options, bool exact_only,
           const EngineTuning& tuning, BlockTallies& tallies)
      : target_(target),
        plans_(plans),
        sources_(sources),
        options_(options),
        tuning_(tuning),
        from_interval_(estimate_from_interval_only(options.estimate)),
        // One source whose images are single values (their mean and median are the value, the
        // midrange of [v, v]), whose estimates are computed per index, or whose untabled images
        // the row path enumerates from the source's own values, or several sources whose images
        // are all single values (the values pooled are the covering intervals' lo): the row path
        // can take it.
        row_estimate_(from_interval_ ? options.estimate : Estimate::kMidrange),
        rows_allowed_(from_interval_ ||
                      (plans.size() == 1 && (plans[0]->points() || plans[0]->estimates() ||
                                             (!plans[0]->tabled() && plans[0]->unfolded()))) ||
                      std::all_of(plans.begin(), plans.end(),
                                  [](const auto& plan) { return plan->points(); })),
        exact_only_(exact_only),
        block_count_(block_count(target, tuning)),
        tallies_(tallies) {
    plan_odometer();
    if (rows_allowed_) plan_rows();
    if (!from_interval_ && tail_size_ == 0) plan_value_memo();
  }

  static uint64_t block_count(const PairLayout& target, const EngineTuning& tuning) {
    return (target.pair_count + tuning.block_pairs - 1) / tuning.block_pairs;
  }

  // Runs blocks [first_block, end_block) into `output` (its element 0 is pair
  // output.first_pair; null arrays are not written).
  void run(uint64_t first_block, uint64_t end_block, const EngineOutput& output) {
    output_ = output;
    inexact_.store(false);
    if (exact_only_) holes_.assign(end_block - first_block, {});
    tbb::parallel_for(tbb::blocked_range<uint64_t>(first_block, end_block, 1),
                      [&](const tbb::blocked_range<uint64_t>& range) {
                        Scratch scratch;
                        scratch.ids.resize(rule_ids_);
                        scratch.digits.resize(target_.sizes.size());
                        scratch.keys.resize(plans_.size());
                        scratch.head_empty.resize(plans_.size());
                        scratch.intervals.resize(plans_.size());
                        scratch.head_offsets.resize(plans_.size());
                        scratch.tails.resize(plans_.size());
                        scratch.multi_tails.resize(plans_.size());
                        scratch.row_index.resize(plans_.size());
                        scratch.row_offsets.resize(plans_.size());
                        scratch.row_empty.resize(plans_.size());
                        std::vector<uint64_t> projection(odometer_.projections.size());
                        for (uint64_t block = range.begin(); block != range.end(); ++block) {
                          // An exact-only pass that found an inexact pair is redone in full.
                          if (exact_only_ && inexact_.load(std::memory_order_relaxed)) break;
                          if (exact_only_) {
                            scratch.holes = &holes_[block - first_block];
                            scratch.holes->clear();
                          }
                          if (tail_size_ > 0) {
                            run_block_by_rows(block, scratch);
                          } else {
                            run_block(block, scratch, projection);
                          }
                          report_progress();
                        }
                      });
  }

  // Exact-only output: whether every pair was exact or uncovered by every source (the q written
  // stands); the uncovered pairs are holes().
  bool exact() const { return !inexact_.load(); }
  bool holes() const {
    return std::any_of(holes_.begin(), holes_.end(), [](const auto& h) { return !h.empty(); });
  }

  // After an exact-only run() of the same blocks that stood: the full arrays of `full` (element
  // 0 is pair full.first_pair; full.q is the q that run wrote), lo = hi = q and every source
  // where covered, NaN and 0 at the holes: what the full pass writes, without running it again.
  void fill_from_q(uint64_t first_block, uint64_t end_block, const EngineOutput& full) {
    const auto k = uint32_t(plans_.size());
    tbb::parallel_for(first_block, end_block, [&](uint64_t block) {
      const uint64_t begin = block * tuning_.block_pairs - full.first_pair;
      const uint64_t end =
          std::min(target_.pair_count, (block + 1) * tuning_.block_pairs) - full.first_pair;
      std::copy(full.q + begin, full.q + end, full.lo + begin);
      std::copy(full.q + begin, full.q + end, full.hi + begin);
      std::fill(full.sources + begin, full.sources + end, k);
      const FusedInterval uncovered;
      for (const uint64_t pair : holes_[block - first_block]) {
        full.lo[pair - full.first_pair] = uncovered.lo;
        full.hi[pair - full.first_pair] = uncovered.hi;
        full.sources[pair - full.first_pair] = uncovered.sources;
      }
    });
    holes_.clear();
    holes_.shrink_to_fit();
  }

 private:
  // A head rule of a single-tuple source, flattened: its weight (row_weight of its set, or
  // kEmptyWeight for an empty set) per projection, and the projection's terms in the row number.
  static constexpr uint64_t kEmptyWeight = ~uint64_t{0};
  // Row lengths (plan_rows): always allowed, and the fewest rows a longer tail must leave.
  static constexpr uint64_t kShortRowPairs = uint64_t{1} << 12;
  static constexpr uint64_t kRowsAtLeast = 64;
  // Bound on a flattened rule's projections: its table is at most twice its set_of_projection.
  static constexpr size_t kMaxFlatProjections = size_t{1} << 22;
  struct HeadTerm {
    uint64_t divisor;  // the row number's weight of the feature's digit
    uint64_t size;     // the feature's domain size
    uint64_t stride;   // the digit's weight in the rule's projection
  };
  struct HeadRule {
    std::vector<uint64_t> weight;
    std::vector<HeadTerm> terms;
  };
  struct RowPlan {
    std::vector<size_t> head_rules, tail_rules;
    // Rules that read features on both sides of the split, flattened as head rules are (their
    // terms: the projection's head part from the row number; multi: no weights), with the tail
    // part of their projection per tail pair; a row adds their weights to tail_index, or (multi)
    // their sets to the tail pairs' lists, into the scratch.
    std::vector<HeadRule> straddle_rules;
    std::vector<size_t> straddle_rule_ids;
    std::vector<std::vector<uint64_t>> straddle_tail;
    std::vector<uint64_t> tail_index;  // not multi
    std::vector<uint8_t> tail_empty;
    // Not multi: no tail pair is empty, and moreover tail_index[i] == tail_index[0] + i.
    bool tail_full = false, tail_consecutive = false;
    // Not multi and not projection-keyed: the head index is the sum of these rules' weights
    // (the others read the row's head digits).
    bool flat_head = false;
    std::vector<HeadRule> flat_head_rules;
    // Multi-tuple images: tail pair i's offsets are tail_offsets[tail_first[i] .. [i + 1]).
    bool multi = false;
    std::vector<uint64_t> tail_first, tail_offsets;
  };

  // One projection per rule of every source, one per projection-keyed source, and one onto
  // every read feature when the mean/median memo is keyed by it.
  void plan_odometer() {
    odometer_.moves.resize(target_.sizes.size());
    auto add_projection = [&](const uint32_t* set_of_projection, std::span<const size_t> features,
                              std::span<const uint64_t> strides) {
      const size_t slot = odometer_.add(set_of_projection);
      for (size_t i = 0; i < features.size(); ++i)
        if (strides[i] != 0) odometer_.moves[features[i]].emplace_back(slot, strides[i]);
      return slot;
    };
    std::vector<size_t> all_features(target_.sizes.size());
    for (size_t f = 0; f < all_features.size(); ++f) all_features[f] = f;
    for (size_t s = 0; s < plans_.size(); ++s) {
      const SourcePlan& plan = *plans_[s];
      first_rule_id_.push_back(rule_ids_);
      rule_ids_ += plan.rule_count();
      first_slot_.push_back(odometer_.projections.size());
      for (const RuleValueSets& rule : rules_of(s))
        add_projection(rule.set_of_projection.data(), rule.new_features, rule.projection_strides);
      if (plan.projection_keys()) add_projection(nullptr, all_features, plan.key_strides());
    }
  }

  std::span<const RuleValueSets> rules_of(size_t s) const { return sources_[s].rules; }

  // The mean/median memo's key: the packed tuple of the sources' keys (key_count as the
  // "uncovered" digit), or the projection onto every read feature when that is smaller.
  void plan_value_memo() {
    uint64_t tuple_count = 1;
    value_radix_.assign(plans_.size(), 1);
    for (size_t s = plans_.size(); s-- > 0;) {
      value_radix_[s] = tuple_count;
      tuple_count = saturating_product(tuple_count, plans_[s]->key_count() + 1);
    }
    std::vector<bool> read(target_.sizes.size(), false);
    for (size_t s = 0; s < plans_.size(); ++s)
      for (const RuleValueSets& rule : rules_of(s))
        for (size_t f : rule.new_features) read[f] = true;
    std::vector<uint64_t> strides(target_.sizes.size(), 0);
    uint64_t projections = 1;
    for (size_t f = target_.sizes.size(); f-- > 0;) {
      if (!read[f]) continue;
      strides[f] = projections;
      projections *= target_.sizes[f];
    }
    uint64_t key_count = tuple_count;
    if (tuning_.force_projection_value_keys || projections < tuple_count) {
      std::vector<size_t> features(target_.sizes.size());
      for (size_t f = 0; f < features.size(); ++f) features[f] = f;
      value_slot_ = odometer_.add(nullptr);
      for (size_t f = 0; f < features.size(); ++f)
        if (strides[f] != 0) odometer_.moves[f].emplace_back(*value_slot_, strides[f]);
      key_count = projections;
    }
    if (worth_a_table(key_count, target_.pair_count, tuning_))
      value_memo_ = std::make_unique<DenseMemo>(key_count);
  }

  // Each source's set ids, key and interval at the pair whose projections are `proj`.
  void intervals_at(const uint64_t* proj, Scratch& scratch) const {
    for (size_t s = 0; s < plans_.size(); ++s) {
      const SourcePlan& plan = *plans_[s];
      const size_t slot = first_slot_[s];
      uint32_t* ids = &scratch.ids[first_rule_id_[s]];
      uint64_t key = 0;
      for (size_t r = 0; r < plan.rule_count(); ++r) {
        ids[r] = uint32_t(odometer_.projections[slot + r].value(proj[slot + r]));
        key += ids[r] * plan.radix(r);
      }
      if (plan.projection_keys()) key = proj[slot + plan.rule_count()];
      scratch.keys[s] = key;
      scratch.intervals[s] = plan.tabled() ? plan.lookup(key) : plan.interval(ids);
    }
  }

  // mean or median of the covering sources' image values, clamped to the fused interval.
  double estimate_from_images(const uint64_t* proj, const FusedInterval& fused,
                              Scratch& scratch) const {
    auto compute = [&] {
      scratch.values.clear();
      for (size_t s = 0; s < plans_.size(); ++s)
        if (scratch.intervals[s].covers())
          plans_[s]->append_values(&scratch.ids[first_rule_id_[s]], scratch.values);
      return estimate_from_values(options_.estimate, scratch.values, fused.lo, fused.hi);
    };
    if (!value_memo_) return compute();
    uint64_t key = 0;
    if (value_slot_) {
      key = proj[*value_slot_];
    } else {
      for (size_t s = 0; s < plans_.size(); ++s)
        key += (scratch.intervals[s].covers() ? scratch.keys[s] : plans_[s]->key_count()) *
               value_radix_[s];
    }
    return value_memo_->get(key, compute);
  }

  void run_block(uint64_t block, Scratch& scratch, std::vector<uint64_t>& projection) {
    const size_t source_count = plans_.size();
    const uint64_t begin = block * tuning_.block_pairs;
    const uint64_t end = std::min(target_.pair_count, begin + tuning_.block_pairs);
    BlockStats stats;
    uint64_t* covered_by = &tallies_.covered_by[block * source_count];
    std::fill_n(covered_by, source_count, 0);  // the block may be run again
    walk_pairs(target_, odometer_, begin, end, scratch.digits, projection,
               [&](uint64_t pair, const uint64_t* proj) {
                 intervals_at(proj, scratch);
                 const FusedInterval fused = fuse_intervals(scratch.intervals, options_);
                 double q = options_.default_value;
                 if (fused.sources > 0) {
                   q = from_interval_
                           ? estimate_from_interval(options_.estimate, fused.lo, fused.hi)
                           : estimate_from_images(proj, fused, scratch);
                   stats.add(fused);
                   for (size_t s = 0; s < source_count; ++s)
                     covered_by[s] += scratch.intervals[s].covers() ? 1 : 0;
                 }
                 write(pair, q, fused, scratch);
               });
    tallies_.stats[block] = stats;
  }

  // The row path, for estimates from the interval: the target features split into a head and a
  // tail (the longest suffix of at most tuning.max_row_pairs pairs), so that each source's index
  // (its key, or its image's offset) is head_index + tail_index[i], with tail_index computed
  // once for the tail's pairs and head_index once per row. A rule that reads features of both
  // (`old.c == new.c + new.a % 4`) adds, per pair, its weight at its projection's head part (per
  // row) plus its tail part (per tail pair, computed once). A source without a table whose
  // images have several tuples (a coarser new feature: `old.a / 2 == new.a2`) has instead, per
  // row, the list of its image's head offsets and, per tail pair, the list of tail offsets
  // (computed once), and a rule of it that reads features of both adds its set at the pair to
  // the tail pair's list (per row); its interval is the min and max over the sums, as in
  // SourcePlan::interval.
  void plan_rows() {
    const size_t feature_count = target_.sizes.size();
    // Long rows pay where a row's head is costly (a multi-tuple image's list of head offsets:
    // coarsen at 2^26 computes 0.72x as long with rows of 2^19 pairs as of 8), but the tail's
    // arrays are built once, on one thread: at most 1/64 of the pairs (or 4096).
    const uint64_t max_row =
        std::min(tuning_.max_row_pairs,
                 std::max<uint64_t>(kShortRowPairs, target_.pair_count / kRowsAtLeast));
    size_t begin = feature_count;
    uint64_t size = 1;
    const auto splits_at = [&](size_t at) {  // every rule that reads both sides may straddle
      for (size_t s = 0; s < plans_.size(); ++s)
        for (const RuleValueSets& rule : rules_of(s))
          if (straddles(rule, at) && !may_straddle(s, rule)) return false;
      return true;
    };
    while (begin > 0 && size * target_.sizes[begin - 1] <= max_row && splits_at(begin - 1))
      size *= target_.sizes[--begin];
    if (begin == feature_count || size < 4) return;  // rows too short to pay
    std::vector<RowPlan> rows(plans_.size());
    std::vector<uint64_t> digits(feature_count, 0);
    for (size_t s = 0; s < plans_.size(); ++s) {
      RowPlan& row = rows[s];
      const SourcePlan& plan = *plans_[s];
      const auto rules = rules_of(s);
      // A projection-keyed table's index is a sum over the features: its rules add nothing.
      const bool keyed_by_projection = plan.tabled() && plan.projection_keys();
      std::vector<size_t> straddling;
      for (size_t r = 0; r < rules.size(); ++r) {
        if (straddles(rules[r], begin) && !keyed_by_projection) {
          straddling.push_back(r);
          continue;
        }
        const bool head = rules[r].new_features.empty() || rules[r].new_features[0] < begin;
        (head ? row.head_rules : row.tail_rules).push_back(r);
      }
      row.multi = !plan.tabled() && !plan.singletons();
      row.straddle_rule_ids = straddling;
      row.straddle_tail.resize(straddling.size());
      uint64_t straddle_bound = 1;  // multi: the most tuples the straddling rules multiply by
      if (row.multi) {
        uint64_t head_bound = 1;  // the longest head list a row can have
        for (size_t r : row.head_rules)
          head_bound = saturating_product(head_bound, plan.max_row_offsets(r));
        if (head_bound > kMaxRowImage) return;  // the per-pair path enumerates without a list
        for (size_t r : straddling) {
          straddle_bound = saturating_product(straddle_bound, plan.max_row_offsets(r));
          row.straddle_rules.push_back(HeadRule{{}, head_terms(s, r, begin)});
        }
        row.tail_first.push_back(0);
      } else {
        row.tail_index.resize(size);
        row.flat_head = !(plan.tabled() && plan.projection_keys());
        for (size_t r : row.head_rules)
          if (rules[r].set_of_projection.size() > kMaxFlatProjections) row.flat_head = false;
        if (row.flat_head) plan_flat_head(s, begin, row);
        for (size_t r : straddling) row.straddle_rules.push_back(flatten(s, r, begin));
      }
      row.tail_empty.resize(size);
      for (uint64_t i = 0; i < size; ++i) {
        uint64_t rest = i;
        for (size_t f = feature_count; f-- > begin;) {
          digits[f] = rest % target_.sizes[f];
          rest /= target_.sizes[f];
        }
        for (size_t k = 0; k < straddling.size(); ++k) {
          const RuleValueSets& rule = rules[straddling[k]];
          uint64_t tail_part = 0;
          for (size_t j = 0; j < rule.new_features.size(); ++j)
            if (rule.new_features[j] >= begin)
              tail_part += digits[rule.new_features[j]] * rule.projection_strides[j];
          row.straddle_tail[k].push_back(tail_part);
        }
        if (!row.multi) {
          row.tail_index[i] =
              index_of(s, row.tail_rules, begin, feature_count, digits, row.tail_empty[i]);
          continue;
        }
        row.tail_empty[i] = offsets_of(s, row.tail_rules, digits, row.tail_offsets) ? 0 : 1;
        if (row.tail_offsets.size() > kMaxRowImage * size / straddle_bound) return;
        row.tail_first.push_back(row.tail_offsets.size());
      }
      if (row.multi && !straddling.empty() &&
          saturating_product(row.tail_offsets.size(), straddle_bound) > kMaxRowList)
        return;
      if (!row.multi) {  // a straddling rule's set may be empty in some rows only
        row.tail_full =
            straddling.empty() && std::none_of(row.tail_empty.begin(), row.tail_empty.end(),
                                               [](uint8_t empty) { return empty != 0; });
        row.tail_consecutive = row.tail_full;
        for (uint64_t i = 1; i < size && row.tail_consecutive; ++i)
          row.tail_consecutive = row.tail_index[i] == row.tail_index[0] + i;
      }
    }
    row_digits_ =
        std::any_of(rows.begin(), rows.end(), [](const RowPlan& row) { return !row.flat_head; });
    rows_ = std::move(rows);
    tail_begin_ = begin;
    tail_size_ = size;
  }

  // Whether `rule` reads target features on both sides of a split before feature `at`.
  static bool straddles(const RuleValueSets& rule, size_t at) {
    size_t below = 0;
    for (size_t f : rule.new_features) below += f < at ? 1 : 0;
    return below != 0 && below != rule.new_features.size();
  }

  // Whether a rule of source s may read features on both sides of the split: its source's index
  // is a sum of per-projection weights (a table, or single-tuple images) that can be flattened,
  // or it adds nothing (a projection-keyed table), or its sets join the tail pairs' lists
  // (several tuples, untabled).
  bool may_straddle(size_t s, const RuleValueSets& rule) const {
    const SourcePlan& plan = *plans_[s];
    if (plan.tabled() && plan.projection_keys()) return true;
    if (!plan.tabled() && !plan.singletons()) return true;
    return rule.set_of_projection.size() <= kMaxFlatProjections;
  }

  // The terms of rule r's (of source s) projection's part from the head features [0, begin) in
  // the row number.
  std::vector<HeadTerm> head_terms(size_t s, size_t r, size_t begin) const {
    const RuleValueSets& rule = rules_of(s)[r];
    std::vector<uint64_t> divisor(begin, 1);
    for (size_t f = begin; f-- > 1;) divisor[f - 1] = divisor[f] * target_.sizes[f];
    std::vector<HeadTerm> terms;
    for (size_t i = 0; i < rule.new_features.size(); ++i) {
      const size_t f = rule.new_features[i];
      if (f < begin && rule.projection_strides[i] != 0)
        terms.push_back({divisor[f], target_.sizes[f], rule.projection_strides[i]});
    }
    return terms;
  }

  // Rule r of source s (not multi) flattened: its weight per projection, and its head terms.
  HeadRule flatten(size_t s, size_t r, size_t begin) const {
    const SourcePlan& plan = *plans_[s];
    const RuleValueSets& rule = rules_of(s)[r];
    HeadRule flat;
    // On the arena's threads: a `same` over a large feature has millions of projections.
    resize_fresh(flat.weight, rule.set_of_projection.size());
    tbb::parallel_for(tbb::blocked_range<size_t>(0, flat.weight.size(), size_t{1} << 16),
                      [&](const tbb::blocked_range<size_t>& range) {
                        for (size_t p = range.begin(); p != range.end(); ++p) {
                          const uint32_t id = rule.set_of_projection[p];
                          flat.weight[p] =
                              plan.row_empty(r, id) ? kEmptyWeight : plan.row_weight(r, id);
                        }
                      });
    flat.terms = head_terms(s, r, begin);
    return flat;
  }

  // Flattens the head rules of single-tuple source s (head features [0, begin)): computed once,
  // so that a row's head index is one look-up per rule, without its digits in memory.
  void plan_flat_head(size_t s, size_t begin, RowPlan& row) const {
    for (size_t r : row.head_rules) row.flat_head_rules.push_back(flatten(s, r, begin));
  }

  // The projection's part of flattened rule `rule` from the head digits of row `row`.
  static uint64_t head_part(const HeadRule& rule, uint64_t row) {
    uint64_t projection = 0;
    for (const HeadTerm& term : rule.terms)
      projection += row / term.divisor % term.size * term.stride;
    return projection;
  }

  // Source s's index parts over tail pairs [first, last) of row `row` (not multi): the row
  // plan's, plus the weights of the rules that read features on both sides.
  void plan_tail_of_row(size_t s, uint64_t row, uint64_t first, uint64_t last,
                        Scratch& scratch) const {
    const RowPlan& plan = rows_[s];
    if (plan.straddle_rules.empty()) {
      scratch.tails[s] = TailView{plan.tail_index.data(), plan.tail_empty.data(), 0};
      return;
    }
    std::vector<uint64_t>& index = scratch.row_index[s];
    std::vector<uint8_t>& empty = scratch.row_empty[s];
    index.assign(plan.tail_index.begin() + first, plan.tail_index.begin() + last);
    empty.assign(plan.tail_empty.begin() + first, plan.tail_empty.begin() + last);
    for (size_t k = 0; k < plan.straddle_rules.size(); ++k) {
      const HeadRule& rule = plan.straddle_rules[k];
      const uint64_t* weight = rule.weight.data() + head_part(rule, row);
      const uint64_t* tail = plan.straddle_tail[k].data();
      for (uint64_t i = first; i < last; ++i) {
        const uint64_t w = weight[tail[i]];
        if (w == kEmptyWeight) {
          empty[i - first] = 1;
        } else {
          index[i - first] += w;
        }
      }
    }
    scratch.tails[s] = TailView{index.data(), empty.data(), first};
  }

  // The same for multi-tuple source s: each tail pair's list of tail offsets, times the sets of
  // the rules that read features on both sides (their Cartesian product).
  void plan_multi_tail_of_row(size_t s, uint64_t row, uint64_t first, uint64_t last,
                              Scratch& scratch) const {
    const RowPlan& plan = rows_[s];
    if (plan.straddle_rules.empty()) {
      scratch.multi_tails[s] = MultiTailView{plan.tail_first.data(), plan.tail_offsets.data(),
                                             plan.tail_empty.data(), 0};
      return;
    }
    const SourcePlan& source = *plans_[s];
    const auto rules = rules_of(s);
    std::vector<uint64_t>& begins = scratch.row_index[s];
    std::vector<uint64_t>& offsets = scratch.row_offsets[s];
    std::vector<uint8_t>& empty = scratch.row_empty[s];
    begins.assign(1, 0);
    offsets.clear();
    empty.assign(plan.tail_empty.begin() + first, plan.tail_empty.begin() + last);
    for (uint64_t i = first; i < last; ++i) {
      const size_t start = offsets.size();
      if (!empty[i - first]) {
        offsets.insert(offsets.end(), plan.tail_offsets.begin() + plan.tail_first[i],
                       plan.tail_offsets.begin() + plan.tail_first[i + 1]);
        for (size_t k = 0; k < plan.straddle_rules.size(); ++k) {
          const size_t r = plan.straddle_rule_ids[k];
          const uint64_t projection =
              head_part(plan.straddle_rules[k], row) + plan.straddle_tail[k][i];
          const auto set = source.row_offsets(r, rules[r].set_of_projection[projection]);
          if (set.empty()) {
            offsets.resize(start);
            empty[i - first] = 1;
            break;
          }
          multiply_offsets(offsets, start, set);
        }
      }
      begins.push_back(offsets.size());
    }
    scratch.multi_tails[s] = MultiTailView{begins.data(), offsets.data(), empty.data(), first};
  }

  // Replaces the sums out[first..] by every such sum plus one of `offsets` (not empty).
  static void multiply_offsets(std::vector<uint64_t>& out, size_t first,
                               std::span<const uint64_t> offsets) {
    const size_t partial = out.size() - first;
    for (size_t k = 1; k < offsets.size(); ++k)
      for (size_t j = 0; j < partial; ++j) out.push_back(out[first + j] + offsets[k]);
    for (size_t j = 0; j < partial; ++j) out[first + j] += offsets[0];
  }

  // The head index of row `row` of a flat-head source; `empty` is set when a head set is empty.
  static uint64_t flat_head_index(const RowPlan& plan, uint64_t row, uint8_t& empty) {
    uint64_t index = 0;
    empty = 0;
    for (const HeadRule& rule : plan.flat_head_rules) {
      const uint64_t weight = rule.weight[head_part(rule, row)];
      if (weight == kEmptyWeight) {
        empty = 1;
      } else {
        index += weight;
      }
    }
    return index;
  }

  // Appends to `out` every sum of one offset per rule of `rules` (source s, untabled) at the
  // pair of `digits`, the Cartesian product of their sets; false (nothing appended) when one
  // set is empty.
  bool offsets_of(size_t s, std::span<const size_t> rules, const std::vector<uint64_t>& digits,
                  std::vector<uint64_t>& out) const {
    const SourcePlan& plan = *plans_[s];
    const auto all_rules = rules_of(s);
    const size_t first = out.size();
    out.push_back(0);
    for (size_t r : rules) {
      const uint32_t id = all_rules[r].set_of_projection[all_rules[r].projection_of(digits.data())];
      const std::span<const uint64_t> offsets = plan.row_offsets(r, id);
      if (offsets.empty()) {
        out.resize(first);
        return false;
      }
      multiply_offsets(out, first, offsets);
    }
    return true;
  }

  // The part of source s's index from `rules`, whose new features are in [first, last) of
  // `digits`; `empty` is set when one of their sets is empty.
  uint64_t index_of(size_t s, std::span<const size_t> rules, size_t first, size_t last,
                    const std::vector<uint64_t>& digits, uint8_t& empty) const {
    const SourcePlan& plan = *plans_[s];
    const auto all_rules = rules_of(s);
    uint64_t index = 0;
    empty = 0;
    for (size_t r : rules) {
      const uint32_t id = all_rules[r].set_of_projection[all_rules[r].projection_of(digits.data())];
      index += plan.row_weight(r, id);
      if (plan.row_empty(r, id)) empty = 1;
    }
    if (plan.tabled() && plan.projection_keys())
      for (size_t f = first; f < last; ++f) index += digits[f] * plan.key_strides()[f];
    return index;
  }

  void run_block_by_rows(uint64_t block, Scratch& scratch) {
    const size_t source_count = plans_.size();
    const uint64_t begin = block * tuning_.block_pairs;
    const uint64_t end = std::min(target_.pair_count, begin + tuning_.block_pairs);
    BlockStats stats;
    uint64_t* covered_by = &tallies_.covered_by[block * source_count];
    std::fill_n(covered_by, source_count, 0);  // the block may be run again
    std::vector<uint64_t>& digits = scratch.digits;
    std::fill(digits.begin(), digits.end(), 0);
    for (uint64_t row = begin / tail_size_; row * tail_size_ < end; ++row) {
      uint64_t rest = row;
      for (size_t f = row_digits_ ? tail_begin_ : 0; f-- > 0;) {
        digits[f] = rest % target_.sizes[f];
        rest /= target_.sizes[f];
      }
      const uint64_t row_begin = row * tail_size_;
      const uint64_t first = std::max(begin, row_begin) - row_begin;
      const uint64_t last = std::min(end, row_begin + tail_size_) - row_begin;
      for (size_t s = 0; s < source_count; ++s) {
        if (rows_[s].multi) {
          scratch.head_offsets[s].clear();
          scratch.head_empty[s] =
              offsets_of(s, rows_[s].head_rules, digits, scratch.head_offsets[s]) ? 0 : 1;
          plan_multi_tail_of_row(s, row, first, last, scratch);
          continue;
        }
        if (rows_[s].flat_head) {
          scratch.keys[s] = flat_head_index(rows_[s], row, scratch.head_empty[s]);
        } else {
          scratch.keys[s] =
              index_of(s, rows_[s].head_rules, 0, tail_begin_, digits, scratch.head_empty[s]);
        }
        plan_tail_of_row(s, row, first, last, scratch);
      }
      if (source_count == 1) {
        const auto from_interval = [&](uint64_t, const FusedInterval& fused) {
          return estimate_from_interval(row_estimate_, fused.lo, fused.hi);
        };
        const auto interval_at = [&](uint64_t i) {
          return row_interval(0, scratch.keys[0], scratch.head_empty[0] != 0, scratch.tails[0], i);
        };
        if (rows_[0].multi) {
          const auto multi_interval_at = [&](uint64_t i) {
            return multi_row_interval(0, scratch.head_offsets[0], scratch.head_empty[0] != 0,
                                      scratch.multi_tails[0], i);
          };
          if (from_interval_) {
            run_row_one_source(row_begin, first, last, stats, covered_by, multi_interval_at,
                               from_interval, scratch);
          } else {
            run_row_one_source(
                row_begin, first, last, stats, covered_by, multi_interval_at,
                [&](uint64_t i, const FusedInterval& fused) {
                  return multi_row_estimate(scratch.head_offsets[0], scratch.multi_tails[0], i,
                                            fused, scratch);
                },
                scratch);
          }
        } else if (plans_[0]->points() && !plans_[0]->tabled() &&
                   (exact_only_ || statistics_only())) {
          // A row of single values: gathered into q (exact-only), or counted (a dry run).
          if (exact_only_) {
            run_row_of_points(row_begin, first, last, stats, covered_by, scratch);
          } else {
            count_row_of_points(first, last, stats, covered_by, scratch);
          }
        } else if (const double* estimates = plans_[0]->estimates()) {
          const double* row_estimates = estimates + scratch.keys[0];
          const TailView& tail = scratch.tails[0];
          run_row_one_source(
              row_begin, first, last, stats, covered_by, interval_at,
              [&](uint64_t i, const FusedInterval&) { return row_estimates[tail.at(i)]; }, scratch);
        } else {
          run_row_one_source(row_begin, first, last, stats, covered_by, interval_at, from_interval,
                             scratch);
        }
        continue;
      }
      if (source_count == 2 && from_interval_ && !rows_[0].multi && !rows_[1].multi) {
        run_row_two_sources(row_begin, first, last, stats, covered_by, scratch);
        continue;
      }
      for (uint64_t i = first; i < last; ++i) {
        for (size_t s = 0; s < source_count; ++s)
          scratch.intervals[s] =
              rows_[s].multi
                  ? multi_row_interval(s, scratch.head_offsets[s], scratch.head_empty[s] != 0,
                                       scratch.multi_tails[s], i)
                  : row_interval(s, scratch.keys[s], scratch.head_empty[s] != 0, scratch.tails[s],
                                 i);
        const FusedInterval fused = fuse_intervals(scratch.intervals, options_);
        double q = options_.default_value;
        if (fused.sources > 0) {
          q = from_interval_ ? estimate_from_interval(row_estimate_, fused.lo, fused.hi)
                             : estimate_from_points(fused, scratch);
          stats.add(fused);
          for (size_t s = 0; s < source_count; ++s)
            covered_by[s] += scratch.intervals[s].covers() ? 1 : 0;
        }
        write(row_begin + i, q, fused, scratch);
      }
    }
    tallies_.stats[block] = stats;
  }

  [[gnu::always_inline]] SourceInterval row_interval(size_t s, uint64_t head_index, bool head_empty,
                                                     const TailView& tail, uint64_t i) const {
    const SourcePlan& plan = *plans_[s];
    const uint64_t index = head_index + tail.at(i);
    if (plan.tabled()) return SourceInterval{plan.table()[index].lo, plan.table()[index].hi};
    if (head_empty || tail.empty(i)) return SourceInterval{};
    return plan.range_at(index);
  }

  // The interval of a multi-tuple source at tail pair i of a row whose image heads are `head`.
  SourceInterval multi_row_interval(size_t s, std::span<const uint64_t> head, bool head_empty,
                                    const MultiTailView& tails, uint64_t i) const {
    if (head_empty || tails.empty(i)) return SourceInterval{};
    const SourcePlan& plan = *plans_[s];
    const double* min_q = plan.min_q();
    const double* max_q = plan.max_q();
    const std::span<const uint64_t> tail_list = tails.at(i);
    const uint64_t* tail = tail_list.data();
    const uint64_t tail_count = tail_list.size();
    TotalOrderRange range(min_q[head[0] + tail[0]], max_q[head[0] + tail[0]]);  // finite values
    for (size_t j = 0; j < head.size(); ++j)
      for (uint64_t k = j == 0 ? 1 : 0; k < tail_count; ++k)  // every sum but the first
        range.add(min_q[head[j] + tail[k]], max_q[head[j] + tail[k]]);
    return SourceInterval{range.min(), range.max()};
  }

  // mean or median at tail pair i of a row of the one, unfolded, multi-tuple source whose image
  // heads are `head`: over every head offset plus every tail offset, the image's values (in
  // another order than the per-pair walk's, which neither the exact mean nor the median sees).
  double multi_row_estimate(std::span<const uint64_t> head, const MultiTailView& tails, uint64_t i,
                            const FusedInterval& fused, Scratch& scratch) const {
    assert(plans_[0]->unfolded());
    const double* q = plans_[0]->min_q();
    scratch.values.clear();
    for (const uint64_t h : head)
      for (const uint64_t t : tails.at(i)) scratch.values.push_back(q[h + t]);
    return estimate_from_values(options_.estimate, scratch.values, fused.lo, fused.hi);
  }

  // mean or median at a pair of several sources whose images are single values (each covering
  // source's interval is [v, v]): over those values, as estimate_from_images pools them.
  double estimate_from_points(const FusedInterval& fused, Scratch& scratch) const {
    scratch.values.clear();
    for (const SourceInterval& interval : scratch.intervals)
      if (interval.covers()) scratch.values.push_back(interval.lo);
    return estimate_from_values(options_.estimate, scratch.values, fused.lo, fused.hi);
  }

  // The common case in its own loop: one source (its interval is the fused interval), whose
  // interval at tail pair i is interval_at(i), and the estimate there estimate_at(i, interval).
  template <class IntervalAt, class EstimateAt>
  void run_row_one_source(uint64_t row_begin, uint64_t first, uint64_t last, BlockStats& stats,
                          uint64_t* covered_by, const IntervalAt& interval_at,
                          const EstimateAt& estimate_at, Scratch& scratch) {
    // The running statistics in locals, so that they stay in registers: through `stats` and
    // `covered_by` every pair waited for the previous pair's store (2x the pass's time). The
    // same additions in the same order: the sums are bit for bit those of the other paths.
    BlockStats running = stats;
    uint64_t covered = 0;
    for (uint64_t i = first; i < last; ++i) {
      const SourceInterval interval = interval_at(i);
      FusedInterval fused;
      double q = options_.default_value;
      if (interval.covers()) {
        fused.lo = interval.lo;
        fused.hi = interval.hi;
        fused.sources = 1;
        q = estimate_at(i, fused);
        running.add(fused);
        ++covered;
      }
      write(row_begin + i, q, fused, scratch);
    }
    stats = running;
    covered_by[0] += covered;
  }

  // Two sources, neither with multi-tuple images, and an estimate from the interval (the farm
  // robots' case) in their own loop: the intervals, the running statistics and the coverage
  // counts in locals, as run_row_one_source keeps them (the same additions in the same order as
  // the general loop, so the sums are bit for bit its own). Two sources at 2^24 pairs compute in
  // 0.65x the general loop's time. Not inlined into run_block_by_rows, where the compiler ran out
  // of inlining budget for fuse() and write() (then 1.5x); a copy for N sources over std::array
  // (N = 2, 3) was no faster than the general loop, so three or more sources take that.
  [[gnu::noinline]] void run_row_two_sources(uint64_t row_begin, uint64_t first, uint64_t last,
                                             BlockStats& stats, uint64_t* covered_by,
                                             Scratch& scratch) {
    BlockStats running = stats;
    uint64_t covered_first = 0, covered_second = 0;
    const uint64_t key_first = scratch.keys[0], key_second = scratch.keys[1];
    const bool empty_first = scratch.head_empty[0] != 0, empty_second = scratch.head_empty[1] != 0;
    const TailView tail_first = scratch.tails[0], tail_second = scratch.tails[1];
    for (uint64_t i = first; i < last; ++i) {
      const std::array<SourceInterval, 2> intervals = {
          row_interval(0, key_first, empty_first, tail_first, i),
          row_interval(1, key_second, empty_second, tail_second, i)};
      const FusedInterval fused = fuse_intervals(intervals, options_);
      double q = options_.default_value;
      if (fused.sources > 0) {
        q = estimate_from_interval(row_estimate_, fused.lo, fused.hi);
        running.add(fused);
        covered_first += intervals[0].covers() ? 1 : 0;
        covered_second += intervals[1].covers() ? 1 : 0;
      }
      write(row_begin + i, q, fused, scratch);
    }
    stats = running;
    covered_by[0] += covered_first;
    covered_by[1] += covered_second;
  }

  // The exact-only pass over a row of one untabled source whose images are single tuples: a
  // covered pair's interval is one finite source value v, whose every estimate is v and whose
  // uncertainty is 0 (which leaves the sums and the maximum as they are), so the row is a gather
  // of source values, a copy where the tail's indices are consecutive (a `same` tail). Bit for
  // bit what run_row_one_source writes, statistics and holes included.
  void run_row_of_points(uint64_t row_begin, uint64_t first, uint64_t last, BlockStats& stats,
                         uint64_t* covered_by, Scratch& scratch) {
    const RowPlan& row = rows_[0];
    const bool head_empty = scratch.head_empty[0] != 0;
    const double* values = plans_[0]->min_q() + scratch.keys[0];
    const uint64_t* tail_index = row.tail_index.data();  // the row's own when tail_full
    double* q = output_.q + (row_begin - output_.first_pair);
    uint64_t covered = 0;
    if (head_empty || !row.tail_full) {
      const TailView& tail = scratch.tails[0];
      for (uint64_t i = first; i < last; ++i) {
        if (head_empty || tail.empty(i)) {
          q[i] = options_.default_value;
          not_exact(row_begin + i, FusedInterval{}, scratch);
        } else {
          q[i] = values[tail.at(i)];
          ++covered;
        }
      }
    } else if (row.tail_consecutive) {
      std::copy_n(values + tail_index[first], last - first, q + first);
      covered = last - first;
    } else {
      for (uint64_t i = first; i < last; ++i) q[i] = values[tail_index[i]];
      covered = last - first;
    }
    stats.covered += covered;
    covered_by[0] += covered;
  }

  // The statistics of such a row, with no output (a dry run): a covered pair adds 1 to the
  // counts and an uncertainty of 0, which leaves the sums and the maximum as they are, so the
  // row is its count of covered pairs.
  void count_row_of_points(uint64_t first, uint64_t last, BlockStats& stats, uint64_t* covered_by,
                           Scratch& scratch) const {
    uint64_t covered = 0;
    if (scratch.head_empty[0] == 0) {
      if (rows_[0].tail_full) {
        covered = last - first;
      } else {
        const TailView& tail = scratch.tails[0];
        for (uint64_t i = first; i < last; ++i) covered += tail.empty(i) ? 0 : 1;
      }
    }
    stats.covered += covered;
    covered_by[0] += covered;
  }

  bool statistics_only() const {
    return !output_.q && !output_.lo && !output_.hi && !output_.sources;
  }

  void write(uint64_t pair, double q, const FusedInterval& fused, Scratch& scratch) {
    if (exact_only_) {
      output_.q[pair - output_.first_pair] = q;
      const auto bits = [](double v) { return std::bit_cast<uint64_t>(v); };
      if (fused.sources != plans_.size() || bits(fused.lo) != bits(q) || bits(fused.hi) != bits(q))
          [[unlikely]]
        not_exact(pair, fused, scratch);
      return;
    }
    pair -= output_.first_pair;
    if (output_.q) output_.q[pair] = q;
    if (output_.lo) output_.lo[pair] = fused.lo;
    if (output_.hi) output_.hi[pair] = fused.hi;
    if (output_.sources) output_.sources[pair] = fused.sources;
  }

  // An exact-only pass's pair that is not exact: a hole (fill_from_q() writes it as the full pass
  // would), or the end of the exact-only output. Out of the per-pair loop, which stays tight.
  [[gnu::noinline]] void not_exact(uint64_t pair, const FusedInterval& fused, Scratch& scratch) {
    if (fused.sources == 0 && scratch.holes->size() < tuning_.max_holes_per_block) {
      scratch.holes->push_back(pair);
    } else {
      inexact_.store(true, std::memory_order_relaxed);
    }
  }

  void report_progress() {
    const uint64_t done = blocks_done_.fetch_add(1, std::memory_order_relaxed) + 1;
    if (!options_.progress || !progress_mutex_.try_lock()) return;
    const double fraction = double(done) / double(block_count_);
    if (fraction - last_reported_ >= 0.01 && done < block_count_) {
      last_reported_ = fraction;
      options_.progress("compute", fraction);
    }
    progress_mutex_.unlock();
  }

  const PairLayout& target_;
  std::span<const std::unique_ptr<SourcePlan>> plans_;
  std::span<const EngineSource> sources_;
  const TransferOptions& options_;
  const EngineTuning& tuning_;
  const bool from_interval_;
  const Estimate row_estimate_;  // of the row path (from the interval, or a single value)
  const bool rows_allowed_;
  const bool exact_only_;
  EngineOutput output_;  // of the current run()
  std::atomic<bool> inexact_{false};
  // An exact-only run's uncovered pairs, per block of the run (at most
  // tuning_.max_holes_per_block: a block with more is inexact).
  std::vector<std::vector<uint64_t>> holes_;
  const uint64_t block_count_;
  BlockTallies& tallies_;
  Odometer odometer_;
  size_t rule_ids_ = 0;                // set ids per pair, all sources
  std::vector<size_t> first_rule_id_;  // per source, into Scratch::ids
  std::vector<size_t> first_slot_;     // per source, its first projection in the odometer
  std::vector<uint64_t> value_radix_;  // per source, weight in the packed tuple
  std::optional<size_t> value_slot_;   // the projection keying the mean/median memo, if used
  std::unique_ptr<DenseMemo> value_memo_;
  // The row path (tail_size_ == 0: not used).
  size_t tail_begin_ = 0;
  uint64_t tail_size_ = 0;
  std::vector<RowPlan> rows_;
  bool row_digits_ = true;  // a source reads a row's head digits (not all heads are flat)
  std::atomic<uint64_t> blocks_done_{0};
  std::mutex progress_mutex_;  // progress reports only, tried once per block
  double last_reported_ = 0;
};

}  // namespace

TransferStats run_engine(const PairLayout& target, std::span<const EngineSource> sources,
                         const TransferOptions& options, const EngineOutput& output,
                         const EngineTuning& tuning, bool* exact) {
  assert(output.first_pair == 0);
  EngineStream stream(target, sources, options, tuning);
  const bool stood = stream.fill(0, target.pair_count, output) != 0;
  if (exact != nullptr) *exact = stood;
  if (options.progress) options.progress("compute", 1.0);
  return stream.stats();
}

struct EngineStream::Impl {
  Impl(const PairLayout& layout, std::span<const EngineSource> borrowed,
       const TransferOptions& given, const EngineTuning& knobs)
      : target(layout),
        sources(borrowed),
        options(given),
        tuning(knobs),
        arena(given.threads > 0 ? given.threads : tbb::task_arena::automatic),
        tallies(PairPass::block_count(layout, knobs), borrowed.size()) {
    arena.execute([&] {
      // mean or median from one source: each image's estimate once, for the row path (several
      // sources' values are pooled per pair, and a point's estimate is its value).
      const bool intervals_only = estimate_from_interval_only(options.estimate);
      const bool image_estimates = sources.size() == 1 && !intervals_only;
      for (const EngineSource& source : sources)
        plans.push_back(
            std::make_unique<SourcePlan>(source, target, tuning, image_estimates, intervals_only));
      if (image_estimates && !plans[0]->points()) plans[0]->build_estimates(options.estimate);
    });
    points =
        std::all_of(plans.begin(), plans.end(), [](const auto& plan) { return plan->points(); });
  }

  // The exact-only or the full pass, made at the first window that needs it.
  PairPass& pass(bool exact_only) {
    std::unique_ptr<PairPass>& made = exact_only ? exact_pass : full_pass;
    if (!made)
      made =
          std::make_unique<PairPass>(target, plans, sources, options, exact_only, tuning, tallies);
    return *made;
  }

  const PairLayout& target;
  std::span<const EngineSource> sources;
  TransferOptions options;
  EngineTuning tuning;
  tbb::task_arena arena;
  BlockTallies tallies;
  std::vector<std::unique_ptr<SourcePlan>> plans;
  bool points = false;  // every source's images are single tuples
  std::unique_ptr<PairPass> exact_pass, full_pass;
};

EngineStream::EngineStream(const PairLayout& target, std::span<const EngineSource> sources,
                           const TransferOptions& options, const EngineTuning& tuning)
    : impl_(std::make_unique<Impl>(target, sources, options, tuning)) {
  assert(tuning.block_pairs > 0);
}

EngineStream::~EngineStream() = default;

uint32_t EngineStream::fill(uint64_t first, uint64_t count, const EngineOutput& output) {
  Impl& s = *impl_;
  const uint64_t block_pairs = s.tuning.block_pairs;
  assert(count > 0 && first % block_pairs == 0 && first + count <= s.target.pair_count);
  assert(count % block_pairs == 0 || first + count == s.target.pair_count);
  assert(!output.widen || (output.q != nullptr && output.lo == nullptr && output.hi == nullptr &&
                           output.sources == nullptr));
  const uint64_t first_block = first / block_pairs;
  const uint64_t end_block = (first + count + block_pairs - 1) / block_pairs;
  uint32_t exact = 0;
  s.arena.execute([&] {
    if (output.widen && s.points) {
      PairPass& pass = s.pass(true);
      pass.run(first_block, end_block,
               EngineOutput{output.q, nullptr, nullptr, nullptr, first, {}});
      if (pass.exact() && !pass.holes()) {
        exact = static_cast<uint32_t>(s.plans.size());
        return;
      }
      if (pass.exact()) {  // exact but where no source covers a pair
        EngineOutput full = output.widen();
        full.first_pair = first;
        pass.fill_from_q(first_block, end_block, full);
        return;
      }
    }
    EngineOutput full = output.widen ? output.widen() : output;
    full.first_pair = first;
    full.widen = {};
    s.pass(false).run(first_block, end_block, full);
  });
  return exact;
}

TransferStats EngineStream::stats() const { return impl_->tallies.sum(impl_->target.pair_count); }

}  // namespace qmigrate::detail
