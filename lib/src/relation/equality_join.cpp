// The join of equality_join.h: keys of the old tuples (per combination of the new features the
// old side reads), grouped by a counting sort when their values are dense (a packed code, a
// permutation) and by a parallel sort otherwise, then one lookup per projection.
#include "relation/equality_join.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_sort.h>

#include <algorithm>
#include <atomic>
#include <cassert>
#include <numeric>

#include "common/huge_pages.h"
#include "relation/relation_impl.h"
#include "relation/set_table.h"

namespace qmigrate::detail {
namespace {

constexpr uint32_t kNone = UINT32_MAX;
constexpr uint64_t kBlock = uint64_t{1} << 14;

// The change in stack depth of an instruction, or nullopt for a jump.
std::optional<int> stack_effect(OpCode op) {
  switch (op) {
    case OpCode::kConst:
    case OpCode::kLoad:
    case OpCode::kLoadHoisted:
      return 1;
    case OpCode::kMapEnum:
    case OpCode::kNeg:
    case OpCode::kNot:
    case OpCode::kBitNot:
    case OpCode::kAbs:
    case OpCode::kPopcount:
    case OpCode::kLowestBit:
    case OpCode::kHighestBit:
      return 0;
    case OpCode::kMul:
    case OpCode::kDiv:
    case OpCode::kMod:
    case OpCode::kAdd:
    case OpCode::kSub:
    case OpCode::kShl:
    case OpCode::kShr:
    case OpCode::kLt:
    case OpCode::kLe:
    case OpCode::kGt:
    case OpCode::kGe:
    case OpCode::kEq:
    case OpCode::kNe:
    case OpCode::kBitAnd:
    case OpCode::kBitXor:
    case OpCode::kBitOr:
    case OpCode::kMin:
    case OpCode::kMax:
    case OpCode::kBit:
      return -1;
    case OpCode::kJump:
    case OpCode::kJumpIfFalsePop:
    case OpCode::kJumpIfFalseKeep:
    case OpCode::kJumpIfTrueKeep:
      break;
  }
  return std::nullopt;
}

// What code[from, to) of `program` reads: old slots, and new features (indices from old_slots
// on), directly or through hoisted values (which read new slots only).
struct Reads {
  bool old_slots = false;
  std::vector<bool> new_features;
};
Reads reads_of(const Program& program, size_t from, size_t to, size_t old_slots) {
  Reads reads;
  const auto read = [&](const Instr& in) {
    if (in.op != OpCode::kLoad) return;
    const auto slot = size_t(in.arg);
    if (slot < old_slots) {
      reads.old_slots = true;
      return;
    }
    if (reads.new_features.size() <= slot - old_slots)
      reads.new_features.resize(slot - old_slots + 1);
    reads.new_features[slot - old_slots] = true;
  };
  for (size_t pc = from; pc < to; ++pc) {
    const Instr& in = program.code[pc];
    if (in.op == OpCode::kLoadHoisted) {
      for (const Instr& h : program.hoisted[size_t(in.arg)].code) read(h);
    } else {
      read(in);
    }
  }
  return reads;
}

Program sub_program(const Program& program, size_t from, size_t to) {
  Program sub;
  sub.code.assign(program.code.begin() + std::ptrdiff_t(from),
                  program.code.begin() + std::ptrdiff_t(to));
  sub.tables = program.tables;
  sub.max_stack = program.max_stack;
  sub.hoisted_base = program.hoisted_base;  // the hoisted values are the body's, in its slots
  return sub;
}

// The digits of index i in the mixed radix `sizes` (first most significant).
void digits_of(uint64_t i, std::span<const uint64_t> sizes, uint64_t* digits) {
  for (size_t k = sizes.size(); k-- > 0;) {
    digits[k] = i % sizes[k];
    i /= sizes[k];
  }
}

// Runs body(first, end, digits) on blocks of [0, count) on the arena's threads, with digits
// holding those of `first` in the radix `sizes`.
template <class Body>
void for_blocks(tbb::task_arena& arena, uint64_t count, std::span<const uint64_t> sizes,
                const Body& body) {
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<uint64_t>(0, count, kBlock),
                      [&](const tbb::blocked_range<uint64_t>& r) {
                        std::vector<uint64_t> digits(sizes.size());
                        digits_of(r.begin(), sizes, digits.data());
                        body(r.begin(), r.end(), digits.data());
                      });
  });
}

