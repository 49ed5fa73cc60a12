// LearningRule updates (see qmigrate/learners.h for what they do and why).
//
// The rule's part of the learner record (encode_rule), little-endian, every double as its
// IEEE-754 bit pattern; written to disk, so append, never reorder:
//   u32 format (2), u32 rule (0 q-learning, 1 prior-residual, 2 guarded, 3 prior-tiles,
//   4 guarded-tiles, 5 proven-tiles),
//   f64 shrink_visits, u32 guard_min_visits, f64 guard_z,
//   (since format 2) u32 trial_episodes, u32 trial_gap,
//   u64 group_count, u64 actions, u64 tile values, u32 end mark 0x21444E45 ("END!").
// Format 1 (without the trial options) is still read.
// The rule's arrays (updates per pair, prior, residuals, tiles, start values, target
// statistics, champion, challenger, trial counters) are payload arrays of the record
// (agent/persistence.cpp). The groups and the tile layout are not stored: they are recomputed from
// the saved table's lo, hi and sources, which the agent saves unchanged; the header's counts check
// that they come out the same.
#include "agent/learner_rules.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cassert>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <unordered_map>

namespace qmigrate {

namespace agent {
namespace {
// A rule's code in a saved record is its index here: append only, never reorder.
constexpr std::array<LearningRule, 6> kRuleByCode = {
    LearningRule::kQLearning,  LearningRule::kPriorResidual, LearningRule::kGuarded,
    LearningRule::kPriorTiles, LearningRule::kGuardedTiles,  LearningRule::kProvenTiles};
}  // namespace
}  // namespace agent

const char* to_string(LearningRule rule) {
  switch (rule) {
    case LearningRule::kQLearning:
      return "q-learning";
    case LearningRule::kPriorResidual:
      return "prior-residual";
    case LearningRule::kGuarded:
      return "guarded";
    case LearningRule::kPriorTiles:
      return "prior-tiles";
    case LearningRule::kGuardedTiles:
      return "guarded-tiles";
    case LearningRule::kProvenTiles:
      return "proven-tiles";
  }
  return "unknown";
}

std::optional<LearningRule> parse_learning_rule(const char* name) {
  const std::string_view n = name ? name : "";
  for (LearningRule r : agent::kRuleByCode) {
    if (n == to_string(r)) return r;
  }
  return std::nullopt;
}

namespace agent {
namespace {

constexpr uint32_t kRuleFormat = 2;
constexpr uint32_t kEndMark = 0x21444E45;

uint32_t rule_code(LearningRule r) {
  return static_cast<uint32_t>(std::find(kRuleByCode.begin(), kRuleByCode.end(), r) -
                               kRuleByCode.begin());
}

// The first allowed index of the largest value (a fixed choice: acting_row only compares
// actions).
uint64_t first_argmax(const double* row, uint64_t n, std::span<const uint8_t> allowed) {
  uint64_t best = n;
  for (uint64_t a = 0; a < n; ++a) {
    if (!allowed.empty() && !allowed[a]) continue;
    if (best == n || row[a] > row[best]) best = a;
  }
  return best;
}

// The exponentially weighted mean and variance (step alpha) of the targets a value learns from
// (the noise of the evidence; the TD error would also measure how far the value still is from
// its target). `updates`: the value's updates before this one.
void track_target(double& mean, double& var, uint32_t updates, double target, double alpha) {
  if (updates == 0) {
    mean = target;
    var = 0.0;
    return;
  }
  const double d = target - mean;
  mean += alpha * d;
  var = (1.0 - alpha) * (var + alpha * d * d);
}

// The squared standard error of a value learned with a constant step alpha from n samples of
// variance `var`: the standard error is about sigma / sqrt(n) while n < 1/alpha, then the
// stationary sigma sqrt(alpha / (2 - alpha)).
double estimate_variance(double var, double n, double alpha) {
  return var * std::max(1.0 / n, alpha / (2.0 - alpha));
}

double shrink_weight(double visits, double shrink_visits) {
  if (shrink_visits == 0.0) return 1.0;
  return visits / (visits + shrink_visits);
}

class Writer {
 public:
  void u32(uint32_t x) { put(x, 4); }
  void u64(uint64_t x) { put(x, 8); }
  void f64(double x) { put(std::bit_cast<uint64_t>(x), 8); }
  std::string take() { return std::move(out_); }

