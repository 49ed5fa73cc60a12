// Loading relation files (docs/reference.md, "Relations"): the checks of the JSON document, the
// rule kinds and their meaning through Relation::accepts, error messages, read_header.
#include "qmigrate/relation.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "qmigrate/error.h"
#include "qmigrate/schema.h"

namespace qmigrate {
namespace {

using ::testing::HasSubstr;

const char* kSourceJson = R"({
  "name": "s", "version": 1,
  "state": [
    {"name": "a", "type": "int", "min": 0, "max": 3},
    {"name": "b", "type": "int", "min": -2, "max": 2},
    {"name": "c", "type": "enum", "values": ["X", "Y", "Z"]}
  ],
  "action": [{"name": "m", "type": "enum", "values": ["L", "R"]}]
})";

const char* kTargetJson = R"({
  "name": "d", "version": 2,
  "state": [
    {"name": "p", "type": "int", "min": 0, "max": 7},
    {"name": "q", "type": "enum", "values": ["Y", "X", "W"]}
  ],
  "action": [
    {"name": "n", "type": "enum", "values": ["R", "L", "S"]},
    {"name": "r", "type": "int", "min": 1, "max": 4}
  ]
})";

class RelationTest : public ::testing::Test {
 protected:
  RelationTest()
      : source_(Schema::from_json(kSourceJson, "s.json")),
        target_(Schema::from_json(kTargetJson, "d.json")) {}

  // A relation from s@1 to d@2 with these rules (JSON array text).
  Relation load(const std::string& rules) {
    return Relation::from_json(R"({"from": "s@1", "to": "d@2", "rules": )" + rules + "}", "m.json",
                               source_, target_);
  }

  std::string load_error(const std::string& document) {
    try {
      Relation::from_json(document, "m.json", source_, target_);
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
      return e.what();
    }
    ADD_FAILURE() << "no error for " << document;
    return "";
  }
  std::string rules_error(const std::string& rules) {
    return load_error(R"({"from": "s@1", "to": "d@2", "rules": )" + rules + "}");
  }

  // Digits of every feature, by name.
  std::vector<uint64_t> src(uint64_t a, uint64_t b, uint64_t c, uint64_t m) { return {a, b, c, m}; }
  std::vector<uint64_t> dst(uint64_t p, uint64_t q, uint64_t n, uint64_t r) { return {p, q, n, r}; }

  Schema source_;
  Schema target_;
};

const std::string kValidRules =
    R"([{"old": "a", "same": "p"}, {"old": ["c", "b"], "where": "old.b < 0 || old.c == new.q"},
        {"old": "m", "any": true}])";

TEST_F(RelationTest, LoadsRulesWithTheirFeatures) {
  Relation rel = Relation::from_json(
      R"({"from": "s@1", "to": "d@2", "description": "test", "rules": )" + kValidRules + "}",
      "m.json", source_, target_);
  EXPECT_EQ(rel.from_id(), "s@1");
  EXPECT_EQ(rel.to_id(), "d@2");
  EXPECT_EQ(rel.description(), "test");
  EXPECT_EQ(rel.origin(), "m.json");
  EXPECT_THAT(rel.text(), HasSubstr("\"description\": \"test\""));
  ASSERT_EQ(rel.rule_count(), 3u);
  EXPECT_EQ(rel.rule_kind(0), Relation::RuleKind::kSame);
  EXPECT_EQ(rel.rule_kind(1), Relation::RuleKind::kWhere);
  EXPECT_EQ(rel.rule_kind(2), Relation::RuleKind::kAny);
  EXPECT_EQ(rel.rule_old_features(0), (std::vector<size_t>{0}));
  EXPECT_EQ(rel.rule_new_features(0), (std::vector<size_t>{0}));
  EXPECT_EQ(rel.rule_old_features(1), (std::vector<size_t>{1, 2}));  // ascending
  EXPECT_EQ(rel.rule_new_features(1), (std::vector<size_t>{1}));
  EXPECT_EQ(rel.rule_old_features(2), (std::vector<size_t>{3}));
  EXPECT_TRUE(rel.rule_new_features(2).empty());
  EXPECT_EQ(rel.rule_label(1), "rules[1] (old: b, c)");
  EXPECT_EQ(rel.rule_label(2), "rules[2] (old: m)");
}

