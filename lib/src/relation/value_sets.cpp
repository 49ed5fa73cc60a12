// tabulate(): every rule's value set per projection, computed once per migration (the
// paper's K mapping, Section 5, restricted to one rule).
//
// Projections are processed in chunks, a wave of chunks in parallel; each chunk deduplicates
// its sets locally, then the chunks are merged in projection order into one table of distinct
// sets. So memory holds each distinct set once (plus one wave of chunk-local sets), set ids are
// in order of first appearance whatever the thread count, and the first evaluation error in
// projection order is the one reported.
#include <tbb/blocked_range.h>
#include <tbb/info.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <exception>
#include <limits>
#include <optional>
#include <span>
#include <unordered_map>

#include <unistd.h>

#include "common/huge_pages.h"
#include "qmigrate/error.h"
#include "relation/equality_join.h"
#include "relation/predicate_solver.h"
#include "relation/relation_impl.h"
#include "relation/set_table.h"
#include "relation/value_sets.h"

namespace qmigrate::detail {
namespace {

// Aim for chunks of about this many predicate evaluations: big enough to amortize scheduling,
// small enough to balance two cores on a rule with few projections.
constexpr uint64_t kChunkWork = uint64_t{1} << 15;
constexpr uint64_t kMaxChunkProjections = 4096;

// Thrown by fill() when the sets pass image_offset_budget(); tabulate_rule() names the rule.
struct ImagesTooLarge {
  uint64_t budget;
};

std::atomic<uint64_t> image_offset_budget_override{0};

struct Chunk {
  ValueSetList sets;             // distinct within the chunk
  std::vector<uint64_t> hashes;  // of `sets`
  std::vector<uint32_t> ids;     // per projection of the chunk, into `sets`
  std::exception_ptr error;
};

// Digits of the rule's new features for projection p (mixed radix, first most significant).
void decode_projection(const RuleValueSets& vs, const std::vector<uint64_t>& sizes, uint64_t p,
                       uint64_t* digits) {
  for (size_t i = 0; i < sizes.size(); ++i) digits[i] = (p / vs.projection_strides[i]) % sizes[i];
}

// Fills vs.set_of_projection and vs.sets. compute(p, new_digits, out) appends the sorted set
// of projection p to `out` (empty on entry); it may throw. The singletons of offsets k *
// singleton_stride, k < singleton_count, are interned by a direct index (SetTable).
template <class Compute>
void fill(RuleValueSets& vs, const std::vector<uint64_t>& new_sizes, uint64_t work_per_projection,
          tbb::task_arena& arena, const Compute& compute, uint64_t singleton_stride = 1,
          uint64_t singleton_count = 0) {
  const uint64_t chunk_size = std::clamp<uint64_t>(
      kChunkWork / std::max<uint64_t>(work_per_projection, 1), 1, kMaxChunkProjections);
  const uint64_t chunk_count = (vs.projection_count + chunk_size - 1) / chunk_size;
  const uint64_t wave = std::max<uint64_t>(4 * uint64_t(arena.max_concurrency()), 1);
  // The merged sets may hold the whole budget, and each chunk of a wave its share of it, so
  // that the sets in flight (distinct within their chunk) add at most as much again.
  const uint64_t budget = image_offset_budget();
  const uint64_t chunk_budget = std::max<uint64_t>(budget / wave, 1);
  vs.set_of_projection.assign(vs.projection_count, 0);
  SetTable table(vs.sets, singleton_stride, singleton_count);
  // A wave of chunks is computed on the arena's threads while the wave before it is merged into
  // `table` (in projection order, one thread: ids are those of first appearance), so that a
  // rule of millions of distinct sets does not leave a core idle during each merge.
  std::vector<Chunk> computed, merging;
  const auto compute_wave = [&](uint64_t wave_begin) {
    const uint64_t wave_end = std::min(chunk_count, wave_begin + wave);
    computed.assign(wave_end - wave_begin, Chunk{});
    auto run_chunk = [&](uint64_t c) {
      Chunk& chunk = computed[c - wave_begin];
      const uint64_t begin = c * chunk_size;
      const uint64_t end = std::min(vs.projection_count, begin + chunk_size);
      std::vector<uint64_t> digits(new_sizes.size());
      std::vector<uint64_t> current;
      SetTable local(chunk.sets);
      try {
        for (uint64_t p = begin; p < end; ++p) {
          decode_projection(vs, new_sizes, p, digits.data());
          current.clear();
          compute(p, digits.data(), current);
          assert(std::is_sorted(current.begin(), current.end()));
          const uint64_t h = hash_set(current);
          const size_t before = chunk.sets.size();
          chunk.ids.push_back(local.intern(current, h));
          if (chunk.sets.size() != before) chunk.hashes.push_back(h);
          if (chunk.sets.offset_count() > chunk_budget) throw ImagesTooLarge{budget};
        }
      } catch (...) {
        chunk.error = std::current_exception();
      }
    };
    tbb::parallel_for(
        tbb::blocked_range<uint64_t>(wave_begin, wave_end, 1),
        [&](const tbb::blocked_range<uint64_t>& r) {
          for (uint64_t c = r.begin(); c != r.end(); ++c) run_chunk(c);
        },
        tbb::simple_partitioner());
  };
  // Rethrows the first error of the wave, in projection order.
  const auto merge_wave = [&](uint64_t wave_begin) {
    for (size_t k = 0; k < merging.size(); ++k) {
      Chunk& chunk = merging[k];
      if (chunk.error) std::rethrow_exception(chunk.error);
      std::vector<uint32_t> global(chunk.sets.size());
      for (size_t i = 0; i < chunk.sets.size(); ++i) {
        global[i] = table.intern(chunk.sets[i], chunk.hashes[i]);
      }
      chunk.sets = ValueSetList{};  // merged: its memory is not needed while the rest merge
      if (vs.sets.offset_count() > budget) throw ImagesTooLarge{budget};
      const uint64_t begin = (wave_begin + k) * chunk_size;
      for (size_t i = 0; i < chunk.ids.size(); ++i) {
        vs.set_of_projection[begin + i] = global[chunk.ids[i]];
      }
    }
  };
  for (uint64_t wave_begin = 0; wave_begin < chunk_count + wave; wave_begin += wave) {
    std::swap(computed, merging);  // merging: the wave before this one (none at first)
    const bool more = wave_begin < chunk_count;
    if (!more) computed.clear();
    arena.execute([&] {
      if (wave_begin == 0) {
        compute_wave(0);
      } else if (!more) {
        merge_wave(wave_begin - wave);
      } else {
        tbb::parallel_invoke([&] { merge_wave(wave_begin - wave); },
                             [&] { compute_wave(wave_begin); });
      }
    });
  }
  computed.clear();
  merging.clear();
}

// Calls visit(offset) for every old tuple of `box` (a range of values per old feature), the
// last feature fastest, with the tuple's values in slots[0 .. box.size()).
template <class Visit>
void for_each_tuple_in(const CandidateSolver::Box& box, const std::vector<int64_t>& first_value,
                       const std::vector<uint64_t>& strides, int64_t* slots, const Visit& visit) {
  const size_t n = box.size();
  uint64_t offset = 0;
  for (size_t k = 0; k < n; ++k) {
    slots[k] = box[k].first;
    offset += uint64_t(box[k].first - first_value[k]) * strides[k];
  }
  while (true) {
    visit(offset);
    size_t k = n;
    while (true) {
      if (k == 0) return;
      --k;
      if (slots[k] < box[k].second) {
        ++slots[k];
        offset += strides[k];
        break;
      }
      offset -= uint64_t(box[k].second - box[k].first) * strides[k];
      slots[k] = box[k].first;
    }
  }
}

// A free old feature with fewer values is enumerated at each tuple of the given ones (solving
// it would cost about as much).
constexpr uint64_t kMinSolvedValues = 16;

// A rule's old features: their domains as one box (the values of digit 0 and of the last
// digit), their sizes and their strides in the source's pair index.
struct OldFeatures {
  CandidateSolver::Box box;
  std::vector<int64_t> first_value;
  std::vector<uint64_t> sizes, strides;
  uint64_t tuples = 1;