 private:
  void put(uint64_t x, int bytes) {
    for (int i = 0; i < bytes; ++i) out_.push_back(static_cast<char>((x >> (8 * i)) & 0xFF));
  }
  std::string out_;
};

class Reader {
 public:
  explicit Reader(std::string_view in) : in_(in) {}
  uint32_t u32() { return static_cast<uint32_t>(get(4)); }
  uint64_t u64() { return get(8); }
  double f64() { return std::bit_cast<double>(get(8)); }
  size_t remaining() const { return in_.size() - at_; }
  // A count of items of `item_bytes` each that must fit in the rest of the input.
  uint64_t count(uint64_t item_bytes) {
    const uint64_t n = u64();
    if (n > remaining() / item_bytes) throw std::string("a count exceeds the learner state");
    return n;
  }

 private:
  uint64_t get(int bytes) {
    if (remaining() < static_cast<size_t>(bytes)) {
      throw std::string("the learner state ends early");
    }
    uint64_t x = 0;
    for (int i = 0; i < bytes; ++i) {
      x |= static_cast<uint64_t>(static_cast<unsigned char>(in_[at_ + i])) << (8 * i);
    }
    at_ += static_cast<size_t>(bytes);
    return x;
  }
  std::string_view in_;
  size_t at_ = 0;
};

void read_header(Reader& r, LearnerOptions& o, uint64_t& group_count, uint64_t& actions) {
  const uint32_t format = r.u32();
  if (format != 1 && format != kRuleFormat) throw std::string("unknown learner state format");
  const uint32_t code = r.u32();
  if (code >= kRuleByCode.size()) throw std::string("unknown learning rule");
  o.rule = kRuleByCode[code];
  o.shrink_visits = r.f64();
  o.guard_min_visits = r.u32();
  o.guard_z = r.f64();
  if (format >= 2) {
    o.trial_episodes = r.u32();
    o.trial_gap = r.u32();
  }
  group_count = r.u64();
  actions = r.u64();
}

// The tiles of prior-tiles: one block per group of more than one state, in it one tile per
// value of every state feature that is not constant within the groups.
void lay_out_tiles(const QTable& table, LearningRule rule, detail::RuleState& rs) {
  const Schema& schema = table.schema;
  const uint64_t states = schema.state_count();
  const size_t features = schema.state_feature_count();
  std::vector<uint64_t> digits(features);
  // The first state's digits of each group, and whether a feature varies inside a group.
  std::vector<uint64_t> first(rs.group_count * features, ~uint64_t{0});
  std::vector<bool> varies(features, false);
  for (uint64_t s = 0; s < states; ++s) {
    const uint32_t g = rs.group[s];
    if (rs.group_size[g] < 2) continue;
    schema.decode_state(s, digits);
    uint64_t* f = first.data() + g * features;
    for (size_t i = 0; i < features; ++i) {
      if (f[i] == ~uint64_t{0}) {
        f[i] = digits[i];
      } else if (f[i] != digits[i]) {
        varies[i] = true;
      }
    }
  }
  rs.tiles_per_group = 0;
  for (size_t i = 0; i < features; ++i) {
    if (!varies[i]) continue;
    rs.tile_features.push_back(static_cast<uint32_t>(i));
    rs.tile_offset.push_back(rs.tiles_per_group);
    rs.tiles_per_group += schema.features()[i].size();
  }
  rs.tile_block.assign(rs.group_count, detail::kNoTiles);
  uint64_t blocks = 0;
  if (rs.tiles_per_group > 0) {
    for (uint64_t g = 0; g < rs.group_count; ++g) {
      if (rs.group_size[g] > 1) rs.tile_block[g] = blocks++;
    }
  }
  const uint64_t actions = schema.action_count();
  const uint64_t values = blocks * rs.tiles_per_group * actions;
  if (values / 4 > table.q.size()) {
    throw std::string("learner.rule " + std::string(to_string(rule)) + " would need " +
                      std::to_string(values) + " tile values for a table of " +
                      std::to_string(table.q.size()) +
                      " pairs (more than 4 times as many; use prior-residual)");
  }
  rs.tiles.assign(values, 0.0);
  rs.tile_index.resize(rs.tile_features.size());
  rs.digits.resize(features);
}

// The first value index of each active tile of `state` in rs.tile_index; their number.
size_t active_tiles(const detail::RuleState& rs, const Schema& schema, uint64_t state) {
  const uint64_t block = rs.tile_block[rs.group[state]];
  if (block == detail::kNoTiles) return 0;
  schema.decode_state(state, rs.digits);
  const uint64_t actions = schema.action_count();
  for (size_t i = 0; i < rs.tile_features.size(); ++i) {
    rs.tile_index[i] =
        (block * rs.tiles_per_group + rs.tile_offset[i] + rs.digits[rs.tile_features[i]]) * actions;
  }
  return rs.tile_features.size();
}

// The row of a prior-tiles estimate with the prior values `prior` and the tile values `tiles`
// (rs.prior and rs.tiles, or proven-tiles' copies of them), in rs.row.
const double* tiled_row(const detail::RuleState& rs, const StepContext& c, uint64_t state,
                        const double* prior, const double* tiles) {
  const uint64_t actions = c.table.schema.action_count();
  std::copy_n(prior + rs.group[state] * actions, actions, rs.row.begin());
  const size_t n = active_tiles(rs, c.table.schema, state);
  for (size_t i = 0; i < n; ++i) {
    const double* tile = tiles + rs.tile_index[i];
    for (uint64_t a = 0; a < actions; ++a) rs.row[a] += tile[a];
  }
  return rs.row.data();
}

// guarded-tiles: the index in rs.count (and the target statistics) of the tile value
// `tile_index` (the prior's values come first, at their own indices).
uint64_t tile_part(const detail::RuleState& rs, uint64_t tile_index) {
  return rs.prior.size() + tile_index;
}

// The update of prior-tiles' estimates (prior-tiles, guarded-tiles): every active weight moves
// by step / (1 + tiles) of the TD error `delta` (set here). Sets rs.tile_index and `n`, the
// state's active tiles. Returns false, changing nothing, when a weight would become non-finite.
bool update_tiles(detail::RuleState& rs, const StepContext& c, uint64_t state, uint64_t action,
                  double target, double step, size_t& n, double& delta) {
  const uint64_t actions = c.table.schema.action_count();
  delta = target - value(rs, c, state, action);
  n = active_tiles(rs, c.table.schema, state);
  const double move = step / static_cast<double>(1 + n) * delta;
  double& prior = rs.prior[rs.group[state] * actions + action];
  if (!std::isfinite(prior + move)) return false;
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(rs.tiles[rs.tile_index[i] + action] + move)) return false;
  }
  prior += move;
  for (size_t i = 0; i < n; ++i) rs.tiles[rs.tile_index[i] + action] += move;
  return true;
}

// proven-tiles: whether the episode under way (or the next one, between episodes) is the
// challenger's: the odd episodes of a trial.
bool on_challenger(const detail::RuleState& rs) {
  return rs.trial[detail::kTrialRunning] != 0.0 &&
         std::fmod(rs.trial[detail::kTrialPhaseEpisodes], 2.0) == 1.0;
}

// Welford's update of the count, mean and sum of squared deviations at t[first], t[first + 1],
// t[first + 2] by x.
void add_sample(std::vector<double>& t, size_t first, double x) {
  double& n = t[first];
  double& mean = t[first + 1];
  double& m2 = t[first + 2];
  n += 1.0;
  const double d = x - mean;
  mean += d / n;
  m2 += d * (x - mean);
}

// guarded-tiles: the standard deviation of the estimate of (state, action) as a result of the
// noise of the TD errors its parts learned from; rs.tile_index must hold the state's n active
// tiles. A part w moved n times by beta times a TD error of variance sigma^2 (from 0 or its
// start) has the variance sigma^2 beta / (2 - beta) (1 - (1 - beta)^(2n)): a tile updated
// rarely has stayed near 0 and adds little noise. The parts move by the same TD errors, so
// their deviations add (the bound for fully correlated parts).
double estimate_deviation(const detail::RuleState& rs, uint64_t prior_index, size_t n,
                          uint64_t action, double alpha) {
  const double beta = alpha / static_cast<double>(1 + n);
  const auto deviation = [&](uint64_t part) {
    const double kept = std::pow(1.0 - beta, 2.0 * static_cast<double>(rs.count[part]));
    return std::sqrt(rs.target_var[part] * beta / (2.0 - beta) * (1.0 - kept));
  };
  double sd = deviation(prior_index);
  for (size_t i = 0; i < n; ++i) sd += deviation(tile_part(rs, rs.tile_index[i] + action));
  return sd;
}

}  // namespace

