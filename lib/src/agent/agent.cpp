// Agent: observations, action selection and the Q-learning update (see qmigrate/agent.h).
#include "qmigrate/agent.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <optional>
#include <string>

#include "agent/learner_rules.h"
#include "qmigrate/error.h"

namespace qmigrate {
namespace {

Error invalid_option(const std::string& what) {
  return Error(Error::Kind::kInvalid, "invalid agent option: " + what);
}

bool finite(double x) { return std::isfinite(x); }

}  // namespace

void validate(const AgentOptions& o) {
  switch (o.policy) {
    case Policy::kGreedy:
    case Policy::kEpsilonGreedy:
    case Policy::kSoftmax:
      break;
    default:
      throw invalid_option("policy is not one of greedy, epsilon-greedy, softmax");
  }
  if (!finite(o.epsilon) || o.epsilon < 0.0 || o.epsilon > 1.0) {
    throw invalid_option("epsilon must be in [0, 1], not " + std::to_string(o.epsilon));
  }
  const TemperatureSchedule& t = o.temperature;
  if (!finite(t.scale) || t.scale < 0.0) {
    throw invalid_option("temperature scale must be finite and >= 0, not " +
                         std::to_string(t.scale));
  }
  if (!finite(t.decay) || t.decay < 0.0) {
    throw invalid_option("temperature decay must be finite and >= 0, not " +
                         std::to_string(t.decay));
  }
  if (!finite(t.floor) || t.floor <= 0.0) {
    throw invalid_option("temperature floor must be finite and > 0, not " +
                         std::to_string(t.floor));
  }
  if (!finite(o.alpha) || o.alpha <= 0.0 || o.alpha > 1.0) {
    throw invalid_option("alpha must be in (0, 1], not " + std::to_string(o.alpha));
  }
  if (!finite(o.gamma) || o.gamma < 0.0 || o.gamma > 1.0) {
    throw invalid_option("gamma must be in [0, 1], not " + std::to_string(o.gamma));
  }
  if (t.clock != TemperatureClock::kEpisodes && t.clock != TemperatureClock::kSteps) {
    throw invalid_option("temperature clock is neither episodes nor steps");
  }
  const RewardCheck& r = o.reward_check;
  if (r.on_bad != BadReward::kRefuse && r.on_bad != BadReward::kClamp) {
    throw invalid_option("reward_check.on_bad is neither refuse nor clamp");
  }
  if (!finite(r.min) || !finite(r.max) || r.min > r.max) {
    throw invalid_option("reward_check needs finite min <= max, not [" + std::to_string(r.min) +
                         ", " + std::to_string(r.max) + "]");
  }
  if (!finite(o.uncertainty_step.width_scale) || o.uncertainty_step.width_scale < 0.0) {
    throw invalid_option("uncertainty_step.width_scale must be finite and >= 0, not " +
                         std::to_string(o.uncertainty_step.width_scale));
  }
  try {
    agent::check_options(o.learner);
  } catch (const std::string& why) {
    throw invalid_option(why);
  }
}

ReadOptions fields_to_read(const AgentOptions& options) {
  ReadOptions read;
  read.lo = read.hi = read.sources = uses_intervals(options);
  return read;
}

void Agent::check_table(QTable& table, const AgentOptions& options, const std::string& name) {
  const uint64_t pairs = table.schema.pair_count();
  validate(table, "table " + name);
  for (uint64_t p = 0; p < pairs; ++p) {
    if (!std::isfinite(table.q[p])) {
      throw Error(Error::Kind::kInvalid, "table " + name + " has a non-finite q value at pair " +
                                             table.schema.format_pair(p));
    }
  }
  if (!uses_intervals(options)) {
    std::vector<double>().swap(table.lo);  // free the memory, not only the size
    std::vector<double>().swap(table.hi);
    std::vector<uint32_t>().swap(table.sources);
    table.exact_sources = 0;
  } else {
    expand(table);  // an exact migration's compact form: the agent indexes lo, hi, sources
  }
}

Agent Agent::create(QTable table, const AgentOptions& options, std::string from_table) {
  validate(options);
  const std::string name = from_table.empty() ? table.schema.id() : from_table;
  check_table(table, options, name);
  Agent agent;
  agent.options_ = options;
  agent.from_table_ = std::move(from_table);
  agent.name_ = name;
  agent.state_count_ = table.schema.state_count();
  agent.action_count_ = table.schema.action_count();
  agent.rng_.seed(options.seed);
  agent.visits_.assign(table.schema.pair_count(), 0);
  agent.scratch_.resize(table.schema.action_count());
  agent.table_ = std::move(table);
  agent.resolve_width_scale();
  agent.rules_ = agent.make_rule_state(agent.table_, options.learner);
  return agent;
}

void Agent::resolve_width_scale() {
  width_scale_ = options_.uncertainty_step.width_scale;
  if (width_scale_ == 0.0 && table_.migrated()) {
    for (uint64_t p = 0; p < table_.q.size(); ++p) {
      const double width = table_.hi[p] - table_.lo[p];
      if (table_.sources[p] > 0 && std::isfinite(width))
        width_scale_ = std::max(width_scale_, width);
    }
  }
}

Agent Agent::load(const Store& store, std::string_view table, const AgentOptions& options) {
  validate(options);  // before reading a large table
  LoadedTable loaded = read_table(store, table, options);
  Agent agent = create(std::move(loaded.table), options, std::string(table));
  agent.table_created_ = std::move(loaded.created);
  agent.table_hash_ = std::move(loaded.content_hash);
  return agent;
}

// ---------------------------------------------------------------------------------------------
// Live reload

LoadedTable Agent::read_table(const Store& store, std::string_view table,
                              const AgentOptions& options) {
  LoadedTable loaded;
  loaded.name = std::string(table);
  // The identity first: a replacement between the two reads then shows as replaced later.
  const std::optional<TableInfo> info = store.find(table);
  if (!info) {
    throw Error(Error::Kind::kNotFound,
                store.path().string() + ": there is no table '" + std::string(table) + "'");
  }
  loaded.created = info->created;
  loaded.content_hash = info->content_hash;
  loaded.table = store.read(table, fields_to_read(options));
  check_table(loaded.table, options, loaded.name);
  return loaded;
}

bool Agent::table_replaced(const Store& store) const {
  if (table_hash_.empty()) return false;
  const std::optional<TableInfo> info = store.find(name_);
  if (!info) {
    throw Error(Error::Kind::kNotFound, store.path().string() + ": the table '" + name_ +
                                            "' that the agent runs on was removed");
  }
  return info->content_hash != table_hash_ || info->created != table_created_;
}

void Agent::adopt(LoadedTable next) {
  check_table(next.table, options_, next.name);  // cheap next to the read; guards hand-made ones
  detail::RuleState rules = make_rule_state(next.table, options_.learner);
  const bool same_pairs = next.table.schema.id() == table_.schema.id() &&
                          next.table.schema.pair_count() == table_.schema.pair_count();
  if (!same_pairs) {
    visits_.assign(next.table.schema.pair_count(), 0);
    scratch_.resize(next.table.schema.action_count());
  }
  state_count_ = next.table.schema.state_count();
  action_count_ = next.table.schema.action_count();
  table_ = std::move(next.table);
  name_ = next.name;
  from_table_ = std::move(next.name);
  table_created_ = std::move(next.created);
  table_hash_ = std::move(next.content_hash);
  resolve_width_scale();
  rules_ = std::move(rules);
}

void Agent::reload(const Store& store) { adopt(read_table(store, name_, options_)); }

// ---------------------------------------------------------------------------------------------
// Errors: cold paths out of line, so that a check on the hot path is one compare and a branch.

void Agent::fail(const std::string& what) const {
  throw Error(Error::Kind::kInvalid, "agent of table " + name_ + ": " + what);
}

void Agent::bad_state(uint64_t state) const {
  fail("state " + std::to_string(state) + " is out of range (the schema " + schema().id() +
       " has " + std::to_string(state_count_) + " states)");
}

void Agent::bad_action(uint64_t action) const {
  fail("action " + std::to_string(action) + " is out of range (the schema " + schema().id() +
       " has " + std::to_string(action_count_) + " actions)");
}

void Agent::check_mask(ActionMask allowed) const {
  if (allowed.size() != action_count_) {
    fail("the action mask has " + std::to_string(allowed.size()) + " entries, the schema " +
         schema().id() + " has " + std::to_string(action_count_) + " actions");
  }
  if (std::find_if(allowed.begin(), allowed.end(), [](uint8_t m) { return m != 0; }) ==
      allowed.end()) {
    fail("the action mask allows no action");
  }
}

// ---------------------------------------------------------------------------------------------
// Observations

uint64_t Agent::encode_state(const FeatureValues& values) const {
  const Schema& schema = table_.schema;
  const size_t n = schema.state_feature_count();
  std::vector<uint64_t> digits(n, 0);
  std::vector<bool> seen(n, false);
  for (const auto& [name, value] : values) {
    const std::optional<size_t> index = schema.find(name);
    if (!index) {
      throw Error(Error::Kind::kInvalid,
                  "observation: schema " + schema.id() + " has no feature '" + name + "'");
    }
    if (*index >= n) {
      throw Error(Error::Kind::kInvalid,
                  "observation: '" + name + "' is an action feature, not a state feature");
    }
    if (seen[*index]) {
      throw Error(Error::Kind::kInvalid, "observation: feature '" + name + "' is given twice");
    }
    const std::optional<uint64_t> digit = schema.features()[*index].digit_of(value);
    if (!digit) {
      throw Error(Error::Kind::kInvalid, "observation: value '" + value +
                                             "' is not in the domain of feature '" + name + "'");
    }
    seen[*index] = true;
    digits[*index] = *digit;
  }
  for (size_t i = 0; i < n; ++i) {
    if (!seen[i]) {
      throw Error(Error::Kind::kInvalid,
                  "observation: state feature '" + schema.features()[i].name + "' is missing");
    }
  }
  return schema.encode_state(digits);
}

uint64_t Agent::encode_state_values(std::span<const std::string_view> values) const {
  const Schema& schema = table_.schema;
  const size_t n = schema.state_feature_count();
  if (values.size() != n) {
    throw Error(Error::Kind::kInvalid, "observation: " + std::to_string(values.size()) +
                                           " values given, schema " + schema.id() + " has " +
                                           std::to_string(n) + " state features");
  }
  uint64_t state = 0;  // the mixed-radix encoding of Schema::encode_state, digit by digit
  for (size_t i = 0; i < n; ++i) {
    const Feature& feature = schema.features()[i];
    const std::optional<uint64_t> digit = feature.digit_of(values[i]);
    if (!digit) {
      throw Error(Error::Kind::kInvalid, "observation: value '" + std::string(values[i]) +
                                             "' is not in the domain of feature '" + feature.name +
                                             "'");
    }
    state = state * feature.size() + *digit;
  }
  return state;
}

uint64_t Agent::parse_state(std::string_view assignment) const {
  const std::vector<uint64_t> digits =
      table_.schema.parse_assignment(assignment, /*with_actions=*/false, "observation");
  return table_.schema.encode_state(digits);
}

uint64_t Agent::encode_state_digits(std::span<const uint64_t> digits) const {
  const Schema& schema = table_.schema;
  const size_t n = schema.state_feature_count();
  if (digits.size() != n) {
    throw Error(Error::Kind::kInvalid, "observation: " + std::to_string(digits.size()) +
                                           " digits given, schema " + schema.id() + " has " +
                                           std::to_string(n) + " state features");
  }
  for (size_t i = 0; i < n; ++i) {
    const Feature& feature = schema.features()[i];
    if (digits[i] >= feature.size()) {
      throw Error(Error::Kind::kInvalid, "observation: digit " + std::to_string(digits[i]) +
                                             " is outside feature '" + feature.name + "' (" +
                                             std::to_string(feature.size()) + " values)");
    }
  }
  return schema.encode_state(digits);
}

FeatureValues Agent::decode_state(uint64_t state) const {
  check_state(state);
  const Schema& schema = table_.schema;
  std::vector<uint64_t> digits(schema.state_feature_count());
  schema.decode_state(state, digits);
  FeatureValues values;
  values.reserve(digits.size());
  for (size_t i = 0; i < digits.size(); ++i) {
    values.emplace_back(schema.features()[i].name, schema.features()[i].value_text(digits[i]));
  }
  return values;
}

std::string Agent::format_state(uint64_t state) const {
  check_state(state);
  return table_.schema.format_state(state);
}

FeatureValues Agent::decode_action(uint64_t action) const {
  check_action(action);
  const Schema& schema = table_.schema;
  const size_t first = schema.state_feature_count();
  std::vector<uint64_t> digits(schema.action_feature_count());
  schema.decode_action(action, digits);
  FeatureValues values;
  values.reserve(digits.size());
  for (size_t i = 0; i < digits.size(); ++i) {
    const Feature& feature = schema.features()[first + i];
    values.emplace_back(feature.name, feature.value_text(digits[i]));
  }
  return values;
}

std::string Agent::format_action(uint64_t action) const {
  std::string text;
  for (const auto& [name, value] : decode_action(action)) {
    if (!text.empty()) text += ',';
    text += name;
    text += '=';
    text += value;
  }
  return text;
}

// ---------------------------------------------------------------------------------------------
// Sampling. We do not use std::uniform_real_distribution, std::uniform_int_distribution or
// std::discrete_distribution: the standard fixes the engine's output sequence but not how the
// distributions turn it into numbers, so libstdc++, libc++ and MSVC give different actions for
// the same seed. These few lines depend only on the mt19937_64 sequence, which is portable.

// A double uniform in [0, 1): the top 53 bits of one draw, exactly representable.
double Agent::uniform01() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }

