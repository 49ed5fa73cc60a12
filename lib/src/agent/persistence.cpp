// Agent::save and Agent::restore: the learned table with a training lineage and the learner
// record (agent/learner_state.h), written in one Store::Transaction.
#include <cassert>
#include <cmath>
#include <ctime>
#include <locale>
#include <optional>
#include <span>
#include <sstream>
#include <string>
#include <type_traits>

#include <nlohmann/json.hpp>

#include "agent/learner_payload.h"
#include "agent/learner_rules.h"
#include "agent/learner_state.h"
#include "qmigrate/agent.h"
#include "qmigrate/error.h"
#include "qmigrate/version.h"

namespace qmigrate {

struct Agent::Access {
  // The learner's per-pair arrays, saved as payload chunks (agent/learner_payload.h) under
  // these names. Adding one is a line here (and its member in Agent, sized pair_count() by
  // create() and adopt()); `visit(name, vector)` sees each array of `a` (const or not).
  template <class A, class Visit>
  static void for_each_array(A& a, Visit&& visit) {
    visit(std::string_view("visits"), a.visits_);
    // The learning rule's state (qmigrate/learners.h); empty arrays for the rules without one.
    visit(std::string_view("rule_count"), a.rules_.count);
    visit(std::string_view("rule_prior"), a.rules_.prior);
    visit(std::string_view("rule_residual"), a.rules_.residual);
    visit(std::string_view("rule_tiles"), a.rules_.tiles);
    visit(std::string_view("rule_start"), a.rules_.start);
    visit(std::string_view("rule_target_mean"), a.rules_.target_mean);
    visit(std::string_view("rule_target_var"), a.rules_.target_var);
    visit(std::string_view("rule_champion"), a.rules_.champion);
    visit(std::string_view("rule_challenger"), a.rules_.challenger);
    visit(std::string_view("rule_trial"), a.rules_.trial);
  }

