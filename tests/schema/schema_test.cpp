#include "qmigrate/schema.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <rapidcheck/gtest.h>

#include "qmigrate/error.h"

namespace qmigrate {
namespace {

using ::testing::HasSubstr;

const char* kCrossroad2 = R"({
  "name": "crossroad", "version": 2, "description": "camera",
  "state": [
    {"name": "occ_v", "type": "int", "min": 0, "max": 1023, "doc": "bits"},
    {"name": "occ_h", "type": "int", "min": 0, "max": 1023},
    {"name": "green", "type": "enum", "values": ["V", "H"]}
  ],
  "action": [{"name": "act", "type": "enum", "values": ["C", "N"]}]
})";

std::string error_of(const std::string& text) {
  try {
    Schema::from_json(text, "s.json");
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
    return e.what();
  }
  return "no error";
}

TEST(Schema, LoadsTheSpecExample) {
  const Schema s = Schema::from_json(kCrossroad2, "s.json");
  EXPECT_EQ(s.id(), "crossroad@2");
  EXPECT_EQ(s.state_count(), 1024u * 1024u * 2u);
  EXPECT_EQ(s.action_count(), 2u);
  EXPECT_EQ(s.pair_count(), 4194304u);
  EXPECT_EQ(s.state_feature_count(), 3u);
  EXPECT_EQ(s.action_feature_count(), 1u);
  EXPECT_EQ(*s.find("green"), 2u);
  EXPECT_FALSE(s.find("nope"));
  EXPECT_EQ(s.features()[0].doc, "bits");
}

TEST(Schema, FirstFeatureIsMostSignificant) {
  const Schema s = Schema::from_json(kCrossroad2, "s.json");
  // state (occ_v=3, occ_h=5, green=H) = (3 * 1024 + 5) * 2 + 1
  const std::vector<uint64_t> state{3, 5, 1};
  EXPECT_EQ(s.encode_state(state), (3u * 1024 + 5) * 2 + 1);
  const std::vector<uint64_t> pair{3, 5, 1, 1};
  EXPECT_EQ(s.encode_pair(pair), ((3u * 1024 + 5) * 2 + 1) * 2 + 1);
  EXPECT_EQ(s.pair_stride(3), 1u);
  EXPECT_EQ(s.pair_stride(2), 2u);
  EXPECT_EQ(s.pair_stride(0), 1024u * 2 * 2);
}

TEST(Schema, IntDigitsAreOffsetFromMin) {
  const Schema s = Schema::from_json(R"({"name":"t","version":1,
    "state":[{"name":"x","type":"int","min":-2,"max":2}],
    "action":[{"name":"a","type":"int","min":10,"max":11}]})",
                                     "t.json");
  EXPECT_EQ(s.features()[0].digit_of("-2"), 0u);
  EXPECT_EQ(s.features()[0].digit_of("2"), 4u);
  EXPECT_FALSE(s.features()[0].digit_of("3"));
  EXPECT_FALSE(s.features()[0].digit_of("1x"));
  EXPECT_FALSE(s.features()[0].digit_of(""));
  EXPECT_EQ(s.features()[1].value_text(1), "11");
  EXPECT_EQ(s.features()[0].value_of(0), -2);
  EXPECT_EQ(s.parse_assignment("x=1,a=10", true, "--pair"), (std::vector<uint64_t>{3, 0}));
  EXPECT_EQ(s.format_pair(s.encode_pair(std::vector<uint64_t>{3, 1})), "x=1,a=11");
}