void check_options(const LearnerOptions& o) {
  if (std::find(kRuleByCode.begin(), kRuleByCode.end(), o.rule) == kRuleByCode.end()) {
    throw std::string(
        "learner.rule is not one of q-learning, prior-residual, guarded, prior-tiles, "
        "guarded-tiles, proven-tiles");
  }
  if (!std::isfinite(o.shrink_visits) || o.shrink_visits < 0.0) {
    throw std::string("learner.shrink_visits must be finite and >= 0, not " +
                      std::to_string(o.shrink_visits));
  }
  if (o.guard_min_visits < 1) throw std::string("learner.guard_min_visits must be >= 1");
  if (!std::isfinite(o.guard_z) || o.guard_z < 0.0) {
    throw std::string("learner.guard_z must be finite and >= 0, not " + std::to_string(o.guard_z));
  }
  if (o.trial_episodes < 2) throw std::string("learner.trial_episodes must be >= 2");
  if (o.trial_gap < 1) throw std::string("learner.trial_gap must be >= 1");
}

std::vector<uint32_t> group_states(const QTable& table, uint64_t& count) {
  const uint64_t states = table.schema.state_count();
  const uint64_t actions = table.schema.action_count();
  std::vector<uint32_t> group(states);
  count = 0;
  if (!table.migrated()) {
    for (uint64_t s = 0; s < states; ++s) group[s] = static_cast<uint32_t>(count++);
    return group;
  }
  // Key: the bit patterns of lo, hi and sources of every action of the state.
  std::unordered_map<std::string, uint32_t> seen;
  std::string key(actions * 20, '\0');
  for (uint64_t s = 0; s < states; ++s) {
    bool covered = true;
    for (uint64_t a = 0; a < actions; ++a) {
      const uint64_t p = s * actions + a;
      const uint32_t sources = table.sources_at(p);
      if (sources == 0) covered = false;
      const uint64_t lo = std::bit_cast<uint64_t>(table.lo_at(p));
      const uint64_t hi = std::bit_cast<uint64_t>(table.hi_at(p));
      std::memcpy(key.data() + a * 20, &lo, 8);
      std::memcpy(key.data() + a * 20 + 8, &hi, 8);
      std::memcpy(key.data() + a * 20 + 16, &sources, 4);
    }
    if (!covered) {
      group[s] = static_cast<uint32_t>(count++);
      continue;
    }
    const auto [it, inserted] = seen.try_emplace(key, static_cast<uint32_t>(count));
    if (inserted) ++count;
    group[s] = it->second;
  }
  return group;
}

