// The agent runtime for deployed controllers: load a Q-table, turn observations into state
// indices, act (greedy, epsilon-greedy, softmax with the paper's temperature schedules), keep
// learning with tabular Q-learning, and persist the table and the learner state so that a
// restarted controller continues bit-identically to one that never stopped. Learning rules
// that use a migrated table's structure (prior-residual, prior-tiles, guarded, guarded-tiles,
// proven-tiles) are AgentOptions::learner (qmigrate/learners.h); a keep-best monitor is
// qmigrate/keep_best.h.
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
//   agent.save(store, "crossroad@2-trained", "agent/crossroad", {.replace = true});
//   auto resumed = qmigrate::Agent::restore(store, "crossroad@2-trained", "agent/crossroad");
#pragma once

#include <atomic>
#include <cmath>
#include <cstdint>
#include <exception>
#include <filesystem>
#include <limits>
#include <memory>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "qmigrate/learners.h"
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

// What the temperature schedule counts: completed episodes (episodic tasks, the paper's
// setting) or learn() calls (continuing tasks that never end an episode).
enum class TemperatureClock { kEpisodes, kSteps };

// Softmax temperature as a function of n, the clock's count (0 at the start):
// tau(n) = scale * exp(-decay * n) + floor.
// REQUIRES: all finite, scale >= 0, decay >= 0, floor > 0 (so tau > 0 always).
struct TemperatureSchedule {
  double scale = 1.0;
  double decay = 0.1;
  double floor = 0.5;
  // Default: kEpisodes. With kSteps choose a decay per step (e.g. 1e-5, not 0.1).
  TemperatureClock clock = TemperatureClock::kEpisodes;

  double tau(uint64_t n) const { return scale * std::exp(-decay * static_cast<double>(n)) + floor; }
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

  bool operator==(const UncertaintyStep&) const = default;
};

// What learn() does with a reward outside [min, max] (NaN and the infinities are always
// outside). Such a reward is never learned as it is.
enum class BadReward {
  kRefuse,  // learn() throws Error(kInvalid); nothing is learned or counted
  kClamp,   // clamped into [min, max] and learned; a NaN is skipped (see skipped_rewards())
};
struct RewardCheck {
  // Default: kRefuse.
  BadReward on_bad = BadReward::kRefuse;
  // The accepted range. REQUIRES: finite, min <= max. Default: all finite rewards.
  double min = std::numeric_limits<double>::lowest();
  double max = std::numeric_limits<double>::max();
};

struct AgentOptions {
  // Default: kSoftmax (the paper's policy).
  Policy policy = Policy::kSoftmax;
  // Exploration probability of kEpsilonGreedy. REQUIRES: 0 <= epsilon <= 1. Default: 0.1.
  double epsilon = 0.1;
  // Temperature of kSoftmax. Default: kFarmTemperature (tau = e^(-0.1 n) + 0.5 by episode).
  TemperatureSchedule temperature = kFarmTemperature;
  // Learning rate. REQUIRES: 0 < alpha <= 1. Default: kPaperAlpha (0.1).
  double alpha = kPaperAlpha;
  // Discount factor. REQUIRES: 0 <= gamma <= 1. Default: kPaperGamma (0.9).
  double gamma = kPaperGamma;
  // Seed of the agent's RNG (std::mt19937_64), which makes every run reproducible. Default: 1.
  uint64_t seed = 1;
  // Default: off.
  UncertaintyStep uncertainty_step;
  // Default: refuse non-finite rewards.
  RewardCheck reward_check;
  // Keep a migrated table's lo, hi and sources (interval(), and saved with the table) even when
  // the uncertainty step is off. Default: false: unless uncertainty_step.enabled they are not
  // read by load(), restore() and read_table() and are dropped by create() (a 4.2M-pair
  // migrated table then takes 48 instead of 136 MiB).
  bool keep_intervals = false;
  // The learning rule (qmigrate/learners.h). Rules other than kQLearning group the states by
  // the migrated intervals, so they keep lo, hi and sources as keep_intervals does.
  // Default: kQLearning.
  LearnerOptions learner;
};

