// The lineage format: a round trip through to_json/parse_lineage, the two unversioned shapes
// written before, other kinds kept verbatim, and hostile text (deep nesting, wrong types, huge
// counts) refused with an Error that names the table and the JSON path.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <string>

#include "common/expect_error.h"
#include "qmigrate/lineage.h"

namespace qmigrate {
namespace {

using ::testing::HasSubstr;
using ::testing::Not;
using testing_common::failure_of;

Lineage sample() {
  Lineage l;
  l.kind = "migration";
  l.target_schema = "toy@2";
  l.sources.push_back(
      {"/data/a.db", "toy@1", "toy@1", "abc", {{"/m/half.json", "{\"x\": 1}", "", ""}}, {}});
  l.sources.push_back(
      {"/data/b.db", "t", "toy@1", "def", {{"", "{}", "", ""}, {"/m/two.json", "[]", "", ""}}, {}});
  l.options = {Fusion::kHull, ConflictPolicy::kHull, Estimate::kMedian, -2.5};
  l.tool = "qmigrate 0.2.0";
  l.created = "2026-12-16T15:00:00Z";
  l.stats.pairs = 16;
  l.stats.covered = 12;
  l.stats.conflicts = 3;
  l.stats.uncertainty_mean = 0.25;
  l.stats.uncertainty_max = 4;
  l.stats.covered_by_source = {12, 8};
  return l;
}

TEST(Lineage, RoundTrip) {
  const Lineage a = sample();
  const Lineage b = parse_lineage(a.to_json());
  EXPECT_EQ(b.format_version, kLineageFormatVersion);
  EXPECT_EQ(b.kind, "migration");
  EXPECT_EQ(b.target_schema, a.target_schema);
  ASSERT_EQ(b.sources.size(), 2u);
  EXPECT_EQ(b.sources[1].store, "/data/b.db");
  EXPECT_EQ(b.sources[1].content_hash, "def");
  ASSERT_EQ(b.sources[1].relations.size(), 2u);  // a chain keeps its order
  EXPECT_EQ(b.sources[1].relations[1].file, "/m/two.json");
  EXPECT_EQ(b.sources[0].relations[0].text, "{\"x\": 1}");
  EXPECT_EQ(b.options.fuse, Fusion::kHull);
  EXPECT_EQ(b.options.on_conflict, ConflictPolicy::kHull);
  EXPECT_EQ(b.options.estimate, Estimate::kMedian);
  EXPECT_EQ(b.options.default_value, -2.5);
  EXPECT_EQ(b.tool, a.tool);
  EXPECT_EQ(b.created, a.created);
  EXPECT_EQ(b.stats.conflicts, 3u);
  EXPECT_EQ(b.stats.uncertainty_max, 4.0);
  EXPECT_EQ(b.stats.covered_by_source, a.stats.covered_by_source);
  EXPECT_EQ(b.to_json(), a.to_json());
}

TEST(Lineage, AChainRecordsEveryStepAndItsIntermediateSchemas) {
  Lineage a = sample();
  a.sources[1].relations[0].from = "toy@1";
  a.sources[1].relations[0].to = "mid@1";
  a.sources[1].relations[1].from = "mid@1";
  a.sources[1].relations[1].to = "toy@2";
  a.sources[1].via.push_back({"mid@1", "/s/mid.json", "{\"name\":\"mid\"}"});
  const auto j = nlohmann::json::parse(a.to_json());
  EXPECT_EQ(j["sources"][1]["relations"][0]["to"], "mid@1");
  EXPECT_EQ(j["sources"][1]["via"][0]["id"], "mid@1");
  EXPECT_FALSE(j["sources"][0].contains("via"));  // a direct migration has none
  const Lineage b = parse_lineage(a.to_json());
  ASSERT_EQ(b.sources[1].via.size(), 1u);
  EXPECT_EQ(b.sources[1].via[0].file, "/s/mid.json");
  EXPECT_EQ(b.sources[1].via[0].text, "{\"name\":\"mid\"}");
  EXPECT_EQ(b.sources[1].relations[1].from, "mid@1");
  EXPECT_EQ(b.to_json(), a.to_json());
  // A lineage of qmigrate 0.2.0 (no from, to or via) reads with them empty.
  const Lineage old = parse_lineage(sample().to_json());
  EXPECT_TRUE(old.sources[1].via.empty());
  EXPECT_EQ(old.sources[1].relations[0].from, "");
  // A via that does not fit the chain is refused naming its path.
  std::string bad = a.to_json();
  bad.replace(bad.find("\"via\":["), 7, "\"via\":[{\"id\":\"x@1\",\"file\":\"\",\"text\":\"\"},");
  const auto f = failure_of([&] { parse_lineage(bad, "t"); });
  EXPECT_EQ(f.kind, Error::Kind::kCorruption);
  EXPECT_THAT(f.message, HasSubstr("$.sources[1].via has 2 schemas for a chain of 2 relations"));
}

TEST(Lineage, TheDocumentedShape) {
  const auto j = nlohmann::json::parse(sample().to_json());
  EXPECT_EQ(j["format_version"], 1);
  EXPECT_EQ(j["sources"][0]["relations"][0]["file"], "/m/half.json");
  EXPECT_EQ(j["options"]["on_conflict"], "hull");
  EXPECT_EQ(j["created"], "2026-12-16T15:00:00Z");
  EXPECT_EQ(j["stats"]["covered_by_source"], nlohmann::json({12, 8}));
}

TEST(Lineage, NanStatisticsAreNull) {
  Lineage l = sample();
  l.stats.uncertainty_mean = std::nan("");
  const auto j = nlohmann::json::parse(l.to_json());
  EXPECT_TRUE(j["stats"]["uncertainty_mean"].is_null());
  EXPECT_TRUE(std::isnan(parse_lineage(l.to_json()).stats.uncertainty_mean));
}

// As app/qmigrate/migrate.cpp of qmigrate 0.1.0 wrote it.
const char* kQmigrate010 = R"({"kind":"migration","tool":"qmigrate 0.1.0",
  "time":"2026-12-15T10:00:00Z","target_schema":"toy@2",
  "sources":[{"db":"/d/a.db","table":"toy@1","schema":"toy@1","content_hash":"h1",
    "relation":{"file":"/m/half.json","text":"REL"}}],
  "options":{"fuse":"intersect","on_conflict":"hull","estimate":"midrange","default":0.0},
  "stats":{"pairs":16,"covered":16,"conflicts":0,"uncertainty_mean":0.0,"uncertainty_max":0.0,
    "covered_by_source":[16]}})";