detail::RuleState make_rule_state(const QTable& table, const LearnerOptions& options) {
  detail::RuleState rs;
  const uint64_t actions = table.schema.action_count();
  rs.row.resize(actions);
  if (options.rule == LearningRule::kQLearning) return rs;
  rs.group = group_states(table, rs.group_count);
  // A group's start values: those of its first state (all its states share lo, hi, sources,
  // so they were given the same values by the transfer).
  std::vector<double> first(rs.group_count * actions);
  rs.group_size.assign(rs.group_count, 0);
  for (uint64_t s = 0; s < rs.group.size(); ++s) {
    const uint32_t g = rs.group[s];
    if (rs.group_size[g]++ > 0) continue;
    std::copy_n(table.q.begin() + static_cast<std::ptrdiff_t>(s * actions), actions,
                first.begin() + static_cast<std::ptrdiff_t>(g * actions));
  }
  rs.count.assign(table.q.size(), 0);
  switch (options.rule) {
    case LearningRule::kQLearning:
      break;
    case LearningRule::kPriorResidual:
      rs.prior = std::move(first);
      rs.residual.assign(table.q.size(), 0.0);
      break;
    case LearningRule::kPriorTiles:
      rs.prior = std::move(first);
      lay_out_tiles(table, options.rule, rs);
      break;
    case LearningRule::kProvenTiles:
      rs.prior = std::move(first);
      lay_out_tiles(table, options.rule, rs);
      rs.champion = rs.prior;  // the start table: the prior at the start values, no tiles
      rs.champion.insert(rs.champion.end(), rs.tiles.begin(), rs.tiles.end());
      rs.challenger = rs.champion;
      rs.trial.assign(detail::kTrialFields, 0.0);
      break;
    case LearningRule::kGuardedTiles:
      rs.start = first;
      rs.prior = std::move(first);
      lay_out_tiles(table, options.rule, rs);
      rs.count.assign(rs.prior.size() + rs.tiles.size(), 0);
      rs.target_mean.assign(rs.count.size(), 0.0);
      rs.target_var.assign(rs.count.size(), 0.0);
      break;
    case LearningRule::kGuarded:
      rs.start = std::move(first);
      rs.target_mean.assign(table.q.size(), 0.0);
      rs.target_var.assign(table.q.size(), 0.0);
      break;
  }
  return rs;
}