TEST_F(RelationTest, SameMatchesIntsByNumber) {
  // old b in -2..2 is the same as new r in 1..4: r=1 -> b=1, r=2 -> b=2, r=3,4 -> nothing.
  Relation rel = load(R"([{"old": "b", "same": "r"}, {"old": ["a", "c", "m"], "any": true}])");
  for (uint64_t r = 0; r < 4; ++r) {
    for (uint64_t b = 0; b < 5; ++b) {
      const bool expected = (r == 0 && b == 3) || (r == 1 && b == 4);
      EXPECT_EQ(rel.accepts(0, dst(0, 0, 0, r), src(0, b, 0, 0)), expected) << r << " " << b;
    }
  }
}

TEST_F(RelationTest, SameMatchesEnumsByName) {
  // old c (X, Y, Z) same new q (Y, X, W); W has no equal old value.
  Relation rel = load(R"([{"old": ["c"], "same": "q"}, {"old": ["a", "b", "m"], "any": true}])");
  EXPECT_TRUE(rel.accepts(0, dst(0, 0, 0, 0), src(0, 0, 1, 0)));   // Y == Y
  EXPECT_FALSE(rel.accepts(0, dst(0, 0, 0, 0), src(0, 0, 0, 0)));  // Y != X
  EXPECT_TRUE(rel.accepts(0, dst(0, 1, 0, 0), src(0, 0, 0, 0)));   // X == X
  for (uint64_t c = 0; c < 3; ++c) EXPECT_FALSE(rel.accepts(0, dst(0, 2, 0, 0), src(0, 0, c, 0)));
}

TEST_F(RelationTest, AnyAcceptsEverything) {
  Relation rel = load(R"([{"old": ["a", "b", "c", "m"], "any": true}])");
  EXPECT_TRUE(rel.accepts(0, dst(7, 2, 2, 3), src(3, 4, 2, 1)));
  EXPECT_TRUE(rel.accepts(0, dst(0, 0, 0, 0), src(0, 0, 0, 0)));
}

TEST_F(RelationTest, JointWhereRuleSeesItsOldFeaturesAndNewOnes) {
  Relation rel = load(
      R"([{"old": ["a", "b"], "where": "old.a + old.b == new.p - 2"},
          {"old": "c", "where": "old.c == new.q"},
          {"old": "m", "where": "new.n == 'S' || old.m == new.n"}])");
  // a=3 (digit 3), b=-1 (digit 1): 2 == p - 2 -> p = 4.
  EXPECT_TRUE(rel.accepts(0, dst(4, 0, 0, 0), src(3, 1, 0, 0)));
  EXPECT_FALSE(rel.accepts(0, dst(5, 0, 0, 0), src(3, 1, 0, 0)));
  EXPECT_TRUE(rel.accepts(1, dst(0, 1, 0, 0), src(0, 0, 0, 0)));  // X == X
  EXPECT_FALSE(rel.accepts(1, dst(0, 2, 0, 0), src(0, 0, 0, 0)));
  EXPECT_TRUE(rel.accepts(2, dst(0, 0, 2, 0), src(0, 0, 0, 0)));  // new.n == 'S'
  EXPECT_TRUE(rel.accepts(2, dst(0, 0, 0, 0), src(0, 0, 0, 1)));  // R == R
  EXPECT_FALSE(rel.accepts(2, dst(0, 0, 0, 0), src(0, 0, 0, 0)));
  EXPECT_EQ(rel.rule_new_features(2), (std::vector<size_t>{2}));
}

TEST_F(RelationTest, EvaluationErrorNamesTheRuleColumnAndValues) {
  Relation rel =
      load(R"([{"old": ["a", "b", "c", "m"], "where": "new.p / old.a == 1 && old.c == new.q"}])");
  try {
    rel.accepts(0, dst(5, 1, 0, 2), src(0, 1, 2, 1));
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kEvaluation);
    EXPECT_EQ(std::string(e.what()),
              "m.json: rules[0] \"where\", column 7: division by zero in 5 / 0, with old.a=0, "
              "old.b=-1, old.c=Z, old.m=R, new.p=5, new.q=X");
  }
  EXPECT_TRUE(rel.accepts(0, dst(3, 1, 0, 2), src(3, 1, 0, 1)));  // 3 / 3 == 1, X == X
  EXPECT_FALSE(rel.accepts(0, dst(3, 1, 0, 2), src(3, 1, 1, 1)));
}

