// The engine core on hand-built value sets (no parser involved), against the brute-force
// reference of reference.h: bit-identical on random cases, every fusion, conflict policy and
// estimate, every internal path (interval tables and per-pair intervals, the mean/median memo
// by key tuple and by projection and none, reduction by blocks, by gather and off, set-id and
// projection keys, block sizes, 1 and 2 threads).
#include <gtest/gtest.h>
#include <rapidcheck/gtest.h>

#include <algorithm>
#include <map>
#include <numeric>
#include <random>

#include "reference.h"
#include "transfer/engine.h"
#include "transfer/fusion.h"
#include "transfer/numeric.h"

namespace qmigrate {
namespace {

using detail::EngineSource;
using detail::EngineTuning;
using detail::PairLayout;
using detail::RuleValueSets;
using test::full_range;

struct HandSource {
  PairLayout layout;
  std::vector<RuleValueSets> rules;
  std::vector<double> q;
};

struct HandCase {
  PairLayout target;
  std::vector<HandSource> sources;
};

std::vector<uint64_t> digits_of(const PairLayout& layout, uint64_t pair) {
  std::vector<uint64_t> digits(layout.sizes.size());
  for (size_t f = 0; f < digits.size(); ++f) digits[f] = pair / layout.strides[f] % layout.sizes[f];
  return digits;
}

// Every offset of a rule's old tuples, ascending.
std::vector<uint64_t> all_tuples(const PairLayout& layout, const std::vector<size_t>& features) {
  std::vector<uint64_t> offsets{0};
  for (size_t f : features) {
    std::vector<uint64_t> next;
    for (uint64_t base : offsets)
      for (uint64_t d = 0; d < layout.sizes[f]; ++d) next.push_back(base + d * layout.strides[f]);
    offsets = std::move(next);
  }
  std::sort(offsets.begin(), offsets.end());
  return offsets;
}

rc::Gen<double> gen_q_value() {
  return rc::gen::oneOf(
      rc::gen::element(0.0, -0.0, 1.0, -1.0, 2.5, -3.75, 1e-300),
      rc::gen::map(full_range(-400, 400), [](int v) { return v / 8.0; }),
      rc::gen::map(full_range(-1000000, 1000000), [](int v) { return v * 1.000000123456789; }),
      rc::gen::element(1.5e308, -1.5e308, 1.7976931348623157e308));
}

rc::Gen<HandCase> gen_hand_case(int max_sources) {
  return rc::gen::exec([max_sources] {
    HandCase c;
    const auto target_sizes =
        *rc::gen::container<std::vector<uint64_t>>(*full_range(1, 4), full_range<uint64_t>(1, 5));
    c.target = PairLayout::mixed_radix(target_sizes);
    const int source_count = *full_range(1, max_sources + 1);
    for (int s = 0; s < source_count; ++s) {
      HandSource source;
      const auto sizes =
          *rc::gen::container<std::vector<uint64_t>>(*full_range(1, 4), full_range<uint64_t>(1, 5));
      source.layout = PairLayout::mixed_radix(sizes);
      // Partition the source features into rules (a rule label per feature).
      const int rule_count = *full_range(1, int(sizes.size()) + 1);
      std::vector<std::vector<size_t>> groups(static_cast<size_t>(rule_count));
      for (size_t f = 0; f < sizes.size(); ++f) {
        const size_t group = f < groups.size() ? f : size_t(*full_range(0, rule_count));
        groups[group].push_back(f);
      }
      for (auto& old_features : groups) {
        std::sort(old_features.begin(), old_features.end());
        RuleValueSets rule;
        rule.old_features = old_features;
        const std::vector<uint64_t> domain = all_tuples(source.layout, old_features);
        const int mode =
            *full_range(0, 4);  // 0 any, 1 random sets, 2 one-to-one-like, 3 fixed subset
        if (mode == 1 || mode == 2) {
          for (size_t f = 0; f < target_sizes.size(); ++f)
            if (*full_range(0, 2)) rule.new_features.push_back(f);
        }
        rule.kind = mode == 0 ? Relation::RuleKind::kAny : Relation::RuleKind::kWhere;
        rule.projection_strides.assign(rule.new_features.size(), 1);
        rule.projection_count = 1;
        for (size_t i = rule.new_features.size(); i-- > 0;) {
          rule.projection_strides[i] = rule.projection_count;
          rule.projection_count *= target_sizes[rule.new_features[i]];
        }
        std::map<std::vector<uint64_t>, uint32_t> set_ids;
        const auto fixed_subset =
            *rc::gen::container<std::vector<bool>>(domain.size(), rc::gen::arbitrary<bool>());
        for (uint64_t p = 0; p < rule.projection_count; ++p) {
          std::vector<uint64_t> set;
          if (mode == 0) {
            set = domain;
          } else if (mode == 1) {
            const int density = *full_range(0, 4);  // 0: empty, 3: everything
            for (uint64_t offset : domain)
              if (density == 3 || (density > 0 && *full_range(0, 3) < density))
                set.push_back(offset);
          } else if (mode == 2) {
            if (p < domain.size() + 1 && p != domain.size()) set.push_back(domain[p]);
          } else {
            for (size_t i = 0; i < domain.size(); ++i)
              if (fixed_subset[i]) set.push_back(domain[i]);
          }
          auto [it, inserted] = set_ids.emplace(set, uint32_t(rule.sets.size()));
          if (inserted) rule.sets.push_back(set);
          rule.set_of_projection.push_back(it->second);
        }
        source.rules.push_back(std::move(rule));
      }
      source.q = *rc::gen::container<std::vector<double>>(source.layout.pair_count, gen_q_value());
      c.sources.push_back(std::move(source));
    }
    return c;
  });
}

// images[s][t] by the definition: every source pair whose every rule's tuple is in that rule's
// set for t's projection.
std::vector<std::vector<std::vector<uint64_t>>> brute_force_images(const HandCase& c) {
  std::vector<std::vector<std::vector<uint64_t>>> images(c.sources.size());
  for (size_t s = 0; s < c.sources.size(); ++s) {
    const HandSource& source = c.sources[s];
    images[s].resize(c.target.pair_count);
    for (uint64_t t = 0; t < c.target.pair_count; ++t) {
      const auto new_digits = digits_of(c.target, t);
      for (uint64_t j = 0; j < source.layout.pair_count; ++j) {
        const auto old_digits = digits_of(source.layout, j);
        bool accepted = true;
        for (const auto& rule : source.rules) {
          uint64_t offset = 0;
          for (size_t f : rule.old_features) offset += old_digits[f] * source.layout.strides[f];
          const auto& set =
              rule.sets[rule.set_of_projection[rule.projection_of(new_digits.data())]];
          if (!std::binary_search(set.begin(), set.end(), offset)) accepted = false;
        }
        if (accepted) images[s][t].push_back(j);
      }
    }
  }
  return images;
}

struct EngineRun {
  std::vector<double> q, lo, hi;
  std::vector<uint32_t> sources;
  TransferStats stats;
  bool exact = false;  // exact-only output: the q-only pass stood (lo, hi, sources filled in)
};

// Runs the engine into fresh arrays; with `exact_only`, through the exact-only output, whose
// compact result is then expanded (lo = hi = q, sources = the source count) for comparison.
EngineRun run(const HandCase& c, const TransferOptions& options, const EngineTuning& tuning,
              bool exact_only = false) {
  std::vector<EngineSource> sources;
  for (const auto& s : c.sources) sources.push_back(EngineSource{s.rules, s.q, &s.layout});
  EngineRun out;
  const uint64_t n = c.target.pair_count;
  out.q.assign(n, 123.0);
  const auto full = [&] {
    out.lo.assign(n, 123.0);
    out.hi.assign(n, 123.0);
    out.sources.assign(n, 99);
    return detail::EngineOutput{
        out.q.data(), out.lo.data(), out.hi.data(), out.sources.data(), 0, {}};
  };
  if (!exact_only) {
    out.stats = detail::run_engine(c.target, sources, options, full(), tuning);
    return out;
  }
  out.stats = detail::run_engine(
      c.target, sources, options,
      detail::EngineOutput{out.q.data(), nullptr, nullptr, nullptr, 0, full}, tuning, &out.exact);
  if (out.exact) {
    RC_ASSERT(out.lo.empty());  // widen() was not called
    out.lo = out.q;
    out.hi = out.q;
    out.sources.assign(n, uint32_t(c.sources.size()));
  }
  return out;
}

// Whether every set of every rule has at most one tuple (the exact-only pass is tried).
bool single_tuple_sets(const HandCase& c) {
  for (const auto& s : c.sources)
    for (const auto& rule : s.rules)
      for (const auto& set : rule.sets)
        if (set.size() > 1) return false;
  return true;
}

// The exact-only output equals the full one, and is taken exactly when the result is exact
// and every image has at most one tuple.
void check_exact_only(const HandCase& c, const TransferOptions& options, const EngineTuning& tuning,
                      const test::RefResult& want, bool exact_mean);

bool close(double a, double b) {
  return test::same_bits(a, b) || std::fabs(a - b) <= 1e-12 * std::max(std::fabs(a), std::fabs(b));
}

void expect_equal(const EngineRun& got, const test::RefResult& want, const std::string& what,
                  bool exact_mean) {
  RC_ASSERT(test::first_difference(got.q, want.q) == -1);
  RC_ASSERT(test::first_difference(got.lo, want.lo) == -1);
  RC_ASSERT(test::first_difference(got.hi, want.hi) == -1);
  RC_ASSERT(got.sources == want.sources);
  RC_ASSERT(got.stats.pairs == want.stats.pairs);
  RC_ASSERT(got.stats.covered == want.stats.covered);
  RC_ASSERT(got.stats.conflicts == want.stats.conflicts);
  RC_ASSERT(got.stats.covered_by_source == want.stats.covered_by_source);
  RC_ASSERT(test::same_bits(got.stats.uncertainty_max, want.stats.uncertainty_max));
  if (exact_mean) {
    RC_ASSERT(test::same_bits(got.stats.uncertainty_mean, want.stats.uncertainty_mean));
  } else {
    RC_ASSERT(close(got.stats.uncertainty_mean, want.stats.uncertainty_mean));
  }
  (void)what;
}

void check_exact_only(const HandCase& c, const TransferOptions& options, const EngineTuning& tuning,
                      const test::RefResult& want, bool exact_mean) {
  const EngineRun got = run(c, options, tuning, true);
  expect_equal(got, want, "exact-only", exact_mean);
  const bool exact = test::is_exact(want, c.sources.size());
  RC_ASSERT(got.exact == (exact && single_tuple_sets(c)));
  RC_CLASSIFY(got.exact, "exact-only output stood");
}

// The engine run window by window (EngineStream), windows of random whole numbers of blocks in
// random order, each into its own buffer, an exact window's lo, hi and sources filled in from q
// and its source count: the same arrays and statistics as one run, and a window is exact
// exactly when its pairs are exact and every image has at most one tuple.
void check_stream(const HandCase& c, const TransferOptions& options, const EngineTuning& tuning,
                  const test::RefResult& want, bool exact_mean) {
  std::vector<EngineSource> sources;
  for (const auto& s : c.sources) sources.push_back(EngineSource{s.rules, s.q, &s.layout});
  const uint64_t n = c.target.pair_count;
  const uint64_t blocks = (n + tuning.block_pairs - 1) / tuning.block_pairs;
  std::vector<std::pair<uint64_t, uint64_t>> windows;  // first, count
  for (uint64_t block = 0; block < blocks;) {
    const uint64_t take = std::min(blocks - block, *full_range<uint64_t>(1, 4));
    const uint64_t first = block * tuning.block_pairs;
    windows.emplace_back(first, std::min(n, first + take * tuning.block_pairs) - first);
    block += take;
  }
  std::vector<size_t> order(windows.size());
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), std::mt19937(*rc::gen::arbitrary<uint32_t>()));
  EngineRun got;
  got.q.assign(n, 123.0);
  got.lo.assign(n, 123.0);
  got.hi.assign(n, 123.0);
  got.sources.assign(n, 99);
  detail::EngineStream stream(c.target, sources, options, tuning);
  bool some_exact = false, some_inexact = false;
  for (size_t w : order) {
    const auto [first, count] = windows[w];
    std::vector<double> q(count, 321.0), lo(count, 321.0), hi(count, 321.0);
    std::vector<uint32_t> counts(count, 77);
    const auto full = [&] {
      return detail::EngineOutput{q.data(), lo.data(), hi.data(), counts.data(), 0, {}};
    };
    const uint32_t exact = stream.fill(
        first, count, detail::EngineOutput{q.data(), nullptr, nullptr, nullptr, 0, full});
    bool window_exact = single_tuple_sets(c);
    for (uint64_t i = 0; i < count; ++i) {
      const uint64_t t = first + i;
      window_exact = window_exact && want.sources[t] == c.sources.size() &&
                     test::same_bits(want.lo[t], want.q[t]) &&
                     test::same_bits(want.hi[t], want.q[t]);
    }
    RC_ASSERT((exact != 0) == window_exact);
    (exact != 0 ? some_exact : some_inexact) = true;
    for (uint64_t i = 0; i < count; ++i) {
      got.q[first + i] = q[i];
      got.lo[first + i] = exact ? q[i] : lo[i];
      got.hi[first + i] = exact ? q[i] : hi[i];
      got.sources[first + i] = exact ? exact : counts[i];
    }
  }
  got.stats = stream.stats();
  expect_equal(got, want, "stream", exact_mean);
  RC_CLASSIFY(some_exact && some_inexact, "exact and inexact windows");
}