double value(const detail::RuleState& rs, const StepContext& c, uint64_t state, uint64_t action) {
  const uint64_t actions = c.table.schema.action_count();
  const uint64_t p = state * actions + action;
  switch (c.options.rule) {
    case LearningRule::kQLearning:
    case LearningRule::kGuarded:
      return c.table.q[p];
    case LearningRule::kPriorResidual: {
      const double w = shrink_weight(static_cast<double>(rs.count[p]), c.options.shrink_visits);
      return rs.prior[rs.group[state] * actions + action] + w * rs.residual[p];
    }
    case LearningRule::kPriorTiles:
    case LearningRule::kGuardedTiles:
    case LearningRule::kProvenTiles:
      break;
  }
  double q = rs.prior[rs.group[state] * actions + action];
  const size_t n = active_tiles(rs, c.table.schema, state);
  for (size_t i = 0; i < n; ++i) q += rs.tiles[rs.tile_index[i] + action];
  return q;
}

const double* value_row(const detail::RuleState& rs, const StepContext& c, uint64_t state) {
  const uint64_t actions = c.table.schema.action_count();
  switch (c.options.rule) {
    case LearningRule::kQLearning:
    case LearningRule::kGuarded:
      return c.table.q.data() + state * actions;
    case LearningRule::kPriorResidual:
      for (uint64_t a = 0; a < actions; ++a) rs.row[a] = value(rs, c, state, a);
      return rs.row.data();
    case LearningRule::kPriorTiles:
    case LearningRule::kGuardedTiles:
    case LearningRule::kProvenTiles:
      break;
  }
  return tiled_row(rs, c, state, rs.prior.data(), rs.tiles.data());
}