  static agent::LearnerState state_of(const Agent& a, std::string_view table,
                                      std::string table_hash);
  static Agent from_state(QTable table, std::string_view table_name, const agent::LearnerState& s,
                          const AgentOptions* options, std::string_view origin);
  // The arrays of a version-3 record (payload chunks), or the sparse visit counts of an older one.
  static void read_arrays(const Store& store, std::string_view record_key,
                          const agent::LearnerState& s, Agent& a, std::string_view origin);
  // save() inside the caller's transaction.
  static SaveReport save_within(const Agent& a, Store& store, std::string_view table,
                                std::string_view record_key, const WriteOptions& options);
};

namespace {

std::string_view policy_name(Policy p) {
  switch (p) {
    case Policy::kGreedy:
      return "greedy";
    case Policy::kEpsilonGreedy:
      return "epsilon-greedy";
    case Policy::kSoftmax:
      return "softmax";
  }
  return "unknown";
}

uint32_t policy_code(Policy p) {
  switch (p) {
    case Policy::kGreedy:
      return agent::kPolicyGreedy;
    case Policy::kEpsilonGreedy:
      return agent::kPolicyEpsilonGreedy;
    case Policy::kSoftmax:
      return agent::kPolicySoftmax;
  }
  assert(false);
  return agent::kPolicySoftmax;
}

std::string lineage_json(const Agent& a, std::string_view record_key) {
  const AgentOptions& o = a.options();
  std::string summary = "trained " + std::to_string(a.episodes()) + " episodes";
  if (!a.from_table().empty()) summary += " from " + a.from_table();
  nlohmann::ordered_json options = {
      {"policy", policy_name(o.policy)},
      {"epsilon", o.epsilon},
      {"temperature",
       {{"scale", o.temperature.scale},
        {"decay", o.temperature.decay},
        {"floor", o.temperature.floor},
        {"clock", o.temperature.clock == TemperatureClock::kSteps ? "steps" : "episodes"}}},
      {"alpha", o.alpha},
      {"gamma", o.gamma},
      {"seed", o.seed},
      {"uncertainty_step",
       {{"enabled", o.uncertainty_step.enabled}, {"width_scale", o.uncertainty_step.width_scale}}},
      {"reward_check",
       {{"on_bad", o.reward_check.on_bad == BadReward::kClamp ? "clamp" : "refuse"},
        {"min", o.reward_check.min},
        {"max", o.reward_check.max}}},
      {"keep_intervals", o.keep_intervals},
      {"learner",
       {{"rule", to_string(o.learner.rule)},
        {"shrink_visits", o.learner.shrink_visits},
        {"guard_min_visits", o.learner.guard_min_visits},
        {"guard_z", o.learner.guard_z}}},
  };
  nlohmann::ordered_json lineage = {
      {"kind", "training"},
      {"summary", summary},
      {"trained_episodes", a.episodes()},
      {"steps", a.steps()},
      {"from_table", a.from_table().empty() ? nlohmann::ordered_json(nullptr)
                                            : nlohmann::ordered_json(a.from_table())},
      {"learner_record", record_key},
      {"options", options},
      {"tool", "qmigrate " + std::string(version())},
      {"time", utc_timestamp()},
  };
  if (a.table().migrated()) {
    lineage["interval"] = "lo, hi and sources are those of the transferred start in from_table";
  }
  return lineage.dump();
}

}  // namespace

agent::LearnerState Agent::Access::state_of(const Agent& a, std::string_view table,
                                            std::string table_hash) {
  agent::LearnerState s;
  s.table_name = std::string(table);
  s.schema_id = a.schema().id();
  s.table_hash = std::move(table_hash);
  s.from_table = a.from_table_;
  s.pair_count = a.schema().pair_count();
  const AgentOptions& o = a.options_;
  s.policy = policy_code(o.policy);
  s.epsilon = o.epsilon;
  s.tau_scale = o.temperature.scale;
  s.tau_decay = o.temperature.decay;
  s.tau_floor = o.temperature.floor;
  s.alpha = o.alpha;
  s.gamma = o.gamma;
  s.seed = o.seed;
  s.uncertainty_enabled = o.uncertainty_step.enabled ? 1 : 0;
  s.uncertainty_width_scale = o.uncertainty_step.width_scale;
  s.width_scale = a.width_scale_;
  s.episodes = a.episodes_;
  s.steps = a.steps_;
  s.in_episode = a.in_episode_ ? 1 : 0;
  s.episode_reward = a.episode_reward_;
  std::ostringstream rng;
  rng.imbue(std::locale::classic());
  rng << a.rng_;  // the textual representation fixed by [rand.eng.mers]
  s.rng_state = std::move(rng).str();
  s.tau_clock =
      o.temperature.clock == TemperatureClock::kSteps ? agent::kClockSteps : agent::kClockEpisodes;
  s.reward_on_bad =
      o.reward_check.on_bad == BadReward::kClamp ? agent::kRewardClamp : agent::kRewardRefuse;
  s.reward_min = o.reward_check.min;
  s.reward_max = o.reward_check.max;
  s.keep_intervals = o.keep_intervals ? 1 : 0;
  s.skipped_rewards = a.skipped_rewards_;
  s.rule_state = agent::encode_rule(o.learner, a.rules_);
  return s;
}

Agent Agent::Access::from_state(QTable table, std::string_view table_name,
                                const agent::LearnerState& s, const AgentOptions* options,
                                std::string_view origin) {
  const auto corrupt = [&](const std::string& why) {
    return Error(Error::Kind::kCorruption,
                 std::string(origin) + ": the learner record is damaged (" + why + ")");
  };
  if (s.pair_count != table.schema.pair_count()) {
    throw corrupt("it holds " + std::to_string(s.pair_count) + " pairs, the table " +
                  std::to_string(table.schema.pair_count()));
  }
  AgentOptions o;
  switch (s.policy) {
    case agent::kPolicyGreedy:
      o.policy = Policy::kGreedy;
      break;
    case agent::kPolicyEpsilonGreedy:
      o.policy = Policy::kEpsilonGreedy;
      break;
    case agent::kPolicySoftmax:
      o.policy = Policy::kSoftmax;
      break;
    default:
      throw corrupt("unknown policy " + std::to_string(s.policy));
  }
  o.epsilon = s.epsilon;
  o.temperature = {s.tau_scale, s.tau_decay, s.tau_floor};
  o.alpha = s.alpha;
  o.gamma = s.gamma;
  o.seed = s.seed;
  o.uncertainty_step.enabled = s.uncertainty_enabled != 0;
  o.uncertainty_step.width_scale = s.uncertainty_width_scale;
  switch (s.tau_clock) {
    case agent::kClockEpisodes:
      o.temperature.clock = TemperatureClock::kEpisodes;
      break;
    case agent::kClockSteps:
      o.temperature.clock = TemperatureClock::kSteps;
      break;
    default:
      throw corrupt("unknown temperature clock " + std::to_string(s.tau_clock));
  }
  switch (s.reward_on_bad) {
    case agent::kRewardRefuse:
      o.reward_check.on_bad = BadReward::kRefuse;
      break;
    case agent::kRewardClamp:
      o.reward_check.on_bad = BadReward::kClamp;
      break;
    default:
      throw corrupt("unknown reward check " + std::to_string(s.reward_on_bad));
  }
  o.reward_check.min = s.reward_min;
  o.reward_check.max = s.reward_max;
  o.keep_intervals = s.keep_intervals != 0;
  try {
    o.learner = agent::decode_rule_options(s.rule_state);
  } catch (const std::string& why) {
    throw corrupt(why);
  }
  try {
    validate(o);
  } catch (const Error& e) {
    throw corrupt(e.what());
  }
  if (!std::isfinite(s.width_scale) || s.width_scale < 0.0) throw corrupt("bad width scale");
  if (!std::isfinite(s.episode_reward)) throw corrupt("non-finite episode reward");

  std::mt19937_64 rng;
  {
    std::istringstream in(s.rng_state);
    in.imbue(std::locale::classic());
    in >> rng;
    if (in.fail()) throw corrupt("unreadable RNG state");
    in >> std::ws;
    if (!in.eof()) throw corrupt("trailing text after the RNG state");
  }

  // Table checks (size, finite q) and the derived members, then the saved state on top. The
  // given options replace the saved ones (validated by create()); the RNG state stays.
  AgentOptions applied = o;
  if (options) {
    applied = *options;
    applied.seed = o.seed;
  }
  Agent a = create(std::move(table), applied, std::string(table_name));
  a.from_table_ = s.from_table;
  if (applied.uncertainty_step == o.uncertainty_step) a.width_scale_ = s.width_scale;
  a.skipped_rewards_ = s.skipped_rewards;
  a.rng_ = rng;
  a.episodes_ = s.episodes;
  a.steps_ = s.steps;
  a.in_episode_ = s.in_episode != 0;
  a.episode_reward_ = s.episode_reward;
  // The saved rule state continues only under the saved rule (read_arrays); another rule
  // starts afresh.
  if (applied.learner.rule == o.learner.rule) {
    try {
      agent::check_rule_layout(s.rule_state, a.rules_, a.action_count_);
    } catch (const std::string& why) {
      throw corrupt(why);
    }
  }
  return a;
}

void Agent::Access::read_arrays(const Store& store, std::string_view record_key,
                                const agent::LearnerState& s, Agent& a, std::string_view origin) {
  const auto corrupt = [&](const std::string& why) {
    return Error(Error::Kind::kCorruption,
                 std::string(origin) + ": the learner record is damaged (" + why + ")");
  };
  std::vector<uint32_t>& visits = a.visits_;
  for (size_t i = 0; i < s.visited_pairs.size(); ++i) {  // versions 1 and 2
    const uint64_t p = s.visited_pairs[i];
    if (p >= visits.size() || (i > 0 && p <= s.visited_pairs[i - 1]) || s.visit_counts[i] == 0) {
      throw corrupt("visit counts out of order or out of range");
    }
    visits[p] = s.visit_counts[i];
  }
  LearningRule saved_rule = LearningRule::kQLearning;
  try {
    saved_rule = agent::decode_rule_options(s.rule_state).rule;
  } catch (const std::string& why) {
    throw corrupt(why);
  }
  // Restored under another rule than the saved one: the saved rule's arrays are not read.
  const bool skip_rule = saved_rule != a.options_.learner.rule;
  for (size_t i = 0; i < s.arrays.size(); ++i) {  // version 3
    const agent::PayloadArray& entry = s.arrays[i];
    for (size_t j = 0; j < i; ++j) {
      if (s.arrays[j].name == entry.name) throw corrupt("the array " + entry.name + " twice");
    }
    bool known = false;
    for_each_array(a, [&](std::string_view name, auto& values) {
      if (name != entry.name) return;
      known = true;
      if (skip_rule && name.starts_with("rule_")) return;
      using Element = typename std::remove_reference_t<decltype(values)>::value_type;
      agent::read_array(store, record_key, entry, std::as_writable_bytes(std::span(values)),
                        sizeof(Element), origin);
    });
    if (!known) {
      throw Error(Error::Kind::kUnsupported,
                  std::string(origin) + " holds an array '" + entry.name +
                      "' that this qmigrate does not know (written by a newer version)");
    }
  }
  try {
    agent::check_rule_values(a.rules_);
  } catch (const std::string& why) {
    throw corrupt(why);
  }
}

SaveReport Agent::Access::save_within(const Agent& a, Store& store, std::string_view table,
                                      std::string_view record_key, const WriteOptions& options) {
  SaveReport report;
  std::optional<StoredRecord> previous_record = store.get_record(record_key);
  if (!options.replace && previous_record) {
    throw Error(Error::Kind::kExists, store.path().string() + ": a record '" +
                                          std::string(record_key) +
                                          "' exists already (save with replace to overwrite it)");
  }
  // A hierarchical rule's estimates live beside the table: the saved table holds them.
  report.table = a.options_.learner.hierarchical()
                     ? store.write(table, a.current_table(), lineage_json(a, record_key), options)
                     : store.write(table, a.table_, lineage_json(a, record_key), options);
  const std::optional<TableInfo> info = store.find(table);
  assert(info);  // just written in this transaction
  agent::LearnerState state = state_of(a, table, info ? info->content_hash : "");

  // The replaced record's manifest tells which payload chunks can stay (only_changed_chunks);
  // a record that does not decode keeps none.
  std::vector<agent::PayloadArray> previous;
  if (options.only_changed_chunks && previous_record &&
      previous_record->kind == kLearnerRecordKind && previous_record->version >= 3) {
    try {
      previous = agent::decode(previous_record->bytes, record_key).arrays;
    } catch (const Error&) {
      previous.clear();
    }
  }
  const std::vector<RecordInfo> existing = store.records();
  agent::PayloadWrite payload;
  for_each_array(a, [&](std::string_view name, const auto& values) {
    using Element = typename std::remove_reference_t<decltype(values)>::value_type;
    if (values.empty() && name.starts_with("rule_")) return;  // not this rule's
    const agent::PayloadArray* before = nullptr;
    for (const agent::PayloadArray& p : previous) {
      if (p.name == name) before = &p;
    }
    state.arrays.push_back(agent::write_array(store, record_key, name,
                                              std::as_bytes(std::span(values)), sizeof(Element),
                                              before, existing, payload));
  });
  agent::remove_stale_chunks(store, record_key, state.arrays, existing);

  StoredRecord record;
  record.kind = std::string(kLearnerRecordKind);
  record.version = kLearnerRecordVersion;
  record.bytes = agent::encode(state);
  store.put_record(record_key, record);
  report.payload_chunks_written = payload.chunks_written;
  report.payload_chunks_unchanged = payload.chunks_unchanged;
  return report;
}

SaveReport Agent::save(Store& store, std::string_view table, std::string_view record_key,
                       const WriteOptions& options) const {
  Store::Transaction transaction(store);
  SaveReport report = Access::save_within(*this, store, table, record_key, options);
  transaction.commit();
  return report;
}

std::optional<SaveReport> Agent::try_save(Store& store, std::string_view table,
                                          std::string_view record_key,
                                          const WriteOptions& options) const {
  std::optional<Store::Transaction> transaction;
  try {
    transaction.emplace(store, Store::Transaction::Wait::kNever);
  } catch (const Error& e) {
    if (e.kind() == Error::Kind::kBusy) return std::nullopt;
    throw;
  }
  SaveReport report = Access::save_within(*this, store, table, record_key, options);
  transaction->commit();
  return report;
}

Agent Agent::restore(const Store& store, std::string_view table, std::string_view record_key) {
  return restore_with(store, table, record_key, nullptr);
}

Agent Agent::restore(const Store& store, std::string_view table, std::string_view record_key,
                     const AgentOptions& options) {
  validate(options);  // before reading a large table
  return restore_with(store, table, record_key, &options);
}

Agent Agent::restore_with(const Store& store, std::string_view table, std::string_view record_key,
                          const AgentOptions* options) {
  const std::string origin = store.path().string() + ": record '" + std::string(record_key) + "'";
  std::optional<StoredRecord> record = store.get_record(record_key);
  if (!record) {
    throw Error(Error::Kind::kNotFound,
                store.path().string() + ": there is no record '" + std::string(record_key) + "'");
  }
  if (record->kind != kLearnerRecordKind) {
    throw Error(Error::Kind::kInvalid, origin + " is a '" + record->kind +
                                           "' record, not an agent's learner state (" +
                                           std::string(kLearnerRecordKind) + ")");
  }
  if (record->version > kLearnerRecordVersion) {
    throw Error(Error::Kind::kUnsupported,
                origin + " has version " + std::to_string(record->version) +
                    "; this qmigrate reads learner records up to version " +
                    std::to_string(kLearnerRecordVersion));
  }
  if (record->version == 0) {
    throw Error(Error::Kind::kCorruption, origin + " has version 0, which was never written");
  }
  const agent::LearnerState state = agent::decode(record->bytes, origin);

  const std::optional<TableInfo> info = store.find(table);
  if (!info) {
    throw Error(Error::Kind::kNotFound,
                store.path().string() + ": there is no table '" + std::string(table) + "'");
  }
  if (state.table_name != table || state.schema_id != info->schema_id) {
    throw Error(Error::Kind::kInvalid,
                origin + " belongs to table '" + state.table_name + "' (schema " + state.schema_id +
                    "), not to '" + std::string(table) + "' (schema " + info->schema_id + ")");
  }
  if (state.table_hash != info->content_hash) {
    throw Error(Error::Kind::kInvalid, origin + " was saved with other contents of table '" +
                                           std::string(table) +
                                           "' (the table was replaced after the record)");
  }
  // Only the fields the restored agent uses (its options: the given or the saved ones).
  AgentOptions reading;
  reading.uncertainty_step.enabled = state.uncertainty_enabled != 0;
  reading.keep_intervals = state.keep_intervals != 0;
  try {
    reading.learner = agent::decode_rule_options(state.rule_state);
  } catch (const std::string& why) {
    throw Error(Error::Kind::kCorruption, origin + ": the learner record is damaged (" + why + ")");
  }
  if (options) reading = *options;
  Agent agent =
      Access::from_state(store.read(table, fields_to_read(reading)), table, state, options, origin);
  Access::read_arrays(store, record_key, state, agent, origin);
  agent.table_created_ = info->created;
  agent.table_hash_ = info->content_hash;
  return agent;
}

}  // namespace qmigrate
