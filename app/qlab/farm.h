// qlab farm: the harvesting robots of the paper's Section 7.1 (Figures 3-4): robot 3 learns
// without transfer, from robot 1, from robot 2 and from both fused (every fusion policy of
// docs/reference.md, "Transfer semantics"), with regret against the optimal policy computed by
// value iteration.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <vector>

#include <CLI/CLI.hpp>

#include "common.h"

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
  qmigrate::TemperatureSchedule temperature = qmigrate::kFarmTemperature;
  double alpha = qmigrate::kPaperAlpha;
  double gamma = qmigrate::kPaperGamma;
  size_t eval_episodes = 200;
  // Also run the fused start with the agent's UncertaintyStep (interval-driven step size).
  bool uncertainty_step = false;
};

void setup_farm(CLI::App& app, FarmExperimentOptions& options);
int run_farm(const FarmExperimentOptions& options);

// Value iteration of a deterministic episodic MDP given as flat (state * actions + action)
// arrays, without discounting (gamma = 1: the optimal expected return, in the same units as
// an episode's reward). Gauss-Seidel sweeps until the largest change is below `tolerance`.
// REQUIRES: every policy that never terminates accumulates unbounded negative reward (true on
// the farm: every step that does not end the episode costs at least 1).
// Header-inline so that tests/qlab can check it on a hand case.
inline std::vector<double> value_iteration(size_t states, size_t actions,
                                           std::span<const uint64_t> next,
                                           std::span<const double> reward,
                                           std::span<const uint8_t> terminal,
                                           double tolerance = 1e-9, size_t max_sweeps = 100000) {
  std::vector<double> v(states, 0.0);
  for (size_t sweep = 0; sweep < max_sweeps; ++sweep) {
    double delta = 0;
    for (size_t s = 0; s < states; ++s) {
      double best = -1e300;
      for (size_t a = 0; a < actions; ++a) {
        const size_t i = s * actions + a;
        const double value = reward[i] + (terminal[i] ? 0.0 : v[next[i]]);
        if (value > best) best = value;
      }
      const double change = best > v[s] ? best - v[s] : v[s] - best;
      if (change > delta) delta = change;
      v[s] = best;
    }
    if (delta < tolerance) break;
  }
  return v;
}

}  // namespace qlab