namespace {

// acting_row of guarded-tiles.
const double* guarded_tiles_row(const detail::RuleState& rs, const StepContext& c, uint64_t state,
                                std::span<const uint8_t> allowed) {
  const uint32_t g = rs.group[state];
  if (rs.group_size[g] < 2) return value_row(rs, c, state);  // nothing shared: Q-learning
  const uint64_t actions = c.table.schema.action_count();
  const double* start = rs.start.data() + g * actions;
  const size_t n = active_tiles(rs, c.table.schema, state);
  const double* estimate = value_row(rs, c, state);
  for (uint64_t a = 0; a < actions; ++a) {
    if (!allowed.empty() && !allowed[a]) continue;
    if (rs.count[g * actions + a] < c.options.guard_min_visits) {
      return start;
    }
  }
  const uint64_t source_best = first_argmax(start, actions, allowed);
  const uint64_t learned_best = first_argmax(estimate, actions, allowed);
  // Only the refinement within the group may move the policy: where the group's prior no
  // longer picks the source's action, the group-level values have wandered (the old sensor's
  // decision, learned by the source from far more data) and the guard stays closed.
  if (learned_best == source_best ||
      first_argmax(rs.prior.data() + g * actions, actions, allowed) != source_best) {
    return start;
  }
  const auto variance = [&](uint64_t a) {
    return std::pow(estimate_deviation(rs, g * actions + a, n, a, c.alpha), 2);
  };
  const double margin =
      c.options.guard_z * std::sqrt(variance(learned_best) + variance(source_best));
  return estimate[learned_best] - estimate[source_best] > margin ? estimate : start;
}

}  // namespace

const double* acting_row(const detail::RuleState& rs, const StepContext& c, uint64_t state,
                         std::span<const uint8_t> allowed) {
  if (c.options.rule == LearningRule::kGuardedTiles) {
    return guarded_tiles_row(rs, c, state, allowed);
  }
  if (c.options.rule == LearningRule::kProvenTiles) {
    const bool challenger =
        c.in_episode && on_challenger(rs) && rs.trial[detail::kTrialCutOff] == 0.0;
    const std::vector<double>& values = challenger ? rs.challenger : rs.champion;
    return tiled_row(rs, c, state, values.data(), values.data() + rs.prior.size());
  }
  if (c.options.rule != LearningRule::kGuarded) return value_row(rs, c, state);
  const uint64_t actions = c.table.schema.action_count();
  const double* learned = c.table.q.data() + state * actions;
  const double* start = rs.start.data() + rs.group[state] * actions;
  for (uint64_t a = 0; a < actions; ++a) {
    if (!allowed.empty() && !allowed[a]) continue;
    if (rs.count[state * actions + a] < c.options.guard_min_visits) return start;
  }
  const uint64_t source_best = first_argmax(start, actions, allowed);
  const uint64_t learned_best = first_argmax(learned, actions, allowed);
  if (learned_best == source_best) return start;
  const auto variance = [&](uint64_t a) {
    const uint64_t p = state * actions + a;
    return estimate_variance(rs.target_var[p], static_cast<double>(rs.count[p]), c.alpha);
  };
  const double margin =
      c.options.guard_z * std::sqrt(variance(learned_best) + variance(source_best));
  return learned[learned_best] - learned[source_best] > margin ? learned : start;
}

bool update(detail::RuleState& rs, const StepContext& c, std::span<double> q, uint64_t state,
            uint64_t action, double target, double step) {
  const uint64_t actions = c.table.schema.action_count();
  const uint64_t p = state * actions + action;
  const auto count = [&] {
    if (rs.count[p] != std::numeric_limits<uint32_t>::max()) ++rs.count[p];
  };
  switch (c.options.rule) {
    case LearningRule::kQLearning:
      assert(false);
      return true;
    case LearningRule::kPriorResidual: {
      double& prior = rs.prior[rs.group[state] * actions + action];
      const double before = prior;
      const double next_prior = prior + c.alpha * (target - before);
      double next_residual = rs.residual[p];
      // A group of one state has nothing to share: its prior is its value (Q-learning).
      if (rs.group_size[rs.group[state]] > 1) {
        next_residual += step * (target - before - next_residual);
      }
      if (!std::isfinite(next_prior) || !std::isfinite(next_residual)) return false;
      prior = next_prior;
      rs.residual[p] = next_residual;
      count();
      return true;
    }
    case LearningRule::kPriorTiles:
    case LearningRule::kProvenTiles: {
      size_t n = 0;
      double delta = 0.0;
      if (!update_tiles(rs, c, state, action, target, step, n, delta)) return false;
      count();
      return true;
    }
    case LearningRule::kGuardedTiles: {
      size_t n = 0;
      double delta = 0.0;
      if (!update_tiles(rs, c, state, action, target, step, n, delta)) return false;
      // The noise is the spread of the TD errors, not of the targets: a part's targets also
      // differ by what the other parts of the sum explain (the states sharing a tile differ).
      const auto track = [&](uint64_t part) {
        track_target(rs.target_mean[part], rs.target_var[part], rs.count[part], delta, c.alpha);
        if (rs.count[part] != std::numeric_limits<uint32_t>::max()) ++rs.count[part];
      };
      track(rs.group[state] * actions + action);
      for (size_t i = 0; i < n; ++i) track(tile_part(rs, rs.tile_index[i] + action));
      return true;
    }
    case LearningRule::kGuarded:
      break;
  }
  const double next_q = q[p] + step * (target - q[p]);
  if (!std::isfinite(next_q)) return false;
  q[p] = next_q;
  track_target(rs.target_mean[p], rs.target_var[p], rs.count[p], target, c.alpha);
  count();
  return true;
}

