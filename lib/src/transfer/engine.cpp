#include "transfer/engine.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <bit>
#include <cassert>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>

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

// a * b, or kMaxKeySpace + 1 when that exceeds kMaxKeySpace.
uint64_t saturating_product(uint64_t a, uint64_t b) {
  if (a != 0 && b > kMaxKeySpace / a) return kMaxKeySpace + 1;
  return a * b;
}

// Calls f(offset) for every sum of one offset from each set (the Cartesian product of the
// rules' value sets, docs/reference.md, "Relations"), with an odometer over all but the last set.
// Nothing when a set is empty; f(0) once when there are no sets.
template <class F>
void for_each_offset(std::span<const std::vector<uint64_t>* const> sets, F&& f) {
  const size_t n = sets.size();
  if (n == 0) {
    f(uint64_t{0});
    return;
  }
  for (const auto* set : sets)
    if (set->empty()) return;
  std::vector<size_t> index(n, 0);
  std::vector<uint64_t> partial(n, 0);  // partial[k]: sum of the chosen offsets of sets 0..k-1
  for (size_t k = 0; k + 1 < n; ++k) partial[k + 1] = partial[k] + (*sets[k])[0];
  const std::vector<uint64_t>& last = *sets[n - 1];
  for (;;) {
    const uint64_t base = partial[n - 1];
    for (uint64_t offset : last) f(base + offset);
    size_t k = n - 1;
    while (k > 0) {
      --k;
      if (++index[k] < sets[k]->size()) break;
      index[k] = 0;
      if (k == 0) return;
    }
    if (n == 1) return;
    for (size_t j = k; j + 1 < n; ++j) partial[j + 1] = partial[j] + (*sets[j])[index[j]];
  }
}

// A thread-safe map from keys to values computed on first use. The values are deterministic
// functions of their keys, so when two threads race on one key, both compute the same value
// and either may be kept.
template <class Key, class Value, class Hash = std::hash<Key>>
class ShardedMemo {
 public:
  template <class F>
  Value get(const Key& key, F&& compute) {
    Shard& shard = shards_[Hash{}(key) % kShards];
    {
      std::lock_guard lock(shard.mutex);
      auto it = shard.map.find(key);
      if (it != shard.map.end()) return it->second;
    }
    const Value value = compute();
    std::lock_guard lock(shard.mutex);
    shard.map.emplace(key, value);
    return value;
  }

 private:
  static constexpr size_t kShards = 64;
  struct Shard {
    std::mutex mutex;
    std::unordered_map<Key, Value, Hash> map;
  };
  std::unique_ptr<Shard[]> shards_ = std::make_unique<Shard[]>(kShards);
};

// Mixes the bits of a key before sharding and bucketing (keys are mixed-radix numbers whose
// low bits are often constant).
struct MixHash {
  size_t operator()(uint64_t x) const {
    x ^= x >> 33;
    x *= 0xff51afd7ed558ccdULL;
    x ^= x >> 33;
    return size_t(x);
  }
};

// A memo over keys 0..key_count-1: a dense array with a publication flag per key when
// key_count is small enough, else a sharded hash map.
template <class Value>
class Memo {
 public:
  Memo(uint64_t key_count, uint64_t dense_limit) : dense_(key_count <= dense_limit) {
    if (dense_) {
      values_.resize(key_count);
      state_ = std::make_unique<std::atomic<uint8_t>[]>(key_count);  // value-initialized: 0
    }
  }

  bool dense() const { return dense_; }

  template <class F>
  Value get(uint64_t key, F&& compute) {
    if (!dense_) return sparse_.get(key, compute);
    std::atomic<uint8_t>& state = state_[key];
    if (state.load(std::memory_order_acquire) == kReady) return values_[key];
    const Value value = compute();
    uint8_t expected = kEmpty;
    if (state.compare_exchange_strong(expected, kWriting, std::memory_order_acq_rel)) {
      values_[key] = value;
      state.store(kReady, std::memory_order_release);
    }
    return value;
  }

 private:
  static constexpr uint8_t kEmpty = 0, kWriting = 1, kReady = 2;
  bool dense_;
  std::vector<Value> values_;
  std::unique_ptr<std::atomic<uint8_t>[]> state_;
  ShardedMemo<uint64_t, Value, MixHash> sparse_;
};