// An integer uniform in [0, n) without modulo bias: draws below 2^64 mod n are rejected so that
// the accepted range [2^64 mod n, 2^64) holds a whole multiple of n values.
// Not sim::detail::uniform_below, which rejects the top draws: sharing would change a stream.
uint64_t Agent::uniform_below(uint64_t n) {
  assert(n > 0);
  const uint64_t reject_below = (0 - n) % n;  // == 2^64 mod n
  for (;;) {
    const uint64_t x = rng_();
    if (x >= reject_below) return x % n;
  }
}

// ---------------------------------------------------------------------------------------------
// Acting

uint64_t Agent::greedy_action(uint64_t state) {
  check_state(state);
  return greedy_unchecked(state);
}

uint64_t Agent::greedy_action(uint64_t state, ActionMask allowed) {
  check_state(state);
  check_mask(allowed);
  return greedy_unchecked(state, allowed);
}

uint64_t Agent::greedy_unchecked(uint64_t state) {
  const uint64_t actions = action_count_;
  const double* row = acting_row(state, {});
  double best = row[0];
  uint64_t best_action = 0;
  uint64_t ties = 1;
  for (uint64_t a = 1; a < actions; ++a) {
    if (row[a] > best) {
      best = row[a];
      best_action = a;
      ties = 1;
    } else if (row[a] == best) {
      ++ties;
    }
  }
  if (ties == 1) return best_action;
  uint64_t k = uniform_below(ties);  // the k-th maximum in index order
  for (uint64_t a = best_action;; ++a) {
    if (row[a] == best && k-- == 0) return a;
  }
}