rc::Gen<EngineTuning> gen_tuning() {
  return rc::gen::exec([] {
    EngineTuning tuning;
    // 0: every key space tabulated; 1 << 30: every interval and estimate computed per pair.
    tuning.min_reuse = *rc::gen::element<uint64_t>(0, 1, 4, uint64_t{1} << 30);
    tuning.block_pairs = *rc::gen::element<uint64_t>(1, 3, 7, 64, uint64_t{1} << 14);
    tuning.max_row_pairs = *rc::gen::element<uint64_t>(0, 4, 6, 16, uint64_t{1} << 12);
    tuning.reduce_fixed_rules = *rc::gen::arbitrary<bool>();
    tuning.block_reduction = *rc::gen::arbitrary<bool>();
    tuning.force_keyed_fold = *rc::gen::arbitrary<bool>();
    // 0: no rule folded by set id; 1: one at most; 2: a fold of a fold.
    tuning.max_keyed_folds = *rc::gen::element<size_t>(0, 1, 2, SIZE_MAX);
    tuning.fold_tile = *rc::gen::element<uint64_t>(1, 3, 256);
    // 0: every fold into tables; 2: per pair where there are two fixed tuples (`any` over a
    // feature of two values); 1 << 30: per pair wherever the other sets are single tuples.
    tuning.max_fold_per_pair = *rc::gen::element<uint64_t>(0, 2, 8, uint64_t{1} << 30);
    tuning.force_projection_keys = *rc::gen::arbitrary<bool>();
    tuning.force_projection_value_keys = *rc::gen::arbitrary<bool>();
    tuning.max_holes_per_block = *rc::gen::element<uint64_t>(0, 1, 2, 1024);
    return tuning;
  });
}

