// Internal: distinct value sets interned by content (value_sets.cpp, equality_join.cpp): each
// set once in a ValueSetList, its id in order of first insertion.
#pragma once

#include <algorithm>
#include <cassert>
#include <cstdint>
#include <span>
#include <vector>

#include "relation/value_sets.h"

namespace qmigrate::detail {

inline uint64_t mix64(uint64_t x) {  // splitmix64 finalizer
  x ^= x >> 30;
  x *= 0xbf58476d1ce4e5b9ULL;
  x ^= x >> 27;
  x *= 0x94d049bb133111ebULL;
  x ^= x >> 31;
  return x;
}

inline uint64_t hash_set(std::span<const uint64_t> set) {
  uint64_t h = mix64(set.size() + 0x9e3779b97f4a7c15ULL);
  for (uint64_t x : set) h = mix64(h ^ (x + 0x9e3779b97f4a7c15ULL));
  return h;
}

// Distinct sets with a hash index; ids in order of insertion. The index is open addressing
// (linear probing, at most half full) in one array: a rule with millions of distinct sets (a
// shift of a sensor of 4Mi values) interns them without a heap node each.
class SetTable {
 public:
  explicit SetTable(ValueSetList& sets) : sets_(sets), slots_(16) {}
  // With singletons of offsets k * stride for k < count indexed directly by k, without hashing:
  // a rule whose every projection relates to one old tuple of its own (two readings packed into
  // one code) has as many sets as projections, and their offsets follow the projections.
  // The index is made at the first singleton, so a rule of larger sets does not pay for it.
  SetTable(ValueSetList& sets, uint64_t stride, uint64_t count)
      : sets_(sets), slots_(16), stride_(stride), singleton_count_(count) {}

  // The id of `set`, appending it to the table when it is new.
  uint32_t intern(std::span<const uint64_t> set, uint64_t hash) {
    if (singleton_count_ != 0 && set.size() == 1 && set[0] % stride_ == 0 &&
        set[0] / stride_ < singleton_count_) {
      if (singletons_.empty()) singletons_.assign(singleton_count_, kEmpty);
      uint32_t& id = singletons_[set[0] / stride_];
      if (id == kEmpty) {
        assert(sets_.size() < kEmpty);
        id = static_cast<uint32_t>(sets_.size());
        sets_.push_back(set);
      }
      return id;
    }
    if (2 * (sets_.size() + 1) > slots_.size()) grow();
    const size_t mask = slots_.size() - 1;
    const auto tag = static_cast<uint32_t>(hash);
    for (size_t i = tag & mask;; i = (i + 1) & mask) {
      Slot& slot = slots_[i];
      if (slot.id == kEmpty) {
        assert(sets_.size() < kEmpty);
        slot = {tag, static_cast<uint32_t>(sets_.size())};
        sets_.push_back(set);
        return slot.id;
      }
      if (slot.tag == tag && std::ranges::equal(sets_[slot.id], set)) return slot.id;
    }
  }

 private:
  static constexpr uint32_t kEmpty = UINT32_MAX;
  // The hash's low 32 bits, which place the slot (ids are 32-bit, so there are at most 2^33
  // slots; past 2^32 the placement repeats, which probing tolerates), and the set's id: 8
  // bytes, so that millions of sets index in half the memory.
  struct Slot {
    uint32_t tag = 0;
    uint32_t id = kEmpty;
  };

  void grow() {
    std::vector<Slot> old(slots_.size() * 2);
    old.swap(slots_);
    const size_t mask = slots_.size() - 1;
    for (const Slot& slot : old) {
      if (slot.id == kEmpty) continue;
      size_t i = slot.tag & mask;
      while (slots_[i].id != kEmpty) i = (i + 1) & mask;
      slots_[i] = slot;
    }
  }

  ValueSetList& sets_;
  std::vector<Slot> slots_;  // a power of two
  uint64_t stride_ = 1;
  uint64_t singleton_count_ = 0;
  std::vector<uint32_t> singletons_;  // the id of {k * stride_}, or kEmpty
};

}  // namespace qmigrate::detail
