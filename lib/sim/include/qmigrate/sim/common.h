// Types shared by the simulators of the paper's case studies (qmigrate::sim).
// The simulators are test and experiment fixtures, not part of the embedding API.
#pragma once

#include <cstdint>

namespace qmigrate::sim {

// The outcome of one time step, seen through one schema.
struct StepResult {
  uint64_t state = 0;      // the observation after the step, as a state index of the schema
  double reward = 0.0;     // the reward of the step
  bool done = false;       // the episode has ended (terminal or truncated); call reset()
  bool truncated = false;  // ended by the step limit, not by the task (then done is true too)
};

// One outcome of a (state, action) pair in a tabular model (value iteration, tests).
struct Transition {
  double probability = 1.0;
  uint64_t next_state = 0;
  double reward = 0.0;
  bool terminal = false;  // no value follows next_state
};

}  // namespace qmigrate::sim