RC_GTEST_PROP(EngineCore, EqualsBruteForceBitForBit, ()) {
  const HandCase c = *gen_hand_case(3);
  const EngineTuning tuning = *gen_tuning();
  const double default_value = *rc::gen::element(0.0, -0.0, -7.5, 42.0);
  const auto images = brute_force_images(c);
  std::vector<std::vector<double>> values;
  for (const auto& s : c.sources) values.push_back(s.q);
  for (TransferOptions options : test::all_option_combinations(default_value)) {
    const test::RefResult want =
        test::reference_transfer(images, values, c.target.pair_count, options);
    for (int threads : {1, 2}) {
      options.threads = threads;
      const EngineRun got = run(c, options, tuning);
      expect_equal(got, want, "", tuning.block_pairs >= c.target.pair_count);
      check_exact_only(c, options, tuning, want, tuning.block_pairs >= c.target.pair_count);
      check_stream(c, options, tuning, want, tuning.block_pairs >= c.target.pair_count);
      // The estimate lies in the fused interval.
      for (size_t t = 0; t < got.q.size(); ++t)
        if (got.sources[t] > 0) RC_ASSERT(got.lo[t] <= got.q[t] && got.q[t] <= got.hi[t]);
    }
  }
}

// A rule reading new feature `feature` of `target` whose set for value v is set_of(v).
template <class SetOf>
RuleValueSets one_feature_rule(const PairLayout& target, size_t feature, size_t old_feature,
                               SetOf&& set_of) {
  RuleValueSets rule;
  rule.kind = Relation::RuleKind::kWhere;
  rule.new_features = {feature};
  rule.old_features = {old_feature};
  rule.projection_strides = {1};
  rule.projection_count = target.sizes[feature];
  std::map<std::vector<uint64_t>, uint32_t> ids;
  for (uint64_t v = 0; v < rule.projection_count; ++v) {
    std::vector<uint64_t> set = set_of(v);
    auto [it, inserted] = ids.emplace(set, uint32_t(rule.sets.size()));
    if (inserted) rule.sets.push_back(std::move(set));
    rule.set_of_projection.push_back(it->second);
  }
  return rule;
}