  OldFeatures(const Rule& rule, const Schema& source) {
    const auto domains = CandidateSolver::domains_of(rule.old_defs);
    box.assign(domains.begin(), domains.end());
    for (size_t i = 0; i < rule.old_features.size(); ++i) {
      const Feature& f = rule.old_defs[i];
      first_value.push_back(f.value_of(0));
      sizes.push_back(f.size());
      strides.push_back(source.pair_stride(rule.old_features[i]));
      tuples *= f.size();
    }
  }
};

// Every tuple of the rule's old features in ascending offset order (the first feature is the
// most significant, as in the source encoding; offsets ascend because old features are in
// ascending schema order and pair strides form a mixed radix, schema.h), with the tuple's
// values in slots[0 ..).
template <class Visit>
void for_each_old_tuple(const OldFeatures& old, int64_t* slots, const Visit& visit) {
  for_each_tuple_in(old.box, old.first_value, old.strides, slots, visit);
}

// One old feature of a rule solved one feature at a time: its values allowed at each tuple of
// the features before it, by its solver, or all of them (no solver).
struct Level {
  size_t slot = 0;
  std::optional<CandidateSolver> solver;
};

// The features one at a time (SolverChoice::levels): at each level the values of its feature
// that its solver allows, given the values chosen at the levels before (or its whole domain,
// also where the solver keeps too many boxes), and at the last level holds() (the predicate at
// `slots`) decides. The set sorted, as the levels are not in offset order.
template <class Holds>
void solve_levels(const std::vector<Level>& levels, const OldFeatures& old, int64_t* slots,
                  std::vector<uint64_t>& set, const Holds& holds) {
  // Once per thread, not per projection.
  static thread_local std::vector<CandidateSolver::Box> boxes;
  static thread_local std::vector<std::vector<CandidateSolver::Range>> runs;
  if (runs.size() < levels.size()) runs.resize(levels.size());
  const auto visit = [&](const auto& self, size_t k, uint64_t offset) -> void {
    const size_t slot = levels[k].slot;
    std::vector<CandidateSolver::Range>& allowed = runs[k];
    allowed.clear();
    if (levels[k].solver && levels[k].solver->candidates(slots, boxes)) {
      for (const CandidateSolver::Box& box : boxes) allowed.push_back(box[slot]);
      std::sort(allowed.begin(), allowed.end());
    } else {
      allowed.push_back(old.box[slot]);
    }
    const bool last = k + 1 == levels.size();
    SolverWide next = std::numeric_limits<int64_t>::min();  // the boxes' ranges may overlap
    for (const auto& [from, to] : allowed) {
      if (SolverWide{to} < next) continue;
      for (int64_t v = int64_t(std::max<SolverWide>(from, next));; ++v) {
        slots[slot] = v;
        const uint64_t at = offset + uint64_t(v - old.first_value[slot]) * old.strides[slot];
        if (!last) {
          self(self, k + 1, at);
        } else if (holds()) {
          set.push_back(at);
        }
        if (v == to) break;  // to may be INT64_MAX
      }
      next = SolverWide{to} + 1;
    }
  };
  visit(visit, 0, 0);
  std::sort(set.begin(), set.end());
}

// How a `where` rule is tabulated: its candidates solved per projection, every old feature at
// once (solver), or one feature at a time (levels), or no solver (every old tuple is tried).
struct SolverChoice {
  std::optional<CandidateSolver> solver;
  std::vector<Level> levels;
  uint64_t given_tuples = 1;  // with levels: the tuples of the levels without a solver
  bool solved() const { return solver || !levels.empty(); }
};

// The candidate tuples solved per projection, when the predicate bounds every old feature;
// else, for a joint rule whose largest solvable feature (of at least kMinSolvedValues values)
// can be solved given all the others (`old.a * 16 + old.b == new.ab`, for b or for a), the
// features one at a time: the others smallest first, each given the ones before it and with
// the ones after it ranged (a for any b: one value), that feature last (b given a); else the
// candidates of the features the predicate bounds.
SolverChoice choose_solver(const Rule& rule, std::span<const CandidateSolver::Range> domains,
                           const std::vector<uint64_t>& old_sizes) {
  SolverChoice choice;
  const size_t n_old = rule.old_defs.size();
  const auto new_domains = CandidateSolver::domains_of(rule.new_defs);
  choice.solver = CandidateSolver::make(rule.program, domains, new_domains);
  if (n_old == 1 || (choice.solver && choice.solver->bounds_every_feature())) return choice;
  std::vector<size_t> by_size;  // the largest first, and of equal ones the last
  for (size_t slot = n_old; slot-- > 0;) by_size.push_back(slot);
  std::stable_sort(by_size.begin(), by_size.end(),
                   [&](size_t a, size_t b) { return old_sizes[a] > old_sizes[b]; });
  std::optional<CandidateSolver> last;
  size_t free_slot = 0;
  for (const size_t slot : by_size) {
    if (old_sizes[slot] < kMinSolvedValues) break;
    last = CandidateSolver::make(rule.program, domains, new_domains, slot);
    if (last) {
      free_slot = slot;
      break;
    }
  }
  if (!last) return choice;
  std::vector<size_t> order;  // the others, smallest first
  for (size_t k = by_size.size(); k-- > 0;)
    if (by_size[k] != free_slot) order.push_back(by_size[k]);
  for (size_t k = 0; k < order.size(); ++k) {
    std::vector<size_t> ranged(order.begin() + std::ptrdiff_t(k) + 1, order.end());
    ranged.push_back(free_slot);
    Level level{order[k],
                CandidateSolver::make(rule.program, domains, new_domains, order[k], ranged)};
    if (!level.solver) choice.given_tuples *= old_sizes[order[k]];
    choice.levels.push_back(std::move(level));
  }
  choice.levels.push_back({free_slot, std::move(last)});
  choice.solver.reset();
  return choice;
}

// A table rule by lookup: one pass over the projections in order, walking the sorted rows
// alongside, so the cost is O(projections + rows) and never a scan of rows per pair. Set ids
// are in order of first appearance, as fill() gives them.
void fill_table(RuleValueSets& vs, const Rule& rule, const OldFeatures& old) {
  std::vector<uint64_t> otherwise;
  if (rule.table_otherwise_any) {
    std::vector<int64_t> slots(rule.old_defs.size());
    for_each_old_tuple(old, slots.data(), [&](uint64_t offset) { otherwise.push_back(offset); });
  }
  const uint64_t otherwise_hash = hash_set(otherwise);
  std::optional<uint32_t> otherwise_id;
  SetTable table(vs.sets);
  vs.set_of_projection.assign(vs.projection_count, 0);
  auto row = rule.table_lookup.begin();
  const auto end = rule.table_lookup.end();
  std::vector<uint64_t> set;
  for (uint64_t p = 0; p < vs.projection_count; ++p) {
    if (row == end || row->first != p) {
      if (!otherwise_id) otherwise_id = table.intern(otherwise, otherwise_hash);
      vs.set_of_projection[p] = *otherwise_id;
      continue;
    }
    set.clear();
    for (; row != end && row->first == p; ++row) {
      // Old tuple (mixed radix over the rule's old features) -> source pair-index offset;
      // ascending tuples give ascending offsets (old features are in schema order).
      uint64_t tuple = row->second, offset = 0;
      for (size_t i = old.sizes.size(); i-- > 0;) {
        offset += (tuple % old.sizes[i]) * old.strides[i];
        tuple /= old.sizes[i];
      }
      set.push_back(offset);
    }
    vs.set_of_projection[p] = table.intern(set, hash_set(set));
  }
}

// A `same` rule's sets. Equality is injective: each matched new value has a singleton set of its
// own and all unmatched ones share the empty set, so the sets are known without hashing them (an
// identity-like relation over a large feature has as many sets as values). Ids are in order of
// first appearance, as fill() gives them: the empty set's id is the first unmatched
// projection's index (every one before it is matched), and the matched ones after it count one
// more.
// Two passes over blocks of projections on the arena's threads (counting, then writing), so a
// feature of millions of values is neither tabulated nor first touched on one thread.
void tabulate_same(RuleValueSets& vs, const Rule& rule, const OldFeatures& old,
                   tbb::task_arena& arena) {
  constexpr uint64_t kBlock = uint64_t{1} << 16;
  const uint64_t count = vs.projection_count;
  const uint64_t blocks = (count + kBlock - 1) / kBlock;
  const uint64_t stride = old.strides[0];
  // Per block: its matched projections, and its first unmatched one (count if none).
  std::vector<uint64_t> matched(blocks + 1, 0);
  std::vector<uint64_t> first_unmatched(blocks, count);
  const auto for_blocks = [&](const auto& body) {
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<uint64_t>(0, blocks, 1),
                        [&](const tbb::blocked_range<uint64_t>& r) {
                          for (uint64_t b = r.begin(); b != r.end(); ++b)
                            body(b, b * kBlock, std::min(count, (b + 1) * kBlock));
                        });
    });
  };
  for_blocks([&](uint64_t b, uint64_t begin, uint64_t end) {
    for (uint64_t p = begin; p < end; ++p) {
      if (rule.same_old_digit(p)) {
        ++matched[b + 1];
      } else if (first_unmatched[b] == count) {
        first_unmatched[b] = p;
      }
    }
  });
  // matched[b]: the matched projections before block b.
  for (uint64_t b = 0; b < blocks; ++b) matched[b + 1] += matched[b];
  const uint64_t unmatched_at = *std::min_element(first_unmatched.begin(), first_unmatched.end());
  const bool has_empty = unmatched_at < count;
  const uint64_t matched_before_empty = has_empty ? unmatched_at : matched[blocks];
  const auto empty_id = static_cast<uint32_t>(matched_before_empty);
  const uint64_t set_count = matched[blocks] + (has_empty ? 1 : 0);
  assert(set_count < UINT32_MAX);
  std::vector<uint64_t> offsets;
  std::vector<uint64_t> begins;
  arena.execute([&] {
    resize_fresh(vs.set_of_projection, count);
    resize_fresh(offsets, matched[blocks]);
    resize_fresh(begins, set_count + 1);
  });
  begins[0] = 0;
  if (has_empty) begins[empty_id + 1] = matched_before_empty;
  for_blocks([&](uint64_t b, uint64_t begin, uint64_t end) {
    uint64_t m = matched[b];
    for (uint64_t p = begin; p < end; ++p) {
      if (auto d = rule.same_old_digit(p)) {
        const uint64_t id = m + (has_empty && p > unmatched_at ? 1 : 0);
        vs.set_of_projection[p] = static_cast<uint32_t>(id);
        offsets[m] = *d * stride;
        begins[id + 1] = ++m;
      } else {
        vs.set_of_projection[p] = empty_id;
      }
    }
  });
  vs.sets = ValueSetList::from_arrays(std::move(offsets), std::move(begins));
}

