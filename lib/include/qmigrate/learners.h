// Learning rules of the agent runtime that keep what a transfer gave while a controller keeps
// learning (AgentOptions::learner). The keep-best monitor for deployment is qmigrate/keep_best.h.
//
// The plain rule (kQLearning) updates one pair at a time. On a migrated table that is a weak
// use of the transfer: every new state that the relation maps to the same old states starts
// with the same values, and tabular updates then change them one new state at a time, so the
// shared knowledge erodes while the refinement the new sensor allows is learned slowly. The
// other rules use the migrated table's structure. States whose rows of (lo, hi, sources) are
// identical in the start table form one group g (the transfer gave them the same values: the
// relation maps them to the same old states); a state with an uncovered action, and every
// state of a table that is not migrated, is a group of its own.
//
// - kPriorResidual: Q(s,a) = P(g(s),a) + w(n) R(s,a). P is a prior over groups, updated by every
//   state of the group; R a per-state residual learned on top and shrunk toward zero by
//   w(n) = n / (n + shrink_visits) until the pair has been updated n times by the rule.
// - kPriorTiles: Q(s,a) = P(g(s),a) + sum_i T_i(g(s), d_i(s), a): the prior plus one tile per
//   state feature i whose value d_i(s) the group does not determine (tile coding, Sutton and
//   Barto, 2nd ed., Section 9.5.4, with the relation's groups as the coarse partition). A tile
//   is shared by every state of the group with that feature value, so it is updated far more
//   often than one state (crossroad: a camera state is one of 2^20 lane patterns, a tile one
//   lane's pattern within its group). Every active weight moves by step / (1 + tiles) times the
//   TD error, so the sum learns at the agent's step size.
// - kGuarded: Q-learning, but the agent acts (greedy and softmax alike) on the start values
//   of a state until its learned values are better with confidence: every allowed action of the
//   state updated at least guard_min_visits times, and the learned best action beating the
//   start table's best by guard_z standard errors of the learned values (from a running
//   variance of each pair's update targets). So the policy moves away from the source only where
//   evidence says it should.
// - kGuardedTiles: the estimates of kPriorTiles (learned by the same update), acted on as
//   kGuarded acts: on the start values of a state's group until the estimates are better with
//   confidence. The evidence is the estimate's parts (the group's prior and the state's tiles):
//   every allowed action's least-updated part updated at least guard_min_visits times, and the
//   estimated best action beating the start table's best by guard_z standard errors (from a
//   running variance of the targets of each part). A tile is updated far more often than a
//   pair, so the guard can open where kGuarded's per-pair evidence never suffices; and as the
//   agent acts on the source policy until then, the data the shared values learn from stays the
//   source's, not that of a policy the shared values are still changing. A group of one state
//   (nothing shared) is acted on directly: there the rule is Q-learning.
// - kProvenTiles: the estimates of kPriorTiles (learned by the same update), acted on only once
//   their policy has earned better returns than the policy in use. The agent acts on a
//   champion, at first the start table. After trial_gap episodes on it, a trial freezes a copy
//   of the estimates (the challenger) and alternates episodes between champion and challenger,
//   trial_episodes each; the challenger becomes the champion when its mean episode return beats
//   the champion's in the same trial by guard_z standard errors of the difference (Welch). The
//   values alone cannot tell a group's drift from an improvement (both are confident); the
//   returns the changed policy earns can, and alternating episodes exposes both policies to the
//   same conditions (the same temperature, the same time of day). Two stops keep a bad
//   challenger cheap: its trial ends early when it is worse by twice guard_z standard errors
//   (looked at after each of its episodes, once each side has a fifth of trial_episodes and at
//   least 2), and an episode of it whose return so far falls below d - |d| is finished on the
//   champion and fails the trial, d being the lowest return so far that any step of the
//   champion's episodes since the last trial reached (twice d when d < 0: a light that
//   switches at every step never ends its episode, and goes twice as deep as the champion
//   within a few hundred steps). The challenger acts inside its own episodes only: outside an
//   episode (greedy_action() between episodes, an evaluation) the agent acts on the champion.
//   The returns are episode_reward() at end_episode(), so the rule needs episodes: without
//   them it acts on the start table.
//
// A hierarchical rule (prior-residual, prior-tiles, guarded-tiles, proven-tiles) keeps its
// estimates beside the table: the agent's table() stays the start table, q() and current_table()
// give the estimates, and save() writes them (Agent in qmigrate/agent.h).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

