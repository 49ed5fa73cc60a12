// The learner-state record of an agent (StoredRecord kind kLearnerRecordKind): everything
// besides the Q-table that a restarted agent needs to continue bit-identically.
//
// Format: a Boost.Serialization *text* archive of LearnerState, class version ==
// kLearnerRecordVersion. Text, not binary: Boost's binary archives write native endianness and
// native integer sizes, so a record saved on one architecture may not load on another, while a
// controller's store is expected to move between machines (trained on a workstation, deployed
// on a board). Inside the text archive every double is stored as its IEEE-754 bit pattern
// (uint64), so no value depends on decimal formatting or the stream's locale, and the RNG state
// is mt19937_64's textual representation, which the C++ standard fixes. Lengths are written
// explicitly and checked against the record's size before anything is allocated.
//
// Fields in order (version 1) — these are written to disk; append, never reorder:
//   table_name, schema_id, table_hash, from_table        strings
//   pair_count                                           uint64
//   policy (0 greedy, 1 epsilon-greedy, 2 softmax)       uint32
//   epsilon, tau scale, tau decay, tau floor, alpha, gamma   double bits
//   seed                                                 uint64
//   uncertainty enabled (0/1), width_scale option, width_scale resolved   uint32, double bits x2
//   episodes, steps                                      uint64
//   in_episode (0/1)                                     uint32
//   episode_reward                                       double bits
//   rng_state                                            string
//   visited pairs: count, then (pair, visits) per pair with visits > 0, pairs ascending
//                                                        (versions 1 and 2 only; since version
//                                                        3 the visit counts are a payload array)
// Appended in version 2 (a version 1 record reads as their defaults):
//   tau clock (0 episodes, 1 steps)                      uint32
//   reward check: on_bad (0 refuse, 1 clamp), min, max   uint32, double bits x2
//   keep_intervals (0/1)                                 uint32
//   skipped_rewards                                      uint64
// Appended in version 3: the manifest of the per-pair arrays, stored as payload chunks next to
// the record (agent/learner_payload.h):
//   array count                                          uint64
//   per array: name                                      string
//              element_size, elements, chunk count       uint32, uint64, uint64
//              per chunk: codec, stored bytes, XXH3-64 of the raw bytes   uint32, uint64 x2
//   the end marker "end"                                 string; always the last field (a
//                                                        later version appends before it)
//
// Adding to the record: a small field goes into LearnerState, then into save() and, under
// `if (version >= N)`, load() in learner_state.cpp (before the end marker), with
// kLearnerRecordVersion raised to N (a record of an older version reads as the field's default); a
// per-pair array is one line in for_each_array() (agent/persistence.cpp) and needs no new version,
// since the manifest lists the arrays by name (an array an older record does not list restores as
// create() sets it; a name this library does not know is Error(kUnsupported)).
#pragma once

#include <cstddef>
#include <cstdint>
#include <limits>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace qmigrate::agent {

// One payload chunk of a per-pair array (agent/learner_payload.h).
struct PayloadChunk {
  uint32_t codec = 0;         // store_format::Codec: kRaw or kZstd
  uint64_t stored_bytes = 0;  // the length of the chunk record's bytes
  uint64_t checksum = 0;      // XXH3-64 of the chunk's raw little-endian bytes
};
// A per-pair array of the learner: every chunk holds store_format::kChunkBytes raw bytes but
// the last, which holds the rest.
struct PayloadArray {
  std::string name;           // e.g. "visits"; no '#' or '.'
  uint32_t element_size = 0;  // bytes per element
  uint64_t elements = 0;      // the table's pair count
  std::vector<PayloadChunk> chunks;
};

struct LearnerState {
  std::string table_name;
  std::string schema_id;
  std::string table_hash;
  std::string from_table;
  uint64_t pair_count = 0;

  uint32_t policy = 0;
  double epsilon = 0, tau_scale = 0, tau_decay = 0, tau_floor = 0, alpha = 0, gamma = 0;
  uint64_t seed = 0;
  uint32_t uncertainty_enabled = 0;
  double uncertainty_width_scale = 0;
  double width_scale = 0;

  uint64_t episodes = 0;
  uint64_t steps = 0;
  uint32_t in_episode = 0;
  double episode_reward = 0;
  std::string rng_state;

  // Versions 1 and 2 only (read, never written): the visit counts, sparse.
  std::vector<uint64_t> visited_pairs;  // ascending
  std::vector<uint32_t> visit_counts;   // > 0, parallel to visited_pairs

  // Version 2; the defaults are what a version 1 record means.
  uint32_t tau_clock = 0;
  uint32_t reward_on_bad = 0;
  double reward_min = std::numeric_limits<double>::lowest();
  double reward_max = std::numeric_limits<double>::max();
  uint32_t keep_intervals = 0;
  uint64_t skipped_rewards = 0;

  // Version 3: the per-pair arrays saved as payload chunks.
  std::vector<PayloadArray> arrays;
};

// Policy values in the record. Written to disk; never reuse a number.
inline constexpr uint32_t kPolicyGreedy = 0;
inline constexpr uint32_t kPolicyEpsilonGreedy = 1;
inline constexpr uint32_t kPolicySoftmax = 2;
inline constexpr uint32_t kClockEpisodes = 0;
inline constexpr uint32_t kClockSteps = 1;
inline constexpr uint32_t kRewardRefuse = 0;
inline constexpr uint32_t kRewardClamp = 1;

std::vector<std::byte> encode(const LearnerState& state);
// Throws Error(kCorruption) naming `origin` when the bytes do not decode (or
// Error(kUnsupported) for a layout newer than this library's). Checks only the archive's
// structure; the caller checks the values against the table.
LearnerState decode(std::span<const std::byte> bytes, std::string_view origin);

}  // namespace qmigrate::agent