// The sides of a `where` rule that a join may tabulate: one equality, and few enough evaluations
// of its old side.
std::optional<EqualitySides> joinable(const Rule& rule, bool solve_predicates) {
  if (!solve_predicates) return std::nullopt;
  std::optional<EqualitySides> sides = equality_sides(rule.program, rule.old_defs.size());
  if (sides && join_evaluations(rule, *sides) >
                   (sides->old_side_new_features.empty() ? kMaxJoinTuples : kMaxJoinCombinedTuples))
    return std::nullopt;
  return sides;
}

// A rule's value sets before they are filled: its features and projections, with the sizes of
// its new features into `new_sizes`.
RuleValueSets projections_of(const Rule& rule, std::vector<uint64_t>& new_sizes) {
  RuleValueSets vs;
  vs.kind = rule.kind;
  vs.new_features = rule.new_features;
  vs.old_features = rule.old_features;
  for (const Feature& g : rule.new_defs) new_sizes.push_back(g.size());
  vs.projection_strides.assign(new_sizes.size(), 1);
  for (size_t i = new_sizes.size(); i-- > 1;) {
    vs.projection_strides[i - 1] = vs.projection_strides[i] * new_sizes[i];
  }
  vs.projection_count = 1;
  for (uint64_t s : new_sizes) vs.projection_count *= s;
  return vs;
}