// {digit_of(v) * stride}, or empty when digit_of(v) < 0.
RuleValueSets mapping_rule(const PairLayout& target, size_t feature, size_t old_feature,
                           uint64_t stride, const std::vector<int>& digit_of) {
  return one_feature_rule(target, feature, old_feature, [&](uint64_t v) {
    const int d = digit_of[v];
    return d < 0 ? std::vector<uint64_t>{} : std::vector<uint64_t>{uint64_t(d) * stride};
  });
}

// {2v, 2v + 1} (those below old_size) times `stride`: a coarser new sensor,
// `old.a / 2 == new.a2`, two tuples per image.
RuleValueSets coarsening_rule(const PairLayout& target, size_t feature, size_t old_feature,
                              uint64_t stride, uint64_t old_size) {
  return one_feature_rule(target, feature, old_feature, [&](uint64_t v) {
    std::vector<uint64_t> set;
    for (uint64_t d = 2 * v; d < std::min(2 * v + 2, old_size); ++d) set.push_back(d * stride);
    return set;
  });
}

// {d * stride, ..., (d + width - 1) * stride} for d = v_c + v_a % 3 at the projection (v_a, v_c)
// of new features a and c (a before c), those below old_size: a rule that reads features on
// both sides of the rows' split (`old.c >= new.c + new.a % 3 && old.c < new.c + new.a % 3 +
// width`).
RuleValueSets straddling_rule(const PairLayout& target, size_t a, size_t c, size_t old_feature,
                              uint64_t stride, uint64_t old_size, uint64_t width) {
  RuleValueSets rule;
  rule.kind = Relation::RuleKind::kWhere;
  rule.new_features = {a, c};
  rule.old_features = {old_feature};
  rule.projection_strides = {target.sizes[c], 1};
  rule.projection_count = target.sizes[a] * target.sizes[c];
  std::map<std::vector<uint64_t>, uint32_t> ids;
  for (uint64_t p = 0; p < rule.projection_count; ++p) {
    const uint64_t d = p % target.sizes[c] + p / target.sizes[c] % 3;
    std::vector<uint64_t> set;
    for (uint64_t v = d; v < std::min(d + width, old_size); ++v) set.push_back(v * stride);
    auto [it, inserted] = ids.emplace(set, uint32_t(rule.sets.size()));
    if (inserted) rule.sets.push_back(std::move(set));
    rule.set_of_projection.push_back(it->second);
  }
  return rule;
}

