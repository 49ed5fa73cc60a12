// The agent runtime for deployed controllers: load a Q-table, turn observations into state
// indices, act (greedy, epsilon-greedy, softmax with the paper's temperature schedules), keep
// learning with tabular Q-learning, and persist the table and the learner state so that a
// restarted controller continues bit-identically to one that never stopped.
//
// Algorithm: one-step Q-learning (Watkins 1989; Sutton and Barto, 2nd ed., Section 6.5) with
// the settings of Mousavi, Araabi, Nili Ahmadabadi, "Context Transfer in Reinforcement Learning
// Using Action-Value Functions" (2014), Section 7 (softmax, alpha 0.1, gamma 0.9,
// tau = e^(-0.1 n) + 0.5 on the farm, tau = 5 e^(-0.1 n) + 0.5 on the crossroad).
//
// Thread safety: an Agent is used by one thread at a time. Agents do not share state.
//
// Example:
//   auto store = qmigrate::Store::open("crossroad.db", qmigrate::Store::Access::kReadWrite);
//   qmigrate::AgentOptions options;                       // softmax, alpha 0.1, gamma 0.9
//   options.temperature = qmigrate::kCrossroadTemperature;
//   auto agent = qmigrate::Agent::load(store, "crossroad@2", options);
//   agent.begin_episode();
//   uint64_t s = agent.parse_state("occ_v=3,occ_h=0,green=V");
//   uint64_t a = agent.act(s);          // agent.format_action(a) == "act=C" or "act=N"
//   ...                                 // apply a, observe reward r and next state s2
//   agent.learn(s, a, r, s2, /*terminal=*/false);
//   agent.end_episode();
//   agent.save(store, "crossroad@2-trained", "agent/crossroad", /*replace=*/true);
//   auto resumed = qmigrate::Agent::restore(store, "crossroad@2-trained", "agent/crossroad");
#pragma once

#include <cmath>
#include <cstdint>
#include <random>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"

namespace qmigrate {

// The paper's learning rate and discount factor (Section 7.1 and 7.2).
inline constexpr double kPaperAlpha = 0.1;
inline constexpr double kPaperGamma = 0.9;

enum class Policy {
  kGreedy,         // argmax_a Q(s, a); ties broken uniformly by the agent's RNG
  kEpsilonGreedy,  // with probability epsilon a uniformly random action, else greedy
  kSoftmax,        // P(a) = exp(Q(s,a)/tau) / sum_b exp(Q(s,b)/tau), tau from the schedule
};

// Softmax temperature as a function of the episode number n (0 for the first episode):
// tau(n) = scale * exp(-decay * n) + floor.
// REQUIRES: all finite, scale >= 0, decay >= 0, floor > 0 (so tau > 0 always).
struct TemperatureSchedule {
  double scale = 1.0;
  double decay = 0.1;
  double floor = 0.5;

  double tau(uint64_t episode) const {
    return scale * std::exp(-decay * static_cast<double>(episode)) + floor;
  }
};

// The farm robots' schedule (Section 7.1): tau = e^(-0.1 n) + 0.5.
inline constexpr TemperatureSchedule kFarmTemperature{1.0, 0.1, 0.5};
// The crossroad controller's schedule (Section 7.2): tau = 5 e^(-0.1 n) + 0.5.
inline constexpr TemperatureSchedule kCrossroadTemperature{5.0, 0.1, 0.5};
// A constant temperature tau.
constexpr TemperatureSchedule constant_temperature(double tau) { return {0.0, 0.0, tau}; }

// Trust a transferred start value according to its interval (docs/reference.md, "Transfer
// semantics": a migrated table keeps lo, hi and the number of covering sources per pair). A pair's
// untrust is
//   u = 1                                  when no source covers it (its q is only --default),
//   u = min(1, (hi - lo) / width_scale)    otherwise,
// and the update of a pair visited n times before uses the step size
//   alpha_t = max(alpha, u / (1 + n)),
// so the first update of an untrusted pair replaces its start value (alpha_t = 1), an exact
// transfer (hi == lo) learns at alpha from the start, and after a few visits every pair is
// back at alpha. Off by default: whether it helps is measured by qlab before it becomes one.
// Has no effect on a table that is not migrated (no lo, hi, sources).
struct UncertaintyStep {
  // Default: false (every update uses alpha).
  bool enabled = false;
  // The width hi - lo that counts as fully untrusted. 0 means the largest finite hi - lo of
  // the table the agent starts from. REQUIRES: finite, >= 0. Default: 0.
  double width_scale = 0.0;
};

struct AgentOptions {
  // Default: kSoftmax (the paper's policy).
  Policy policy = Policy::kSoftmax;
  // Exploration probability of kEpsilonGreedy. REQUIRES: 0 <= epsilon <= 1. Default: 0.1.
  double epsilon = 0.1;
  // Temperature of kSoftmax by episode. Default: kFarmTemperature (tau = e^(-0.1 n) + 0.5).
  TemperatureSchedule temperature = kFarmTemperature;
  // Learning rate. REQUIRES: 0 < alpha <= 1. Default: kPaperAlpha (0.1).
  double alpha = kPaperAlpha;
  // Discount factor. REQUIRES: 0 <= gamma <= 1. Default: kPaperGamma (0.9).
  double gamma = kPaperGamma;
  // Seed of the agent's RNG (std::mt19937_64), which makes every run reproducible. Default: 1.
  uint64_t seed = 1;
  // Default: off.
  UncertaintyStep uncertainty_step;
};

// Throws Error(kInvalid) naming the first option that breaks its REQUIRES.
void validate(const AgentOptions& options);

// Feature values by name, e.g. {{"occ_v", "3"}, {"occ_h", "0"}, {"green", "V"}}.
using FeatureValues = std::vector<std::pair<std::string, std::string>>;

// The kind and version of the learner-state record (StoredRecord) that save() writes. These
// are written to disk and must not be changed; a new layout gets a new version.
inline constexpr std::string_view kLearnerRecordKind = "qmigrate.agent.learner";
inline constexpr uint32_t kLearnerRecordVersion = 1;

class Agent {
 public:
  // Starts learning from `table` (trained, imported or migrated). `from_table` names it in the
  // lineage of saved tables ("trained N episodes from crossroad@2").
  // Throws Error(kInvalid) for invalid options, a table whose size does not match its schema,
  // or a non-finite q value.
  static Agent create(QTable table, const AgentOptions& options, std::string from_table = {});
  // create() with the stored table `table` (read and verified by Store::read).
  static Agent load(const Store& store, std::string_view table, const AgentOptions& options);
  // Continues a saved agent: the table `table` and the learner record `record_key` written
  // together by save(). The options are the saved ones. Throws Error: kNotFound (no such table
  // or record), kInvalid (a record of another kind or of another table), kUnsupported (a newer
  // record version), kCorruption (a record that does not decode or does not fit the table).
  static Agent restore(const Store& store, std::string_view table, std::string_view record_key);

