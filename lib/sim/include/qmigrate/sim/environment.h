// One controller's view of a simulated world as a tabular environment: discrete states and
// actions, the indices of one schema (docs/reference.md, "Feature schemas"). The shape follows
// OpenSpiel's State (reset, apply an action, observe), reduced to what a tabular learner and
// the experiments of qlab need, so that an experiment runs on any case study through it.
//
// Thread safety: none; use one Environment per thread.
#pragma once

#include <cstdint>

#include "qmigrate/sim/common.h"

namespace qmigrate::sim {

class Environment {
 public:
  virtual ~Environment() = default;

  // The sizes of this view's schema.
  virtual uint64_t state_count() const = 0;
  virtual uint64_t action_count() const = 0;

  // Restarts the RNG of the episode starts (and of the dynamics, if any).
  virtual void reseed(uint64_t seed) = 0;
  // Starts a new episode and returns its first observation.
  virtual uint64_t reset() = 0;
  // One step with an action index of this view. REQUIRES: an episode that is not done,
  // action < action_count().
  virtual StepResult step(uint64_t action) = 0;
  // The current observation, a state index of this view.
  virtual uint64_t observe() const = 0;
};

}  // namespace qmigrate::sim
