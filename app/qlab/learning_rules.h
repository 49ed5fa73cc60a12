// The agent's learning rules (qmigrate/learners.h) in the qlab experiments: `qlab crossroad
// --rules ...` and `qlab farm --rules ...` add, for each named rule, variants that learn from the
// migrated start with that rule, a keep-best monitor's result per run, and paired comparisons
// of every rule with plain Q-learning from the same start (docs/experiments.md).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "experiment.h"
#include "qmigrate/agent.h"
#include "qmigrate/learners.h"

namespace CLI {
class App;
}

namespace qlab {

// A learning rule as a variant: its name (to_string(LearningRule)) and options.
struct RuleVariant {
  std::string name;
  qmigrate::LearnerOptions options;
};

// The rules of an experiment's command line: --rules (names, comma-separated; each rule with
// its default options but the trial lengths), --keep-best-block N (0: no monitor),
// --trial-episodes N and --trial-gap N (proven-tiles).
struct RuleOptions {
  std::vector<std::string> names;
  uint64_t keep_best_block = 0;
  uint32_t trial_episodes = qmigrate::LearnerOptions{}.trial_episodes;
  uint32_t trial_gap = qmigrate::LearnerOptions{}.trial_gap;
  // The named rules. Throws qmigrate::Error(kInvalid) for an unknown name.
  std::vector<RuleVariant> variants() const;
};
void add_rule_options(CLI::App& app, RuleOptions& rules, const std::string& keep_best_help);

// Feeds a keep-best monitor of `block` episodes (0: none) during a run and gives, at the end,
// the agent to evaluate as the monitor's result: the best block's copy (or the agent itself
// when no block ended or no monitor runs).
class KeepBestRun {
 public:
  explicit KeepBestRun(uint64_t block);
  void record(const qmigrate::Agent& agent, double episode_return);
  bool enabled() const { return block_ > 0; }
  const qmigrate::Agent& best_or(const qmigrate::Agent& agent) const;

 private:
  uint64_t block_;
  struct Monitor;
  std::shared_ptr<Monitor> monitor_;
};

// Paired comparisons (same seeds) of the variants named "<base> + <rule>" with `base`:
// differences of early reward, final greedy reward, total regret and (when measured) the
// keep-best final greedy reward, rule minus base.
nlohmann::json rule_comparisons(const std::vector<VariantResult>& variants,
                                const std::vector<std::string>& bases);

}  // namespace qlab