// Everything about one source that the per-pair pass needs.
class SourcePlan {
 public:
  SourcePlan(const EngineSource& source, const PairLayout& target, const EngineTuning& tuning)
      : source_(source), target_(target) {
    const auto& rules = source.rules;
    // The key: mixed radix over the rules' set counts, the last rule fastest.
    radix_.assign(rules.size(), 1);
    uint64_t product = 1;
    for (size_t r = rules.size(); r-- > 0;) {
      assert(!rules[r].sets.empty() &&
             rules[r].set_of_projection.size() == rules[r].projection_count);
      radix_[r] = product;
      product = saturating_product(product, rules[r].sets.size());
    }
    projection_keys_ = tuning.force_projection_keys || product > kMaxKeySpace;
    if (projection_keys_) {
      // Fallback key: the projection onto every new feature some rule reads (<= target pairs).
      std::vector<bool> read(target.sizes.size(), false);
      for (const auto& rule : rules)
        for (size_t f : rule.new_features) read[f] = true;
      key_count_ = 1;
      key_strides_.assign(target.sizes.size(), 0);
      for (size_t f = target.sizes.size(); f-- > 0;) {
        if (!read[f]) continue;
        key_features_.insert(key_features_.begin(), f);
        key_strides_[f] = key_count_;
        key_count_ *= target.sizes[f];
      }
    } else {
      key_count_ = product;
    }
    const uint64_t dense_limit =
        std::min(tuning.dense_memo_limit, std::max<uint64_t>(target.pair_count, 4096));
    // A memo pays when keys repeat. When the key space is dense or a large fraction of the
    // pairs (an identity-like relation), each key is met a few times at most: computing its
    // interval per pair is cheaper than a hashed memo's lookup and insert.
    direct_ = key_count_ > dense_limit && key_count_ * tuning.memo_min_reuse >= target.pair_count;
    if (!direct_) memo_ = std::make_unique<Memo<SourceInterval>>(key_count_, dense_limit);
    if (tuning.reduce_fixed_rules) build_reduction();
  }

  // True when intervals are computed per pair, without a memo.
  bool direct() const { return direct_; }

  bool projection_keys() const { return projection_keys_; }
  uint64_t key_count() const { return key_count_; }
  uint64_t radix(size_t rule) const { return radix_[rule]; }
  const std::vector<uint64_t>& key_strides() const { return key_strides_; }

  // The source's interval for a key (eq. 15-16), computed once per key.
  SourceInterval interval(uint64_t key) {
    if (direct_) return compute_interval(key);
    return memo_->get(key, [&] { return compute_interval(key); });
  }

  // Appends the Q-values of the key's image (all of them, with repetitions in the multiset).
  void append_values(uint64_t key, std::vector<double>& values) const {
    const auto& ids = set_ids(key);
    thread_local std::vector<const std::vector<uint64_t>*> sets;
    sets.clear();
    for (size_t r = 0; r < ids.size(); ++r) sets.push_back(&source_.rules[r].sets[ids[r]]);
    const double* q = source_.q.data();
    for_each_offset(sets, [&](uint64_t offset) { values.push_back(q[offset]); });
  }

 private:
  // The rules' set ids of a key, in a per-thread buffer (valid until the next call; this runs
  // once per pair on the direct path, so it must not allocate).
  const std::vector<uint32_t>& set_ids(uint64_t key) const {
    const auto& rules = source_.rules;
    thread_local std::vector<uint32_t> ids;
    ids.resize(rules.size());
    if (!projection_keys_) {
      for (size_t r = 0; r < rules.size(); ++r)
        ids[r] = uint32_t(key / radix_[r] % rules[r].sets.size());
      return ids;
    }
    thread_local std::vector<uint64_t> digits;
    digits.assign(target_.sizes.size(), 0);
    for (size_t f : key_features_) digits[f] = key / key_strides_[f] % target_.sizes[f];
    for (size_t r = 0; r < rules.size(); ++r)
      ids[r] = rules[r].set_of_projection[rules[r].projection_of(digits.data())];
    return ids;
  }