void end_episode(detail::RuleState& rs, const LearnerOptions& o, double episode_return) {
  if (o.rule != LearningRule::kProvenTiles) return;
  std::vector<double>& t = rs.trial;
  using namespace detail;
  if (t[kTrialRunning] == 0.0) {
    if (++t[kTrialPhaseEpisodes] < o.trial_gap) return;
    // The challenger is the estimates as they are now, frozen for the trial.
    std::copy(rs.prior.begin(), rs.prior.end(), rs.challenger.begin());
    std::copy(rs.tiles.begin(), rs.tiles.end(),
              rs.challenger.begin() + static_cast<std::ptrdiff_t>(rs.prior.size()));
    std::fill(t.begin() + kTrialChampionN, t.begin() + kTrialCount, 0.0);
    t[kTrialCutOff] = 0.0;
    t[kTrialRunning] = 1.0;
    t[kTrialPhaseEpisodes] = 0.0;
    t[kTrialCount] += 1.0;
    return;
  }
  const bool challenger_side = on_challenger(rs);
  const bool cut_off = t[kTrialCutOff] != 0.0;
  add_sample(t, challenger_side ? kTrialChallengerN : kTrialChampionN, episode_return);
  ++t[kTrialPhaseEpisodes];
  // Welch: the difference of the means against its standard error.
  const double n1 = t[kTrialChampionN], n2 = t[kTrialChallengerN];
  const double lead = t[kTrialChallengerMean] - t[kTrialChampionMean];
  const auto margin = [&] {
    return o.guard_z * std::sqrt(t[kTrialChampionM2] / (n1 - 1.0) / n1 +
                                 t[kTrialChallengerM2] / (n2 - 1.0) / n2);
  };
  const bool complete = t[kTrialPhaseEpisodes] >= 2.0 * o.trial_episodes;
  // A challenger that is clearly worse stops its trial early (a bad challenger costs returns):
  // by twice the margin, since it is looked at after every episode; a promotion needs the whole
  // trial, so the early looks never promote.
  const double min_n = std::max(2.0, std::floor(o.trial_episodes / 5.0));
  const bool futile =
      cut_off || (challenger_side && n1 >= min_n && n2 >= min_n && lead < -2.0 * margin());
  if (!complete && !futile) return;
  if (complete && !cut_off && lead > margin()) {
    rs.champion.swap(rs.challenger);
    t[kTrialPromotions] += 1.0;
  }
  t[kTrialRunning] = 0.0;
  t[kTrialPhaseEpisodes] = 0.0;
  t[kTrialCutOff] = 0.0;
  t[kTrialDipSeen] = 0.0;  // the next gap measures the champion's dip afresh
}

void watch_episode(detail::RuleState& rs, double episode_reward) {
  std::vector<double>& t = rs.trial;
  using namespace detail;
  if (!on_challenger(rs)) {  // the champion's episode: how low its return so far goes
    t[kTrialChampionDip] =
        t[kTrialDipSeen] != 0.0 ? std::min(t[kTrialChampionDip], episode_reward) : episode_reward;
    t[kTrialDipSeen] = 1.0;
    return;
  }
  if (t[kTrialCutOff] != 0.0 || t[kTrialDipSeen] == 0.0) return;
  const double dip = t[kTrialChampionDip];
  if (episode_reward < dip - std::abs(dip)) t[kTrialCutOff] = 1.0;
}