// Throws Error(kInvalid) naming the first option that breaks its REQUIRES.
void validate(const AgentOptions& options);

// Whether an agent with these options keeps a migrated table's lo, hi and sources
// (uncertainty_step.enabled, keep_intervals, or a learning rule other than Q-learning, which
// groups the states by them).
inline bool uses_intervals(const AgentOptions& options) {
  return options.uncertainty_step.enabled || options.keep_intervals ||
         options.learner.rule != LearningRule::kQLearning;
}
// The fields Agent::load, restore and read_table read: q, and lo, hi, sources only when
// uses_intervals(options), so that a 4.2M-pair migrated table never takes more than its q
// (and the visit counts) in memory.
ReadOptions fields_to_read(const AgentOptions& options);

// Feature values by name, e.g. {{"occ_v", "3"}, {"occ_h", "0"}, {"green", "V"}}.
using FeatureValues = std::vector<std::pair<std::string, std::string>>;

// The kind and version of the learner-state record (StoredRecord) that save() writes. These
// are written to disk and must not be changed; a new layout gets a new version.
inline constexpr std::string_view kLearnerRecordKind = "qmigrate.agent.learner";
inline constexpr uint32_t kLearnerRecordVersion = 4;  // 4 adds the learning rule

// What Agent::save wrote: the table (Store::write's report) and the payload chunks of the
// learner's per-pair arrays (visit counts), of which only_changed_chunks keeps the unchanged.
struct SaveReport {
  WriteReport table;
  uint64_t payload_chunks_written = 0;
  uint64_t payload_chunks_unchanged = 0;
};

// Actions a state allows: one byte per action of the schema, non-zero = allowed.
using ActionMask = std::span<const uint8_t>;

// How a learn() step ended. kTruncated (a time limit, a reset by the operator) bootstraps from
// the next state like kContinues, since the state itself is not final (Pardo et al., "Time
// Limits in Reinforcement Learning", 2018); only kTerminal drops the bootstrap term.
enum class Transition { kContinues, kTerminal, kTruncated };

// A migrated pair's transferred interval and the number of source pairs that cover it.
struct PairInterval {
  double lo = 0.0;
  double hi = 0.0;
  uint32_t sources = 0;
};

// Views of Q for controllers that compute with Eigen: row-major, |S| x |A| (one row a state).
using QRowView = Eigen::Map<const Eigen::Matrix<double, 1, Eigen::Dynamic>>;
using QTableView =
    Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;

// A stored table read for Agent::adopt(): checked like Agent::create checks a table, and with
// the identity (creation time, content hash) that Agent::table_replaced() compares.
struct LoadedTable {
  std::string name;
  QTable table;
  std::string created;
  std::string content_hash;
};

// Errors: every misuse and bad input is Error(kInvalid) (in Release builds too) and leaves the
// agent unchanged; the message names the agent's table (name()): the table given to load() or
// restore(), or create()'s from_table (the schema id without one).
class Agent {
 public:
  // Starts learning from `table` (trained, imported or migrated). `from_table` names it in the
  // lineage of saved tables ("trained N episodes from crossroad@2") and in errors.
  // Throws Error(kInvalid) for invalid options, a table whose size does not match its schema,
  // or a non-finite q value.
  static Agent create(QTable table, const AgentOptions& options, std::string from_table = {});
  // create() with the stored table `table` (read and verified by Store::read).
  static Agent load(const Store& store, std::string_view table, const AgentOptions& options);
  // Continues a saved agent: the table `table` and the learner record `record_key` written
  // together by save(). The options are the saved ones. Throws Error: kNotFound (no such table
  // or record), kInvalid (a record of another kind or of another table), kUnsupported (a newer
  // record version), kCorruption (a record that does not decode or does not fit the table).
  // The restored agent is in the state save() saw, inside an episode if it was saved in one
  // (see begin_episode() for what a restarted controller does then).
  static Agent restore(const Store& store, std::string_view table, std::string_view record_key);
  // restore() with `options` in place of the saved ones (all of them are applied, validated
  // first), except the seed: the RNG continues from its saved state and options().seed stays
  // the saved one.
  static Agent restore(const Store& store, std::string_view table, std::string_view record_key,
                       const AgentOptions& options);

