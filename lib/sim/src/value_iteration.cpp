#include "qmigrate/sim/value_iteration.h"

#include <Eigen/Core>
#include <Eigen/SparseCore>

#include <cassert>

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

  Eigen::VectorXd v = Eigen::VectorXd::Zero(static_cast<Index>(states));
  Eigen::VectorXd q(pairs);
  for (size_t sweep = 0; sweep < options.max_sweeps; ++sweep) {
    q.noalias() = p * v;
    q += r;
    // Q as |A| x |S| (column s holds state s's actions): V(s) is the column's max.
    const Eigen::VectorXd next = q.reshaped(static_cast<Index>(actions), static_cast<Index>(states))
                                     .colwise()
                                     .maxCoeff()
                                     .transpose();
    const double delta = (next - v).cwiseAbs().maxCoeff();
    v = next;
    if (delta < options.tolerance) break;
  }
  return {v.data(), v.data() + v.size()};
}

}  // namespace qmigrate::sim
