// qlab learners: the agent's learning rules (qmigrate/learners.h) on the crossroad over a
// range of arrival rates and on the farm, against the old controller, the no-transfer
// learner, the best hand-written camera policy and the optimum.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "qmigrate/learners.h"

namespace qlab {

// A learner variant: a name for the tables and plots, and the rule's options.
struct LearnerVariant {
  std::string name;
  qmigrate::LearnerOptions options;
};

struct LearnersExperimentOptions {
  // Crossroad: runs x episodes per rate, rates, old controller's training.
  size_t runs = 10;
  size_t episodes = 8000;
  std::vector<double> rates = {0.1, 0.2, 0.3, 0.4, 0.5};
  size_t source_episodes = 5000;
  size_t eval_episodes = 100;
  // Farm: runs x episodes (0 runs: no farm).
  size_t farm_runs = 10;
  size_t farm_episodes = 500;
  // Rules to compare with plain Q-learning, by name (to_string(LearningRule)).
  std::vector<std::string> rules = {"prior-residual", "guarded"};
  // Episodes per block of the keep-best monitor on the crossroad and on the farm.
  uint64_t keep_best_block = 100;
  uint64_t farm_keep_best_block = 25;
  uint64_t seed = 1;
  int threads = 0;
  std::string out = "qlab-out/learners";
  bool no_plot = false;
  bool progress = true;
};

void setup_learners(CLI::App& app, LearnersExperimentOptions& options);
int run_learners(const LearnersExperimentOptions& options);

}  // namespace qlab
