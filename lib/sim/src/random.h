// Platform-independent draws from std::mt19937_64 (whose output sequence the standard fixes;
// the std:: distributions are implementation-defined, so they are not used).
#pragma once

#include <cassert>
#include <cstdint>
#include <random>

namespace qmigrate::sim::detail {

// Uniform in [0, n) by rejection. REQUIRES: n >= 1.
// Not Agent::uniform_below, which rejects the lowest draws: sharing would change a stream.
inline uint64_t uniform_below(std::mt19937_64& rng, uint64_t n) {
  assert(n >= 1);
  const uint64_t limit = UINT64_MAX - UINT64_MAX % n;  // a multiple of n
  uint64_t draw = rng();
  while (draw >= limit) draw = rng();
  return draw % n;
}

// True with probability p (exact for p = 0 and p = 1); always one draw.
inline bool bernoulli(std::mt19937_64& rng, double p) {
  const double u = static_cast<double>(rng() >> 11) * 0x1.0p-53;  // [0, 1)
  return u < p;
}

}  // namespace qmigrate::sim::detail