  Agent(Agent&&) noexcept = default;
  Agent& operator=(Agent&&) noexcept = default;
  Agent(const Agent&) = default;
  Agent& operator=(const Agent&) = default;

  // --- Observations. Errors are Error(kInvalid) naming the feature or item.
  // Every state feature exactly once, by name; values as text ("3", "V").
  uint64_t encode_state(const FeatureValues& values) const;
  // The state features' values as text in schema order ({"3", "0", "V"}); allocates nothing.
  uint64_t encode_state_values(std::span<const std::string_view> values) const;
  // "occ_v=3,occ_h=0,green=V".
  uint64_t parse_state(std::string_view assignment) const;
  // One digit per state feature in schema order (an int's value - min, an enum's position).
  uint64_t encode_state_digits(std::span<const uint64_t> digits) const;
  FeatureValues decode_state(uint64_t state) const;
  std::string format_state(uint64_t state) const;
  // The actuator values of an action index, e.g. {{"act", "C"}}, and "act=C".
  FeatureValues decode_action(uint64_t action) const;
  std::string format_action(uint64_t action) const;

  // --- Acting. A state outside [0, state_count()) is Error(kInvalid). With a mask, only the
  // allowed actions are chosen (a mask of another size than action_count(), or one that allows
  // nothing, is Error(kInvalid)); without one, every action.
  // An action by the configured policy; draws from the RNG.
  uint64_t act(uint64_t state);
  uint64_t act(uint64_t state, ActionMask allowed);
  // argmax_a Q(state, a); among equal maxima one uniformly at random (an RNG draw only when
  // there is a tie).
  uint64_t greedy_action(uint64_t state);
  uint64_t greedy_action(uint64_t state, ActionMask allowed);
  // The softmax probabilities of the state's actions at the current temperature.
  std::vector<double> action_probabilities(uint64_t state) const;
  // The same into the caller's buffer of action_count() entries (masked actions get 0).
  void action_probabilities(uint64_t state, std::span<double> out, ActionMask allowed = {}) const;
  // The current softmax temperature: tau(episodes()) or tau(steps()), by the schedule's clock.
  double temperature() const {
    const TemperatureSchedule& t = options_.temperature;
    return t.tau(t.clock == TemperatureClock::kSteps ? steps_ : episodes_);
  }

  // --- Learning: Q(s,a) += alpha_t * (r + gamma * max_a' Q(s',a') - Q(s,a)), without the
  // bootstrap term when the transition is kTerminal (then `next_state` is not used). The max
  // runs over the actions `next_allowed` allows (all without a mask). alpha_t is alpha unless
  // options().uncertainty_step is enabled. Counts the visit of (s, a) and the step. With
  // another options().learner.rule, Q is that rule's estimate and the update is the rule's.
  // Error(kInvalid), nothing changed: a state or action out of range, a reward that
  // options().reward_check refuses, or an update that would make Q(s,a) or the episode reward
  // non-finite (overflow). Returns false when the reward was skipped (a NaN under kClamp).
  bool learn(uint64_t state, uint64_t action, double reward, uint64_t next_state,
             Transition transition, ActionMask next_allowed = {});
  // `terminal` true is Transition::kTerminal, false kContinues.
  bool learn(uint64_t state, uint64_t action, double reward, uint64_t next_state, bool terminal) {
    return learn(state, action, reward, next_state,
                 terminal ? Transition::kTerminal : Transition::kContinues);
  }
  // The step size the next learn(state, action, ...) will use.
  double step_size(uint64_t state, uint64_t action) const;

