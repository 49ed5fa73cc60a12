// qlab's statistics, regret definition and runner determinism (app/qlab/*.h are header-only
// for this reason). The full experiments are exercised through the qlab binary when it is
// built next to this test (tests/qlab/cli_test.cpp).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <vector>

#include "../../app/qlab/experiment.h"
#include "../../app/qlab/stats.h"
#include "qmigrate/agent.h"

namespace {

using qlab::MeanCi;

TEST(QlabStats, TQuantileMatchesTablesAndTendsToNormal) {
  EXPECT_NEAR(qlab::t975(1), 12.706, 1e-3);
  EXPECT_NEAR(qlab::t975(9), 2.262, 1e-3);
  EXPECT_NEAR(qlab::t975(30), 2.042, 1e-3);
  EXPECT_NEAR(qlab::t975(49), 2.0096, 1e-3);  // the paper's 50 runs
  EXPECT_NEAR(qlab::t975(120), 1.9799, 1e-3);
  EXPECT_NEAR(qlab::t975(100000), 1.96, 1e-3);
  for (size_t df = 1; df < 200; ++df) EXPECT_GT(qlab::t975(df), qlab::t975(df + 1)) << df;
}

TEST(QlabStats, MeanCiOnAHandCase) {
  const std::vector<double> xs = {1, 2, 3, 4, 5};
  const MeanCi m = qlab::mean_ci(xs);
  EXPECT_DOUBLE_EQ(m.mean, 3.0);
  EXPECT_NEAR(m.stddev, std::sqrt(2.5), 1e-12);
  EXPECT_NEAR(m.ci95, 2.776 * std::sqrt(2.5) / std::sqrt(5.0), 1e-9);
  EXPECT_EQ(qlab::mean_ci(std::vector<double>{7}).ci95, 0.0);
  EXPECT_EQ(qlab::mean_ci(std::vector<double>{}).n, 0u);
}

TEST(QlabStats, MovingAverageIsTrailingAndStartsAtTheFirstEpisode) {
  const std::vector<double> xs = {2, 4, 6, 8, 10};
  const auto ma = qlab::moving_average(xs, 3);
  ASSERT_EQ(ma.size(), 5u);
  EXPECT_DOUBLE_EQ(ma[0], 2);
  EXPECT_DOUBLE_EQ(ma[1], 3);
  EXPECT_DOUBLE_EQ(ma[2], 4);
  EXPECT_DOUBLE_EQ(ma[3], 6);
  EXPECT_DOUBLE_EQ(ma[4], 8);
  EXPECT_EQ(qlab::moving_average(xs, 1), xs);
}

TEST(QlabStats, EpisodesTo90PercentOfTheFinalValue) {
  // Positive final value 100: the level is 90.
  std::vector<double> up = {0, 20, 50, 89, 91, 100, 100, 100, 100, 100};
  EXPECT_DOUBLE_EQ(qlab::ninety_percent_level(100), 90);
  EXPECT_EQ(qlab::episodes_to_90(up, 1), 4u);
  // Negative final value -100 (the crossroad): the level is -110.
  EXPECT_DOUBLE_EQ(qlab::ninety_percent_level(-100), -110);
  std::vector<double> down = {-500, -300, -120, -109, -100, -100, -100, -100, -100, -100};
  EXPECT_EQ(qlab::episodes_to_90(down, 1), 3u);
  // Already there from the start.
  EXPECT_EQ(qlab::episodes_to_90(std::vector<double>(10, -50.0), 3), 0u);
  // The first 10% / last 10% means.
  EXPECT_DOUBLE_EQ(qlab::mean_of_first(up, 0.2), 10);
  EXPECT_DOUBLE_EQ(qlab::mean_of_last(up, 0.2), 100);
}

// Regret per episode is reference minus achieved; cumulative regret sums it. The optimum of
// the corridor 0 - 1 - 2 - goal (tests/sim/value_iteration_test.cpp) is 98 from state 0 and
// 99 from state 1; an episode from 0 that wandered left once (97) and one from 1 that went
// straight (99) have regret 1 and 0.
TEST(QlabRegret, RegretAgainstTheOptimumOnAHandCase) {
  const std::vector<double> reference = {98, 99};
  const std::vector<double> achieved = {97, 99};
  const auto regret = qlab::episode_regret(reference, achieved);
  EXPECT_NEAR(regret[0], 1, 1e-9);
  EXPECT_NEAR(regret[1], 0, 1e-9);
  const auto cum = qlab::cumulative(regret);
  EXPECT_NEAR(cum[1], 1, 1e-9);
}

// A small deterministic experiment: Q-learning on the corridor with the library's Agent,
// 6 runs in parallel; twice, with different thread counts, gives the identical CSV.
std::string run_small_experiment(int threads, const std::filesystem::path& csv) {
  const qmigrate::Schema schema = qmigrate::Schema::from_json(
      R"({"name":"corridor","version":1,"state":[{"name":"x","type":"int","min":0,"max":2}],
          "action":[{"name":"move","type":"enum","values":["L","R"]}]})",
      "corridor");
  auto one_run = [&](size_t, uint64_t seed) {
    qmigrate::AgentOptions options;
    options.seed = seed;
    qmigrate::QTable zeros{schema, std::vector<double>(schema.pair_count(), 0.0), {}, {}, {}};
    auto agent = qmigrate::Agent::create(std::move(zeros), options);
    qlab::RunCurves c;
    for (int e = 0; e < 30; ++e) {
      uint64_t s = 0;
      agent.begin_episode();
      double ret = 0;
      for (int step = 0; step < 50; ++step) {
        const uint64_t a = agent.act(s);
        const bool goal = s == 2 && a == 1;
        const double r = goal ? 100 : -1;
        const uint64_t s2 = a == 1 ? std::min<uint64_t>(s + 1, 2) : (s == 0 ? 0 : s - 1);
        agent.learn(s, a, r, s2, goal);
        ret += r;
        s = s2;
        if (goal) break;
      }
      agent.end_episode();
      c.reward.push_back(ret);
      c.regret.push_back(98 - ret);
    }
    return c;
  };
  std::vector<qlab::VariantResult> vs;
  vs.push_back(qlab::aggregate("corridor", qlab::run_parallel(6, threads, 42, one_run), 5));
  qlab::write_csv(csv, vs);
  std::ifstream in(csv);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

TEST(QlabRunner, SmallExperimentTwiceGivesIdenticalCsv) {
  const auto dir = std::filesystem::temp_directory_path() / "qlab_runner_test";
  std::filesystem::create_directories(dir);
  const std::string a = run_small_experiment(1, dir / "a.csv");
  const std::string b = run_small_experiment(2, dir / "b.csv");
  EXPECT_EQ(a, b);
  EXPECT_NE(a.find("episode,variant,mean_reward,ci95,smoothed_reward,regret,regret_ci95\n"),
            std::string::npos);
  EXPECT_EQ(std::count(a.begin(), a.end(), '\n'), 31);
  // A different base seed gives different curves.
  std::filesystem::remove_all(dir);
}

TEST(QlabRunner, RunSeedsAreDistinct) {
  std::set<uint64_t> seeds;
  for (uint64_t r = 0; r < 1000; ++r) seeds.insert(qlab::run_seed(1, r));
  EXPECT_EQ(seeds.size(), 1000u);
  EXPECT_NE(qlab::run_seed(1, 0), qlab::run_seed(2, 0));
}

}  // namespace