uint64_t Agent::greedy_unchecked(uint64_t state, ActionMask allowed) {
  const double* row = acting_row(state, allowed);
  double best = -std::numeric_limits<double>::infinity();
  uint64_t best_action = 0;
  uint64_t ties = 0;
  for (uint64_t a = 0; a < action_count_; ++a) {
    if (!allowed[a]) continue;
    if (ties == 0 || row[a] > best) {
      best = row[a];
      best_action = a;
      ties = 1;
    } else if (row[a] == best) {
      ++ties;
    }
  }
  if (ties == 1) return best_action;
  uint64_t k = uniform_below(ties);
  for (uint64_t a = best_action;; ++a) {
    if (allowed[a] && row[a] == best && k-- == 0) return a;
  }
}

uint64_t Agent::act(uint64_t state) {
  check_state(state);
  switch (options_.policy) {
    case Policy::kGreedy:
      return greedy_unchecked(state);
    case Policy::kEpsilonGreedy:
      if (uniform01() < options_.epsilon) return uniform_below(action_count_);
      return greedy_unchecked(state);
    case Policy::kSoftmax:
      break;
  }
  return softmax_draw(acting_row(state, {}), {});
}

uint64_t Agent::act(uint64_t state, ActionMask allowed) {
  check_state(state);
  check_mask(allowed);
  switch (options_.policy) {
    case Policy::kGreedy:
      return greedy_unchecked(state, allowed);
    case Policy::kEpsilonGreedy:
      if (uniform01() < options_.epsilon) {
        const auto count = static_cast<uint64_t>(
            std::count_if(allowed.begin(), allowed.end(), [](uint8_t m) { return m != 0; }));
        uint64_t k = uniform_below(count);  // the k-th allowed action
        for (uint64_t a = 0;; ++a) {
          if (allowed[a] && k-- == 0) return a;
        }
      }
      return greedy_unchecked(state, allowed);
    case Policy::kSoftmax:
      break;
  }
  return softmax_draw(acting_row(state, allowed), allowed);
}