TEST_F(RelationTest, PredicateErrorsNameFileRuleAndColumn) {
  EXPECT_EQ(rules_error(R"([{"old": ["a", "b", "c"], "any": true},
                            {"old": "m", "where": "lowbit(new.p) == 1"}])"),
            "m.json: rules[1] \"where\", column 1: unknown function 'lowbit' (known: abs, min, "
            "max, popcount, bit, lowest_bit, highest_bit)");
  EXPECT_THAT(rules_error(R"([{"old": ["a", "b", "c"], "any": true},
                              {"old": "m", "where": "old.m == 'L' && old.a == 1"}])"),
              HasSubstr("m.json: rules[1] \"where\", column 17: old.a belongs to another rule "
                        "(rules[0])"));
  EXPECT_THAT(
      rules_error(R"([{"old": ["a", "b", "c"], "any": true},
                              {"old": "m", "where": "old.m == 'L' && new.m == 'L'"}])"),
      HasSubstr("rules[1] \"where\", column 17: unknown feature 'm' in the target schema d@2"));
  EXPECT_THAT(rules_error(R"([{"old": ["a", "b", "c"], "any": true},
                              {"old": "m", "where": "old.m == 'Q'"}])"),
              HasSubstr("rules[1] \"where\", column 10: 'Q' is not a value of old.m (L, R)"));
  EXPECT_THAT(rules_error(R"([{"old": ["a", "b", "c", "m"], "where": "new.p + 1"}])"),
              HasSubstr("rules[0] \"where\", column 1: a \"where\" predicate must be boolean"));
}

TEST_F(RelationTest, FromAndToMustMatchTheSchemas) {
  EXPECT_EQ(load_error(R"({"from": "s@2", "to": "d@2", "rules": )" + kValidRules + "}"),
            "m.json: $.from: the relation is from s@2 but the source schema is s@1");
  EXPECT_EQ(load_error(R"({"from": "s@1", "to": "e@2", "rules": )" + kValidRules + "}"),
            "m.json: $.to: the relation is to e@2 but the target schema is d@2");
  EXPECT_THAT(load_error(R"({"from": "s", "to": "d@2", "rules": )" + kValidRules + "}"),
              HasSubstr("$.from: expected \"name@version\""));
  EXPECT_THAT(load_error(R"({"from": 1, "to": "d@2", "rules": )" + kValidRules + "}"),
              HasSubstr("$.from: expected a string"));
  EXPECT_THAT(load_error(R"({"to": "d@2", "rules": )" + kValidRules + "}"),
              HasSubstr("$: missing key \"from\""));
  EXPECT_THAT(load_error(R"({"from": "s@1", "rules": )" + kValidRules + "}"),
              HasSubstr("$: missing key \"to\""));
}

TEST_F(RelationTest, DocumentShapeErrors) {
  EXPECT_THAT(load_error("[]"), HasSubstr("m.json: $: expected a JSON object"));
  EXPECT_THAT(load_error("{"), HasSubstr("m.json: line 1, column 1: syntax error"));
  EXPECT_THAT(
      load_error(R"({"from": "s@1", "to": "d@2", "rules": )" + kValidRules + R"(, "comment": 1})"),
      HasSubstr("m.json: $: unknown key \"comment\""));
  EXPECT_THAT(
      load_error(R"({"from": "s@1", "from": "s@1", "to": "d@2", "rules": )" + kValidRules + "}"),
      HasSubstr("key \"from\" appears twice"));
  EXPECT_THAT(
      load_error(R"({"from": "s@1", "to": "d@2", "description": 3, "rules": )" + kValidRules + "}"),
      HasSubstr("$.description: expected a string"));
  EXPECT_THAT(load_error(R"({"from": "s@1", "to": "d@2"})"), HasSubstr("$: missing key \"rules\""));
  EXPECT_THAT(rules_error("[]"), HasSubstr("$.rules: expected a non-empty array of rules"));
  EXPECT_THAT(rules_error("{}"), HasSubstr("$.rules: expected a non-empty array of rules"));
  EXPECT_THAT(rules_error("[3]"), HasSubstr("$.rules[0]: expected a rule object"));
}

