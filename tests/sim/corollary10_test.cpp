// Corollary 10 in practice, through the real transfer engine: robots 1, 2 and 3 are
// homomorphic images of one abstract MDP (Example 11), so their optimal Q-values agree on
// corresponding pairs. Migrating robot 1's and robot 2's optimal tables (value iteration) to
// robot 3 with the bundled relations must give intervals that hold robot 3's optimum, exact
// where the relation is exact (1 -> 3), and the intersection of both must not conflict.
#include <gtest/gtest.h>

#include <cmath>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/sim/farm.h"
#include "qmigrate/transfer.h"
#include "sim/farm_helpers.h"

namespace qmigrate::sim {
namespace {

constexpr double kTolerance = 1e-9;  // value iteration converges to 1e-12 per robot

TEST(Corollary10, TransferredIntervalsHoldTheTargetsOptimalValues) {
  const testing::SmallFarmTransfer world;
  const Farm& farm = world.farm;
  const Schema &s1 = world.s1, &s2 = world.s2, &s3 = world.s3;
  const Relation &r13 = world.r13, &r23 = world.r23;
  const QTable t1{s1, testing::optimal_q(farm, Robot::k1), {}, {}, {}};
  const QTable t2{s2, testing::optimal_q(farm, Robot::k2), {}, {}, {}};
  const std::vector<double> q3 = testing::optimal_q(farm, Robot::k3);

  const TransferSource from1{&t1, &r13}, from2{&t2, &r23};
  const TransferSource both[] = {from1, from2};
  TransferOptions options;  // intersect, midrange
  const TransferResult only1 = transfer(s3, std::span(&from1, 1), options);
  const TransferResult only2 = transfer(s3, std::span(&from2, 1), options);
  const TransferResult fused = transfer(s3, both, options);

  uint64_t reachable = 0, wide2 = 0;
  for (uint64_t pair = 0; pair < s3.pair_count(); ++pair) {
    if (!farm.decode(Robot::k3, pair / s3.action_count())) continue;  // beacon pairs off the grid
    ++reachable;
    const double optimum = q3[pair];
    for (const TransferResult* r : {&only1, &only2, &fused}) {
      ASSERT_EQ(r->table.sources[pair], r == &fused ? 2u : 1u) << s3.format_pair(pair);
      ASSERT_LE(r->table.lo[pair], optimum + kTolerance) << s3.format_pair(pair);
      ASSERT_GE(r->table.hi[pair], optimum - kTolerance) << s3.format_pair(pair);
    }
    // The 1 -> 3 relation is exact: a point interval, and the start value is the optimum.
    ASSERT_NEAR(only1.table.lo[pair], only1.table.hi[pair], kTolerance);
    ASSERT_NEAR(only1.table.q[pair], optimum, kTolerance);
    ASSERT_NEAR(fused.table.q[pair], optimum, kTolerance);
    wide2 += only2.table.hi[pair] - only2.table.lo[pair] > kTolerance;
  }
  EXPECT_GT(reachable, 0u);
  EXPECT_GT(wide2, 0u);  // robot 2's crop camera relates only "nothing" exactly
  EXPECT_EQ(fused.stats.conflicts, 0u);
  EXPECT_EQ(fused.stats.covered, reachable);  // off-grid beacon pairs relate to no cell
}

}  // namespace
}  // namespace qmigrate::sim