// The sets of the first of a rule's joined operands (Rule::joined_operand) whose join evaluates
// its old side at most a few times per projection of the rule, faults nowhere and leaves at
// most two tuples per projection on average (a packed code, not `bit(old.b, 0) == 1`, where the
// solver's candidates are fewer).
std::optional<RuleValueSets> joined_operand_sets(const Rule& rule, const OldFeatures& old,
                                                 uint64_t projections, tbb::task_arena& arena) {
  for (const Rule& operand : rule.joined_operand) {
    const std::optional<EqualitySides> sides = joinable(operand, true);
    if (!sides || join_evaluations(operand, *sides) > 4 * projections) continue;
    std::vector<uint64_t> sizes;
    RuleValueSets vs = projections_of(operand, sizes);
    if (!tabulate_by_join(operand, *sides, old.strides, sizes, arena, vs)) continue;
    uint64_t candidates = 0;
    for (const uint32_t id : vs.set_of_projection) candidates += vs.sets[id].size();
    if (candidates <= 2 * vs.projection_count) return vs;
  }
  return std::nullopt;
}

// The classes of a `where` rule's hidden new features: those its body reads only through
// hoisted subexpressions that read no other new feature (a mode switch, `new.m == 0 && ...`).
// Tuples of them whose subexpressions take the same values give every projection the same set,
// so the rule is tabulated once per class and the others' tuples.
struct HiddenClasses {
  std::vector<bool> hidden;                        // per new feature of the rule
  std::vector<uint32_t> class_of;                  // per tuple of the hidden features, in order
  std::vector<std::vector<uint64_t>> first_tuple;  // per class: its first tuple's digits
};

