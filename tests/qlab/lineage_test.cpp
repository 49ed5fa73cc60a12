// A table that qlab migrated carries the library's lineage: `qmigrate inspect` shows its
// source and relation. Skipped when qlab or qmigrate is not built (build/app/).
#include <gtest/gtest.h>

#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <nlohmann/json.hpp>

namespace {

namespace fs = std::filesystem;

fs::path app_binary(const char* name) {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return {};
  const fs::path bin = exe.parent_path().parent_path() / "app" / name;
  return fs::exists(bin, ec) ? bin : fs::path{};
}

// stdout of `cmd`, and its exit status.
std::string output_of(const std::string& cmd, int& status) {
  std::string out;
  FILE* p = ::popen((cmd + " 2>/dev/null").c_str(), "r");
  if (!p) return out;
  std::array<char, 4096> buf;
  for (size_t n; (n = std::fread(buf.data(), 1, buf.size(), p)) > 0;) out.append(buf.data(), n);
  status = ::pclose(p);
  return out;
}

TEST(QlabLineage, InspectShowsTheRelationsOfAQlabTable) {
  const fs::path qlab = app_binary("qlab");
  const fs::path qmigrate = app_binary("qmigrate");
  if (qlab.empty() || qmigrate.empty()) GTEST_SKIP() << "qlab or qmigrate is not built";
  const fs::path dir =
      fs::temp_directory_path() / ("qlab_lineage_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  int status = -1;
  output_of(qlab.string() +
                " farm --size 6 --crops 1 --runs 1 --episodes 3 --source-episodes 5 "
                "--eval-episodes 1 --max-steps 100 --no-plot --no-progress --threads 1 -o " +
                dir.string(),
            status);
  ASSERT_EQ(status, 0);
  const std::string db = (dir / "farm.db").string();
  const auto doc = nlohmann::json::parse(
      output_of(qmigrate.string() + " inspect " + db + " robot3@1-from-robot1 --json", status));
  ASSERT_EQ(status, 0);
  const auto& lineage = doc["lineage"];
  EXPECT_EQ(lineage["kind"], "migration");
  EXPECT_EQ(lineage["format_version"], 1);
  ASSERT_EQ(lineage["sources"].size(), 1u);
  EXPECT_EQ(lineage["sources"][0]["table"], "robot1@1");
  ASSERT_EQ(lineage["sources"][0]["relations"].size(), 1u);
  const std::string text = lineage["sources"][0]["relations"][0]["text"];
  EXPECT_NE(text.find("\"rules\""), std::string::npos);
  EXPECT_NE(text.find("robot3@1"), std::string::npos);

  const std::string human = output_of(
      qmigrate.string() + " inspect " + db + " robot3@1-from-both-intersect-narrowest", status);
  ASSERT_EQ(status, 0);
  EXPECT_NE(human.find("migrated from farm.db:robot1@1 + farm.db:robot2@1"), std::string::npos)
      << human;
  EXPECT_NE(human.find("relation "), std::string::npos) << human;
  fs::remove_all(dir);
}

TEST(QlabLineage, TheCrossroadsEstimateReachesTheMigration) {
  const fs::path qlab = app_binary("qlab");
  const fs::path qmigrate = app_binary("qmigrate");
  if (qlab.empty() || qmigrate.empty()) GTEST_SKIP() << "qlab or qmigrate is not built";
  const fs::path dir =
      fs::temp_directory_path() / ("qlab_estimate_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  int status = -1;
  output_of(qlab.string() +
                " crossroad --estimate max --runs 1 --episodes 2 --source-episodes 2 "
                "--eval-episodes 1 --no-plot --no-progress --threads 1 -o " +
                dir.string(),
            status);
  ASSERT_EQ(status, 0);
  const auto doc = nlohmann::json::parse(output_of(
      qmigrate.string() + " inspect " + (dir / "crossroad.db").string() + " crossroad@2 --json",
      status));
  ASSERT_EQ(status, 0);
  EXPECT_EQ(doc["lineage"]["options"]["estimate"], "max");
  fs::remove_all(dir);
}

}  // namespace
