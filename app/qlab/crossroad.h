// qlab crossroad and qlab demo: the crossroad traffic controller of the paper's Section 7.2
// (Figures 6-7), the sensor upgrade crossroad@1 (distance sensor) -> crossroad@2 (camera).
#pragma once

#include <cstddef>
#include <filesystem>
#include <vector>

#include "common.h"
#include "learning_rules.h"

namespace qlab {

struct CrossroadExperimentOptions {
  CommonOptions common;
  // Target learning episodes per run (paper: 40 000).
  size_t episodes = 40000;
  // Episodes the old (crossroad@1) controller is trained before the upgrade.
  size_t source_episodes = 5000;
  // Arrival probability per step and lane (both lanes).
  double arrival = 0.3;
  // Softmax schedule tau = 5 e^(-0.1 n) + 0.5 (the paper's), alpha, gamma; greedy evaluation
  // episodes (source quality, reference, final tables).
  LearnerOptions learner{qmigrate::kCrossroadTemperature, qmigrate::kPaperAlpha,
                         qmigrate::kPaperGamma, 100};
  // Arrival-rate sweep (empty: none), each at sweep_runs x sweep_episodes.
  std::vector<double> sweep_rates;
  size_t sweep_runs = 10;
  size_t sweep_episodes = 4000;
  // demo only: migrate with the qmigrate binary next to qlab when it exists.
  bool use_cli = true;
  // The start value of the migrated pairs (qmigrate/transfer.h, --estimate). Default: the
  // paper's midrange.
  qmigrate::Estimate estimate = qmigrate::Estimate::kMidrange;
  // Learning rules run on the migrated start besides Q-learning ("transfer + <rule>"), and the
  // keep-best monitor of every run (learning_rules.h). Default: none.
  RuleOptions rules;
  // A second relation (e.g. one fitted from a paired log) migrated from the same old
  // controller into "crossroad@2-fitted": a third start, "transfer (fitted)", compared paired
  // with "transfer". Empty: none. Not used by the sweep.
  std::filesystem::path fitted_relation;
};

int run_crossroad(const CrossroadExperimentOptions& options);
int run_demo(const CrossroadExperimentOptions& options);

}  // namespace qlab
