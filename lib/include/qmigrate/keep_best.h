// Keep-best for a deployed controller: track the returns of the episodes an agent plays,
// block by block, and keep a copy of the agent as it was at the end of the best block so far,
// so that a controller that learned itself into a worse policy can roll back to the best
// table it has had. A controller in the field has no simulator to evaluate its table on; the
// returns it earns are the only evidence, and they include its exploration.
//
// Works with every learning rule; independent of the Agent's own state. Not thread-safe.
//
// Example:
//   qmigrate::KeepBest keep(agent);               // blocks of 100 episodes
//   for (...) { agent.begin_episode(); ...; double r = agent.episode_reward();
//               agent.end_episode(); keep.record(agent, r); }
//   keep.roll_back(agent);                        // agent = the best block's agent
//   keep.save(store, "crossroad@2-best", "agent/crossroad-best", /*replace=*/true);
#pragma once

#include <cstdint>
#include <limits>
#include <optional>
#include <string_view>

#include "qmigrate/agent.h"
#include "qmigrate/store.h"

namespace qmigrate {

struct KeepBestOptions {
  // Episodes per block; a block's mean return is compared with the best block's.
  // REQUIRES: >= 1. Default: 100.
  uint64_t block_episodes = 100;
};

// The kind and version of the record KeepBest::save writes beside the best agent's own.
inline constexpr std::string_view kKeepBestRecordKind = "qmigrate.agent.keep_best";
inline constexpr uint32_t kKeepBestRecordVersion = 1;

class KeepBest {
 public:
  // Throws Error(kInvalid) for invalid options. No block has been measured yet: best() is
  // empty until the first block ends.
  explicit KeepBest(KeepBestOptions options = {});

  // Counts one finished episode of `agent` with return `episode_return` (finite). When a block
  // ends with a mean above the best block's, `agent` is copied as the new best.
  void record(const Agent& agent, double episode_return);
  // Replaces `agent` by the best copy; false (and `agent` unchanged) when no block has ended.
  bool roll_back(Agent& agent) const;

  const std::optional<Agent>& best() const { return best_; }
  // The best block's mean return (-infinity before the first block).
  double best_mean() const { return best_mean_; }
  // Episodes recorded when the best block ended (0 before the first block).
  uint64_t best_at_episode() const { return best_at_; }
  uint64_t episodes() const { return episodes_; }
  const KeepBestOptions& options() const { return options_; }

  // Saves the best agent (Agent::save: `table`, `record_key`) and this monitor's counters
  // under `record_key` + ".keep_best" (the agent first, then the counters: two transactions).
  // Error(kInvalid) when no block has ended; as Agent::save for existing names.
  void save(Store& store, std::string_view table, std::string_view record_key, bool replace) const;
  // The monitor saved by save(), with its best agent. Error kinds as Agent::restore, and
  // kCorruption for a counter record that does not decode.
  static KeepBest restore(const Store& store, std::string_view table, std::string_view record_key);

 private:
  KeepBestOptions options_;
  uint64_t episodes_ = 0;
  uint64_t in_block_ = 0;
  double block_sum_ = 0.0;
  double best_mean_ = -std::numeric_limits<double>::infinity();
  uint64_t best_at_ = 0;
  std::optional<Agent> best_;
};

}  // namespace qmigrate