// The hidden features' classes, when they are at most half their tuples (up to 2^18 tuples: the
// largest hidden features are made visible until the others fit);
// nullopt otherwise, or when a subexpression faults at some tuple (the full tabulation then meets
// the fault where it would).
std::optional<HiddenClasses> hidden_classes(const Rule& rule,
                                            const std::vector<uint64_t>& new_sizes) {
  const size_t n_old = rule.old_defs.size(), n_new = new_sizes.size();
  const Program& program = rule.program;
  if (n_new < 2 || program.hoisted.empty()) return std::nullopt;
  // The new features a program loads (false: it loads an old or hoisted slot).
  const auto loads = [&](const Program& code, std::vector<bool>& read) {
    for (const Instr& in : code.code) {
      if (in.op != OpCode::kLoad) continue;
      if (in.arg < int64_t(n_old) || in.arg >= int64_t(n_old + n_new)) return false;
      read[size_t(in.arg) - n_old] = true;
    }
    return true;
  };
  std::vector<std::vector<bool>> reads(program.hoisted.size(), std::vector<bool>(n_new, false));
  std::vector<bool> direct(n_new, false);  // read by the body itself
  for (const Instr& in : program.code)
    if (in.op == OpCode::kLoad && in.arg >= int64_t(n_old) && in.arg < int64_t(n_old + n_new))
      direct[size_t(in.arg) - n_old] = true;
  for (size_t h = 0; h < program.hoisted.size(); ++h)
    if (!loads(program.hoisted[h], reads[h])) return std::nullopt;
  HiddenClasses out;
  out.hidden.assign(n_new, false);
  for (size_t i = 0; i < n_new; ++i) out.hidden[i] = !direct[i];
  constexpr uint64_t kMaxHiddenTuples = uint64_t{1} << 18;
  uint64_t hidden_tuples = 1;
  std::vector<size_t> hidden_at;  // the hidden features' positions
  while (true) {
    // A subexpression that reads a hidden feature and another makes both visible, until none
    // does.
    for (bool changed = true; changed;) {
      changed = false;
      for (const std::vector<bool>& read : reads) {
        bool any_hidden = false, any_visible = false;
        for (size_t i = 0; i < n_new; ++i)
          if (read[i]) (out.hidden[i] ? any_hidden : any_visible) = true;
        if (!any_hidden || !any_visible) continue;
        for (size_t i = 0; i < n_new; ++i)
          if (read[i] && out.hidden[i]) out.hidden[i] = false, changed = true;
      }
    }
    hidden_tuples = 1;
    hidden_at.clear();
    for (size_t i = 0; i < n_new; ++i)
      if (out.hidden[i]) hidden_at.push_back(i), hidden_tuples *= new_sizes[i];
    if (hidden_at.empty()) return std::nullopt;
    if (hidden_tuples <= kMaxHiddenTuples) break;
    // Too many tuples: the largest hidden feature is made visible (`old.b == new.b / 2 &&
    // new.m == 0` keeps m hidden and b visible when b is large).
    size_t largest = hidden_at[0];
    for (const size_t i : hidden_at)
      if (new_sizes[i] > new_sizes[largest]) largest = i;
    out.hidden[largest] = false;
  }
  std::vector<size_t> subexpressions;  // those of hidden features
  for (size_t h = 0; h < reads.size(); ++h)
    for (const size_t i : hidden_at)
      if (reads[h][i]) {
        subexpressions.push_back(h);
        break;
      }
  std::vector<int64_t> slots(program.slot_count(), 0);
  std::vector<uint64_t> digits(hidden_at.size(), 0), hidden_sizes;
  for (const size_t i : hidden_at) hidden_sizes.push_back(new_sizes[i]);
  struct KeyHash {
    size_t operator()(const std::vector<int64_t>& key) const {
      uint64_t h = key.size();
      for (const int64_t v : key) h = mix64(h ^ uint64_t(v));
      return size_t(h);
    }
  };
  std::unordered_map<std::vector<int64_t>, uint32_t, KeyHash> classes;
  std::vector<int64_t> key(subexpressions.size());
  out.class_of.reserve(hidden_tuples);
  try {
    for (uint64_t t = 0; t < hidden_tuples; ++t) {
      for (size_t k = 0; k < hidden_at.size(); ++k)
        slots[n_old + hidden_at[k]] = rule.new_defs[hidden_at[k]].value_of(digits[k]);
      for (size_t k = 0; k < subexpressions.size(); ++k)
        key[k] = program.hoisted[subexpressions[k]].run(slots.data(), nullptr);
      const auto [it, added] = classes.emplace(key, uint32_t(out.first_tuple.size()));
      if (added) out.first_tuple.push_back(digits);
      if (2 * out.first_tuple.size() > hidden_tuples) return std::nullopt;  // not worth it
      out.class_of.push_back(it->second);
      step_digits(digits.data(), hidden_sizes);
    }
  } catch (const EvalFault&) {
    return std::nullopt;
  }
  return out;
}