// The shapes of the benchmarks, small enough for the brute force: a finer sensor
// (old.a == new.a2 / 2) or a coarser one (old.a / 2 == new.a2, also on the last feature), a
// broadcast feature (read by no rule), an `any` feature in the middle of the old layout (reduced
// as whole axes), `same` features with many values (many keys) and some unmatched (uncovered
// pairs), and a last feature read together with the first (`old.c == new.c + new.a % 3`, or a
// window of two there: rows whose split it straddles), on 1-3 sources; Q-values from a small
// pool with both zeros, so that extremes tie and sources conflict.
// points: one source whose images are single tuples (no `any`, no coarsening, no window), the
// exact-only pass's gather. straddle: the last feature is always read with the first.
rc::Gen<HandCase> gen_benchmark_shaped_case(bool points = false, bool straddle = false) {
  return rc::gen::exec([points, straddle] {
    const uint64_t a = *full_range<uint64_t>(1, 5), b = *full_range<uint64_t>(1, 25);
    const uint64_t x = *full_range<uint64_t>(1, 4), c = *full_range<uint64_t>(1, 4);
    HandCase hand;
    hand.target = PairLayout::mixed_radix({2 * a, b, x, c});
    const int source_count = points ? 1 : *full_range(1, 4);
    for (int s = 0; s < source_count; ++s) {
      HandSource source;
      // 1: no `any` feature
      const uint64_t d = points ? 1 : *rc::gen::element<uint64_t>(1, 2, 3);
      // The old sizes of a and c: finer (4a, or 2c - 1 for a last, partial pair) when coarsened.
      const bool coarse_a = !points && *full_range(0, 3) == 0;
      const bool coarse_c = !points && !straddle && *full_range(0, 3) == 0;
      // c read with a (`old.c == new.c + new.a % 3`), over an old c of up to two more values.
      const bool straddle_c = straddle || (!coarse_c && *full_range(0, 3) == 0);
      const uint64_t old_a = coarse_a ? 4 * a : a;
      const uint64_t old_c = coarse_c     ? 2 * c - c % 2
                             : straddle_c ? c + *full_range<uint64_t>(0, 3)
                                          : c;
      source.layout = d > 1 ? PairLayout::mixed_radix({old_a, b, d, old_c})
                            : PairLayout::mixed_radix({old_a, b, old_c});
      const size_t c_feature = d > 1 ? 3 : 2;
      std::vector<int> refine(2 * a), same_b(b), same_c(c);
      for (uint64_t v = 0; v < 2 * a; ++v) refine[v] = int(v / 2);
      // Unmatched values of b: uncovered pairs in some rows, or none.
      const int unmatched = *rc::gen::element(8, 1000);
      for (uint64_t v = 0; v < b; ++v) same_b[v] = *full_range(0, unmatched) == 0 ? -1 : int(v);
      for (uint64_t v = 0; v < c; ++v) same_c[v] = int(v);
      source.rules.push_back(
          coarse_a ? coarsening_rule(hand.target, 0, 0, source.layout.strides[0], old_a)
                   : mapping_rule(hand.target, 0, 0, source.layout.strides[0], refine));
      source.rules.push_back(mapping_rule(hand.target, 1, 1, source.layout.strides[1], same_b));
      if (d > 1) {
        RuleValueSets any;
        any.old_features = {2};
        any.sets = {all_tuples(source.layout, {2})};
        any.set_of_projection = {0};
        source.rules.push_back(any);
      }
      const uint64_t c_stride = source.layout.strides[c_feature];
      source.rules.push_back(coarse_c ? coarsening_rule(hand.target, 3, c_feature, c_stride, old_c)
                             : straddle_c
                                 ? straddling_rule(hand.target, 0, 3, c_feature, c_stride, old_c,
                                                   points ? 1 : *full_range<uint64_t>(1, 3))
                                 : mapping_rule(hand.target, 3, c_feature, c_stride, same_c));
      source.q = *rc::gen::container<std::vector<double>>(
          source.layout.pair_count,
          rc::gen::oneOf(rc::gen::element(0.0, -0.0, 1.0, -1.0, 2.5), gen_q_value()));
      hand.sources.push_back(std::move(source));
    }
    return hand;
  });
}

