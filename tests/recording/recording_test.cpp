// Paired logs, relation test and relation fit on the bundled crossroad schemas, scaffolds, and
// schema discovery by identity.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "qmigrate/error.h"
#include "qmigrate/paired_log.h"
#include "qmigrate/relation.h"
#include "qmigrate/relation_check.h"
#include "qmigrate/schema_search.h"

namespace qmigrate {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

const fs::path kSource = QMIGRATE_SOURCE_DIR;

class TempDir {
 public:
  TempDir() {
    char tmpl[] = "/tmp/qmigrate-recording-XXXXXX";
    path_ = ::mkdtemp(tmpl);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  fs::path operator/(const std::string& name) const { return path_ / name; }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

void write_file(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

std::string error_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

int lowest_bit(int x) { return x == 0 ? 0 : __builtin_ctz(unsigned(x)) + 1; }

// A paired log of the crossroad upgrade that agrees with the bundled relation: `rows` random
// camera states, and the distance sensor's reading of the same state. Columns in an unusual
// order, with a time column that must be ignored.
std::string crossroad_log(int rows, uint32_t seed) {
  std::mt19937 rng(seed);
  std::string out =
      "t,new.green,old.dist_v,new.occ_v,old.dist_h,new.occ_h,old.green,new.act,old.cmd\n";
  for (int i = 0; i < rows; ++i) {
    const int occ_v = int(rng() % 64), occ_h = int(rng() % 64);
    const bool v = rng() % 2;
    const bool change = rng() % 2;
    const std::string cmd = change ? (v ? "GH" : "GV") : "N";
    out += std::to_string(i) + "," + (v ? "V" : "H") + "," +
           std::to_string(lowest_bit(occ_v & 31)) + "," + std::to_string(occ_v) + "," +
           std::to_string(lowest_bit(occ_h & 31)) + "," + std::to_string(occ_h) + "," +
           (v ? "V" : "H") + "," + (change ? "C" : "N") + "," + cmd + "\n";
  }
  return out;
}

class Crossroad : public ::testing::Test {
 protected:
  Schema old_ = Schema::load_file(kSource / "schemas/crossroad-1.json");
  Schema new_ = Schema::load_file(kSource / "schemas/crossroad-2.json");
  Relation bundled_ = Relation::load_file(kSource / "migrations/crossroad-1-to-2.json", old_, new_);
  TempDir dir_;
};

TEST_F(Crossroad, ReaderStreamsRowsWithObservedFlags) {
  write_file(dir_ / "log.csv", "note,old.dist_v,new.occ_v\r\nx,3,4\r\n\r\ny,,1023\r\nz,0,\r\n");
  PairedLogReader reader(dir_ / "log.csv", old_, new_);
  EXPECT_EQ(reader.old_logged(), (std::vector<uint8_t>{1, 0, 0, 0}));
  EXPECT_EQ(reader.new_logged(), (std::vector<uint8_t>{1, 0, 0, 0}));
  PairedLogRow row;
  ASSERT_TRUE(reader.next(row));
  EXPECT_EQ(row.line, 2u);
  EXPECT_EQ(row.old_digits[0], 3u);
  EXPECT_EQ(row.new_digits[0], 4u);
  ASSERT_TRUE(reader.next(row));
  EXPECT_EQ(row.line, 4u);  // the blank line 3 is skipped
  EXPECT_EQ(row.old_observed[0], 0);
  EXPECT_EQ(row.new_digits[0], 1023u);
  ASSERT_TRUE(reader.next(row));
  EXPECT_EQ(row.new_observed[0], 0);
  EXPECT_FALSE(reader.next(row));
}

TEST_F(Crossroad, ReaderErrorsNameTheLineAndColumn) {
  auto reading = [&](const std::string& text) {
    write_file(dir_ / "bad.csv", text);
    return error_of([&] {
      PairedLogReader reader(dir_ / "bad.csv", old_, new_);
      PairedLogRow row;
      while (reader.next(row)) {
      }
    });
  };
  const std::string name = (dir_ / "bad.csv").string();
  EXPECT_EQ(reading("old.dist_v,new.occ_v\n3,4\n9,4\n"),
            name + ": line 3, column 1 (old.dist_v): '9' is outside its domain 0..5");
  EXPECT_EQ(reading("old.dist_v,new.green\n3,V\n3,X\n"),
            name + ": line 3, column 2 (new.green): 'X' is outside its domain V, H");
  EXPECT_EQ(reading("old.dist_v,new.occ_v\n3,4,5\n"),
            name + ": line 2, column 3: the row has 3 fields, the header 2");
  EXPECT_EQ(reading("old.dist_v,new.occ_v\n3\n"),
            name + ": line 2, column 1: the row has 1 fields, the header 2");
  EXPECT_EQ(reading("t,old.speed\n"),
            name + ": line 1, column 2: 'old.speed' is not a feature of crossroad@1");
  EXPECT_EQ(reading("old.dist_v,old.dist_v\n"),
            name + ": line 1, column 2: 'old.dist_v' appears twice in the header");
  EXPECT_THAT(reading("t,x\n1,2\n"), HasSubstr("line 1, column 1: the header names no old.X"));
  EXPECT_EQ(reading(""), name + ": the log is empty (no header line)");
  EXPECT_THAT(error_of([&] { PairedLogReader r(dir_ / "missing.csv", old_, new_); }),
              HasSubstr("missing.csv: cannot read the log"));
  EXPECT_THAT(error_of([&] { PairedLogReader r(dir_.path(), old_, new_); }),
              HasSubstr("not a regular file"));
  // A line beyond the limit is an error, not an unbounded buffer.
  write_file(dir_ / "long.csv", "old.dist_v,t\n1," + std::string(5000, 'x') + "\n");
  PairedLogOptions small;
  small.max_line_bytes = 1000;
  EXPECT_THAT(error_of([&] {
                PairedLogReader reader(dir_ / "long.csv", old_, new_, small);
                PairedLogRow row;
                reader.next(row);
              }),
              HasSubstr("line 2, the line is longer than 1000 bytes"));
}

TEST_F(Crossroad, BundledRelationPassesItsOwnLog) {
  write_file(dir_ / "log.csv", crossroad_log(3000, 1));
  const RelationTestReport report = test_relation(bundled_, old_, new_, dir_ / "log.csv");
  EXPECT_TRUE(report.passed);
  EXPECT_EQ(report.rows, 3000u);
  for (const RuleTestResult& rule : report.rules) {
    EXPECT_EQ(rule.rows_checked, 3000u) << rule.label;
    EXPECT_EQ(rule.rows_violating, 0u) << rule.label;
  }
}

TEST_F(Crossroad, ViolationsAreCountedWithTheirFirstLine) {
  // dist_v off by one in three rows (two the same combination); dist_h unobserved.
  write_file(dir_ / "log.csv",
             "old.dist_v,new.occ_v,old.green,new.green\n1,1,V,V\n2,1,V,V\n3,4,V,V\n2,1,H,H\n");
  const RelationTestReport report = test_relation(bundled_, old_, new_, dir_ / "log.csv");
  EXPECT_FALSE(report.passed);
  const RuleTestResult& green = report.rules[0];
  EXPECT_EQ(green.rows_checked, 4u);
  EXPECT_EQ(green.rows_violating, 0u);
  const RuleTestResult& dist_v = report.rules[1];
  EXPECT_EQ(dist_v.rows_checked, 4u);
  EXPECT_EQ(dist_v.rows_violating, 2u);
  ASSERT_EQ(dist_v.combinations.size(), 1u);
  EXPECT_EQ(dist_v.combinations[0].new_values, "occ_v=1");
  EXPECT_EQ(dist_v.combinations[0].old_values, "dist_v=2");
  EXPECT_EQ(dist_v.combinations[0].count, 2u);
  EXPECT_EQ(dist_v.combinations[0].first_line, 3u);
  EXPECT_FALSE(report.rules[2].tested());
  EXPECT_FALSE(report.rules[3].tested());
  RelationTestOptions lenient;
  lenient.max_violations = 0.5;
  EXPECT_TRUE(test_relation(bundled_, old_, new_, dir_ / "log.csv", lenient).passed);
}

TEST_F(Crossroad, FailingWhereCountsAsAViolationWithItsError) {
  write_file(dir_ / "r.json", R"({"from":"crossroad@1","to":"crossroad@2","rules":[
    {"old":"green","same":"green"},{"old":"dist_v","where":"old.dist_v == 10 / new.occ_v"},
    {"old":"dist_h","any":true},{"old":"cmd","any":true}]})");
  const Relation r = Relation::load_file(dir_ / "r.json", old_, new_);
  write_file(dir_ / "log.csv", "old.dist_v,new.occ_v\n5,2\n1,0\n");
  const RelationTestReport report = test_relation(r, old_, new_, dir_ / "log.csv");
  EXPECT_FALSE(report.passed);
  ASSERT_EQ(report.rules[1].combinations.size(), 1u);
  EXPECT_EQ(report.rules[1].combinations[0].first_line, 3u);
  EXPECT_THAT(report.rules[1].combinations[0].error, HasSubstr("division by zero"));
}

TEST_F(Crossroad, ScaffoldIsValidAndUsesSameForEqualFeatures) {
  const std::string text = relation_scaffold(old_, new_);
  const Relation r = Relation::from_json(text, "scaffold", old_, new_);
  ASSERT_EQ(r.rule_count(), 4u);
  EXPECT_EQ(r.rule_kind(2), Relation::RuleKind::kSame);  // green
  EXPECT_EQ(r.rule_kind(0), Relation::RuleKind::kAny);
  EXPECT_THAT(r.rule_doc(0), HasSubstr("placeholder"));
}

TEST_F(Crossroad, ExplicitFitLearnsTheDistanceRules) {
  write_file(dir_ / "log.csv", crossroad_log(20000, 2));
  RelationFitOptions options;
  options.fits = {{{"dist_v"}, {"occ_v"}}, {{"dist_h"}, {"occ_h"}}};
  const RelationFitResult fit =
      fit_relation(old_, new_, dir_ / "log.csv", std::nullopt, "", options);
  const Relation fitted = Relation::from_json(fit.relation_json, "fitted", old_, new_);
  ASSERT_EQ(fit.rules.size(), 2u);
  EXPECT_EQ(fit.rules[0].combinations, 64u);  // occ_v 0..63 each with one distance
  EXPECT_DOUBLE_EQ(fit.rules[0].domain_coverage, 64.0 / 1024.0);
  EXPECT_DOUBLE_EQ(fit.rules[0].entropy_after, 0.0);
  // The fitted rules agree with the bundled ones wherever the log had data.
  EXPECT_TRUE(test_relation(fitted, old_, new_, dir_ / "log.csv").passed);
  // Deterministic: the same text from the same inputs.
  EXPECT_EQ(fit_relation(old_, new_, dir_ / "log.csv", std::nullopt, "", options).relation_json,
            fit.relation_json);
  EXPECT_THAT(fit.relation_json, HasSubstr("20000 rows; --min-count 1, --fit dist_v:occ_v"));
}

TEST_F(Crossroad, AutomaticFitChoosesTheDeterminingFeatures) {
  write_file(dir_ / "log.csv", crossroad_log(20000, 3));
  RelationFitOptions options;
  options.holdout = 0.2;
  const RelationFitResult fit =
      fit_relation(old_, new_, dir_ / "log.csv", std::nullopt, "", options);
  ASSERT_EQ(fit.rules.size(), 3u);  // dist_v, dist_h, cmd: the scaffold's "any" rules
  EXPECT_EQ(fit.rules[0].old_features, std::vector<std::string>{"dist_v"});
  EXPECT_EQ(fit.rules[0].new_features, std::vector<std::string>{"occ_v"});
  EXPECT_EQ(fit.rules[1].new_features, std::vector<std::string>{"occ_h"});
  EXPECT_EQ(fit.rules[2].new_features, (std::vector<std::string>{"green", "act"}));
  for (const FittedRule& rule : fit.rules) {
    EXPECT_TRUE(rule.automatic);
    ASSERT_TRUE(rule.holdout_violations);
    EXPECT_EQ(*rule.holdout_violations, 0u);
    EXPECT_GT(*rule.holdout_rows, 3000u);
  }
  const Relation fitted = Relation::from_json(fit.relation_json, "fitted", old_, new_);
  EXPECT_TRUE(test_relation(fitted, old_, new_, dir_ / "log.csv").passed);
}

TEST_F(Crossroad, FitErrors) {
  write_file(dir_ / "log.csv", crossroad_log(10, 4));
  auto fit_error = [&](RelationFitOptions options, std::optional<std::string> base = {}) {
    return error_of([&] { fit_relation(old_, new_, dir_ / "log.csv", base, "b.json", options); });
  };
  RelationFitOptions unknown;
  unknown.fits = {{{"speed"}, {"occ_v"}}};
  EXPECT_EQ(fit_error(unknown), "--fit speed:occ_v: 'speed' is not a feature of crossroad@1");
  RelationFitOptions shared;
  shared.fits = {{{"dist_v"}, {"occ_v"}}};
  const std::string joint = R"({"from":"crossroad@1","to":"crossroad@2","rules":[
    {"old":"green","same":"green"},{"old":["dist_v","dist_h"],"any":true},{"old":"cmd","any":true}]})";
  EXPECT_THAT(
      fit_error(shared, joint),
      HasSubstr("old feature 'dist_v' shares rules[1] (old: dist_v, dist_h) with 'dist_h'"));
  RelationFitOptions bad_holdout;
  bad_holdout.holdout = 1.5;
  EXPECT_THAT(fit_error(bad_holdout), HasSubstr("--holdout"));
}