// Fills vs (the rule's projections over new features of `new_sizes`) as fill() would with
// compute, by computing only the first tuple of each class of the hidden features: the same
// sets, with ids in order of first appearance. False when a computation throws (the caller
// then fills vs in full, to meet the error where the full enumeration does), but for the memory
// budget, which it passes on.
template <class Compute>
bool fill_by_classes(RuleValueSets& vs, const std::vector<uint64_t>& new_sizes,
                     const HiddenClasses& hidden, uint64_t work, tbb::task_arena& arena,
                     const Compute& compute, uint64_t singleton_stride, uint64_t singleton_count) {
  const size_t n_new = new_sizes.size();
  RuleValueSets classes;  // over (class, the visible features)
  std::vector<uint64_t> sizes = {hidden.first_tuple.size()};
  for (size_t i = 0; i < n_new; ++i)
    if (!hidden.hidden[i]) sizes.push_back(new_sizes[i]);
  classes.projection_strides.assign(sizes.size(), 1);
  for (size_t i = sizes.size(); i-- > 1;)
    classes.projection_strides[i - 1] = classes.projection_strides[i] * sizes[i];
  classes.projection_count = classes.projection_strides[0] * sizes[0];
  const uint64_t visible_tuples = classes.projection_strides[0];
  try {
    fill(
        classes, sizes, work, arena,
        [&](uint64_t p, const uint64_t* class_digits, std::vector<uint64_t>& set) {
          uint64_t digits[64];
          std::vector<uint64_t> heap(n_new > 64 ? n_new : 0);
          uint64_t* full = n_new > 64 ? heap.data() : digits;
          const std::vector<uint64_t>& first = hidden.first_tuple[class_digits[0]];
          for (size_t i = 0, h = 0, v = 1; i < n_new; ++i)
            full[i] = hidden.hidden[i] ? first[h++] : class_digits[v++];
          compute(p, full, set);
        },
        singleton_stride, singleton_count);
  } catch (const ImagesTooLarge&) {
    throw;  // the full enumeration holds the same distinct sets: it would pass the budget too
  } catch (...) {
    return false;
  }
  // Every projection's class and visible tuple, then ids by first appearance.
  vs.set_of_projection.assign(vs.projection_count, 0);
  std::vector<uint32_t> renumbered(classes.sets.size(), UINT32_MAX);
  vs.sets = ValueSetList{};
  std::vector<uint64_t> digits(n_new, 0);
  for (uint64_t p = 0; p < vs.projection_count; ++p) {
    uint64_t hidden_tuple = 0, visible_tuple = 0;
    for (size_t i = 0; i < n_new; ++i) {
      if (hidden.hidden[i]) {
        hidden_tuple = hidden_tuple * new_sizes[i] + digits[i];
      } else {
        visible_tuple = visible_tuple * new_sizes[i] + digits[i];
      }
    }
    const uint32_t id =
        classes.set_of_projection[hidden.class_of[hidden_tuple] * visible_tuples + visible_tuple];
    if (renumbered[id] == UINT32_MAX) {
      renumbered[id] = uint32_t(vs.sets.size());
      vs.sets.push_back(classes.sets[id]);
    }
    vs.set_of_projection[p] = renumbered[id];
    step_digits(digits.data(), new_sizes);
  }
  return true;
}

