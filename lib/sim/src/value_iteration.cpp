#include "qmigrate/sim/value_iteration.h"

#include <Eigen/Core>
#include <Eigen/SparseCore>

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>

namespace qmigrate::sim {

std::vector<double> optimal_values(uint64_t states, uint64_t actions,
                                   const TransitionFunction& transition,
                                   const ValueIterationOptions& options) {
  assert(options.gamma > 0 && options.gamma <= 1);
  using Index = Eigen::Index;
  const Index pairs = static_cast<Index>(states * actions);
  // P row by row (row-major, so each row is appended once and the product walks it in order).
  Eigen::SparseMatrix<double, Eigen::RowMajor> p(pairs, static_cast<Index>(states));
  p.reserve(Eigen::VectorXi::Constant(pairs, 1));
  Eigen::VectorXd r(pairs);
  std::vector<Transition> outcomes;
  for (uint64_t s = 0; s < states; ++s)
    for (uint64_t a = 0; a < actions; ++a) {
      const Index row = static_cast<Index>(s * actions + a);
      outcomes.clear();
      transition(s, a, outcomes);
      double expected = 0;
      for (const Transition& t : outcomes) {
        expected += t.probability * t.reward;
        if (!t.terminal) p.coeffRef(row, static_cast<Index>(t.next_state)) += t.probability;
      }
      r[row] = expected;
    }
  p.makeCompressed();
  p *= options.gamma;

  // Gauss-Seidel: each state's new value is used at once by the states after it, and the
  // sweeps alternate direction, so values travel both ways along a path in one pair of sweeps
  // (Jacobi sweeps, Q = r + P V for all pairs at once, needed several times as many here).
  std::vector<double> v(states, 0.0);
  for (size_t sweep = 0; sweep < options.max_sweeps; ++sweep) {
    const bool forward = sweep % 2 == 0;
    double delta = 0;
    for (uint64_t i = 0; i < states; ++i) {
      const uint64_t s = forward ? i : states - 1 - i;
      double best = -std::numeric_limits<double>::infinity();
      for (uint64_t a = 0; a < actions; ++a) {
        const Index row = static_cast<Index>(s * actions + a);
        double q = r[row];
        for (decltype(p)::InnerIterator it(p, row); it; ++it)
          q += it.value() * v[static_cast<size_t>(it.index())];
        best = std::max(best, q);
      }
      delta = std::max(delta, std::abs(best - v[s]));
      v[s] = best;
    }
    if (delta < options.tolerance) break;
  }
  return v;
}

}  // namespace qmigrate::sim
