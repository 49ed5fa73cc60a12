// qlab farm: the harvesting robots of the paper's Section 7.1 (Figures 3-4): robot 3 learns
// without transfer, from robot 1, from robot 2 and from both fused (every fusion policy of
// docs/reference.md, "Transfer semantics"), with regret against the optimal policy computed by
// value iteration (qmigrate/sim/value_iteration.h).
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>

#include "common.h"
#include "qmigrate/sim/farm.h"

namespace qlab {

struct FarmExperimentOptions {
  CommonOptions common;
  size_t episodes = 500;          // target episodes per run (paper: 500)
  size_t source_episodes = 1000;  // robots 1 and 2 (paper: 1000)
  int size = 50;                  // cells per side (paper: 50)
  int crops_per_kind = 10;
  double puddle_density = 0.1;
  uint64_t layout_seed = 1;    // one farm for the whole experiment
  uint64_t max_steps = 10000;  // truncation of an episode
  LearnerOptions learner{qmigrate::kFarmTemperature, qmigrate::kPaperAlpha, qmigrate::kPaperGamma,
                         200};
  // Also run the fused start with the agent's UncertaintyStep (interval-driven step size).
  bool uncertainty_step = false;
  // A second relation from robot 2 to robot 3 (e.g. one fitted from a paired log): adds the
  // starts "robot 2 (fitted)" and "both (fitted) <fusion>" for intersect/hull and
  // intersect/narrowest. Empty: none.
  std::filesystem::path fitted_relation2;
};

int run_farm(const FarmExperimentOptions& options);

// The simulator's options of the experiment's farm (size, beds, puddles, layout, truncation).
qmigrate::sim::FarmOptions farm_world_options(const FarmExperimentOptions& options);

}  // namespace qlab