// One rule's value sets. With `hoisted_fault`, a `where` projection whose hoisted
// subexpressions fault sets it and is left empty (the caller discards the result).
RuleValueSets tabulate_rule_sets(const Rule& rule, const Schema& source, tbb::task_arena& arena,
                                 bool solve_predicates, const std::string& origin,
                                 std::atomic<bool>* hoisted_fault) {
  std::vector<uint64_t> new_sizes;
  RuleValueSets vs = projections_of(rule, new_sizes);
  const OldFeatures old(rule, source);

  switch (rule.kind) {
    case Relation::RuleKind::kAny: {
      fill(vs, new_sizes, old.tuples, arena,
           [&](uint64_t, const uint64_t*, std::vector<uint64_t>& set) {
             std::vector<int64_t> slots(rule.old_defs.size());
             set.reserve(old.tuples);
             for_each_old_tuple(old, slots.data(), [&](uint64_t offset) { set.push_back(offset); });
           });
      break;
    }
    case Relation::RuleKind::kSame:
      tabulate_same(vs, rule, old, arena);
      break;
    case Relation::RuleKind::kTable:
      fill_table(vs, rule, old);
      break;
    case Relation::RuleKind::kWhere: {
      const size_t n_old = rule.old_defs.size();
      // One equality between old and new features by a join (equality_join.h) where it
      // evaluates its old side at most a few times per projection, or where no solver bounds it.
      const std::optional<EqualitySides> sides = joinable(rule, solve_predicates);
      const bool join_first = sides && join_evaluations(rule, *sides) <= 4 * vs.projection_count;
      if (join_first && tabulate_by_join(rule, *sides, old.strides, new_sizes, arena, vs)) break;
      const SolverChoice choice =
          solve_predicates ? choose_solver(rule, {old.box.data(), old.box.size()}, old.sizes)
                           : SolverChoice{};
      if (sides && !join_first && !choice.solved() &&
          tabulate_by_join(rule, *sides, old.strides, new_sizes, arena, vs))
        break;
      // A conjunction with an operand that is one equality: the operand's set at a projection
      // holds every tuple at which the body may hold, and the body cannot fault where a solver
      // was made, so it is evaluated at those tuples only. `bound_at[i]`: the position among
      // the rule's new features of the operand's i-th.
      const std::optional<RuleValueSets> bound =
          choice.solved() ? joined_operand_sets(rule, old, vs.projection_count, arena)
                          : std::nullopt;
      std::vector<size_t> bound_at;
      if (bound)
        for (const size_t g : bound->new_features)
          bound_at.push_back(
              size_t(std::find(rule.new_features.begin(), rule.new_features.end(), g) -
                     rule.new_features.begin()));
      const std::optional<CandidateSolver>& solver = choice.solver;
      const uint64_t work = (choice.solved() ? 8 * choice.given_tuples : old.tuples) *
                            std::max<uint64_t>(rule.program.code.size(), 1);
      // Singletons by a direct index over the rule's offsets (multiples of its last feature's
      // stride) when that index costs no more than the projections' own ids.
      const uint64_t stride =
          old.strides.empty() ? 1 : *std::min_element(old.strides.begin(), old.strides.end());
      uint64_t span = 1;
      for (size_t i = 0; i < n_old; ++i) span += (old.sizes[i] - 1) * (old.strides[i] / stride);
      const bool direct = span <= std::max<uint64_t>(vs.projection_count, uint64_t{1} << 16);
      const auto compute = [&](uint64_t, const uint64_t* digits, std::vector<uint64_t>& set) {
        const size_t n_slots = rule.program.slot_count();
        int64_t inline_slots[64];
        std::vector<int64_t> heap_slots(n_slots > 64 ? n_slots : 0);
        int64_t* slots = n_slots > 64 ? heap_slots.data() : inline_slots;
        for (size_t i = 0; i < rule.new_defs.size(); ++i) {
          slots[n_old + i] = rule.new_defs[i].value_of(digits[i]);
        }
        std::optional<HoistFaults> faults;
        rule.prepare(slots, faults);  // reads only the new slots
        if (faults && hoisted_fault != nullptr) {
          hoisted_fault->store(true, std::memory_order_relaxed);
          return;
        }
        if (bound && !faults) {
          uint64_t q = 0;
          for (size_t i = 0; i < bound_at.size(); ++i)
            q += digits[bound_at[i]] * bound->projection_strides[i];
          for (const uint64_t offset : bound->sets[bound->set_of_projection[q]]) {
            for (size_t k = 0; k < n_old; ++k)
              slots[k] = old.first_value[k] + int64_t(offset / old.strides[k] % old.sizes[k]);
            if (rule.evaluate(slots, nullptr, origin)) set.push_back(offset);
          }
          return;
        }
        if (!choice.levels.empty() && !faults) {
          solve_levels(choice.levels, old, slots, set,
                       [&] { return rule.evaluate(slots, nullptr, origin); });
          return;
        }
        static thread_local std::vector<CandidateSolver::Box> boxes;
        if (solver && !faults && solver->candidates(slots, boxes)) {
          // No evaluation can fault: only the candidates, each box in offset order.
          for (const CandidateSolver::Box& box : boxes)
            for_each_tuple_in(box, old.first_value, old.strides, slots, [&](uint64_t offset) {
              if (rule.evaluate(slots, nullptr, origin)) set.push_back(offset);
            });
          if (boxes.size() > 1) {  // boxes of several features may overlap
            std::sort(set.begin(), set.end());
            set.erase(std::unique(set.begin(), set.end()), set.end());
          }
          return;
        }
        const HoistFaults* f = faults ? &*faults : nullptr;
        for_each_old_tuple(old, slots, [&](uint64_t offset) {
          if (rule.evaluate(slots, f, origin)) set.push_back(offset);
        });
      };
      // Without solve_predicates, every projection in full: the definition the tests compare with.
      const std::optional<HiddenClasses> hidden =
          solve_predicates ? hidden_classes(rule, new_sizes) : std::nullopt;
      if (hidden &&
          fill_by_classes(vs, new_sizes, *hidden, work, arena, compute, stride, direct ? span : 0))
        break;
      fill(vs, new_sizes, work, arena, compute, stride, direct ? span : 0);
      break;
    }
  }
  return vs;
}