TEST(Schema, ParseAssignmentErrors) {
  const Schema s = Schema::from_json(kCrossroad2, "s.json");
  EXPECT_EQ(s.parse_assignment("occ_v=3,occ_h=0,green=V", false, "--state"),
            (std::vector<uint64_t>{3, 0, 0}));
  EXPECT_EQ(s.parse_assignment("green=H, occ_h=0 ,occ_v=3,act=N", true, "--pair"),
            (std::vector<uint64_t>{3, 0, 1, 1}));
  auto message = [&](const char* text, bool actions) {
    try {
      s.parse_assignment(text, actions, "--pair");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_THAT(message("occ_v=3,occ_h=0", true), HasSubstr("'green' is missing"));
  EXPECT_THAT(message("occ_v=3,occ_v=3,occ_h=0,green=V,act=C", true), HasSubstr("given twice"));
  EXPECT_THAT(message("occ_v=1024,occ_h=0,green=V,act=C", true), HasSubstr("0..1023"));
  EXPECT_THAT(message("occ_v=1,occ_h=0,green=X,act=C", true),
              HasSubstr("'X' is not a value of 'green'"));
  EXPECT_THAT(message("speed=1", true), HasSubstr("unknown feature 'speed'"));
  EXPECT_THAT(message("occ_v=1,occ_h=0,green=V,act=C", false), HasSubstr("action feature"));
  EXPECT_THAT(message("occ_v", true), HasSubstr("name=value"));
}

TEST(Schema, ReportsErrorsWithTheJsonPath) {
  EXPECT_THAT(error_of("{"), HasSubstr("s.json: line 1, column 1: syntax error"));
  EXPECT_THAT(error_of("[]"), HasSubstr("s.json: $: expected an object"));
  EXPECT_THAT(error_of(R"({"name":"x","version":1,"state":[],"action":[]})"),
              HasSubstr("$.state: must not be empty"));
  EXPECT_THAT(error_of(R"({"name":"X","version":1})"),
              HasSubstr("$.name: 'X' is not a valid name"));
  EXPECT_THAT(error_of(R"({"name":"x","version":0})"), HasSubstr("$.version: version must be"));
  EXPECT_THAT(error_of(R"({"name":"x","version":"1"})"),
              HasSubstr("$.version: expected an integer, found a string"));
  EXPECT_THAT(error_of(R"({"name":"x","version":1.5})"),
              HasSubstr("$.version: expected an integer, found a number"));
  EXPECT_THAT(error_of(R"({"name":"x","version":1,"colour":1})"),
              HasSubstr("$: unknown key 'colour'"));
  EXPECT_THAT(error_of(R"({"name":"x","version":1,"action":[]})"),
              HasSubstr("missing key 'state'"));
  const std::string head =
      R"({"name":"x","version":1,"action":[{"name":"a","type":"enum","values":["u"]}],"state":[)";
  EXPECT_THAT(error_of(head + R"({"name":"v","type":"int","min":3,"max":2}]})"),
              HasSubstr("$.state[0]: empty domain: min 3 > max 2"));
  EXPECT_THAT(error_of(head + R"({"name":"v","type":"enum","values":[]}]})"),
              HasSubstr("$.state[0].values: empty domain"));
  EXPECT_THAT(error_of(head + R"({"name":"v","type":"enum","values":["p","p"]}]})"),
              HasSubstr("$.state[0].values[1]: duplicate enum value 'p'"));
  EXPECT_THAT(error_of(head + R"({"name":"a","type":"int","min":0,"max":1}]})"),
              HasSubstr("$.action[0].name: duplicate feature name 'a'"));
  EXPECT_THAT(error_of(head + R"({"name":"1v","type":"int","min":0,"max":1}]})"),
              HasSubstr("$.state[0].name: '1v' is not an identifier"));
  EXPECT_THAT(error_of(head + R"({"name":"v","type":"float"}]})"),
              HasSubstr("$.state[0].type: unknown feature type 'float'"));
  EXPECT_THAT(error_of(head + R"({"name":"v","type":"int","min":0,"max":1,"values":[]}]})"),
              HasSubstr("$.state[0]: unknown key 'values'"));
  EXPECT_THAT(error_of(head + R"({"name":"v","type":"int","min":0}]})"),
              HasSubstr("$.state[0]: missing key 'max'"));
  EXPECT_THAT(
      error_of(
          head +
          R"({"name":"v","type":"int","min":-9223372036854775808,"max":9223372036854775807}]})"),
      HasSubstr("exceeds the supported"));
  EXPECT_THAT(
      error_of(
          head +
          R"({"name":"v","type":"int","min":0,"max":99999},{"name":"w","type":"int","min":0,"max":99999}]})"),
      HasSubstr("$: 10000000000 states x 1 actions = 10000000000 pairs exceeds the supported "
                "268435456 pairs"));
  EXPECT_THAT(error_of(head + R"("v"]})"),
              HasSubstr("$.state[0]: expected an object, found a string"));
}

// The limit: 2^28 pairs load; one more state row is refused with the actual pair count.
TEST(Schema, LimitIsTwoToThe28PairsAndItsErrorGivesThePairCount) {
  const auto schema_with = [](int states) {
    return R"({"name":"x","version":1,"state":[{"name":"s","type":"int","min":0,"max":)" +
           std::to_string(states - 1) +
           R"(}],"action":[{"name":"a","type":"int","min":0,"max":16383}]})";
  };
  EXPECT_EQ(Schema::from_json(schema_with(16384), "x.json").pair_count(), uint64_t{1} << 28);
  EXPECT_THAT(error_of(schema_with(16385)),
              HasSubstr("s.json: $: 16385 states x 16384 actions = 268451840 pairs exceeds the "
                        "supported 268435456 pairs"));
}

TEST(Schema, LoadFileNamesTheFile) {
  try {
    Schema::load_file("/nonexistent/dir/s.json");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kNotFound);
    EXPECT_THAT(e.what(), HasSubstr("/nonexistent/dir/s.json"));
  }
  const Schema s = Schema::load_file(QMIGRATE_SOURCE_DIR "/schemas/crossroad-1.json");
  EXPECT_EQ(s.id(), "crossroad@1");
  EXPECT_EQ(s.pair_count(), 6u * 6 * 2 * 3);
}

TEST(Schema, CanonicalJsonRoundTrips) {
  const Schema s = Schema::from_json(kCrossroad2, "s.json");
  const Schema again = Schema::from_json(s.to_json(), "again");
  EXPECT_EQ(s, again);
  EXPECT_EQ(again.description(), "camera");
  EXPECT_EQ(again.to_json(), s.to_json());
}

// Random small schemas: encode and decode are inverse, and the flat pair index is
// state * |A| + action (docs/reference.md, "Feature schemas").
RC_GTEST_PROP(SchemaProperty, EncodingIsABijection, ()) {
  const auto state_sizes =
      *rc::gen::container<std::vector<int>>(*rc::gen::inRange(1, 4), rc::gen::inRange(1, 6));
  const auto action_sizes =
      *rc::gen::container<std::vector<int>>(*rc::gen::inRange(1, 3), rc::gen::inRange(1, 5));
  std::string text = R"({"name":"p","version":1,"state":[)";
  auto feature = [](const std::string& name, int size, bool as_enum) {
    if (!as_enum)
      return R"({"name":")" + name + R"(","type":"int","min":-1,"max":)" +
             std::to_string(size - 2) + "}";
    std::string values;
    for (int v = 0; v < size; ++v)
      values += (v ? ",\"" : "\"") + std::string(1, char('a' + v)) + "\"";
    return R"({"name":")" + name + R"(","type":"enum","values":[)" + values + "]}";
  };
  for (size_t i = 0; i < state_sizes.size(); ++i)
    text += (i ? "," : "") + feature("s" + std::to_string(i), state_sizes[i], i % 2 == 1);
  text += R"(],"action":[)";
  for (size_t i = 0; i < action_sizes.size(); ++i)
    text += (i ? "," : "") + feature("a" + std::to_string(i), action_sizes[i], i % 2 == 0);
  text += "]}";
  const Schema s = Schema::from_json(text, "gen");
  std::vector<uint64_t> digits(s.features().size());
  for (uint64_t pair = 0; pair < s.pair_count(); ++pair) {
    s.decode_pair(pair, digits);
    RC_ASSERT(s.encode_pair(digits) == pair);
    const std::span<const uint64_t> all(digits);
    const uint64_t state = s.encode_state(all.first(s.state_feature_count()));
    const uint64_t action = s.encode_action(all.subspan(s.state_feature_count()));
    RC_ASSERT(state * s.action_count() + action == pair);
    RC_ASSERT(s.parse_assignment(s.format_pair(pair), true, "gen") == digits);
  }
}

}  // namespace
}  // namespace qmigrate