// Softmax, stable: subtracting the (allowed) row's maximum keeps every exponent <= 0, so no
// weight overflows and the largest weight is exactly 1 (z >= 1). Masked actions weigh 0.
uint64_t Agent::softmax_draw(const double* row, ActionMask allowed) {
  const uint64_t actions = action_count_;
  const double inverse_tau = 1.0 / temperature();
  const bool masked = !allowed.empty();
  double max_q = -std::numeric_limits<double>::infinity();
  for (uint64_t a = 0; a < actions; ++a) {
    if (!masked || allowed[a]) max_q = std::max(max_q, row[a]);
  }
  double z = 0.0;
  for (uint64_t a = 0; a < actions; ++a) {
    scratch_[a] = masked && !allowed[a] ? 0.0 : std::exp((row[a] - max_q) * inverse_tau);
    z += scratch_[a];
  }
  const double u = uniform01() * z;
  double cumulative = 0.0;
  uint64_t last_positive = 0;
  for (uint64_t a = 0; a < actions; ++a) {
    cumulative += scratch_[a];
    if (u < cumulative) return a;
    if (scratch_[a] > 0.0) last_positive = a;
  }
  return last_positive;  // u rounded up to z: the last action with a positive weight
}

std::vector<double> Agent::action_probabilities(uint64_t state) const {
  std::vector<double> p(action_count_);
  action_probabilities(state, p);
  return p;
}

