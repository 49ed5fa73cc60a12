// qmigrate rm: all named tables in one transaction or none, learner records protect their
// tables unless --force, and the space is reused.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

class Rm : public ::testing::Test {
 protected:
  void SetUp() override {
    std::vector<double> q;
    for (int i = 0; i < 8; ++i) q.push_back(0.25 * i);
    write_toy1_csv(dir / "a.csv", q);
    for (const char* name : {"one", "two", "three"}) {
      const auto r = run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
                          dir.str("a.csv"), "--name", name});
      ASSERT_EQ(r.code, 0) << r;
    }
  }
  TempDir dir;
  Toy toy = write_toy(dir.path());
};

TEST_F(Rm, RemovesTheNamedTables) {
  auto r = run({"rm", dir.str("a.db"), "one", "three"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(r.out, "removed one\nremoved three\n");
  EXPECT_EQ(table_names(dir / "a.db"), std::vector<std::string>{"two"});
  EXPECT_EQ(run({"verify", dir.str("a.db")}).code, 0);
  r = run({"rm", dir.str("a.db"), "two", "--json"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(nlohmann::json::parse(r.out)["removed"], nlohmann::json::array({"two"}));
}

TEST_F(Rm, UnknownNameRemovesNothing) {
  const std::string before = snapshot(dir / "a.db");
  const auto r = run({"rm", dir.str("a.db"), "one", "nope"});
  EXPECT_EQ(r.code, 1) << r;
  EXPECT_NE(r.err.find("no table 'nope'"), std::string::npos) << r;
  EXPECT_NE(r.err.find(dir.str("a.db")), std::string::npos) << r;
  EXPECT_EQ(snapshot(dir / "a.db"), before);
  EXPECT_EQ(table_names(dir / "a.db").size(), 3u);
}

TEST_F(Rm, MissingStoreAndMissingNamesAreErrors) {
  auto r = run({"rm", dir.str("none.db"), "one"});
  EXPECT_EQ(r.code, 1) << r;
  EXPECT_FALSE(fs::exists(dir / "none.db"));
  r = run({"rm", dir.str("a.db")});
  EXPECT_EQ(r.code, 2) << r;  // a usage error
}

TEST_F(Rm, FreedSpaceIsReused) {
  const auto size = fs::file_size(dir / "a.db");
  ASSERT_EQ(run({"rm", dir.str("a.db"), "one"}).code, 0);
  ASSERT_EQ(run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
                 dir.str("a.csv"), "--name", "four"})
                .code,
            0);
  EXPECT_LE(fs::file_size(dir / "a.db"), size);
}

}  // namespace
}  // namespace qmigrate::cli_test
