// qlab crossroad and qlab demo: the crossroad traffic controller of the paper's Section 7.2
// (Figures 6-7), the sensor upgrade crossroad@1 (distance sensor) -> crossroad@2 (camera).
#pragma once

#include <cstddef>
#include <vector>

#include <CLI/CLI.hpp>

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
  // Softmax schedule tau = scale e^(-decay n) + floor (paper: 5 e^(-0.1 n) + 0.5).
  qmigrate::TemperatureSchedule temperature = qmigrate::kCrossroadTemperature;
  double alpha = qmigrate::kPaperAlpha;
  double gamma = qmigrate::kPaperGamma;
  // Greedy evaluation episodes (source quality, reference, final tables).
  size_t eval_episodes = 100;
  // Arrival-rate sweep (empty: none), each at sweep_runs x sweep_episodes.
  std::vector<double> sweep_rates;
  size_t sweep_runs = 10;
  size_t sweep_episodes = 4000;
  // demo only: migrate with the qmigrate binary next to qlab when it exists.
  bool use_cli = true;
  // More variants on the migrated start, one per learning rule (qlab learners); when not
  // empty, every run also measures its regret against the old controller.
  std::vector<LearnerVariant> learners;
  // Blocks of a qmigrate::KeepBest per run (0: none); its best agent's greedy reward is the
  // measure final_greedy_keep_best.
  uint64_t keep_best_block = 0;
};

// One arrival rate as `qlab crossroad` runs it (o.common.runs x o.episodes), for qlab learners.
struct CrossroadRate {
  std::vector<VariantResult> variants;
  nlohmann::json info;
};
CrossroadRate run_crossroad_rate(const CrossroadExperimentOptions& o, double arrival,
                                 qmigrate::Store& store, const std::string& suffix);

void setup_crossroad(CLI::App& app, CrossroadExperimentOptions& options);
void setup_demo(CLI::App& app, CrossroadExperimentOptions& options);
int run_crossroad(const CrossroadExperimentOptions& options);
int run_demo(const CrossroadExperimentOptions& options);

}  // namespace qlab