// step_digits(), and the slots of features[k] (slot base + k) with the digits.
void advance(uint64_t* digits, std::span<const uint64_t> sizes, std::span<const Feature> features,
             int64_t* slots) {
  for (size_t k = step_digits(digits, sizes); k < sizes.size(); ++k)
    slots[k] = features[k].value_of(digits[k]);
}

// A key as unsigned bits that order as the key does (offset binary).
uint64_t key_bits(int64_t key) { return uint64_t(key) ^ (uint64_t{1} << 63); }

// The source pair offset of the old tuple of this rank: its digits weighted by the strides.
uint64_t offset_of(uint32_t rank, std::span<const uint64_t> sizes,
                   std::span<const uint64_t> strides, uint64_t* digits) {
  digits_of(rank, sizes, digits);
  uint64_t offset = 0;
  for (size_t k = 0; k < sizes.size(); ++k) offset += digits[k] * strides[k];
  return offset;
}

// The old tuples grouped by key (as key_bits): group g holds ranks[begin[g] .. begin[g + 1]),
// ascending. Dense: group g is key lo + g (empty groups included); else the key of group g is
// keys[g]. Singletons (dense, and no key repeats): no ranks, begin[g] is the rank + 1 of g's
// tuple, 0 for none.
struct Groups {
  bool dense = false, singletons = false;
  uint64_t lo = 0, hi = 0;
  std::vector<uint64_t> keys;
  std::vector<uint32_t> begin;
  std::vector<uint32_t> ranks;

  uint32_t find(int64_t value) const {
    const uint64_t key = key_bits(value);
    uint64_t g = 0;
    if (dense) {
      if (key < lo || key > hi) return kNone;
      g = key - lo;
      if (singletons) return begin[g] == 0 ? kNone : uint32_t(g);
    } else {
      const auto it = std::lower_bound(keys.begin(), keys.end(), key);
      if (it == keys.end() || *it != key) return kNone;
      g = uint64_t(it - keys.begin());
    }
    return begin[g] == begin[g + 1] ? kNone : uint32_t(g);
  }
  size_t count() const { return dense ? size_t(hi - lo) + 1 : keys.size(); }
};

// Groups `keys`; dense when they span at most 2 x tuples + slack values.
Groups group(const std::vector<uint64_t>& keys, uint64_t slack, tbb::task_arena& arena) {
  const uint64_t tuples = keys.size();
  Groups groups;
  const auto [lo, hi] = std::minmax_element(keys.begin(), keys.end());
  groups.lo = *lo;
  groups.hi = *hi;
  const uint64_t span_1 = groups.hi - groups.lo;  // the span less one: 2^64 keys do not fit
  groups.dense = span_1 < 2 * tuples + slack;
  if (groups.dense) {
    arena.execute([&] { resize_fresh(groups.begin, size_t(span_1) + 3); });
    // Singletons, until a key repeats (a packed code or a permutation never does).
    groups.singletons = true;
    for (uint64_t t = 0; t < tuples && groups.singletons; ++t) {
      uint32_t& first = groups.begin[size_t(keys[t] - groups.lo)];
      groups.singletons = first == 0;
      first = uint32_t(t) + 1;
    }
    if (groups.singletons) return groups;
    // A counting sort: the counts of group g at begin[g + 2], their sums make begin[g + 1] the
    // start of g, and placing each rank there moves it to the end of g, the start of g + 1.
    std::fill(groups.begin.begin(), groups.begin.end(), 0);
    arena.execute([&] { resize_fresh(groups.ranks, tuples); });
    for (const uint64_t key : keys) ++groups.begin[size_t(key - groups.lo) + 2];
    for (size_t g = 2; g < groups.begin.size(); ++g) groups.begin[g] += groups.begin[g - 1];
    for (uint64_t t = 0; t < tuples; ++t) {
      uint32_t& at = groups.begin[size_t(keys[t] - groups.lo) + 1];
      groups.ranks[at++] = uint32_t(t);
    }
    groups.begin.pop_back();
    return groups;
  }
  arena.execute([&] { resize_fresh(groups.ranks, tuples); });
  std::iota(groups.ranks.begin(), groups.ranks.end(), uint32_t{0});
  arena.execute([&] {
    tbb::parallel_sort(groups.ranks.begin(), groups.ranks.end(), [&](uint32_t a, uint32_t b) {
      return keys[a] < keys[b] || (keys[a] == keys[b] && a < b);
    });
  });
  for (uint64_t i = 0; i < tuples; ++i) {
    const uint64_t key = keys[groups.ranks[i]];
    if (groups.keys.empty() || groups.keys.back() != key) {
      groups.keys.push_back(key);
      groups.begin.push_back(uint32_t(i));
    }
  }
  groups.begin.push_back(uint32_t(tuples));
  return groups;
}