TEST_F(RelationTest, RuleShapeErrors) {
  const std::string rest = R"({"old": ["b", "c", "m"], "any": true})";
  auto with = [&](const std::string& rule) { return rules_error("[" + rule + ", " + rest + "]"); };
  EXPECT_THAT(with(R"({"old": "a", "sme": "p"})"),
              HasSubstr("m.json: $.rules[0]: unknown key \"sme\" (expected old, same, any, where, "
                        "table or doc)"));
  EXPECT_THAT(with(R"({"same": "p"})"), HasSubstr("$.rules[0]: missing key \"old\""));
  EXPECT_THAT(with(R"({"old": [], "same": "p"})"),
              HasSubstr("$.rules[0].old: expected a source feature name or a non-empty list"));
  EXPECT_THAT(with(R"({"old": 1, "same": "p"})"), HasSubstr("$.rules[0].old: expected"));
  EXPECT_THAT(with(R"({"old": ["a", 2], "any": true})"),
              HasSubstr("$.rules[0].old[1]: expected a feature name"));
  EXPECT_THAT(with(R"({"old": "zz", "any": true})"),
              HasSubstr("$.rules[0].old: 'zz' is not a feature of the source schema s@1"));
  EXPECT_THAT(
      with(R"({"old": "a"})"),
      HasSubstr("$.rules[0]: a rule needs one of \"same\", \"any\", \"where\" or \"table\""));
  EXPECT_THAT(
      with(R"({"old": "a", "same": "p", "where": "true"})"),
      HasSubstr("$.rules[0]: a rule has exactly one of \"same\", \"any\", \"where\" or \"table\""));
  EXPECT_THAT(with(R"({"old": "a", "any": false})"), HasSubstr("$.rules[0].any: expected true"));
  EXPECT_THAT(with(R"({"old": "a", "any": 1})"), HasSubstr("$.rules[0].any: expected true"));
  EXPECT_THAT(with(R"({"old": "a", "same": 1})"),
              HasSubstr("$.rules[0].same: expected a target feature name"));
  EXPECT_THAT(with(R"({"old": "a", "same": "zz"})"),
              HasSubstr("$.rules[0].same: 'zz' is not a feature of the target schema d@2"));
  EXPECT_THAT(with(R"({"old": "a", "where": true})"),
              HasSubstr("$.rules[0].where: expected a predicate string"));
  EXPECT_THAT(with(R"({"old": "a", "same": "q"})"),
              HasSubstr("$.rules[0]: \"same\" relates int feature 'a' to enum feature 'q'"));
  EXPECT_THAT(rules_error(R"([{"old": "c", "same": "p"}, {"old": ["a", "b", "m"], "any": true}])"),
              HasSubstr("$.rules[0]: \"same\" relates enum feature 'c' to int feature 'p'"));
  EXPECT_THAT(
      rules_error(R"([{"old": ["a", "b"], "same": "p"}, {"old": ["c", "m"], "any": true}])"),
      HasSubstr("$.rules[0]: a \"same\" rule relates exactly one old feature, this one has 2"));
}

TEST_F(RelationTest, EverySourceFeatureInExactlyOneRule) {
  EXPECT_EQ(rules_error(R"([{"old": ["a", "b"], "any": true}, {"old": "a", "same": "p"}])"),
            "m.json: $.rules[1].old: source feature 'a' is already related by rules[0]");
  EXPECT_EQ(rules_error(R"([{"old": ["a", "b", "a"], "any": true}])"),
            "m.json: $.rules[0].old: source feature 'a' is listed twice");
  EXPECT_EQ(rules_error(R"([{"old": ["a", "b", "c"], "any": true}])"),
            "m.json: $.rules: source feature 'm' is in no rule's \"old\"");
  EXPECT_EQ(rules_error(R"([{"old": ["b", "m"], "any": true}])"),
            "m.json: $.rules: source features 'a', 'c' are in no rule's \"old\"");
}