RuleValueSets tabulate_rule(const Rule& rule, const Schema& source, tbb::task_arena& arena,
                            bool solve_predicates, const std::string& origin,
                            std::atomic<bool>* hoisted_fault) {
  try {
    return tabulate_rule_sets(rule, source, arena, solve_predicates, origin, hoisted_fault);
  } catch (const ImagesTooLarge& e) {
    throw Error(Error::Kind::kUnsupported,
                origin + ": " + rule.label + ": its images hold more than " +
                    std::to_string(e.budget) +
                    " old tuples in all, more than this machine's memory allows at 16 bytes "
                    "each (a predicate such as old.b != new.b relates each new value to almost "
                    "every old one)");
  }
}

}  // namespace

uint64_t image_offset_budget() {
  if (const uint64_t forced = image_offset_budget_override.load()) return forced;
  const long pages = ::sysconf(_SC_PHYS_PAGES);
  const long page_size = ::sysconf(_SC_PAGE_SIZE);
  const uint64_t memory = pages > 0 && page_size > 0 ? uint64_t(pages) * uint64_t(page_size) : 0;
  return std::max<uint64_t>(memory / 20, uint64_t{1} << 26);
}

void set_image_offset_budget(uint64_t offsets) { image_offset_budget_override.store(offsets); }

uint64_t unsolved_evaluations(const Rule& rule) {
  if (rule.kind != Relation::RuleKind::kWhere) return 0;
  if (rule.parts.size() > 1) {
    uint64_t sum = 0;
    for (const Rule& part : rule.parts) {
      const uint64_t n = unsolved_evaluations(part);
      sum = n > UINT64_MAX - sum ? UINT64_MAX : sum + n;
    }
    return sum;
  }
  if (joinable(rule, true)) return 0;
  std::vector<uint64_t> old_sizes;
  for (const Feature& f : rule.old_defs) old_sizes.push_back(f.size());
  if (choose_solver(rule, CandidateSolver::domains_of(rule.old_defs), old_sizes).solved()) return 0;
  uint64_t evaluations = 1;
  for (const std::vector<Feature>* features : {&rule.old_defs, &rule.new_defs})
    for (const Feature& f : *features)
      evaluations = f.size() != 0 && evaluations > UINT64_MAX / f.size() ? UINT64_MAX
                                                                         : evaluations * f.size();
  return evaluations;
}

std::vector<RuleValueSets> tabulate(const Relation& relation, const Schema& source,
                                    [[maybe_unused]] const Schema& target, int threads,
                                    bool solve_predicates, bool split_rules) {
  assert(relation.from_id() == source.id() && relation.to_id() == target.id());
  const Relation::Impl& impl = relation.impl();
  tbb::task_arena arena(threads > 0 ? threads : tbb::info::default_concurrency());
  std::vector<RuleValueSets> out;
  out.reserve(impl.rules.size());
  for (const Rule& rule : impl.rules) {
    // A separable rule as its parts (Rule::parts: its body cannot fault), when none of the
    // parts' hoisted subexpressions faults: the product of the parts' sets is then the rule's
    // set at every projection, and the parts' projections are far fewer (a joint refinement
    // `old.a == new.a2 / 2 && old.b == new.b` has |a2| + |b| instead of |a2| x |b|).
    if (split_rules && solve_predicates && rule.parts.size() > 1) {
      std::atomic<bool> fault{false};
      std::vector<RuleValueSets> parts;
      for (const Rule& part : rule.parts) {
        parts.push_back(tabulate_rule(part, source, arena, true, impl.origin, &fault));
        if (fault.load()) break;
      }
      if (!fault.load()) {
        for (RuleValueSets& part : parts) out.push_back(std::move(part));
        continue;
      }
    }
    out.push_back(tabulate_rule(rule, source, arena, solve_predicates, impl.origin, nullptr));
  }
  return out;
}

}  // namespace qmigrate::detail