// The old side at every old tuple (as key_bits, by rank: the tuple's index in the radix
// old_sizes) into `keys` (sized), with the new and hoisted slots of `base`; false where it
// faults.
bool old_keys(const Rule& rule, const EqualitySides& sides, const std::vector<int64_t>& base,
              const HoistFaults* faults, std::span<const uint64_t> old_sizes,
              tbb::task_arena& arena, std::vector<uint64_t>& keys) {
  std::atomic<bool> faulted{false};
  for_blocks(arena, keys.size(), old_sizes, [&](uint64_t first, uint64_t end, uint64_t* digits) {
    std::vector<int64_t> slots(base);
    for (size_t k = 0; k < old_sizes.size(); ++k) slots[k] = rule.old_defs[k].value_of(digits[k]);
    try {
      for (uint64_t t = first; t < end; ++t) {
        keys[t] = key_bits(sides.old_side.run(slots.data(), faults));
        advance(digits, old_sizes, rule.old_defs, slots.data());
      }
    } catch (const EvalFault&) {
      faulted.store(true, std::memory_order_relaxed);
    }
  });
  return !faulted.load();
}

// The old tuples of group g as source pair offsets, written from `out` on (group_size() of
// them); digits: scratch of old_sizes.size(). Not for singletons once number_groups marks them.
void write_offsets(const Groups& groups, uint32_t g, std::span<const uint64_t> old_sizes,
                   std::span<const uint64_t> old_strides, uint64_t* digits, uint64_t* out) {
  if (groups.singletons) {
    *out = offset_of(groups.begin[g] - 1, old_sizes, old_strides, digits);
    return;
  }
  for (uint32_t i = groups.begin[g]; i < groups.begin[g + 1]; ++i)
    *out++ = offset_of(groups.ranks[i], old_sizes, old_strides, digits);
}
uint32_t group_size(const Groups& groups, uint32_t g) {
  return groups.singletons ? 1 : groups.begin[g + 1] - groups.begin[g];
}

// Set ids and sets from the groups of one combination (ids: each projection's group, or kNone),
// numbered in order of first appearance without hashing: distinct groups are distinct sets.
void number_groups(Groups& groups, std::vector<uint64_t>& keys, std::span<const uint64_t> old_sizes,
                   std::span<const uint64_t> old_strides, tbb::task_arena& arena,
                   RuleValueSets& vs) {
  std::vector<uint32_t>& ids = vs.set_of_projection;
  const size_t n_old = old_sizes.size();
  // Set ids in order of first appearance (the empty set's too), as fill() numbers them. Large
  // buffers are first touched on every thread (resize_fresh): page faults would cost more than
  // the passes themselves. The sets' offsets go to the keys' buffer: the sets hold each old
  // tuple at most once, and the keys are no longer read.
  std::vector<uint64_t> set_begin, offsets;
  if (groups.singletons) {
    // begin[g]: the rank + 1 of g's tuple until g's first projection, then its id | kSeen.
    constexpr uint32_t kSeen = uint32_t{1} << 31;
    std::vector<uint32_t> rank_of_id;  // kNone: the empty set
    arena.execute([&] {
      resize_fresh(rank_of_id, std::min<uint64_t>(groups.count(), vs.projection_count) + 1);
    });
    uint32_t empty_id = kNone, next_id = 0;
    for (uint32_t& id : ids) {
      if (id == kNone) {
        if (empty_id == kNone) rank_of_id[empty_id = next_id++] = kNone;
        id = empty_id;
        continue;
      }
      uint32_t& at = groups.begin[id];
      if ((at & kSeen) == 0) {
        rank_of_id[next_id] = at - 1;
        at = next_id++ | kSeen;
      }
      id = at & ~kSeen;
    }
    arena.execute([&] { resize_fresh(set_begin, size_t(next_id) + 1); });
    for (size_t id = 0; id < next_id; ++id)
      set_begin[id + 1] = set_begin[id] + (rank_of_id[id] == kNone ? 0 : 1);
    offsets = std::move(keys);
    offsets.resize(set_begin.back());
    arena.execute([&] {
      tbb::parallel_for(tbb::blocked_range<size_t>(0, next_id, kBlock),
                        [&](const tbb::blocked_range<size_t>& r) {
                          std::vector<uint64_t> digits(n_old);
                          for (size_t id = r.begin(); id != r.end(); ++id)
                            if (rank_of_id[id] != kNone)
                              offsets[set_begin[id]] =
                                  offset_of(rank_of_id[id], old_sizes, old_strides, digits.data());
                        });
    });
    vs.sets = ValueSetList::from_arrays(std::move(offsets), std::move(set_begin));
    return;
  }
  // id_of_group holds id + 1, 0 for a group not seen yet.
  std::vector<uint32_t> id_of_group, group_of_id;
  arena.execute([&] {
    resize_fresh(id_of_group, groups.count());
    resize_fresh(group_of_id, std::min<uint64_t>(groups.count(), vs.projection_count) + 1);
  });
  uint32_t empty_id = 0, next_id = 0;
  for (uint32_t& id : ids) {
    const uint32_t g = id;
    uint32_t& known = g == kNone ? empty_id : id_of_group[g];
    if (known == 0) {
      group_of_id[next_id] = g;
      known = ++next_id;
    }
    id = known - 1;
  }
  group_of_id.resize(next_id);
  arena.execute([&] { resize_fresh(set_begin, group_of_id.size() + 1); });
  for (size_t id = 0; id < group_of_id.size(); ++id) {
    const uint32_t g = group_of_id[id];
    set_begin[id + 1] = set_begin[id] + (g == kNone ? 0 : group_size(groups, g));
  }
  offsets = std::move(keys);
  offsets.resize(set_begin.back());
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, group_of_id.size(), 1024),
                      [&](const tbb::blocked_range<size_t>& r) {
                        std::vector<uint64_t> digits(n_old);
                        for (size_t id = r.begin(); id != r.end(); ++id) {
                          const uint32_t g = group_of_id[id];
                          if (g == kNone) continue;
                          write_offsets(groups, g, old_sizes, old_strides, digits.data(),
                                        offsets.data() + set_begin[id]);
                        }
                      });
  });
  vs.sets = ValueSetList::from_arrays(std::move(offsets), std::move(set_begin));
}

}  // namespace

