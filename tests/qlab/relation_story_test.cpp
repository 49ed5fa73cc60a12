// qlab relation-crossroad and qlab relation-farm end to end at a tiny scale: the recorded
// paired log, the fitted rules, the test of the bundled relation, the start tables and the
// variants; the printed command-line equivalent of the fit gives the same relation. Skipped
// when qlab is not built next to this test (build/app/qlab).
#include <gtest/gtest.h>

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

#include "binary_util.h"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

using qlab_test::slurp;

int run(const std::string& cmd) { return std::system((cmd + " >/dev/null 2>&1").c_str()); }
int run_to(const std::string& cmd, const std::string& out) {
  return std::system((cmd + " >'" + out + "' 2>/dev/null").c_str());
}

class RelationStory : public ::testing::Test {
 protected:
  void SetUp() override {
    qlab_ = qlab_test::built_tool("qlab");
    qmigrate_ = qlab_test::built_tool("qmigrate");
    if (qlab_.empty() || qmigrate_.empty()) GTEST_SKIP() << "qlab is not built next to the tests";
    dir_ = fs::temp_directory_path() / ("qlab_relation_story_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
  }
  void TearDown() override {
    if (!dir_.empty()) fs::remove_all(dir_);
  }
  fs::path qlab_, qmigrate_, dir_;
  const fs::path source_ = QMIGRATE_SOURCE_DIR;
};

TEST_F(RelationStory, CrossroadFitsTheDistanceRulesAndTheDeclaredRelationPasses) {
  ASSERT_EQ(run(qlab_.string() +
                " relation-crossroad --runs 2 --episodes 10 --source-episodes 10 --log-rows 200000"
                " --eval-episodes 2 --no-plot --no-progress --threads 1 --data-dir " +
                source_.string() + " -o " + dir_.string()),
            0);
  const json s = json::parse(slurp(dir_ / "relation-crossroad-summary.json"));
  EXPECT_EQ(s["log"]["rows"], 200000);
  EXPECT_TRUE(s["test_declared"]["passed"]);
  for (const auto& rule : s["test_declared"]["rules"]) EXPECT_EQ(rule["rows_checked"], 200000);
  ASSERT_EQ(s["fit"]["rules"].size(), 3u);
  EXPECT_EQ(s["fit"]["rules"][0]["old"], json::array({"dist_v"}));
  EXPECT_EQ(s["fit"]["rules"][0]["new"], json::array({"occ_v"}));
  EXPECT_EQ(s["fit"]["rules"][0]["entropy_after"], 0.0);
  EXPECT_EQ(s["fit"]["rules"][1]["new"], json::array({"occ_h"}));
  EXPECT_EQ(s["fit"]["rules"][2]["old"], json::array({"cmd"}));
  EXPECT_EQ(s["fit"]["rules"][2]["new"], json::array({"green", "act"}));
  EXPECT_EQ(s["fit"]["rules"][2]["combinations"], 6);  // the declared rule's six combinations
  for (const auto& rule : s["fit_holdout"]["rules"]) EXPECT_EQ(rule["holdout_violations"], 0);
  // The starts differ only where the log never showed a camera reading, and there the fitted
  // relation is wider (its table says "any"), so its interval contains the declared one.
  const json& t = s["start_tables"];
  EXPECT_GT(t["identical"].get<uint64_t>(), 0u);
  EXPECT_EQ(t["different_with_both_seen"], 0);
  EXPECT_EQ(t["different_and_fitted_interval_contains_declared"], t["different"]);
  EXPECT_EQ(t["identical"].get<uint64_t>() + t["different"].get<uint64_t>(), 4194304u);
  EXPECT_EQ(s["variants"].size(), 3u);
  EXPECT_TRUE(s["paired_gain_fitted_minus_transfer"].contains("total_regret"));
  // The command line that the experiment prints gives the same relation.
  const fs::path cli = dir_ / "cli-fitted.json";
  ASSERT_EQ(
      run(qmigrate_.string() + " relation fit " + (source_ / "schemas/crossroad-1.json").string() +
          " " + (source_ / "schemas/crossroad-2.json").string() + " --log " +
          (dir_ / "crossroad-paired.csv").string() + " -o " + cli.string()),
      0);
  EXPECT_EQ(slurp(cli), slurp(dir_ / "crossroad-fitted.json"));
}

TEST_F(RelationStory, FarmLearnsWhatTheCameraMeans) {
  ASSERT_EQ(
      run_to(qlab_.string() +
                 " relation-farm --size 10 --crops 2 --runs 2 --episodes 5 --source-episodes 5"
                 " --max-steps 300 --log-rows 30000 --log-episode-steps 500 --eval-episodes 2"
                 " --no-plot --no-progress --threads 1 --json -o " +
                 dir_.string(),
             dir_.string() + ".stdout"),
      0);
  const json s = json::parse(slurp(dir_ / "relation-farm-summary.json"));
  // With --json, stdout is that one document (what the farm run prints goes to stderr).
  EXPECT_EQ(json::parse(slurp(dir_.string() + ".stdout")), s);
  fs::remove(dir_.string() + ".stdout");
  for (const auto& [load, rows] : s["log"]["rows_per_load"].items())
    ASSERT_GT(rows.get<uint64_t>(), 0u) << load;
  EXPECT_TRUE(s["test_declared"]["passed"]);
  // Table 1 of the paper, learned: small globe = tomato, rod = cucumber, big globe = either
  // watermelon, nothing = nothing.
  const json& rule = s["fitted_relation"]["rules"].back();
  EXPECT_EQ(rule["old"], "c");
  EXPECT_EQ(rule["table"]["new"], json::array({"k"}));
  EXPECT_EQ(rule["table"]["rows"],
            json::parse(R"([["RL", "SG"], ["GL", "T"], ["GH", "BG"], ["YH", "BG"], ["0", "0"]])"));
  EXPECT_EQ(s["variants"].size(), 9u);
  // Both relations exact: narrowest fusion keeps the first source, robot 1, pair for pair.
  const json& same = s["paired"]["both (fitted) intersect/narrowest - robot 1"]["total_regret"];
  EXPECT_EQ(same["mean"], 0.0);
  EXPECT_TRUE(s["paired"].contains("robot 2 (fitted) - robot 2"));
  EXPECT_TRUE(s["paired"].contains("both (fitted) intersect/hull - both intersect/hull"));
}

}  // namespace