  // --- Episodes: the episode counter drives an episode-clocked temperature schedule.
  // Begins an episode. Inside an episode it first ends the open one as end_episode() would
  // (it counts): that is what a controller restarted from a save made mid-episode does when it
  // starts its loop afresh. To continue the saved episode instead, do not call it.
  void begin_episode();
  // Increments episodes(). Error(kInvalid) outside an episode (nothing is counted).
  void end_episode();
  bool in_episode() const { return in_episode_; }
  // Completed episodes, counted over the agent's whole life (across save and restore).
  uint64_t episodes() const { return episodes_; }
  // learn() calls that learned, over the agent's whole life.
  uint64_t steps() const { return steps_; }
  // Rewards that learn() skipped (NaN under BadReward::kClamp), over the agent's whole life.
  uint64_t skipped_rewards() const { return skipped_rewards_; }
  // Sum of the rewards learned since begin_episode() (after clamping).
  double episode_reward() const { return episode_reward_; }

  // --- Configuration while running. Each validates like validate(AgentOptions) and throws
  // Error(kInvalid) without changing anything. The seed cannot change (the RNG runs on).
  // Another learner.rule starts the new rule from the current estimates (current_table()), its
  // groups from the intervals the agent keeps; the same rule with other parameters keeps its
  // state.
  void set_options(const AgentOptions& options);
  void set_policy(Policy policy);
  void set_epsilon(double epsilon);
  void set_temperature(const TemperatureSchedule& schedule);
  void set_alpha(double alpha);
  void set_gamma(double gamma);

  // --- Persistence. Writes, in one Store::Transaction, the table under `table` (lineage
  // {"kind":"training","trained_episodes":N,"from_table":...}) and the learner state under
  // `record_key` (kLearnerRecordKind, kLearnerRecordVersion). An existing table or record is
  // Error(kExists) unless `options.replace`; `options.only_changed_chunks` rewrites only the
  // table chunks that changed since the last save. May be called inside an episode. A migrated
  // start's lo, hi and sources are kept in the saved table when the agent keeps them (uncertainty
  // step or keep_intervals). The record is a small portable Boost.Serialization text archive
  // (lib/src/agent/learner_state.h) holding the episode and step counts, the RNG state, the
  // options, the name, schema and content hash of the table it belongs to, and the manifest of
  // the per-pair arrays (the visit counts), which are stored like a table's payload: 4 MiB
  // chunks, checksummed, compressed when that pays, as records "<record_key>#visits.<i>"
  // (only_changed_chunks keeps those unchanged since the last save too). Everything save()
  // writes is accepted by restore(). Records of versions 1 and 2 (sparse visit counts in the
  // archive) are still restored.
  SaveReport save(Store& store, std::string_view table, std::string_view record_key,
                  const WriteOptions& options = {}) const;
  // save() that never waits for another writer: nullopt at once, nothing written, when another
  // connection holds the store's write lock (where save() waits up to the store's busy timeout
  // and then throws Error(kBusy)). Other failures throw like save(). With the rollback journal
  // the commit may still wait for a reader in the middle of a read; with StoreOptions kWal not.
  std::optional<SaveReport> try_save(Store& store, std::string_view table,
                                     std::string_view record_key,
                                     const WriteOptions& options = {}) const;

  // --- Live reload: a controller that runs on while `qmigrate` migrates or retrains the table
  // it started from (the table named name()).
  // Whether name() in `store` is another table than the one this agent holds: another
  // content hash or creation time (one indexed query). Error(kNotFound) when it was removed.
  // false for an agent made by create() (nothing to compare).
  bool table_replaced(const Store& store) const;
  // Reads and checks `table` for adopt(), dropping lo, hi and sources unless `options` use
  // them. Touches no agent: run it in another thread (with its own Store) to keep a 4.2M-pair
  // read (tens to hundreds of ms) out of the control loop.
  static LoadedTable read_table(const Store& store, std::string_view table,
                                const AgentOptions& options);
  // Continues on `next` (a move, no copy): the episode and step counts, the episode state, the
  // RNG and the options stay. The visit counts stay when `next` has the agent's schema (the
  // same pairs, e.g. a retrained table), and start again at 0 for another schema (a migrated
  // table: its pairs are new to this agent, their start values unlearned); the uncertainty
  // step's width scale is resolved anew. The learning rule starts again from next.table (its
  // values become the start values, its intervals the groups). name() and from_table() become
  // next.name. State
  // indices of another schema mean other states: encode the next observation anew.
  // Checks next.table again (a scan of q, a few ms for 4.2M pairs): Error(kInvalid), agent
  // unchanged, when it does not fit its schema or has a non-finite value.
  void adopt(LoadedTable next);
  // read_table(store, name(), options()) then adopt(), in the caller's thread.
  void reload(const Store& store);