void Agent::action_probabilities(uint64_t state, std::span<double> out, ActionMask allowed) const {
  check_state(state);
  if (out.size() != action_count_) {
    fail("the probability buffer has " + std::to_string(out.size()) + " entries, the schema " +
         schema().id() + " has " + std::to_string(action_count_) + " actions");
  }
  const bool masked = !allowed.empty();
  if (masked) check_mask(allowed);
  const double* row = acting_row(state, allowed);
  const double inverse_tau = 1.0 / temperature();
  double max_q = -std::numeric_limits<double>::infinity();
  for (uint64_t a = 0; a < action_count_; ++a) {
    if (!masked || allowed[a]) max_q = std::max(max_q, row[a]);
  }
  double z = 0.0;
  for (uint64_t a = 0; a < action_count_; ++a) {
    out[a] = masked && !allowed[a] ? 0.0 : std::exp((row[a] - max_q) * inverse_tau);
    z += out[a];
  }
  for (double& x : out) x /= z;
}

// ---------------------------------------------------------------------------------------------
// Learning

double Agent::step_size(uint64_t state, uint64_t action) const {
  check_state(state);
  check_action(action);
  return step_size_of(state * action_count_ + action);
}

double Agent::uncertain_step_size(uint64_t pair) const {
  const double alpha = options_.alpha;
  const double width = table_.hi[pair] - table_.lo[pair];
  double untrust = 1.0;  // uncovered, or an interval without finite bounds
  if (table_.sources[pair] > 0 && std::isfinite(width)) {
    if (width_scale_ > 0.0) {
      untrust = std::min(1.0, width / width_scale_);
    } else {
      untrust = width > 0.0 ? 1.0 : 0.0;
    }
  }
  return std::max(alpha, untrust / (1.0 + static_cast<double>(visits_[pair])));
}

