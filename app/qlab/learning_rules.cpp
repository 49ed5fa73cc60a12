// The learning rules in the qlab experiments (see learning_rules.h).
#include "learning_rules.h"

#include <memory>

#include <CLI/CLI.hpp>

#include "qmigrate/error.h"
#include "qmigrate/keep_best.h"

namespace qlab {

std::vector<RuleVariant> RuleOptions::variants() const {
  std::vector<RuleVariant> out;
  for (const std::string& name : names) {
    const std::optional<qmigrate::LearningRule> rule = qmigrate::parse_learning_rule(name.c_str());
    if (!rule) {
      throw qmigrate::Error(qmigrate::Error::Kind::kInvalid,
                            "--rules: '" + name +
                                "' is not a learning rule (q-learning, prior-residual, guarded, "
                                "prior-tiles, guarded-tiles, proven-tiles)");
    }
    qmigrate::LearnerOptions o;
    o.rule = *rule;
    o.trial_episodes = trial_episodes;
    o.trial_gap = trial_gap;
    out.push_back({name, o});
  }
  return out;
}

void add_rule_options(CLI::App& app, RuleOptions& rules, const std::string& keep_best_help) {
  app.add_option("--rules", rules.names,
                 "learning rules to run on the migrated starts besides Q-learning: "
                 "prior-residual, guarded, prior-tiles, guarded-tiles, proven-tiles "
                 "(comma-separated)")
      ->delimiter(',');
  app.add_option("--keep-best-block", rules.keep_best_block, keep_best_help);
  app.add_option("--trial-episodes", rules.trial_episodes,
                 "proven-tiles: episodes of a trial on each side, champion and challenger")
      ->capture_default_str()
      ->check(CLI::Range(2u, 1u << 30));
  app.add_option("--trial-gap", rules.trial_gap,
                 "proven-tiles: episodes on the champion alone before each trial")
      ->capture_default_str()
      ->check(CLI::Range(1u, 1u << 30));
}

struct KeepBestRun::Monitor {
  qmigrate::KeepBest keep;
};

KeepBestRun::KeepBestRun(uint64_t block) : block_(block) {
  if (block_ > 0) {
    monitor_ = std::make_shared<Monitor>(Monitor{qmigrate::KeepBest({.block_episodes = block_})});
  }
}

void KeepBestRun::record(const qmigrate::Agent& agent, double episode_return) {
  if (monitor_) monitor_->keep.record(agent, episode_return);
}

const qmigrate::Agent& KeepBestRun::best_or(const qmigrate::Agent& agent) const {
  if (monitor_ && monitor_->keep.best()) return *monitor_->keep.best();
  return agent;
}

nlohmann::json rule_comparisons(const std::vector<VariantResult>& v,
                                const std::vector<std::string>& bases) {
  nlohmann::json out = nlohmann::json::object();
  const auto early = [](const RunCurves& c) { return mean_of_first(c.reward, 0.1); };
  const auto greedy = [](const RunCurves& c) { return c.final_greedy; };
  const auto regret = [](const RunCurves& c) {
    double s = 0;
    for (double x : c.regret) s += x;
    return s;
  };
  const auto keep_best = [](const RunCurves& c) {
    for (const auto& [name, x] : c.measures)
      if (name == "keep_best_final_greedy") return x;
    return 0.0;
  };
  for (const std::string& base : bases) {
    const VariantResult* b = nullptr;
    for (const auto& x : v)
      if (x.name == base) b = &x;
    if (!b) continue;
    for (const auto& x : v) {
      if (x.name.rfind(base + " + ", 0) != 0) continue;
      nlohmann::json d = {{"early_reward", to_json(paired_difference(*b, x, early))},
                          {"final_greedy", to_json(paired_difference(*b, x, greedy))},
                          {"total_regret", to_json(paired_difference(*b, x, regret))}};
      if (!x.runs.empty() && !x.runs.front().measures.empty() &&
          x.runs.front().measures.back().first == "keep_best_final_greedy") {
        d["keep_best_final_greedy"] = to_json(paired_difference(*b, x, keep_best));
      }
      out[x.name + " - " + base] = d;
    }
  }
  return out;
}

}  // namespace qlab
