// Agent: observations, action selection and the Q-learning update (see qmigrate/agent.h).
#include "qmigrate/agent.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <optional>
#include <string>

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
  if (!finite(o.uncertainty_step.width_scale) || o.uncertainty_step.width_scale < 0.0) {
    throw invalid_option("uncertainty_step.width_scale must be finite and >= 0, not " +
                         std::to_string(o.uncertainty_step.width_scale));
  }
}

Agent Agent::create(QTable table, const AgentOptions& options, std::string from_table) {
  validate(options);
  const uint64_t pairs = table.schema.pair_count();
  const std::string name = from_table.empty() ? table.schema.id() : from_table;
  validate(table, "table " + name);
  for (uint64_t p = 0; p < pairs; ++p) {
    if (!std::isfinite(table.q[p])) {
      throw Error(Error::Kind::kInvalid, "table " + name + " has a non-finite q value at pair " +
                                             table.schema.format_pair(p));
    }
  }

  Agent agent;
  agent.options_ = options;
  agent.from_table_ = std::move(from_table);
  agent.rng_.seed(options.seed);
  agent.visits_.assign(pairs, 0);
  agent.scratch_.resize(table.schema.action_count());
  agent.width_scale_ = options.uncertainty_step.width_scale;
  if (agent.width_scale_ == 0.0 && table.migrated()) {
    for (uint64_t p = 0; p < pairs; ++p) {
      const double width = table.hi[p] - table.lo[p];
      if (table.sources[p] > 0 && std::isfinite(width)) {
        agent.width_scale_ = std::max(agent.width_scale_, width);
      }
    }
  }
  agent.table_ = std::move(table);
  return agent;
}

Agent Agent::load(const Store& store, std::string_view table, const AgentOptions& options) {
  validate(options);  // before reading a large table
  return create(store.read(table), options, std::string(table));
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
  const Schema& schema = table_.schema;
  assert(state < schema.state_count());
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
  assert(state < table_.schema.state_count());
  return table_.schema.format_state(state);
}

FeatureValues Agent::decode_action(uint64_t action) const {
  const Schema& schema = table_.schema;
  assert(action < schema.action_count());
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
  const uint64_t actions = table_.schema.action_count();
  assert(state < table_.schema.state_count());
  const double* row = table_.q.data() + state * actions;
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

uint64_t Agent::act(uint64_t state) {
  assert(state < table_.schema.state_count());
  const uint64_t actions = table_.schema.action_count();
  switch (options_.policy) {
    case Policy::kGreedy:
      return greedy_action(state);
    case Policy::kEpsilonGreedy:
      if (uniform01() < options_.epsilon) return uniform_below(actions);
      return greedy_action(state);
    case Policy::kSoftmax:
      break;
  }
  // Softmax, stable: subtracting the row's maximum keeps every exponent <= 0, so no weight
  // overflows and the largest weight is exactly 1 (z >= 1).
  const double* row = table_.q.data() + state * actions;
  const double inverse_tau = 1.0 / temperature();
  const double max_q = *std::max_element(row, row + actions);
  double z = 0.0;
  for (uint64_t a = 0; a < actions; ++a) {
    scratch_[a] = std::exp((row[a] - max_q) * inverse_tau);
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
  assert(state < table_.schema.state_count());
  const uint64_t actions = table_.schema.action_count();
  const double* row = table_.q.data() + state * actions;
  const double inverse_tau = 1.0 / temperature();
  const double max_q = *std::max_element(row, row + actions);
  std::vector<double> p(actions);
  double z = 0.0;
  for (uint64_t a = 0; a < actions; ++a) {
    p[a] = std::exp((row[a] - max_q) * inverse_tau);
    z += p[a];
  }
  for (double& x : p) x /= z;
  return p;
}

// ---------------------------------------------------------------------------------------------
// Learning

double Agent::step_size(uint64_t state, uint64_t action) const {
  const double alpha = options_.alpha;
  if (!options_.uncertainty_step.enabled || !table_.migrated()) return alpha;
  const uint64_t pair = state * table_.schema.action_count() + action;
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

void Agent::learn(uint64_t state, uint64_t action, double reward, uint64_t next_state,
                  bool terminal) {
  const uint64_t actions = table_.schema.action_count();
  assert(state < table_.schema.state_count());
  assert(action < actions);
  assert(terminal || next_state < table_.schema.state_count());
  assert(std::isfinite(reward));
  double target = reward;
  if (!terminal) {
    const double* next = table_.q.data() + next_state * actions;
    target += options_.gamma * *std::max_element(next, next + actions);
  }
  const double alpha = step_size(state, action);  // before the visit is counted
  const uint64_t pair = state * actions + action;
  double& q = table_.q[pair];
  q += alpha * (target - q);
  if (visits_[pair] != std::numeric_limits<uint32_t>::max()) ++visits_[pair];
  ++steps_;
  episode_reward_ += reward;
}

// ---------------------------------------------------------------------------------------------
// Episodes and accessors

void Agent::begin_episode() {
  assert(!in_episode_);
  in_episode_ = true;
  episode_reward_ = 0.0;
}

void Agent::end_episode() {
  assert(in_episode_);
  in_episode_ = false;
  ++episodes_;
}

uint32_t Agent::visits(uint64_t state, uint64_t action) const {
  assert(state < table_.schema.state_count() && action < table_.schema.action_count());
  return visits_[state * table_.schema.action_count() + action];
}

double Agent::q(uint64_t state, uint64_t action) const {
  assert(state < table_.schema.state_count() && action < table_.schema.action_count());
  return table_.q[state * table_.schema.action_count() + action];
}

}  // namespace qmigrate