std::optional<EqualitySides> equality_sides(const Program& program, size_t old_slots) {
  const std::vector<Instr>& code = program.code;
  if (code.size() < 3 || code.back().op != OpCode::kEq) return std::nullopt;
  // The first operand ends where the depth last is 1 before the comparison.
  int depth = 0;
  size_t split = 0;
  for (size_t pc = 0; pc + 1 < code.size(); ++pc) {
    const std::optional<int> effect = stack_effect(code[pc].op);
    if (!effect) return std::nullopt;
    depth += *effect;
    if (depth < 1) return std::nullopt;
    if (depth == 1) split = pc + 1;
  }
  if (depth != 2 || split == 0) return std::nullopt;
  const size_t end = code.size() - 1;
  Reads first = reads_of(program, 0, split, old_slots);
  const Reads second = reads_of(program, split, end, old_slots);
  if (first.old_slots == second.old_slots) return std::nullopt;
  const bool old_first = first.old_slots;
  EqualitySides sides;
  sides.old_side = sub_program(program, old_first ? 0 : split, old_first ? split : end);
  sides.new_side = sub_program(program, old_first ? split : 0, old_first ? end : split);
  const std::vector<bool>& read = (old_first ? first : second).new_features;
  for (size_t i = 0; i < read.size(); ++i)
    if (read[i]) sides.old_side_new_features.push_back(i);
  return sides;
}

uint64_t join_evaluations(const Rule& rule, const EqualitySides& sides) {
  uint64_t n = 1;
  const auto times = [&](uint64_t size) {
    n = size != 0 && n > UINT64_MAX / size ? UINT64_MAX : n * size;
  };
  for (const Feature& f : rule.old_defs) times(f.size());
  for (const size_t i : sides.old_side_new_features) times(rule.new_defs[i].size());
  return n;
}