void materialize(const detail::RuleState& rs, const StepContext& c, std::span<double> q) {
  if (!c.options.hierarchical()) return;
  const uint64_t actions = c.table.schema.action_count();
  for (uint64_t s = 0; s < rs.group.size(); ++s) {
    const double* row = value_row(rs, c, s);
    std::copy_n(row, actions, q.begin() + static_cast<std::ptrdiff_t>(s * actions));
  }
}

std::string encode_rule(const LearnerOptions& o, const detail::RuleState& rs) {
  Writer w;
  w.u32(kRuleFormat);
  w.u32(rule_code(o.rule));
  w.f64(o.shrink_visits);
  w.u32(o.guard_min_visits);
  w.f64(o.guard_z);
  w.u32(o.trial_episodes);
  w.u32(o.trial_gap);
  w.u64(rs.group_count);
  w.u64(rs.row.size());
  w.u64(rs.tiles.size());
  w.u32(kEndMark);
  return w.take();
}

LearnerOptions decode_rule_options(std::string_view bytes) {
  LearnerOptions o;
  if (bytes.empty()) return o;
  Reader r(bytes);
  uint64_t groups = 0, actions = 0;
  read_header(r, o, groups, actions);
  check_options(o);
  return o;
}

void check_rule_layout(std::string_view bytes, const detail::RuleState& rs, uint64_t actions) {
  if (bytes.empty()) return;
  Reader r(bytes);
  LearnerOptions o;
  uint64_t groups = 0, stored_actions = 0;
  read_header(r, o, groups, stored_actions);
  const uint64_t tiles = r.u64();
  if (r.u32() != kEndMark) throw std::string("the learner state has no end mark");
  if (r.remaining() != 0) throw std::string("trailing bytes after the learner state");
  if (o.rule == LearningRule::kQLearning) return;
  if (groups != rs.group_count || stored_actions != actions || tiles != rs.tiles.size()) {
    throw std::string("the learner state's groups do not match the table's (" +
                      std::to_string(groups) + " stored, " + std::to_string(rs.group_count) +
                      " in the table)");
  }
}

void check_rule_values(const detail::RuleState& rs) {
  const auto finite = [](const std::vector<double>& xs) {
    for (double x : xs)
      if (!std::isfinite(x)) throw std::string("a non-finite value in the learner state");
  };
  finite(rs.prior);
  finite(rs.residual);
  finite(rs.tiles);
  finite(rs.start);
  finite(rs.target_mean);
  finite(rs.target_var);
  for (double v : rs.target_var)
    if (v < 0.0) throw std::string("a negative variance in the learner state");
  const auto only_updated = [&](const std::vector<double>& xs) {
    for (size_t p = 0; p < xs.size(); ++p)
      if (xs[p] != 0.0 && rs.count[p] == 0) {
        throw std::string("a learned value for a pair the rule never updated");
      }
  };
  only_updated(rs.residual);
  only_updated(rs.target_var);
  finite(rs.champion);
  finite(rs.challenger);
  finite(rs.trial);
  if (!rs.trial.empty()) {
    using namespace detail;
    const auto whole = [&](size_t i) {
      return rs.trial[i] >= 0.0 && std::floor(rs.trial[i]) == rs.trial[i];
    };
    if (!whole(kTrialRunning) || rs.trial[kTrialRunning] > 1.0 || !whole(kTrialPhaseEpisodes) ||
        !whole(kTrialChampionN) || !whole(kTrialChallengerN) || !whole(kTrialCount) ||
        !whole(kTrialPromotions) || !whole(kTrialCutOff) || rs.trial[kTrialCutOff] > 1.0 ||
        !whole(kTrialDipSeen) || rs.trial[kTrialDipSeen] > 1.0 ||
        rs.trial[kTrialChampionM2] < 0.0 || rs.trial[kTrialChallengerM2] < 0.0) {
      throw std::string("the trial counters of the learner state are out of range");
    }
  }
}

}  // namespace agent
}  // namespace qmigrate