// As app/qlab/common.cpp of qlab 0.1.0 wrote it: the relations beside the sources.
const char* kQlab010 = R"({"kind":"migration",
  "sources":[{"db":"farm.db","table":"robot1@1","schema":"robot-1@1","content_hash":"h1"},
             {"db":"farm.db","table":"robot2@1","schema":"robot-2@1","content_hash":"h2"}],
  "relations":[{"file":"r1.json","text":"R1"},{"file":"r2.json","text":"R2"}],
  "target_schema":"robot-3@1",
  "options":{"fuse":"intersect","on_conflict":"narrowest","estimate":"midrange","default":0.0},
  "tool":"qlab 0.1.0","time":"2026-12-15T11:00:00Z",
  "stats":{"pairs":100,"covered":90,"uncovered":10,"conflicts":5,"uncertainty_mean":1.5,
    "uncertainty_max":3.0,"covered_by_source":[90,60]}})";

TEST(Lineage, ReadsTheShapesWrittenBefore) {
  const Lineage a = parse_lineage(kQmigrate010);
  EXPECT_EQ(a.format_version, 0);
  EXPECT_EQ(a.created, "2026-12-15T10:00:00Z");
  ASSERT_EQ(a.sources.size(), 1u);
  EXPECT_EQ(a.sources[0].store, "/d/a.db");
  ASSERT_EQ(a.sources[0].relations.size(), 1u);
  EXPECT_EQ(a.sources[0].relations[0].text, "REL");
  EXPECT_EQ(a.options.on_conflict, ConflictPolicy::kHull);

  const Lineage b = parse_lineage(kQlab010);
  EXPECT_EQ(b.format_version, 0);
  EXPECT_EQ(b.tool, "qlab 0.1.0");
  ASSERT_EQ(b.sources.size(), 2u);
  EXPECT_EQ(b.sources[1].relations.at(0).file, "r2.json");
  EXPECT_EQ(b.sources[1].relations.at(0).text, "R2");
  EXPECT_EQ(b.stats.covered_by_source, (std::vector<uint64_t>{90, 60}));
  // Read back in the current shape.
  EXPECT_EQ(parse_lineage(b.to_json()).sources[1].relations.at(0).text, "R2");
}

TEST(Lineage, OtherKindsAndNoLineage) {
  const Lineage none = parse_lineage("{}");
  EXPECT_TRUE(none.kind.empty());
  EXPECT_EQ(none.to_json(), "{}");
  const Lineage import = parse_lineage(
      R"({"kind":"import","file":"/q.csv","format":"csv","time":"T","tool":"qmigrate 0.1.0"})");
  EXPECT_EQ(import.kind, "import");
  EXPECT_EQ(import.created, "T");
  EXPECT_FALSE(import.is_migration());
  EXPECT_EQ(nlohmann::json::parse(import.to_json())["file"], "/q.csv");
}