  // --- Accessors. A state or action out of range is Error(kInvalid).
  // The learned table. With a hierarchical rule (LearnerOptions::hierarchical(): prior-residual,
  // prior-tiles, guarded-tiles, proven-tiles) it is the table the agent was created, restored or
  // adopted with, and the rule's estimates are q(), q_row(), current_table() and what save()
  // writes (proven-tiles acts on its champion, which the learner record keeps).
  const QTable& table() const { return table_; }
  // table() with the learning rule's current estimates (a copy).
  QTable current_table() const;
  const Schema& schema() const { return table_.schema; }
  const AgentOptions& options() const { return options_; }
  const std::string& from_table() const { return from_table_; }
  // The table this agent was loaded or restored from, the name its errors give.
  const std::string& name() const { return name_; }
  uint64_t state_count() const { return state_count_; }
  uint64_t action_count() const { return action_count_; }
  // How often learn() updated the pair state * |A| + action (saturates at 2^32 - 1).
  uint32_t visits(uint64_t state, uint64_t action) const;
  double q(uint64_t state, uint64_t action) const;
  // Q(state, .) and all of Q (row-major |S| x |A|). Valid until the agent is changed by
  // anything but act() and learn() (which change values, not the storage), moved or destroyed.
  // With a hierarchical rule, q_row() and q_row_view() are the rule's estimates, valid until the
  // next call of either, and q_values() and q_table_view() the start table (see table()).
  std::span<const double> q_row(uint64_t state) const;
  std::span<const double> q_values() const { return table_.q; }
  QRowView q_row_view(uint64_t state) const;
  QTableView q_table_view() const;
  // Whether interval() has data: a migrated table whose intervals the agent keeps.
  bool has_intervals() const { return table_.migrated(); }
  // The pair's transferred interval. Error(kInvalid) when !has_intervals().
  PairInterval interval(uint64_t state, uint64_t action) const;

  struct Access;  // for the persistence code in lib/src/agent

 private:
  friend class AgentSnapshot;
  Agent() = default;
  uint64_t uniform_below(uint64_t n);
  double uniform01();
  // The values the policy acts on in `state` (the table's row, or the learning rule's), and
  // the estimates of Q(state, .).
  const double* acting_row(uint64_t state, ActionMask allowed) const;
  const double* value_row(uint64_t state) const;
  // The rule's state for `table` (Error(kInvalid) when the rule cannot run on it).
  detail::RuleState make_rule_state(const QTable& table, const LearnerOptions& learner) const;
  void check_state(uint64_t state) const {
    if (state >= state_count_) [[unlikely]]
      bad_state(state);
  }
  void check_action(uint64_t action) const {
    if (action >= action_count_) [[unlikely]]
      bad_action(action);
  }
  void check_mask(ActionMask allowed) const;
  [[noreturn]] void bad_state(uint64_t state) const;
  [[noreturn]] void bad_action(uint64_t action) const;
  [[noreturn]] void fail(const std::string& what) const;
  // learn() when its one combined check failed: throws for a bad index or a refused reward,
  // skips a NaN reward (false), learns a clamped one, or throws for an overflowing update.
  bool learn_unusual(uint64_t state, uint64_t action, double reward, uint64_t next_state,
                     Transition transition, ActionMask next_allowed);
  [[noreturn]] void overflow(uint64_t state, uint64_t action, double reward) const;
  // act() and greedy_action() after their checks.
  uint64_t greedy_unchecked(uint64_t state);
  uint64_t greedy_unchecked(uint64_t state, ActionMask allowed);
  uint64_t softmax_draw(const double* row, ActionMask allowed);
  void resolve_width_scale();
  static void check_table(QTable& table, const AgentOptions& options, const std::string& name);
  // step_size() without the checks; the plain step size inline (the hot path's common case).
  double step_size_of(uint64_t pair) const {
    if (!options_.uncertainty_step.enabled || !table_.migrated()) return options_.alpha;
    return uncertain_step_size(pair);
  }
  double uncertain_step_size(uint64_t pair) const;
  static Agent restore_with(const Store& store, std::string_view table, std::string_view record_key,
                            const AgentOptions* options);