bool Agent::learn(uint64_t state, uint64_t action, double reward, uint64_t next_state,
                  Transition transition, ActionMask next_allowed) {
  const bool bootstrap = transition != Transition::kTerminal;
  // Every check of the common case is folded into one branch, taken last, just before the
  // first write: a branch early in this function measurably slowed a loop whose states miss
  // the cache (its misses overlapped less). Until then an out-of-range index reads pair 0, in
  // bounds, and the branch sends the step to learn_unusual(), which says what was wrong.
  const bool indices_ok = (state < state_count_) & (action < action_count_) &
                          (!bootstrap | (next_state < state_count_));
  const uint64_t keep = -static_cast<uint64_t>(indices_ok);  // all ones, or 0
  const uint64_t s = state & keep;
  const uint64_t next = next_state & keep;
  const uint64_t actions = action_count_;
  const uint64_t pair = s * actions + (action & keep);
  // The visit count is a cache miss on a large table, like the next state's row: ask for it
  // now so that the two misses overlap.
  __builtin_prefetch(visits_.data() + pair, 1);
  const agent::StepContext context{options_.learner, table_, options_.alpha};
  const bool plain = options_.learner.rule == LearningRule::kQLearning;
  double target = reward;
  if (bootstrap) {
    const double* row =
        plain ? table_.q.data() + next * actions : agent::value_row(rules_, context, next);
    double best = -std::numeric_limits<double>::infinity();
    if (next_allowed.empty()) {  // the common case without a branch per action
      best = *std::max_element(row, row + actions);
    } else {
      check_mask(next_allowed);
      for (uint64_t a = 0; a < actions; ++a) {
        if (next_allowed[a]) best = std::max(best, row[a]);
      }
    }
    target += options_.gamma * best;
  }
  const double alpha = step_size_of(pair);  // before the visit is counted
  double& q = table_.q[pair];
  const double updated = q + alpha * (target - q);
  const double episode_reward = episode_reward_ + reward;
  const RewardCheck& check = options_.reward_check;
  // q is finite and alpha > 0, so a non-finite target (or reward) makes `updated` non-finite
  // too; NaN fails both reward compares. Each `&` is a flag, not a jump.
  const bool ok = indices_ok & (reward >= check.min) & (reward <= check.max) &
                  std::isfinite(plain ? updated : target) & std::isfinite(episode_reward);
  if (!ok) [[unlikely]]
    return learn_unusual(state, action, reward, next_state, transition, next_allowed);
  if (plain) {
    q = updated;
  } else {
    if (!agent::update(rules_, context, table_.q, state, action, target, alpha)) {
      overflow(state, action, reward);
    }
    if (options_.learner.rule == LearningRule::kProvenTiles && in_episode_) {
      agent::watch_episode(rules_, episode_reward);
    }
  }
  if (visits_[pair] != std::numeric_limits<uint32_t>::max()) ++visits_[pair];
  ++steps_;
  episode_reward_ = episode_reward;
  return true;
}

bool Agent::learn_unusual(uint64_t state, uint64_t action, double reward, uint64_t next_state,
                          Transition transition, ActionMask next_allowed) {
  check_state(state);
  check_action(action);
  if (transition != Transition::kTerminal) check_state(next_state);
  const RewardCheck& check = options_.reward_check;
  if (!(reward >= check.min && reward <= check.max)) {
    if (check.on_bad == BadReward::kRefuse) {
      fail("reward " + std::to_string(reward) + " for state " + std::to_string(state) +
           " is outside the accepted range [" + std::to_string(check.min) + ", " +
           std::to_string(check.max) + "] (nothing was learned)");
    }
    if (std::isnan(reward)) {
      ++skipped_rewards_;
      return false;
    }
    // In range now: this second call either learns or finds an overflow.
    return learn(state, action, std::clamp(reward, check.min, check.max), next_state, transition,
                 next_allowed);
  }
  overflow(state, action, reward);  // the inputs are fine: the update itself overflows
}

void Agent::overflow(uint64_t state, uint64_t action, double reward) const {
  fail("the update of state " + std::to_string(state) + ", action " + std::to_string(action) +
       " with reward " + std::to_string(reward) +
       " overflows (nothing was learned; are the rewards scaled?)");
}

// ---------------------------------------------------------------------------------------------
// Episodes and accessors

void Agent::begin_episode() {
  if (in_episode_) end_episode();  // the open episode (e.g. of a restored save) ends here
  in_episode_ = true;
  episode_reward_ = 0.0;
}