// The Error for a hostile lineage: its kind, and a message that names the table.
testing_common::Failure refused(const std::string& text) {
  const auto f = failure_of([&] { parse_lineage(text, "x.db: table 't'"); });
  EXPECT_THAT(f.message, HasSubstr("x.db: table 't'"));
  EXPECT_THAT(f.message, Not(HasSubstr("json.exception")));
  return f;
}

std::string with(const std::string& from, const std::string& to) {
  std::string text = sample().to_json();
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return text.replace(at, from.size(), to);
}

TEST(HostileLineage, DeepNestingIsRefusedBeforeParsing) {
  const size_t depth = 100000;  // would exhaust a recursive parser's stack
  const std::string deep = std::string(depth, '[') + std::string(depth, ']');
  auto f = refused(deep);
  EXPECT_EQ(f.kind, Error::Kind::kInvalid);
  EXPECT_THAT(f.message, HasSubstr("nested deeper than 64 levels"));
  f = refused("{\"kind\": " + std::string(65, '[') + std::string(65, ']') + "}");
  EXPECT_THAT(f.message, HasSubstr("deeper than 64"));
  // Brackets inside strings are text, not nesting.
  Lineage l = sample();
  l.sources[0].relations[0].text = std::string(1000, '[');
  EXPECT_EQ(parse_lineage(l.to_json()).sources[0].relations[0].text.size(), 1000u);
}

TEST(HostileLineage, NotJsonOrNotAnObject) {
  EXPECT_THAT(refused("{\"kind\": ").message, HasSubstr("line 1"));
  EXPECT_THAT(refused("[1]").message, HasSubstr("lineage $ is an array, not an object"));
  EXPECT_EQ(refused("").kind, Error::Kind::kInvalid);
  EXPECT_THAT(refused(R"({"kind": "a", "kind": "b"})").message, HasSubstr("appears twice"));
}

TEST(HostileLineage, WrongTypesNameTheJsonPath) {
  EXPECT_THAT(refused(with(R"("sources":[)", R"("sources":4294967295,"x":[)")).message,
              HasSubstr("$.sources is an integer, not an array"));
  EXPECT_THAT(refused(with(R"("table":"toy@1")", R"("table":7)")).message,
              HasSubstr("$.sources[0].table is an integer, not a string"));
  EXPECT_THAT(refused(with(R"("text":"[]")", R"("text":null)")).message,
              HasSubstr("$.sources[1].relations[1].text is a null, not a string"));
  EXPECT_THAT(refused(with(R"("fuse":"hull")", R"("fuse":"melt")")).message,
              HasSubstr("$.options.fuse names no known option"));
  EXPECT_THAT(refused(with(R"("default":-2.5)", R"("default":"0")")).message,
              HasSubstr("$.options.default is a string, not a number"));
  EXPECT_THAT(refused(with(R"("target_schema":"toy@2",)", "")).message,
              HasSubstr("$ has no \"target_schema\""));
  EXPECT_THAT(refused(with(R"("kind":"migration")", R"("kind":["migration"])")).message,
              HasSubstr("$.kind is an array, not a string"));
}

TEST(HostileLineage, CountsAreRangeChecked) {
  EXPECT_THAT(refused(with(R"("pairs":16)", R"("pairs":1e8)")).message,
              HasSubstr("$.stats.pairs is a fractional number, not a count"));
  EXPECT_THAT(refused(with(R"("pairs":16)", R"("pairs":-1)")).message,
              HasSubstr("$.stats.pairs is an integer, not a count"));
  EXPECT_THAT(refused(with(R"("pairs":16)", R"("pairs":1e400)")).message,
              HasSubstr("out of the float64 range"));
  EXPECT_THAT(refused(with(R"("covered":12)", R"("covered":17)")).message,
              HasSubstr("$.stats.covered is 17, more than 16"));
  EXPECT_THAT(refused(with(R"("covered_by_source":[12,8])", R"("covered_by_source":[12])")).message,
              HasSubstr("$.stats.covered_by_source has 1 entries for 2 sources"));
  EXPECT_THAT(refused(with(R"("format_version":1)", R"("format_version":4294967296)")).message,
              HasSubstr("$.format_version is 4294967296"));
  const auto newer = refused(with(R"("format_version":1)", R"("format_version":2)"));
  EXPECT_EQ(newer.kind, Error::Kind::kUnsupported);
  EXPECT_THAT(newer.message, HasSubstr("newer"));
  // Many sources: refused by count, not allocated per a number in the text.
  std::string many = R"({"format_version":1,"kind":"migration","target_schema":"t","sources":[)";
  for (int i = 0; i < 5000; ++i) many += (i ? ",{}" : "{}");
  many += "]}";
  EXPECT_THAT(refused(many).message, HasSubstr("$.sources has 5000 entries, more than the 4096"));
}

}  // namespace
}  // namespace qmigrate