namespace qmigrate {

enum class LearningRule {
  kQLearning,      // one-step Q-learning, pair by pair (the paper's learner)
  kPriorResidual,  // group prior plus shrunk per-state residual
  kGuarded,        // Q-learning, acting on the start values until the learned ones are better
  kPriorTiles,     // group prior plus per-feature tiles within the group
  kGuardedTiles,   // prior-tiles' estimates, acting on the start values until they are better
  kProvenTiles,    // prior-tiles' estimates, acted on once a trial of them earned better returns
};

// "q-learning", "prior-residual", "guarded", "prior-tiles", "guarded-tiles", "proven-tiles".
const char* to_string(LearningRule rule);
// The rule of a name of to_string(); std::nullopt for any other text.
std::optional<LearningRule> parse_learning_rule(const char* name);

struct LearnerOptions {
  // Default: kQLearning, chosen by the measurements in docs/results.md ("The learning rules
  // after the upgrade").
  LearningRule rule = LearningRule::kQLearning;
  // kPriorResidual: updates at which a residual counts half. REQUIRES: finite, >= 0.
  // Default: 10 (0: residuals count fully from the first update).
  double shrink_visits = 10.0;
  // kGuarded: updates of every action of a state before its learned values may be acted on
  // (kGuardedTiles: of the least-updated part of every action's estimate). REQUIRES: >= 1.
  // Default: 10.
  uint32_t guard_min_visits = 10;
  // kGuarded, kGuardedTiles: standard errors by which the learned best action must beat the
  // start table's best; kProvenTiles: by which a challenger's mean return must beat the
  // champion's. REQUIRES: finite, >= 0. Default: 2 (about a one-sided 97.5% test).
  double guard_z = 2.0;
  // kProvenTiles: a trial's episodes on each side (champion, challenger), and the episodes on
  // the champion alone before each trial (the first one too). REQUIRES: trial_episodes >= 2,
  // trial_gap >= 1. Default: 50 and 50 (a third of the episodes act on a challenger).
  uint32_t trial_episodes = 50;
  uint32_t trial_gap = 50;

  // Whether the rule's estimates live beside the table (prior-residual, prior-tiles,
  // guarded-tiles, proven-tiles).
  bool hierarchical() const { return rule == LearningRule::kPriorResidual || tiled(); }
  // Whether the rule learns prior-tiles' estimates (prior-tiles, guarded-tiles, proven-tiles).
  bool tiled() const {
    return rule == LearningRule::kPriorTiles || rule == LearningRule::kGuardedTiles ||
           rule == LearningRule::kProvenTiles;
  }
  bool operator==(const LearnerOptions&) const = default;
};

namespace detail {
// The rule's state inside an Agent (lib/src/agent/learner_rules.h works on it). Not API.
struct RuleState {
  std::vector<uint32_t> group;  // per state; empty for kQLearning
  uint64_t group_count = 0;
  std::vector<uint32_t> group_size;  // states per group
  // Per pair: the rule's updates of the pair; kGuardedTiles: per part of the estimates (the
  // prior's values, then the tiles' values, in their order).
  std::vector<uint32_t> count;
  std::vector<double> prior;     // hierarchical: group * |A| + action
  std::vector<double> residual;  // kPriorResidual: per pair
  // kPriorTiles: the tiled state features, the offset of each one's block within a group's
  // tiles, the tiles per group, the block of each group (kNoTiles for a group of one state).
  std::vector<uint32_t> tile_features;
  std::vector<uint64_t> tile_offset;
  uint64_t tiles_per_group = 0;
  std::vector<uint64_t> tile_block;
  std::vector<double> tiles;  // (block * tiles_per_group + offset + digit) * |A| + action
  std::vector<double> start;  // kGuarded, kGuardedTiles: the start values, group * |A| + action
  // kGuarded: running mean and variance of each pair's targets; kGuardedTiles: of each part's
  // (indexed as count).
  std::vector<double> target_mean;
  std::vector<double> target_var;
  // kProvenTiles: the champion's and the challenger's prior and tile values (each prior's
  // values, then the tiles', laid out as prior and tiles), and the trial's counters and return
  // statistics (kTrial* below).
  std::vector<double> champion;
  std::vector<double> challenger;
  std::vector<double> trial;
  mutable std::vector<double> row;           // scratch: one row of values, |A| entries
  mutable std::vector<uint64_t> tile_index;  // scratch: a state's active tiles (pair 0)
  mutable std::vector<uint64_t> digits;      // scratch: a state's digits
};
inline constexpr uint64_t kNoTiles = ~uint64_t{0};
// RuleState::trial: whether a trial runs (0 or 1), the episodes so far of the current phase (the
// gap or the trial), then count, mean and sum of squared deviations (Welford) of the trial's
// champion returns and of its challenger returns, and the trials and promotions so far.
enum TrialField : size_t {
  kTrialRunning,
  kTrialPhaseEpisodes,
  kTrialChampionN,
  kTrialChampionMean,
  kTrialChampionM2,
  kTrialChallengerN,
  kTrialChallengerMean,
  kTrialChallengerM2,
  kTrialCount,
  kTrialPromotions,
  kTrialChampionDip,  // the lowest return so far of the champion's episodes since the last trial
  kTrialDipSeen,      // 1: kTrialChampionDip has been measured
  kTrialCutOff,       // 1: the challenger's episode under way fell below the floor
  kTrialFields
};
}  // namespace detail

}  // namespace qmigrate