  Agent(Agent&&) noexcept = default;
  Agent& operator=(Agent&&) noexcept = default;
  Agent(const Agent&) = default;
  Agent& operator=(const Agent&) = default;

  // --- Observations. Errors are Error(kInvalid) naming the feature or item.
  // Every state feature exactly once, by name; values as text ("3", "V").
  uint64_t encode_state(const FeatureValues& values) const;
  // "occ_v=3,occ_h=0,green=V".
  uint64_t parse_state(std::string_view assignment) const;
  // One digit per state feature in schema order (an int's value - min, an enum's position).
  uint64_t encode_state_digits(std::span<const uint64_t> digits) const;
  FeatureValues decode_state(uint64_t state) const;
  std::string format_state(uint64_t state) const;
  // The actuator values of an action index, e.g. {{"act", "C"}}, and "act=C".
  FeatureValues decode_action(uint64_t action) const;
  std::string format_action(uint64_t action) const;

  // --- Acting. REQUIRES: state < schema().state_count().
  // An action by the configured policy; draws from the RNG.
  uint64_t act(uint64_t state);
  // argmax_a Q(state, a); among equal maxima one uniformly at random (an RNG draw only when
  // there is a tie).
  uint64_t greedy_action(uint64_t state);
  // The softmax probabilities of the state's actions at the current temperature.
  std::vector<double> action_probabilities(uint64_t state) const;
  // The current softmax temperature, tau(episodes()).
  double temperature() const { return options_.temperature.tau(episodes_); }

  // --- Learning: Q(s,a) += alpha_t * (r + gamma * max_a' Q(s',a') - Q(s,a)), without the
  // bootstrap term when `terminal` (then `next_state` is ignored). alpha_t is alpha unless
  // options().uncertainty_step is enabled. Counts the visit of (s, a).
  // REQUIRES: state, next_state < state_count(), action < action_count(), reward finite.
  void learn(uint64_t state, uint64_t action, double reward, uint64_t next_state, bool terminal);
  // The step size the next learn(state, action, ...) will use.
  double step_size(uint64_t state, uint64_t action) const;

  // --- Episodes: the episode counter drives the temperature schedule.
  // REQUIRES: not in an episode.
  void begin_episode();
  // REQUIRES: in an episode. Increments episodes().
  void end_episode();
  bool in_episode() const { return in_episode_; }
  // Completed episodes, counted over the agent's whole life (across save and restore).
  uint64_t episodes() const { return episodes_; }
  // learn() calls over the agent's whole life.
  uint64_t steps() const { return steps_; }
  // Sum of the rewards given to learn() since begin_episode().
  double episode_reward() const { return episode_reward_; }

  // --- Persistence. Writes, in one Store::Transaction, the table under `table` (lineage
  // {"kind":"training","trained_episodes":N,"from_table":...}) and the learner state under
  // `record_key` (kLearnerRecordKind, kLearnerRecordVersion). An existing table or record is
  // Error(kExists) unless `replace`. May be called inside an episode. A migrated start's lo, hi
  // and sources are kept in the saved table (the uncertainty step needs them after a restart).
  // The record is a portable Boost.Serialization text archive (lib/src/agent/learner_state.h)
  // holding the episode and step counts, the RNG state, the visit counts (sparse), the options
  // and the name, schema and content hash of the table it belongs to.
  void save(Store& store, std::string_view table, std::string_view record_key, bool replace) const;

  const QTable& table() const { return table_; }
  const Schema& schema() const { return table_.schema; }
  const AgentOptions& options() const { return options_; }
  const std::string& from_table() const { return from_table_; }
  // How often learn() updated the pair state * |A| + action (saturates at 2^32 - 1).
  uint32_t visits(uint64_t state, uint64_t action) const;
  double q(uint64_t state, uint64_t action) const;

  struct Access;  // for the persistence code in lib/src/agent

 private:
  Agent() = default;
  uint64_t uniform_below(uint64_t n);
  double uniform01();

  QTable table_;
  AgentOptions options_;
  std::string from_table_;
  double width_scale_ = 0.0;      // resolved uncertainty_step.width_scale
  std::vector<uint32_t> visits_;  // per pair
  std::mt19937_64 rng_;
  uint64_t episodes_ = 0;
  uint64_t steps_ = 0;
  bool in_episode_ = false;
  double episode_reward_ = 0.0;
  std::vector<double> scratch_;  // softmax weights, |A| entries; not part of the state
};

}  // namespace qmigrate
