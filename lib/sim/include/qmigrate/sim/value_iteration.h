// Value iteration of a tabular episodic MDP (Sutton and Barto, 2nd ed., Section 4.4), the
// optimum that qlab measures regret against.
//
// The model is a sparse transition matrix P (|S||A| x |S|, row state * |A| + action, entry the
// probability of the next state, no entry when the step ends the episode) and the expected
// reward r of each pair, the textbook form (an Eigen row-major sparse matrix). Each state's
// update is the Bellman optimality backup V(s) = max_a (r(s, a) + gamma P(s, a) V), applied in
// place (Gauss-Seidel), in sweeps of alternating direction.
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <vector>

#include "qmigrate/sim/common.h"

namespace qmigrate::sim {

struct ValueIterationOptions {
  // Discount. Default: 1 (undiscounted: the optimal expected return, in the units of an
  // episode's reward). REQUIRES: 0 < gamma <= 1; with gamma = 1, every policy that never
  // ends an episode must accumulate unbounded negative reward (true on the farm).
  double gamma = 1.0;
  // Stop when no value changes by `tolerance` or more in a sweep. Default: 1e-9.
  double tolerance = 1e-9;
  // At most this many sweeps. Default: 100000.
  size_t max_sweeps = 100000;
};

// The outcomes of one (state, action) pair: `transition(state, action, out)` appends them.
using TransitionFunction =
    std::function<void(uint64_t state, uint64_t action, std::vector<Transition>& out)>;

// The optimal state values V* of the model with `states` x `actions` pairs.
std::vector<double> optimal_values(uint64_t states, uint64_t actions,
                                   const TransitionFunction& transition,
                                   const ValueIterationOptions& options = {});

}  // namespace qmigrate::sim