void check_benchmark_shaped_case(const HandCase& c, const EngineTuning& tuning);

RC_GTEST_PROP(EngineCore, EqualsBruteForceOnBenchmarkShapes, ()) {
  check_benchmark_shaped_case(*gen_benchmark_shaped_case(), *gen_tuning());
}

// One source of single tuples, mostly untabled: the exact-only pass's rows are gathers (a copy
// where the tail is all `same`), with holes where b is unmatched.
RC_GTEST_PROP(EngineCore, EqualsBruteForceOnPointSources, ()) {
  EngineTuning tuning = *gen_tuning();
  if (*rc::gen::element(0, 1, 2) != 0) tuning.min_reuse = uint64_t{1} << 30;
  check_benchmark_shaped_case(*gen_benchmark_shaped_case(true), tuning);
}

// A rule reading the first and the last feature, with rows short enough that it straddles their
// split: its weight (single tuples, tables) or its sets (several tuples, untabled) per row.
RC_GTEST_PROP(EngineCore, EqualsBruteForceWithRulesAcrossTheRowSplit, ()) {
  EngineTuning tuning = *gen_tuning();
  tuning.max_row_pairs = *rc::gen::element<uint64_t>(4, 6, 16);
  if (*rc::gen::arbitrary<bool>()) tuning.min_reuse = uint64_t{1} << 30;
  check_benchmark_shaped_case(*gen_benchmark_shaped_case(*rc::gen::arbitrary<bool>(), true),
                              tuning);
}

