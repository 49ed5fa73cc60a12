// The internal checks every input path shares: names without std::regex, regular files only,
// JSON with a depth limit, no duplicate keys and one-sentence errors.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <sys/stat.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "common/expect_error.h"
#include "common/input_file.h"
#include "common/json_parse.h"
#include "common/names.h"
#include "qmigrate/error.h"
#include "qmigrate/schema.h"

namespace qmigrate {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using testing_common::failure_of;

TEST(Names, IdentifiersFollowTheRuleUpToTheLengthLimit) {
  EXPECT_TRUE(detail::is_identifier("occ_v"));
  EXPECT_TRUE(detail::is_identifier("_x9"));
  EXPECT_FALSE(detail::is_identifier(""));
  EXPECT_FALSE(detail::is_identifier("9x"));
  EXPECT_FALSE(detail::is_identifier("a-b"));
  EXPECT_FALSE(detail::is_identifier("a\xc3\xa9"));
  EXPECT_TRUE(detail::is_identifier(std::string(detail::kMaxNameLength, 'a')));
  EXPECT_FALSE(detail::is_identifier(std::string(detail::kMaxNameLength + 1, 'a')));
  // std::regex overflowed the stack on this; a hand-written loop answers at once.
  EXPECT_FALSE(detail::is_identifier(std::string(1'000'000, 'a')));
}

TEST(Names, SchemaNamesAndIds) {
  EXPECT_TRUE(detail::is_schema_name("crossroad-2_b"));
  EXPECT_FALSE(detail::is_schema_name("Crossroad"));
  EXPECT_FALSE(detail::is_schema_name(""));
  EXPECT_FALSE(detail::is_schema_name(std::string(100'000, 'a')));
  const auto id = detail::parse_schema_id("crossroad@12");
  ASSERT_TRUE(id);
  EXPECT_EQ(id->name, "crossroad");
  EXPECT_EQ(id->version, 12);
  for (const char* bad :
       {"crossroad", "crossroad@", "crossroad@0", "crossroad@01", "@1", "crossroad@1x",
        "crossroad@-1", "a@1@2", "crossroad@99999999999999999999"})
    EXPECT_FALSE(detail::parse_schema_id(bad)) << bad;
  EXPECT_FALSE(detail::parse_schema_id(std::string(40'000, 'a') + "@1"));
}

TEST(Names, LongNamesAreShortenedInMessages) {
  EXPECT_EQ(detail::quoted_name("abc"), "abc");
  EXPECT_EQ(detail::quoted_name(std::string(1000, 'x')),
            std::string(40, 'x') + "... (1000 characters)");
}

std::string json_error(const std::string& text, detail::JsonLimits limits = {}) {
  const auto f = failure_of([&] { detail::parse_json(text, "r.json", limits); });
  EXPECT_EQ(f.kind, Error::Kind::kInvalid);
  EXPECT_THAT(f.message, Not(HasSubstr("json.exception")));
  return f.message;
}

TEST(Json, ParsesNestedDocuments) {
  const auto j = detail::parse_json(R"({"a": [1, {"b": null}, "x"], "c": {"d": 2.5}})", "r.json");
  EXPECT_EQ(j["a"][1]["b"], nullptr);
  EXPECT_EQ(j["a"][2], "x");
  EXPECT_EQ(j["c"]["d"], 2.5);
  EXPECT_EQ(detail::parse_json("7", "r.json"), 7);
}

TEST(Json, RefusesDuplicateKeysWithTheirPath) {
  EXPECT_EQ(json_error(R"({"a": [{"k": 1, "k": 2}]})"),
            "r.json: $.a[0].k: the key \"k\" appears twice in one object");
  EXPECT_THAT(json_error(R"({"odd key": 1, "odd key": 2})"), HasSubstr("$[\"odd key\"]"));
  // The same key in two different objects is fine.
  EXPECT_NO_THROW(detail::parse_json(R"({"a": {"k": 1}, "b": {"k": 2}})", "r.json"));
}

TEST(Json, NumbersBeyondFloat64NameTheirPlace) {
  EXPECT_EQ(json_error("{\n  \"x\": 1e400}"),
            "r.json: line 2, column 12: the number 1e400 is out of the float64 range");
  EXPECT_EQ(detail::parse_json("1e-400", "r.json"), 0.0);  // underflow is representable: 0
}

TEST(Json, SyntaxErrorsGiveLineAndColumn) {
  EXPECT_THAT(json_error("{\"a\": tru}"), HasSubstr("r.json: line 1, column 10: syntax error"));
  EXPECT_THAT(json_error(""), HasSubstr("r.json: line 1, column 0: syntax error"));
  EXPECT_THAT(json_error("\"\xff\""), HasSubstr("r.json: line 1, column 2: syntax error"));
}

TEST(Json, DeepNestingIsRefusedWithoutRecursion) {
  const size_t depth = 1'000'000;
  const std::string deep = std::string(depth, '[') + std::string(depth, ']');
  EXPECT_THAT(json_error(deep), HasSubstr("nested deeper than 64 levels"));
  const std::string objects = [] {
    std::string s;
    for (int i = 0; i < 100'000; ++i) s += "{\"a\":";
    return s;
  }();
  EXPECT_THAT(json_error(objects), HasSubstr("r.json: $.a.a"));
  EXPECT_NO_THROW(detail::parse_json(std::string(64, '[') + std::string(64, ']'), "r.json"));
  EXPECT_THAT(json_error("[[[]]]", {.max_depth = 2}), HasSubstr("r.json: $[0]: nested deeper"));
}

class InputFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("qmigrate_input_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path write(const std::string& name, const std::string& bytes) {
    std::ofstream(dir_ / name, std::ios::binary) << bytes;
    return dir_ / name;
  }
  std::filesystem::path dir_;
};

TEST_F(InputFiles, ReadsARegularFile) {
  EXPECT_EQ(detail::read_regular_file(write("a.json", "{}"), "relation file", 100), "{}");
}

TEST_F(InputFiles, RefusesWhatIsNotARegularFileWithoutBlocking) {
  const auto fifo = dir_ / "pipe";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  auto f = failure_of([&] { detail::read_regular_file(fifo, "relation file", 100); });
  EXPECT_EQ(f.kind, Error::Kind::kInvalid);
  EXPECT_EQ(f.message, fifo.string() +
                           ": cannot read the relation file: it is a named pipe (FIFO), not a "
                           "regular file");
  EXPECT_THAT(failure_of([&] { detail::require_regular_file(fifo, "store"); }).message,
              HasSubstr("named pipe"));
  EXPECT_THAT(
      failure_of([&] { detail::read_regular_file("/dev/zero", "schema file", 100); }).message,
      HasSubstr("/dev/zero: cannot read the schema file: it is a character device"));
  EXPECT_THAT(failure_of([&] { detail::read_regular_file(dir_, "schema file", 100); }).message,
              HasSubstr("it is a directory"));
}

TEST_F(InputFiles, RefusesAFileAboveTheCapUnread) {
  const auto path = write("big.json", std::string(101, ' '));
  const auto f = failure_of([&] { detail::read_regular_file(path, "schema file", 100); });
  EXPECT_EQ(f.kind, Error::Kind::kInvalid);
  EXPECT_EQ(f.message,
            path.string() + ": the schema file has 101 bytes, more than the 100 accepted");
}

TEST_F(InputFiles, AMissingFileIsNotFound) {
  const auto f = failure_of([&] { detail::read_regular_file(dir_ / "no.json", "schema file", 9); });
  EXPECT_EQ(f.kind, Error::Kind::kNotFound);
  EXPECT_THAT(f.message, HasSubstr("no.json: cannot read the schema file: No such file"));
}

TEST_F(InputFiles, SniffsTheSqliteHeader) {
  EXPECT_TRUE(detail::has_sqlite_header(write("a.db", std::string("SQLite format 3\0rest", 20))));
  EXPECT_FALSE(detail::has_sqlite_header(write("b.csv", "SQLite format 3 but text")));
  EXPECT_FALSE(detail::has_sqlite_header(write("c.db", "")));
  EXPECT_FALSE(detail::has_sqlite_header(dir_ / "missing.db"));
  EXPECT_FALSE(detail::has_sqlite_header("/dev/zero"));
}

// The schema loader uses these checks: regular files, duplicate keys, long names.
TEST_F(InputFiles, SchemaFilesGoThroughTheChecks) {
  const auto fifo = dir_ / "schema.json";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_THAT(failure_of([&] { Schema::load_file(fifo); }).message, HasSubstr("named pipe"));
  EXPECT_THAT(failure_of([&] { Schema::load_file("/dev/zero"); }).message,
              HasSubstr("character device"));
  const auto dup = write("dup.json", R"({"name": "s", "version": 1, "name": "t",
      "state": [{"name": "x", "type": "int", "min": 0, "max": 1}],
      "action": [{"name": "a", "type": "enum", "values": ["A"]}]})");
  EXPECT_THAT(failure_of([&] { Schema::load_file(dup); }).message,
              HasSubstr("dup.json: $.name: the key \"name\" appears twice in one object"));
  const std::string long_name(30'000, 'f');
  const auto longer = write("long.json", R"({"name": "s", "version": 1,
      "state": [{"name": ")" + long_name + R"(", "type": "int", "min": 0, "max": 1}],
      "action": [{"name": "a", "type": "enum", "values": ["A"]}]})");
  const auto f = failure_of([&] { Schema::load_file(longer); });
  EXPECT_THAT(f.message, HasSubstr("$.state[0].name: 'ffff"));
  EXPECT_THAT(f.message, HasSubstr("(30000 characters)' is not an identifier"));
  EXPECT_LT(f.message.size(), 300u);
}

}  // namespace
}  // namespace qmigrate
