// The update and acting rules of LearningRule (qmigrate/learners.h) on an Agent's table and
// detail::RuleState, and their part of the learner record.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "qmigrate/learners.h"
#include "qmigrate/table.h"

namespace qmigrate::agent {

// Groups of states with identical rows of (lo, hi, sources) in a migrated table, numbered in
// order of their first state; a state with an uncovered action, and every state of a table
// that is not migrated, is a group of its own. Returns one group index per state and sets
// `count`.
std::vector<uint32_t> group_states(const QTable& table, uint64_t& count);

// The rule's state for an agent starting from `table`. Throws a std::string reason when the
// rule cannot run on the table (prior-tiles with more tile values than 4 times its pairs).
detail::RuleState make_rule_state(const QTable& table, const LearnerOptions& options);

// What one step needs to know besides the rule's state.
struct StepContext {
  const LearnerOptions& options;
  const QTable& table;      // learned values (kQLearning, kGuarded); the start (hierarchical)
  double alpha;             // AgentOptions::alpha
  bool in_episode = false;  // kProvenTiles acts on a challenger inside a trial's episodes only
};

// The values the agent acts on in `state` (|A| entries; valid until the next call). `allowed`
// (empty: every action) limits the actions the guard compares.
const double* acting_row(const detail::RuleState& rs, const StepContext& c, uint64_t state,
                         std::span<const uint8_t> allowed);
// The rule's estimates of Q(state, .) (|A| entries; valid until the next call).
const double* value_row(const detail::RuleState& rs, const StepContext& c, uint64_t state);
// The rule's estimate of Q(state, action).
double value(const detail::RuleState& rs, const StepContext& c, uint64_t state, uint64_t action);

// One update of a rule other than kQLearning: `target` is r + gamma max_a' value(s', a') (or r),
// `step` the step size of the pair. Changes `q` (the table's values) for kGuarded. Returns
// false, changing nothing, when an estimate would become non-finite.
bool update(detail::RuleState& rs, const StepContext& c, std::span<double> q, uint64_t state,
            uint64_t action, double target, double step);

// kProvenTiles: counts an ended episode of return `episode_return` (finite): starts a trial,
// or ends one and promotes its challenger when it earned more (qmigrate/learners.h).
void end_episode(detail::RuleState& rs, const LearnerOptions& options, double episode_return);

// kProvenTiles, after every learned step of an episode with its reward so far: measures how
// low the champion's episodes go, and cuts a challenger's episode off when it falls below the
// trial's floor (qmigrate/learners.h).
void watch_episode(detail::RuleState& rs, double episode_reward);

// The table to save: the rule's estimates written into q (only the hierarchical rules differ).
void materialize(const detail::RuleState& rs, const StepContext& c, std::span<double> q);

// The rule's part of the small learner record: its options and the sizes of its state, a
// little-endian byte string (format in learner_rules.cpp); the state itself is saved as the
// record's payload arrays.
std::string encode_rule(const LearnerOptions& options, const detail::RuleState& rs);
// The options stored by encode_rule (defaults for an empty string, an older record). Throws a
// std::string reason when the bytes are malformed.
LearnerOptions decode_rule_options(std::string_view bytes);
// Throws a std::string reason when the sizes stored by encode_rule do not fit `rs` (made by
// make_rule_state for the same table and options).
void check_rule_layout(std::string_view bytes, const detail::RuleState& rs, uint64_t actions);
// Throws a std::string reason when restored arrays hold what the rule never writes (a
// non-finite value, a negative variance, a residual of a pair never updated).
void check_rule_values(const detail::RuleState& rs);

// Throws a std::string naming the first option that breaks its REQUIRES.
void check_options(const LearnerOptions& options);

}  // namespace qmigrate::agent