// A window on two to four axes (`abs(old.f - new.f) <= w_f`, the new feature up to two values
// wider, whose outer values may relate to nothing), sometimes beside an `any` feature and a
// broadcast one, on 1-2 sources: the rules of several tuples that the folds by set id take
// in turn, one of them or a fold of a fold.
RC_GTEST_PROP(EngineCore, EqualsBruteForceOnWindowsOnSeveralAxes, ()) {
  const size_t axes = *full_range<size_t>(2, 5);
  std::vector<uint64_t> old_sizes, new_sizes, widths;
  for (size_t f = 0; f < axes; ++f) {
    old_sizes.push_back(*full_range<uint64_t>(1, 7));
    new_sizes.push_back(old_sizes.back() + *full_range<uint64_t>(0, 3));
    widths.push_back(*full_range<uint64_t>(0, 3));
  }
  const bool broadcast = *rc::gen::arbitrary<bool>();
  std::vector<uint64_t> target_sizes = new_sizes;
  if (broadcast) target_sizes.push_back(2);
  HandCase c;
  c.target = PairLayout::mixed_radix(target_sizes);
  const int source_count = *full_range(1, 3);
  for (int s = 0; s < source_count; ++s) {
    HandSource source;
    // The `any` feature anywhere in the old layout: a fold's run of consecutive tuples stops
    // before it.
    const uint64_t any_size = *rc::gen::element<uint64_t>(1, 2, 3);
    const size_t any_at = *full_range<size_t>(0, axes + 1);
    std::vector<uint64_t> sizes = old_sizes;
    if (any_size > 1) sizes.insert(sizes.begin() + std::ptrdiff_t(any_at), any_size);
    source.layout = PairLayout::mixed_radix(sizes);
    for (size_t f = 0; f < axes; ++f) {
      const size_t old_feature = any_size > 1 && f >= any_at ? f + 1 : f;
      const uint64_t stride = source.layout.strides[old_feature];
      source.rules.push_back(one_feature_rule(c.target, f, old_feature, [&](uint64_t v) {
        std::vector<uint64_t> set;
        for (uint64_t d = 0; d < old_sizes[f]; ++d)
          if (d + widths[f] >= v && d <= v + widths[f]) set.push_back(d * stride);
        return set;
      }));
    }
    if (any_size > 1) {
      RuleValueSets any;
      any.old_features = {any_at};
      any.sets = {all_tuples(source.layout, {any_at})};
      any.set_of_projection = {0};
      source.rules.push_back(any);
    }
    source.q = *rc::gen::container<std::vector<double>>(
        source.layout.pair_count,
        rc::gen::oneOf(rc::gen::element(0.0, -0.0, 1.0, -1.0, 2.5), gen_q_value()));
    c.sources.push_back(std::move(source));
  }
  RC_CLASSIFY(axes > 2, "three or four axes");
  check_benchmark_shaped_case(c, *gen_tuning());
}

// A statistics-only run (a dry run: no output array) gives the statistics of `full`, bit for bit.
void check_statistics_only(const HandCase& c, const TransferOptions& options,
                           const EngineTuning& tuning, const EngineRun& full) {
  std::vector<EngineSource> sources;
  for (const auto& s : c.sources) sources.push_back(EngineSource{s.rules, s.q, &s.layout});
  const TransferStats stats =
      detail::run_engine(c.target, sources, options, detail::EngineOutput{}, tuning);
  RC_ASSERT(stats.covered == full.stats.covered);
  RC_ASSERT(stats.conflicts == full.stats.conflicts);
  RC_ASSERT(test::same_bits(stats.uncertainty_mean, full.stats.uncertainty_mean));
  RC_ASSERT(test::same_bits(stats.uncertainty_max, full.stats.uncertainty_max));
  RC_ASSERT(stats.covered_by_source == full.stats.covered_by_source);
}

void check_benchmark_shaped_case(const HandCase& c, const EngineTuning& tuning) {
  const auto images = brute_force_images(c);
  std::vector<std::vector<double>> values;
  for (const auto& s : c.sources) values.push_back(s.q);
  RC_CLASSIFY(c.sources.size() > 1, "several sources");
  RC_CLASSIFY(c.target.pair_count >= 256, "256+ pairs");
  bool coarsening = false;  // a rule reading a new feature with a two-tuple set
  for (const auto& s : c.sources)
    for (const auto& rule : s.rules)
      for (const auto& set : rule.sets)
        coarsening = coarsening || (!rule.new_features.empty() && set.size() > 1);
  RC_CLASSIFY(coarsening, "coarsening");
  for (TransferOptions options : test::all_option_combinations(-0.0)) {
    const test::RefResult want =
        test::reference_transfer(images, values, c.target.pair_count, options);
    for (int threads : {1, 2}) {
      options.threads = threads;
      const EngineRun full = run(c, options, tuning);
      expect_equal(full, want, "", tuning.block_pairs >= c.target.pair_count);
      check_exact_only(c, options, tuning, want, tuning.block_pairs >= c.target.pair_count);
      check_stream(c, options, tuning, want, tuning.block_pairs >= c.target.pair_count);
      check_statistics_only(c, options, tuning, full);
    }
  }
}

RC_GTEST_PROP(EngineCore, StatisticsOnlyEqualsFullRun, ()) {
  const HandCase c = *gen_hand_case(2);
  const EngineTuning tuning = *gen_tuning();
  for (const TransferOptions& options : test::all_option_combinations(0.0))
    check_statistics_only(c, options, tuning, run(c, options, tuning));
}