  QTable table_;
  AgentOptions options_;
  std::string from_table_;
  std::string name_;
  std::string table_created_;  // of the stored table name_ (empty after create())
  std::string table_hash_;
  uint64_t state_count_ = 0;
  uint64_t action_count_ = 0;
  double width_scale_ = 0.0;      // resolved uncertainty_step.width_scale
  std::vector<uint32_t> visits_;  // per pair
  std::mt19937_64 rng_;
  uint64_t episodes_ = 0;
  uint64_t steps_ = 0;
  uint64_t skipped_rewards_ = 0;
  bool in_episode_ = false;
  double episode_reward_ = 0.0;
  std::vector<double> scratch_;  // softmax weights, |A| entries; not part of the state
  detail::RuleState rules_;      // the state of options_.learner.rule
};

// Everything save() writes, copied out of an agent so that another thread can write it while
// the agent goes on learning. Taking a snapshot into one that held the same table before
// costs about a memcpy of Q and the visit counts (the buffers are reused, no allocation).
class AgentSnapshot {
 public:
  AgentSnapshot() = default;
  // Copies `agent` (the caller's thread, which owns the agent).
  void take(const Agent& agent);
  bool empty() const { return !agent_; }
  // Agent::save of the copy. REQUIRES: !empty().
  SaveReport save(Store& store, std::string_view table, std::string_view record_key,
                  const WriteOptions& options = {}) const;
  // The copied agent. REQUIRES: !empty().
  const Agent& agent() const { return *agent_; }

 private:
  std::optional<Agent> agent_;
};

// Saves an agent without stalling its control loop: start() takes a snapshot in the caller's
// thread and writes it to the store at `store_path` from a thread of its own (with its own
// connection, opened at the first save with `options`), one save at a time. A kill -9 during
// the write loses only that save: the store keeps the previous one (every save is one
// transaction). A store locked by another writer for longer than options.busy_timeout makes
// that save fail with Error(kBusy), reported by wait() or the next start().
class BackgroundSaver {
 public:
  explicit BackgroundSaver(std::filesystem::path store_path, StoreOptions options = {});
  ~BackgroundSaver();  // waits for a running save; its error is dropped
  BackgroundSaver(const BackgroundSaver&) = delete;
  BackgroundSaver& operator=(const BackgroundSaver&) = delete;

  // Starts saving `agent` like Agent::save. Returns false, copying nothing, while the previous
  // save is still running. Rethrows the error of a finished save that nobody collected (so
  // that no failure goes unseen) and then starts nothing.
  bool start(const Agent& agent, std::string table, std::string record_key,
             const WriteOptions& options = {});
  // Whether a save is running.
  bool busy() const;
  // Waits for the running save; rethrows its error (qmigrate::Error), once.
  void wait();

 private:
  void join_and_collect();

  std::filesystem::path store_path_;
  StoreOptions store_options_;
  std::optional<Store> store_;  // used by the save thread only
  AgentSnapshot snapshot_;
  std::thread thread_;
  std::exception_ptr error_;
  std::shared_ptr<std::atomic<bool>> done_;
};

}  // namespace qmigrate