TEST(SchemaSearchTest, FindsByIdentityNotFileName) {
  TempDir a, b;
  fs::copy_file(kSource / "schemas/crossroad-1.json", a / "whatever.json");
  fs::copy_file(kSource / "schemas/crossroad-2.json", b / "x.json");
  write_file(b / "broken.json", "{");
  SchemaSearch search{{a.path(), b.path()}};
  EXPECT_EQ(find_schema("crossroad@1", search).id(), "crossroad@1");
  EXPECT_EQ(find_schema("crossroad@2", search).id(), "crossroad@2");
  EXPECT_THAT(error_of([&] { find_schema("robot@9", search); }),
              HasSubstr("no schema robot@9 found (looked in " + a.path().string() + ", "));
  fs::copy_file(kSource / "schemas/crossroad-2.json", b / "y.json");
  EXPECT_THAT(error_of([&] { find_schema("crossroad@2", search); }),
              HasSubstr("two schemas crossroad@2 in " + b.path().string()));
  ::setenv("QMIGRATE_SCHEMAS", (a.path().string() + "::" + b.path().string()).c_str(), 1);
  const SchemaSearch defaults = default_schema_search("/share/schemas");
  ::unsetenv("QMIGRATE_SCHEMAS");
  ASSERT_EQ(defaults.directories.size(), 4u);
  EXPECT_EQ(defaults.directories[0], fs::path("./schemas"));
  EXPECT_EQ(defaults.directories[1], a.path());
  EXPECT_EQ(defaults.directories[3], fs::path("/share/schemas"));
}

}  // namespace
}  // namespace qmigrate
