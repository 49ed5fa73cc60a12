// The farm's bundled schemas and relations: they are the generated ones for size 50, they load,
// and the relations' images are what the homomorphisms of Example 11 say.
#include <algorithm>
#include <fstream>
#include <optional>
#include <set>
#include <sstream>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/sim/farm.h"
#include "sim/farm_helpers.h"

namespace qmigrate::sim {
namespace {

std::string read(const std::string& relative) {
  std::ifstream in(std::string(QMIGRATE_SOURCE_DIR) + "/" + relative);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

TEST(FarmRelationTest, BundledFilesAreTheGeneratedOnesForSize50) {
  for (int r = 1; r <= 3; ++r) {
    const std::string file = "schemas/robot-" + std::to_string(r) + ".json";
    EXPECT_EQ(read(file), farm_schema_json(Robot(r), 50)) << file;
    const Schema schema = Schema::load_file(std::string(QMIGRATE_SOURCE_DIR) + "/" + file);
    EXPECT_EQ(schema.id(), "robot" + std::to_string(r) + "@1");
    EXPECT_EQ(schema.state_count(), Farm().state_count(Robot(r)));
  }
  EXPECT_EQ(read("migrations/robot-1-to-3.json"), farm_relation_json(Robot::k1, 50));
  EXPECT_EQ(read("migrations/robot-2-to-3.json"), farm_relation_json(Robot::k2, 50));
}

TEST(FarmRelationTest, BundledRelationsLoad) {
  const std::string dir = QMIGRATE_SOURCE_DIR;
  const Schema s1 = Schema::load_file(dir + "/schemas/robot-1.json");
  const Schema s2 = Schema::load_file(dir + "/schemas/robot-2.json");
  const Schema s3 = Schema::load_file(dir + "/schemas/robot-3.json");
  const Relation r13 = Relation::load_file(dir + "/migrations/robot-1-to-3.json", s1, s3);
  const Relation r23 = Relation::load_file(dir + "/migrations/robot-2-to-3.json", s2, s3);
  EXPECT_EQ(r13.rule_count(), 3u);
  EXPECT_EQ(r23.rule_count(), 4u);
}

// The image of one target pair: per rule, the old digit tuples it accepts, joined into full
// source pairs (every source feature is in exactly one rule).
std::set<uint64_t> image(const Relation& relation, const Schema& from, const Schema& to,
                         uint64_t target_pair) {
  std::vector<uint64_t> new_digits(to.features().size());
  to.decode_pair(target_pair, new_digits);
  std::vector<std::vector<uint64_t>> per_rule;  // accepted pair-index contributions
  std::vector<uint64_t> old_digits(from.features().size(), 0);
  for (size_t rule = 0; rule < relation.rule_count(); ++rule) {
    const std::vector<size_t>& features = relation.rule_old_features(rule);
    std::vector<uint64_t> accepted;
    std::vector<uint64_t> odometer(features.size(), 0);
    while (true) {
      for (size_t i = 0; i < features.size(); ++i) old_digits[features[i]] = odometer[i];
      if (relation.accepts(rule, new_digits, old_digits)) {
        uint64_t contribution = 0;
        for (size_t i = 0; i < features.size(); ++i)
          contribution += odometer[i] * from.pair_stride(features[i]);
        accepted.push_back(contribution);
      }
      size_t i = 0;
      while (i < features.size() && ++odometer[i] == from.features()[features[i]].size())
        odometer[i++] = 0;
      if (i == features.size()) break;
    }
    per_rule.push_back(std::move(accepted));
  }
  std::set<uint64_t> pairs = {0};
  for (const auto& contributions : per_rule) {
    std::set<uint64_t> next;
    for (uint64_t base : pairs)
      for (uint64_t c : contributions) next.insert(base + c);
    pairs = std::move(next);
  }
  return pairs;
}

TEST(FarmRelationTest, ImagesFollowTheHomomorphisms) {
  const testing::SmallFarmTransfer world;
  const int size = world.kSize;
  const Farm& farm = world.farm;
  const Schema &s1 = world.s1, &s2 = world.s2, &s3 = world.s3;
  const Relation &r13 = world.r13, &r23 = world.r23;
  uint64_t covered = 0;
  for (uint64_t pair = 0; pair < s3.pair_count(); ++pair) {
    const uint64_t s = pair / 9, a = pair % 9;
    const std::optional<FarmState> state = farm.decode(Robot::k3, s);
    const std::set<uint64_t> from1 = image(r13, s1, s3, pair);
    const std::set<uint64_t> from2 = image(r23, s2, s3, pair);
    if (!state) {  // no cell: uncovered
      ASSERT_TRUE(from1.empty()) << s3.format_pair(pair);
      ASSERT_TRUE(from2.empty()) << s3.format_pair(pair);
      continue;
    }
    ++covered;
    // Robot 1 -> 3 is exact: the image is the one pair that h1 and h3 map to the same
    // abstract pair.
    const uint64_t abstract = uint64_t(world_action(Robot::k3, state->heading, a).action);
    ASSERT_EQ(from1, (std::set<uint64_t>{farm.encode(Robot::k1, *state) * 7 + abstract}))
        << s3.format_pair(pair);
    // Robot 2 -> 3: the same cell, heading and action; any camera reading when k != 0.
    std::set<uint64_t> expected;
    for (uint8_t c = 0; c < 4; ++c) {
      const bool nothing = c == uint8_t(CameraReading::kNothing);
      if (nothing != (state->load == Load::kNone)) continue;
      const uint64_t cell =
          (uint64_t(state->position.x - 1) * size + uint64_t(state->position.y - 1));
      expected.insert(((cell * 4 + uint64_t(state->heading)) * 4 + c) * 9 + a);
    }
    ASSERT_EQ(from2, expected) << s3.format_pair(pair);
    // The true correspondent of the world state is always in the image.
    ASSERT_TRUE(from2.count(farm.encode(Robot::k2, *state) * 9 + a));
  }
  EXPECT_EQ(covered, uint64_t(size * size * 4 * 5 * 9));
}

// Corollary 10 in practice, on the images (eq. 15-16) rather than through the transfer
// engine: the interval [min, max] of a source's optimal Q over the image of a robot-3 pair
// holds robot 3's optimal value, and is that value where the relation is exact (1 -> 3).
TEST(FarmRelationTest, IntervalsOfOptimalSourceValuesHoldTheTargetsOptimum) {
  const testing::SmallFarmTransfer world;
  const Farm& farm = world.farm;
  const Schema &s1 = world.s1, &s2 = world.s2, &s3 = world.s3;
  const Relation &r13 = world.r13, &r23 = world.r23;
  const std::vector<double> q1 = testing::optimal_q(farm, Robot::k1);
  const std::vector<double> q2 = testing::optimal_q(farm, Robot::k2);
  const std::vector<double> q3 = testing::optimal_q(farm, Robot::k3);
  uint64_t wide = 0;
  for (uint64_t pair = 0; pair < s3.pair_count(); ++pair) {
    if (!farm.decode(Robot::k3, pair / 9)) continue;
    for (const auto& [relation, from, q] :
         {std::tuple{&r13, &s1, &q1}, std::tuple{&r23, &s2, &q2}}) {
      const std::set<uint64_t> pairs = image(*relation, *from, s3, pair);
      ASSERT_FALSE(pairs.empty());
      double lo = 1e300, hi = -1e300;
      for (uint64_t p : pairs) lo = std::min(lo, (*q)[p]), hi = std::max(hi, (*q)[p]);
      ASSERT_LE(lo, q3[pair] + 1e-9) << s3.format_pair(pair);
      ASSERT_GE(hi, q3[pair] - 1e-9) << s3.format_pair(pair);
      if (relation == &r13) {
        ASSERT_NEAR(lo, hi, 1e-9);
      }
      wide += hi - lo > 1e-9;
    }
  }
  EXPECT_GT(wide, 0u);  // robot 2's camera relation is partial: some intervals are wide
}

}  // namespace
}  // namespace qmigrate::sim