class TempFile {
 public:
  explicit TempFile(const std::string& text) {
    path_ = std::filesystem::temp_directory_path() /
            ("qmigrate-relation-test-" +
             std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "-" +
             ::testing::UnitTest::GetInstance()->current_test_info()->name() + ".json");
    std::ofstream(path_) << text;
  }
  ~TempFile() { std::filesystem::remove(path_); }
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

TEST_F(RelationTest, ReadHeaderReadsOnlyTheIdentity) {
  // The rules are not looked at: discovery must not need the schemas.
  TempFile file(R"({"from": "a@1", "to": "b@3", "description": "x", "rules": "not checked"})");
  RelationHeader h = Relation::read_header(file.path());
  EXPECT_EQ(h.from, "a@1");
  EXPECT_EQ(h.to, "b@3");
  EXPECT_EQ(h.description, "x");
  TempFile no_description(R"({"from": "a@1", "to": "b@3"})");
  EXPECT_EQ(Relation::read_header(no_description.path()).description, "");
}

TEST_F(RelationTest, ReadHeaderErrorsNameTheFile) {
  TempFile bad(R"({"from": "a@1"})");
  try {
    Relation::read_header(bad.path());
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
    EXPECT_EQ(std::string(e.what()), bad.path().string() + ": $: missing key \"to\"");
  }
  try {
    Relation::read_header("/nonexistent/dir/m.json");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kNotFound);
    EXPECT_THAT(e.what(), HasSubstr("/nonexistent/dir/m.json"));
  }
}

TEST_F(RelationTest, LoadFileUsesThePathAsOrigin) {
  TempFile file(R"({"from": "s@1", "to": "d@2", "rules": [{"old": ["a", "b", "c", "m"],
                    "where": "1 / 0 == 0"}]})");
  Relation rel = Relation::load_file(file.path(), source_, target_);
  EXPECT_EQ(rel.origin(), file.path().string());
  try {
    rel.accepts(0, dst(0, 0, 0, 0), src(0, 0, 0, 0));
    FAIL();
  } catch (const Error& e) {
    EXPECT_THAT(e.what(), HasSubstr(file.path().string() + ": rules[0] \"where\", column 3"));
  }
}

// The bundled crossroad example (migrations/crossroad-1-to-2.json).
class CrossroadTest : public ::testing::Test {
 protected:
  CrossroadTest()
      : v1_(Schema::load_file(QMIGRATE_SOURCE_DIR "/schemas/crossroad-1.json")),
        v2_(Schema::load_file(QMIGRATE_SOURCE_DIR "/schemas/crossroad-2.json")),
        rel_(Relation::load_file(QMIGRATE_SOURCE_DIR "/migrations/crossroad-1-to-2.json", v1_,
                                 v2_)) {}
  Schema v1_, v2_;
  Relation rel_;
};

TEST_F(CrossroadTest, RulesMeanWhatTheExampleSays) {
  using D = std::vector<uint64_t>;
  ASSERT_EQ(rel_.rule_count(), 4u);
  // old: dist_v, dist_h, green, cmd (GV, GH, N); new: occ_v, occ_h, green, act (C, N).
  // dist_v is the first car among the first five squares: lowest_bit(occ_v & 31).
  EXPECT_TRUE(rel_.accepts(1, D{0b01100, 0, 0, 0}, D{3, 0, 0, 0}));
  EXPECT_FALSE(rel_.accepts(1, D{0b01100, 0, 0, 0}, D{4, 0, 0, 0}));
  EXPECT_TRUE(rel_.accepts(1, D{0b1111100000, 0, 0, 0}, D{0, 0, 0, 0}));  // none within 5
  // act=C with green=V means "switch to H": old command GH.
  EXPECT_TRUE(rel_.accepts(3, D{0, 0, 0, 0}, D{0, 0, 0, 1}));
  EXPECT_FALSE(rel_.accepts(3, D{0, 0, 0, 0}, D{0, 0, 0, 0}));
  EXPECT_FALSE(rel_.accepts(3, D{0, 0, 0, 0}, D{0, 0, 0, 2}));
  // act=N with green=H: N, or GH (already green).
  EXPECT_TRUE(rel_.accepts(3, D{0, 0, 1, 1}, D{0, 0, 0, 2}));
  EXPECT_TRUE(rel_.accepts(3, D{0, 0, 1, 1}, D{0, 0, 0, 1}));
  EXPECT_FALSE(rel_.accepts(3, D{0, 0, 1, 1}, D{0, 0, 0, 0}));
  EXPECT_EQ(rel_.rule_new_features(3), (std::vector<size_t>{2, 3}));
}

}  // namespace
}  // namespace qmigrate