// Permuting the sources changes nothing for intersect and hull (narrowest breaks ties by order).
RC_GTEST_PROP(EngineCore, FusionIsOrderIndependent, ()) {
  HandCase c = *gen_hand_case(3);
  const EngineTuning tuning = *gen_tuning();
  HandCase permuted = c;
  std::mt19937 rng(*rc::gen::arbitrary<uint32_t>());
  std::shuffle(permuted.sources.begin(), permuted.sources.end(), rng);
  for (const TransferOptions& options : test::all_option_combinations(1.0)) {
    if (options.fuse == Fusion::kIntersect && options.on_conflict == ConflictPolicy::kNarrowest)
      continue;
    const EngineRun a = run(c, options, tuning);
    const EngineRun b = run(permuted, options, tuning);
    RC_ASSERT(test::first_difference(a.q, b.q) == -1);
    RC_ASSERT(test::first_difference(a.lo, b.lo) == -1);
    RC_ASSERT(test::first_difference(a.hi, b.hi) == -1);
    RC_ASSERT(a.sources == b.sources);
    RC_ASSERT(a.stats.conflicts == b.stats.conflicts);
  }
}

// The identity relation (one rule per feature, reading the same feature) reproduces the table.
RC_GTEST_PROP(EngineCore, IdentityReproducesTheTable, ()) {
  const auto sizes =
      *rc::gen::container<std::vector<uint64_t>>(*full_range(1, 4), full_range<uint64_t>(1, 6));
  HandCase c;
  c.target = PairLayout::mixed_radix(sizes);
  HandSource source;
  source.layout = c.target;
  for (size_t f = 0; f < sizes.size(); ++f) {
    RuleValueSets rule;
    rule.kind = Relation::RuleKind::kSame;
    rule.old_features = {f};
    rule.new_features = {f};
    rule.projection_strides = {1};
    rule.projection_count = sizes[f];
    for (uint64_t d = 0; d < sizes[f]; ++d) {
      rule.sets.push_back(std::vector<uint64_t>{d * source.layout.strides[f]});
      rule.set_of_projection.push_back(uint32_t(d));
    }
    source.rules.push_back(rule);
  }
  source.q = *rc::gen::container<std::vector<double>>(source.layout.pair_count, gen_q_value());
  c.sources.push_back(source);
  const EngineTuning tuning = *gen_tuning();
  for (const TransferOptions& options : test::all_option_combinations(5.0)) {
    const EngineRun got = run(c, options, tuning);
    RC_ASSERT(test::first_difference(got.q, source.q) == -1);
    RC_ASSERT(test::first_difference(got.lo, source.q) == -1);
    RC_ASSERT(test::first_difference(got.hi, source.q) == -1);
    RC_ASSERT(
        std::all_of(got.sources.begin(), got.sources.end(), [](uint32_t n) { return n == 1; }));
    RC_ASSERT(got.stats.covered == c.target.pair_count);
    RC_ASSERT(got.stats.uncertainty_max == 0.0);
    // Exact: the q-only output stands.
    const EngineRun compact = run(c, options, tuning, true);
    RC_ASSERT(compact.exact);
    RC_ASSERT(test::first_difference(compact.q, source.q) == -1);
  }
}

TEST(EngineCore, ReportsProgressUpToOne) {
  HandCase c;
  c.target = PairLayout::mixed_radix({100, 100});
  HandSource source;
  source.layout = PairLayout::mixed_radix({3});
  RuleValueSets rule;
  rule.old_features = {0};
  rule.sets = {{0, 1, 2}};
  rule.set_of_projection = {0};
  source.rules = {rule};
  source.q = {1.0, 2.0, 4.0};
  c.sources.push_back(source);
  std::vector<double> fractions;
  TransferOptions options;
  options.progress = [&](std::string_view phase, double fraction) {
    EXPECT_EQ(phase, "compute");
    fractions.push_back(fraction);
  };
  EngineTuning tuning;
  tuning.block_pairs = 100;
  const EngineRun got = run(c, options, tuning);
  ASSERT_FALSE(fractions.empty());
  EXPECT_EQ(fractions.back(), 1.0);
  EXPECT_TRUE(std::is_sorted(fractions.begin(), fractions.end()));
  EXPECT_EQ(got.q[0], 2.5);
  EXPECT_EQ(got.lo[9999], 1.0);
  EXPECT_EQ(got.hi[9999], 4.0);
}

}  // namespace
}  // namespace qmigrate