void Agent::end_episode() {
  if (!in_episode_) fail("end_episode() without begin_episode() (no episode was counted)");
  in_episode_ = false;
  ++episodes_;
  agent::end_episode(rules_, options_.learner, episode_reward_);
}

// ---------------------------------------------------------------------------------------------
// Configuration

void Agent::set_options(const AgentOptions& options) {
  validate(options);
  AgentOptions next = options;
  next.seed = options_.seed;  // the RNG runs on from its state
  const bool resolve = !(next.uncertainty_step == options_.uncertainty_step);
  if (next.learner.rule != options_.learner.rule) {
    // The new rule starts from the current estimates; made first, so that a rule that cannot
    // run on the table changes nothing.
    QTable current = current_table();
    detail::RuleState rules = make_rule_state(current, next.learner);
    table_ = std::move(current);
    rules_ = std::move(rules);
  }
  options_ = next;
  if (resolve) resolve_width_scale();
}

namespace {
// `options` with one field replaced: each setter is set_options() of the changed copy, so that
// it is validated, and takes effect, exactly as the whole options would.
template <class T>
AgentOptions with(AgentOptions options, T AgentOptions::*field, T value) {
  options.*field = std::move(value);
  return options;
}
}  // namespace

void Agent::set_policy(Policy policy) {
  set_options(with(options_, &AgentOptions::policy, policy));
}
void Agent::set_epsilon(double epsilon) {
  set_options(with(options_, &AgentOptions::epsilon, epsilon));
}
void Agent::set_temperature(const TemperatureSchedule& schedule) {
  set_options(with(options_, &AgentOptions::temperature, schedule));
}
void Agent::set_alpha(double alpha) { set_options(with(options_, &AgentOptions::alpha, alpha)); }
void Agent::set_gamma(double gamma) { set_options(with(options_, &AgentOptions::gamma, gamma)); }

// ---------------------------------------------------------------------------------------------
// Accessors

uint32_t Agent::visits(uint64_t state, uint64_t action) const {
  check_state(state);
  check_action(action);
  return visits_[state * action_count_ + action];
}

double Agent::q(uint64_t state, uint64_t action) const {
  check_state(state);
  check_action(action);
  if (!options_.learner.hierarchical()) return table_.q[state * action_count_ + action];
  return agent::value(rules_, {options_.learner, table_, options_.alpha}, state, action);
}

const double* Agent::value_row(uint64_t state) const {
  if (!options_.learner.hierarchical()) return table_.q.data() + state * action_count_;
  return agent::value_row(rules_, {options_.learner, table_, options_.alpha}, state);
}

const double* Agent::acting_row(uint64_t state, ActionMask allowed) const {
  if (options_.learner.rule == LearningRule::kQLearning) {
    return table_.q.data() + state * action_count_;
  }
  return agent::acting_row(rules_, {options_.learner, table_, options_.alpha, in_episode_}, state,
                           allowed);
}

detail::RuleState Agent::make_rule_state(const QTable& table, const LearnerOptions& learner) const {
  try {
    return agent::make_rule_state(table, learner);
  } catch (const std::string& why) {
    fail(why);
  }
}

QTable Agent::current_table() const {
  QTable out = table_;
  agent::materialize(rules_, {options_.learner, table_, options_.alpha}, out.q);
  return out;
}

std::span<const double> Agent::q_row(uint64_t state) const {
  check_state(state);
  return {value_row(state), action_count_};
}

QRowView Agent::q_row_view(uint64_t state) const {
  check_state(state);
  return QRowView(value_row(state), static_cast<Eigen::Index>(action_count_));
}

QTableView Agent::q_table_view() const {
  return QTableView(table_.q.data(), static_cast<Eigen::Index>(state_count_),
                    static_cast<Eigen::Index>(action_count_));
}

PairInterval Agent::interval(uint64_t state, uint64_t action) const {
  check_state(state);
  check_action(action);
  if (!table_.migrated()) {
    fail(
        "it keeps no intervals (the table is not migrated, or AgentOptions::keep_intervals and "
        "uncertainty_step are off)");
  }
  const uint64_t pair = state * action_count_ + action;
  return {table_.lo[pair], table_.hi[pair], table_.sources[pair]};
}

}  // namespace qmigrate