bool tabulate_by_join(const Rule& rule, const EqualitySides& sides,
                      std::span<const uint64_t> old_strides, std::span<const uint64_t> new_sizes,
                      tbb::task_arena& arena, RuleValueSets& vs) {
  const size_t n_old = rule.old_defs.size();
  std::vector<uint64_t> old_sizes;
  uint64_t tuples = 1;
  for (const Feature& f : rule.old_defs) {
    old_sizes.push_back(f.size());
    tuples *= f.size();
  }
  assert(join_evaluations(rule, sides) <= kMaxJoinTuples);  // the caller's budget
  // The combinations of the new features the old side reads (one when it reads none), each with
  // its own groups, and their digits' weights in a combination's index.
  const std::vector<size_t>& over = sides.old_side_new_features;
  std::vector<uint64_t> combination_sizes;
  for (const size_t i : over) combination_sizes.push_back(new_sizes[i]);
  std::vector<uint64_t> combination_strides(over.size(), 1);
  uint64_t combinations = 1;
  for (size_t k = over.size(); k-- > 0;) {
    combination_strides[k] = combinations;
    combinations *= combination_sizes[k];
  }
  std::vector<Groups> groups(combinations);
  std::vector<uint64_t> keys;
  arena.execute([&] { resize_fresh(keys, tuples); });
  std::vector<int64_t> base(rule.program.slot_count(), 0);
  std::vector<uint64_t> combination_digits(over.size());
  for (uint64_t c = 0; c < combinations; ++c) {
    digits_of(c, combination_sizes, combination_digits.data());
    for (size_t k = 0; k < over.size(); ++k)
      base[n_old + over[k]] = rule.new_defs[over[k]].value_of(combination_digits[k]);
    // The other new slots are 0: only hoisted values of the new side read them.
    std::optional<HoistFaults> faults;
    rule.prepare(base.data(), faults);
    if (!old_keys(rule, sides, base, faults ? &*faults : nullptr, old_sizes, arena, keys))
      return false;
    // Every combination's groups are held at once: each in at most 16 bytes a tuple.
    groups[c] = group(keys, combinations == 1 ? uint64_t{1} << 16 : 0, arena);
  }

  // Each projection's group (kNone: no tuple matches), by the new side's value there.
  std::atomic<bool> faulted{false};
  std::vector<uint32_t>& ids = vs.set_of_projection;
  arena.execute([&] { resize_fresh(ids, vs.projection_count); });
  const auto combination_of = [&](const uint64_t* new_digits) {
    uint64_t c = 0;
    for (size_t k = 0; k < over.size(); ++k) c += new_digits[over[k]] * combination_strides[k];
    return c;
  };
  for_blocks(
      arena, vs.projection_count, new_sizes, [&](uint64_t first, uint64_t end, uint64_t* digits) {
        std::vector<int64_t> slots(rule.program.slot_count(), 0);
        int64_t* new_slots = slots.data() + n_old;
        for (size_t k = 0; k < new_sizes.size(); ++k)
          new_slots[k] = rule.new_defs[k].value_of(digits[k]);
        std::optional<HoistFaults> faults;
        try {
          for (uint64_t p = first; p < end; ++p) {
            rule.prepare(slots.data(), faults);
            if (faults) throw EvalFault{};
            ids[p] = groups[combination_of(digits)].find(sides.new_side.run(slots.data(), nullptr));
            advance(digits, new_sizes, rule.new_defs, new_slots);
          }
        } catch (const EvalFault&) {
          faulted.store(true, std::memory_order_relaxed);
        }
      });
  if (faulted.load()) return false;
  if (combinations == 1) {
    number_groups(groups[0], keys, old_sizes, old_strides, arena, vs);
    return true;
  }
  // Several combinations may hold equal sets (`min(old.b, new.cap)` keeps the values below each
  // cap apart): each used group's set is interned by content, in order of first appearance.
  keys = {};
  std::vector<std::vector<uint32_t>> id_of_group(combinations);
  std::optional<uint32_t> empty_id;
  SetTable table(vs.sets);
  std::vector<uint64_t> set, new_digits(new_sizes.size(), 0), digits(n_old);
  for (uint32_t& id : ids) {
    const uint32_t g = id;
    const uint64_t c = combination_of(new_digits.data());
    if (g == kNone) {
      if (!empty_id) empty_id = table.intern({}, hash_set({}));
      id = *empty_id;
    } else {
      std::vector<uint32_t>& known = id_of_group[c];
      if (known.empty()) known.assign(groups[c].count(), kNone);
      if (known[g] == kNone) {
        set.resize(group_size(groups[c], g));
        write_offsets(groups[c], g, old_sizes, old_strides, digits.data(), set.data());
        known[g] = table.intern(set, hash_set(set));
      }
      id = known[g];
    }
    step_digits(new_digits.data(), new_sizes);
  }
  return true;
}

size_t step_digits(uint64_t* digits, std::span<const uint64_t> sizes) {
  for (size_t k = sizes.size(); k-- > 0;) {
    if (++digits[k] < sizes[k]) return k;
    digits[k] = 0;
  }
  return 0;
}

}  // namespace qmigrate::detail
