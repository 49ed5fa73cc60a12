// The qlab binary end to end on a tiny farm: the whole path (train sources, store, migrate,
// target runs in parallel, CSV, summary) twice with different thread counts gives the
// identical CSV. Skipped when qlab is not built next to this test (build/app/qlab).
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "binary_util.h"

namespace {

namespace fs = std::filesystem;

fs::path qlab_binary() { return qlab_test::built_tool("qlab"); }
using qlab_test::slurp;

int run(const std::string& cmd) { return std::system((cmd + " >/dev/null 2>&1").c_str()); }

TEST(QlabBinary, TinyFarmIsDeterministicAcrossThreadCounts) {
  const fs::path qlab = qlab_binary();
  if (qlab.empty()) GTEST_SKIP() << "qlab is not built next to the tests";
  const fs::path dir = fs::temp_directory_path() / ("qlab_cli_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const std::string args =
      " farm --size 6 --crops 1 --runs 4 --episodes 15 --source-episodes 20 "
      "--eval-episodes 3 --max-steps 300 --no-plot --no-progress --seed 5 ";
  ASSERT_EQ(run(qlab.string() + args + "--threads 1 -o " + (dir / "a").string()), 0);
  ASSERT_EQ(run(qlab.string() + args + "--threads 2 -o " + (dir / "b").string()), 0);
  const std::string a = slurp(dir / "a" / "farm.csv");
  const std::string b = slurp(dir / "b" / "farm.csv");
  ASSERT_FALSE(a.empty());
  EXPECT_EQ(a, b);
  // 6 variants x 15 episodes + header.
  EXPECT_EQ(std::count(a.begin(), a.end(), '\n'), 6 * 15 + 1);
  const auto summary = nlohmann::json::parse(slurp(dir / "a" / "farm-summary.json"));
  EXPECT_EQ(summary["variants"].size(), 6u);
  // Regret is against the optimum: never negative in total.
  for (const auto& v : summary["variants"]) EXPECT_GE(double(v["total_regret"]["mean"]), 0.0);
  fs::remove_all(dir);
}

TEST(QlabBinary, UsageErrorsExitTwo) {
  const fs::path qlab = qlab_binary();
  if (qlab.empty()) GTEST_SKIP() << "qlab is not built next to the tests";
  EXPECT_EQ(WEXITSTATUS(run(qlab.string())), 2);
  EXPECT_EQ(WEXITSTATUS(run(qlab.string() + " farm --no-such-option")), 2);
  EXPECT_EQ(WEXITSTATUS(run(qlab.string() + " --help")), 0);
  EXPECT_EQ(WEXITSTATUS(run(qlab.string() + " crossroad --estimate best")), 2);
  EXPECT_EQ(WEXITSTATUS(run(qlab.string() + " crossroad --trial-episodes 1")), 2);
  EXPECT_EQ(WEXITSTATUS(run(qlab.string() + " farm --trial-gap 0")), 2);
}

}  // namespace