  SourceInterval compute_interval(uint64_t key) const {
    const auto& ids = set_ids(key);
    thread_local std::vector<const std::vector<uint64_t>*> sets;
    sets.clear();
    for (size_t r = 0; r < ids.size(); ++r) {
      if (reduced_.empty()) {
        sets.push_back(&source_.rules[r].sets[ids[r]]);
      } else if (!reduced_[r]) {
        sets.push_back(&compact_sets_[r][ids[r]]);
      }
    }
    const double* min_table = reduced_.empty() ? source_.q.data() : min_table_.data();
    const double* max_table = reduced_.empty() ? source_.q.data() : max_table_.data();
    SourceInterval interval;
    bool first = true;
    for_each_offset(sets, [&](uint64_t offset) {
      const double lo = min_table[offset], hi = max_table[offset];
      if (first) {
        first = false;
        interval.lo = lo;
        interval.hi = hi;
      } else {
        interval.lo = total_min(interval.lo, lo);
        interval.hi = total_max(interval.hi, hi);
      }
    });
    return interval;
  }

  // Folds the rules with one fixed set of several tuples into min/max tables over the other
  // ("residual") source features, indexed compactly (mixed radix over the residual features).
  void build_reduction() {
    const auto& rules = source_.rules;
    const PairLayout& layout = *source_.layout;
    std::vector<bool> reduced(rules.size(), false);
    bool any = false;
    for (size_t r = 0; r < rules.size(); ++r) {
      reduced[r] = rules[r].sets.size() == 1 && rules[r].sets[0].size() > 1;
      any = any || reduced[r];
    }
    if (!any) return;
    reduced_ = reduced;

    std::vector<size_t> residual;
    for (size_t r = 0; r < rules.size(); ++r)
      if (!reduced[r])
        residual.insert(residual.end(), rules[r].old_features.begin(), rules[r].old_features.end());
    std::sort(residual.begin(), residual.end());
    std::vector<uint64_t> compact_stride(layout.sizes.size(), 0);
    uint64_t compact_count = 1;
    for (size_t i = residual.size(); i-- > 0;) {
      compact_stride[residual[i]] = compact_count;
      compact_count *= layout.sizes[residual[i]];
    }
    // Re-express the residual rules' offsets in the compact index.
    compact_sets_.resize(rules.size());
    for (size_t r = 0; r < rules.size(); ++r) {
      if (reduced[r]) continue;
      compact_sets_[r].reserve(rules[r].sets.size());
      for (const auto& set : rules[r].sets) {
        std::vector<uint64_t> compact;
        compact.reserve(set.size());
        for (uint64_t offset : set) {
          uint64_t c = 0;
          for (size_t f : rules[r].old_features)
            c += offset / layout.strides[f] % layout.sizes[f] * compact_stride[f];
          compact.push_back(c);
        }
        compact_sets_[r].push_back(std::move(compact));
      }
    }
    // The reduced rules' joint offsets: the product of their sets.
    std::vector<const std::vector<uint64_t>*> fixed_sets;
    for (size_t r = 0; r < rules.size(); ++r)
      if (reduced[r]) fixed_sets.push_back(&rules[r].sets[0]);
    std::vector<uint64_t> fixed;
    for_each_offset(fixed_sets, [&](uint64_t offset) { fixed.push_back(offset); });

    min_table_.resize(compact_count);
    max_table_.resize(compact_count);
    const double* q = source_.q.data();
    tbb::parallel_for(tbb::blocked_range<uint64_t>(0, compact_count, 256),
                      [&](const tbb::blocked_range<uint64_t>& range) {
                        for (uint64_t c = range.begin(); c != range.end(); ++c) {
                          uint64_t base = 0, rest = c;
                          for (size_t i = residual.size(); i-- > 0;) {
                            const size_t f = residual[i];
                            base += rest % layout.sizes[f] * layout.strides[f];
                            rest /= layout.sizes[f];
                          }
                          double lo = q[base + fixed[0]], hi = lo;
                          for (size_t k = 1; k < fixed.size(); ++k) {
                            const double v = q[base + fixed[k]];
                            lo = total_min(lo, v);
                            hi = total_max(hi, v);
                          }
                          min_table_[c] = lo;
                          max_table_[c] = hi;
                        }
                      });
  }

  const EngineSource& source_;
  const PairLayout& target_;
  std::vector<uint64_t> radix_;
  bool projection_keys_ = false;
  bool direct_ = false;
  uint64_t key_count_ = 1;
  std::vector<size_t> key_features_;   // projection keys only
  std::vector<uint64_t> key_strides_;  // per target feature; projection keys only
  std::unique_ptr<Memo<SourceInterval>> memo_;
  // Reduction (empty when no rule is folded).
  std::vector<bool> reduced_;
  std::vector<std::vector<std::vector<uint64_t>>> compact_sets_;
  std::vector<double> min_table_, max_table_;
};

