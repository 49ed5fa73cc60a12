// Learning rules of the agent runtime that keep what a transfer gave while a controller keeps
// learning (AgentOptions::learner). The keep-best monitor for deployment is qmigrate/keep_best.h.
//
// The plain rule (kQLearning) updates one pair at a time. On a migrated table that is a weak
// use of the transfer: every new state that the relation maps to the same old state starts
// with the same values, and tabular updates then change them one new state at a time, so the
// shared knowledge erodes while the refinement the new sensor allows is learned slowly. The
// other rules use the migrated table's structure:
//
// - kPriorResidual: a hierarchical estimate Q(s,a) = P(g(s),a) + w(n) R(s,a). States whose
//   rows of (lo, hi, sources) are identical in the start table form one group g (they were
//   given the same old values: the relation maps them to the same old states); P is a prior
//   over groups, updated by every state of the group; R is a per-state residual learned on top
//   and shrunk toward zero by w(n) = n / (n + shrink_visits) until the pair has been visited
//   n times (as in state aggregation and tile coding: the coarse estimate generalises, the
//   fine one refines). A state with an uncovered action, and every state of a table that is
//   not migrated, is a group of its own (nothing to share), where the rule is Q-learning.
// - kGuarded: Q-learning, but the agent acts (greedy and softmax alike) on the start values
//   of a state until its learned values are better with confidence: every action of the state
//   visited at least guard_min_visits times, and the learned best action beating the start
//   table's best by guard_z standard errors of the learned values (from a running variance of
//   each pair's update targets). So the policy moves away from the source only where evidence says
//   it should.
//
// KeepBest (qmigrate/keep_best.h) is independent of the rule: it tracks episode returns in blocks
// and keeps a copy of the agent whose block was the best so far, so that a controller in the field,
// with no simulator to evaluate on, can roll back to the best table it has had.
#pragma once

#include <cstdint>
#include <optional>
#include <vector>

namespace qmigrate {

enum class LearningRule {
  kQLearning,      // one-step Q-learning, pair by pair (the paper's learner)
  kPriorResidual,  // group prior plus shrunk per-state residual
  kGuarded,        // Q-learning, acting on the start values until the learned ones are better
};

// "q-learning", "prior-residual", "guarded".
const char* to_string(LearningRule rule);
// The rule of a name of to_string(); std::nullopt for any other text.
std::optional<LearningRule> parse_learning_rule(const char* name);

struct LearnerOptions {
  // Default: kQLearning. Chosen by the measurements in docs/results.md: guarded is best on the
  // crossroad but much worse than Q-learning from a poor source (farm, robot 2), and
  // prior-residual helps nowhere reliably.
  LearningRule rule = LearningRule::kQLearning;
  // kPriorResidual: visits at which a residual counts half. REQUIRES: finite, >= 0.
  // Default: 10 (0: residuals count fully from the first visit).
  double shrink_visits = 10.0;
  // kGuarded: visits of every action of a state before its learned values may be acted on.
  // REQUIRES: >= 1. Default: 10.
  uint32_t guard_min_visits = 10;
  // kGuarded: standard errors by which the learned best action must beat the start table's
  // best. REQUIRES: finite, >= 0. Default: 2 (about a one-sided 97.5% test).
  double guard_z = 2.0;
};

namespace detail {
// The rule's state inside an Agent (lib/src/agent/learner_rules.h works on it). Not API.
struct RuleState {
  std::vector<uint32_t> group;  // per state; empty for kQLearning
  uint64_t group_count = 0;
  std::vector<uint32_t> group_size;  // states per group
  std::vector<double> prior;         // kPriorResidual: group * |A| + action
  std::vector<double> residual;      // kPriorResidual: per pair
  std::vector<double> start;         // kGuarded: the start values, group * |A| + action
  std::vector<double> target_mean;   // kGuarded: running mean of the pair's targets
  std::vector<double> target_var;    // kGuarded: running variance of the pair's targets
  mutable std::vector<double> row;   // scratch: one row of acting values, |A| entries
};
}  // namespace detail

}  // namespace qmigrate