// The memo of mean/median estimates, keyed by the tuple of the sources' keys (a source that
// does not cover the pair contributes its key_count as a sentinel).
class ValueMemo {
 public:
  ValueMemo(std::span<const std::unique_ptr<SourcePlan>> plans, uint64_t dense_limit) {
    uint64_t product = 1;
    for (size_t s = plans.size(); s-- > 0;) {
      radix_.insert(radix_.begin(), product);
      product = saturating_product(product, plans[s]->key_count() + 1);
    }
    packed_ = product <= kMaxKeySpace;
    if (packed_) packed_memo_ = std::make_unique<Memo<double>>(product, dense_limit);
  }

  template <class F>
  double get(std::span<const uint64_t> tuple, F&& compute) {
    if (packed_) {
      uint64_t key = 0;
      for (size_t s = 0; s < tuple.size(); ++s) key += tuple[s] * radix_[s];
      return packed_memo_->get(key, compute);
    }
    std::string bytes(reinterpret_cast<const char*>(tuple.data()), tuple.size_bytes());
    return unpacked_memo_.get(bytes, compute);
  }

 private:
  std::vector<uint64_t> radix_;
  bool packed_ = true;
  std::unique_ptr<Memo<double>> packed_memo_;
  ShardedMemo<std::string, double> unpacked_memo_;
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

// A projection maintained by the odometer: one per rule (set-id keys) or one per source
// (projection keys, set_of_projection == nullptr).
struct Slot {
  const uint32_t* set_of_projection = nullptr;
  uint64_t radix = 0;         // weight in the source's key
  uint64_t packed_radix = 0;  // weight in the packed tuple of all sources' keys
  uint64_t value(uint64_t projection) const {
    return set_of_projection ? set_of_projection[projection] : projection;
  }
};

// Per target feature, the (slot, weight) pairs its digit moves.
using Moves = std::vector<std::vector<std::pair<size_t, uint64_t>>>;

// Calls on_pair(pair, projections) for pair = begin..end-1, keeping every slot's projection
// up to date with an odometer over the target digits (the last feature fastest).
template <class OnPair>
void walk_pairs(const PairLayout& target, const Moves& moves, uint64_t begin, uint64_t end,
                std::vector<uint64_t>& digits, std::vector<uint64_t>& projection,
                OnPair&& on_pair) {
  const size_t feature_count = target.sizes.size();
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

// The whole result of a pair, memoized per packed tuple of the sources' keys.
struct PairResult {
  double q = 0;
  FusedInterval fused;
  uint32_t covering_mask = 0;  // bit s: source s covers the pair
};

constexpr size_t kMaxPackedSources = 32;

// A small direct-mapped cache owned by one task, in front of a hashed memo: neighbouring pairs
// mostly share their tuples, so most lookups avoid the memo's locks.
class LocalPairCache {
 public:
  template <class F>
  PairResult get(uint64_t key, F&& fetch) {
    Entry& entry = entries_[MixHash{}(key) & (kEntries - 1)];
    if (entry.key != key) {
      entry.key = key;
      entry.result = fetch();
    }
    return entry.result;
  }

 private:
  static constexpr size_t kEntries = 1024;
  struct Entry {
    uint64_t key = ~uint64_t{0};  // never a packed tuple (those are <= 2^62)
    PairResult result;
  };
  std::vector<Entry> entries_ = std::vector<Entry>(kEntries);
};

void write(const EngineOutput& output, uint64_t pair, double q, const FusedInterval& fused) {
  if (output.q) output.q[pair] = q;
  if (output.lo) output.lo[pair] = fused.lo;
  if (output.hi) output.hi[pair] = fused.hi;
  if (output.sources) output.sources[pair] = fused.sources;
}

}  // namespace

TransferStats run_engine(const PairLayout& target, std::span<const EngineSource> sources,
                         const TransferOptions& options, const EngineOutput& output,
                         const EngineTuning& tuning) {
  assert(tuning.block_pairs > 0);
  const size_t source_count = sources.size();
  const size_t feature_count = target.sizes.size();
  const uint64_t pair_count = target.pair_count;
  const uint64_t block_count = (pair_count + tuning.block_pairs - 1) / tuning.block_pairs;
  const bool from_interval = estimate_from_interval_only(options.estimate);

  std::vector<BlockStats> block_stats(block_count);
  std::vector<uint64_t> block_covered_by(block_count * source_count, 0);

  tbb::task_arena arena(options.threads > 0 ? options.threads : tbb::task_arena::automatic);
  arena.execute([&] {
    std::vector<std::unique_ptr<SourcePlan>> plans;
    for (const EngineSource& source : sources)
      plans.push_back(std::make_unique<SourcePlan>(source, target, tuning));

    // The packed tuple: mixed radix over the sources' key counts, the last source fastest.
    std::vector<uint64_t> tuple_radix(source_count, 1);
    uint64_t tuple_count = 1;
    for (size_t s = source_count; s-- > 0;) {
      tuple_radix[s] = tuple_count;
      tuple_count = saturating_product(tuple_count, plans[s]->key_count());
    }
    // Whole-pair memo by the packed tuple, unless the tuples are nearly as many as the pairs
    // (then it would be a hashed memo that is hardly ever hit: fuse per pair instead).
    const uint64_t pair_dense_limit =
        std::min(tuning.dense_memo_limit, std::max<uint64_t>(pair_count, 4096));
    bool all_direct = true;
    for (const auto& plan : plans) all_direct = all_direct && plan->direct();
    const bool tuples_repeat =
        tuple_count <= pair_dense_limit || tuple_count * tuning.memo_min_reuse < pair_count;
    const bool packed = tuning.memoize_pairs && tuple_count <= kMaxKeySpace &&
                        source_count <= kMaxPackedSources && (tuples_repeat || !all_direct);

    std::vector<Slot> slots;
    std::vector<size_t> first_slot(source_count + 1, 0);
    Moves moves(feature_count);
    for (size_t s = 0; s < source_count; ++s) {
      first_slot[s] = slots.size();
      if (plans[s]->projection_keys()) {
        for (size_t f = 0; f < feature_count; ++f)
          if (plans[s]->key_strides()[f] != 0)
            moves[f].emplace_back(slots.size(), plans[s]->key_strides()[f]);
        slots.push_back(Slot{nullptr, 1, tuple_radix[s]});
        continue;
      }
      for (size_t r = 0; r < sources[s].rules.size(); ++r) {
        const RuleValueSets& rule = sources[s].rules[r];
        for (size_t i = 0; i < rule.new_features.size(); ++i)
          moves[rule.new_features[i]].emplace_back(slots.size(), rule.projection_strides[i]);
        slots.push_back(Slot{rule.set_of_projection.data(), plans[s]->radix(r),
                             plans[s]->radix(r) * tuple_radix[s]});
      }
    }
    first_slot[source_count] = slots.size();

    // The fused interval and estimate of one combination of the sources' keys (eq. 12-16, 19-21).
    auto compute_pair = [&](std::span<const uint64_t> keys, std::span<SourceInterval> intervals,
                            std::vector<double>& values) {
      PairResult result;
      for (size_t s = 0; s < source_count; ++s) {
        intervals[s] = plans[s]->interval(keys[s]);
        if (intervals[s].covers() && s < kMaxPackedSources)
          result.covering_mask |= uint32_t{1} << s;
      }
      result.fused = fuse(intervals, options.fuse, options.on_conflict);
      result.q = options.default_value;
      if (result.fused.sources == 0) return result;
      if (from_interval) {
        result.q = estimate_from_interval(options.estimate, result.fused.lo, result.fused.hi);
      } else {
        values.clear();
        for (size_t s = 0; s < source_count; ++s)
          if (intervals[s].covers()) plans[s]->append_values(keys[s], values);
        result.q = estimate_from_values(options.estimate, values, result.fused.lo, result.fused.hi);
      }
      return result;
    };

    std::unique_ptr<Memo<PairResult>> pair_memo;
    // Dense only when the key space is not much larger than what the pairs can realize.
    if (packed) pair_memo = std::make_unique<Memo<PairResult>>(tuple_count, pair_dense_limit);
    std::unique_ptr<ValueMemo> value_memo;
    if (!packed && !from_interval && !all_direct)
      value_memo = std::make_unique<ValueMemo>(plans, tuning.dense_memo_limit);

    std::atomic<uint64_t> blocks_done{0};
    std::mutex progress_mutex;
    double last_reported = 0;

    tbb::parallel_for(
        tbb::blocked_range<uint64_t>(0, block_count, 1),
        [&](const tbb::blocked_range<uint64_t>& range) {
          std::vector<uint64_t> digits(feature_count);
          std::vector<uint64_t> projection(slots.size());
          std::vector<uint64_t> keys(source_count);
          std::vector<uint64_t> tuple(source_count);
          std::vector<SourceInterval> intervals(source_count);
          std::vector<double> values;
          std::unique_ptr<LocalPairCache> local_cache;  // hashed memo only
          if (packed && !pair_memo->dense()) local_cache = std::make_unique<LocalPairCache>();
          for (uint64_t block = range.begin(); block != range.end(); ++block) {
            const uint64_t begin = block * tuning.block_pairs;
            const uint64_t end = std::min(pair_count, begin + tuning.block_pairs);
            BlockStats stats;
            uint64_t* covered_by = &block_covered_by[block * source_count];
            if (packed) {
              // One memo lookup per pair: the packed tuple of the sources' keys.
              walk_pairs(target, moves, begin, end, digits, projection,
                         [&](uint64_t pair, const uint64_t* proj) {
                           uint64_t tuple_key = 0;
                           for (size_t k = 0; k < slots.size(); ++k)
                             tuple_key += slots[k].value(proj[k]) * slots[k].packed_radix;
                           auto fetch = [&] {
                             return pair_memo->get(tuple_key, [&] {
                               for (size_t s = 0; s < source_count; ++s)
                                 keys[s] = tuple_key / tuple_radix[s] % plans[s]->key_count();
                               return compute_pair(keys, intervals, values);
                             });
                           };
                           const PairResult result =
                               local_cache ? local_cache->get(tuple_key, fetch) : fetch();
                           write(output, pair, result.q, result.fused);
                           if (result.fused.sources == 0) return;
                           stats.add(result.fused);
                           for (uint32_t mask = result.covering_mask; mask != 0; mask &= mask - 1)
                             ++covered_by[std::countr_zero(mask)];
                         });
            } else {
              // The general path: each source's interval by its key, fused per pair.
              walk_pairs(
                  target, moves, begin, end, digits, projection,
                  [&](uint64_t pair, const uint64_t* proj) {
                    for (size_t s = 0; s < source_count; ++s) {
                      uint64_t key = 0;
                      for (size_t k = first_slot[s]; k != first_slot[s + 1]; ++k)
                        key += slots[k].value(proj[k]) * slots[k].radix;
                      keys[s] = key;
                      intervals[s] = plans[s]->interval(key);
                    }
                    const FusedInterval fused = fuse(intervals, options.fuse, options.on_conflict);
                    double q = options.default_value;
                    if (fused.sources > 0) {
                      if (from_interval) {
                        q = estimate_from_interval(options.estimate, fused.lo, fused.hi);
                      } else {
                        for (size_t s = 0; s < source_count; ++s)
                          tuple[s] = intervals[s].covers() ? keys[s] : plans[s]->key_count();
                        q = value_memo
                                ? value_memo->get(
                                      tuple,
                                      [&] { return compute_pair(keys, intervals, values).q; })
                                : compute_pair(keys, intervals, values).q;
                      }
                      stats.add(fused);
                      for (size_t s = 0; s < source_count; ++s)
                        covered_by[s] += intervals[s].covers() ? 1 : 0;
                    }
                    write(output, pair, q, fused);
                  });
            }
            block_stats[block] = stats;

            const uint64_t done = blocks_done.fetch_add(1, std::memory_order_relaxed) + 1;
            if (options.progress && progress_mutex.try_lock()) {
              const double fraction = double(done) / double(block_count);
              if (fraction - last_reported >= 0.01 && done < block_count) {
                last_reported = fraction;
                options.progress("compute", fraction);
              }
              progress_mutex.unlock();
            }
          }
        });
  });

  TransferStats stats;
  stats.pairs = pair_count;
  stats.covered_by_source.assign(source_count, 0);
  double uncertainty_sum = 0;
  for (uint64_t block = 0; block < block_count; ++block) {
    const BlockStats& b = block_stats[block];
    stats.covered += b.covered;
    stats.conflicts += b.conflicts;
    uncertainty_sum += b.uncertainty_sum;
    if (b.uncertainty_max > stats.uncertainty_max) stats.uncertainty_max = b.uncertainty_max;
    for (size_t s = 0; s < source_count; ++s)
      stats.covered_by_source[s] += block_covered_by[block * source_count + s];
  }
  stats.uncertainty_mean = stats.covered > 0 ? uncertainty_sum / double(stats.covered) : 0.0;
  if (options.progress) options.progress("compute", 1.0);
  return stats;
}

}  // namespace qmigrate::detail
