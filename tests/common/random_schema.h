// Random small schemas and relations for the property tests (rapidcheck generators: call them
// inside a property). Feature i of a schema is named <prefix><i>; the relations name them so.
#pragma once

#include <rapidcheck.h>

#include <algorithm>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "qmigrate/schema.h"

namespace qmigrate::testing_common {

// rc::gen::inRange at full size: the whole range from the first case on (inRange starts small),
// so that larger schemas and several-feature rules are frequent.
template <class T>
rc::Gen<T> any_in(T min, T max) {
  return rc::gen::resize(100, rc::gen::inRange<T>(min, max));
}

struct RandomFeature {
  bool is_enum = false;
  int64_t min = 0;                  // int: the smallest value
  int64_t size = 1;                 // int: how many values
  std::vector<std::string> values;  // enum: the values in order
};

// `count` random features: an enum of one to three of A, B, C in a random order (mostly two or
// more), or an int of 1 to `max_size` values (mostly two or more) from -2..2 on.
inline std::vector<RandomFeature> gen_features(size_t count, int64_t max_size = 4) {
  std::vector<RandomFeature> out;
  for (size_t i = 0; i < count; ++i) {
    RandomFeature f;
    f.is_enum = *rc::gen::arbitrary<bool>();
    if (f.is_enum) {
      std::vector<std::string> pool = {"A", "B", "C"};
      std::shuffle(pool.begin(), pool.end(), std::mt19937(*rc::gen::arbitrary<uint32_t>()));
      const auto picks = *rc::gen::container<std::vector<bool>>(3, rc::gen::arbitrary<bool>());
      for (size_t k = 0; k < pool.size(); ++k)
        if (picks[k]) f.values.push_back(pool[k]);
      if (f.values.size() < 2 && *any_in(0, 4) > 0) f.values = {pool[0], pool[2]};
      if (f.values.empty()) f.values.push_back(*rc::gen::elementOf(pool));
      f.size = int64_t(f.values.size());
    } else {
      f.min = *any_in<int64_t>(-2, 3);
      f.size = *rc::gen::weightedOneOf<int64_t>(
          {{1, rc::gen::just<int64_t>(1)}, {4, any_in<int64_t>(2, max_size + 1)}});
    }
    out.push_back(f);
  }
  return out;
}

// The schema document of `features` (the first `state_count` the state, the rest the action).
inline std::string schema_json(const std::string& name, const std::string& prefix,
                               const std::vector<RandomFeature>& features, size_t state_count) {
  nlohmann::json doc = {{"name", name},
                        {"version", 1},
                        {"state", nlohmann::json::array()},
                        {"action", nlohmann::json::array()}};
  for (size_t i = 0; i < features.size(); ++i) {
    const RandomFeature& f = features[i];
    nlohmann::json j = {{"name", prefix + std::to_string(i)}};
    if (f.is_enum) {
      j["type"] = "enum";
      j["values"] = f.values;
    } else {
      j["type"] = "int";
      j["min"] = f.min;
      j["max"] = f.min + (f.size - 1);  // min + size may not fit in int64
    }
    doc[i < state_count ? "state" : "action"].push_back(j);
  }
  return doc.dump();
}

inline Schema make_schema(const std::string& name, const std::string& prefix,
                          const std::vector<RandomFeature>& features, size_t state_count) {
  return Schema::from_json(schema_json(name, prefix, features, state_count), name + ".json");
}

// Value number `digit` of f as a relation table cell (ints as numbers, enums by name).
inline nlohmann::json cell(const RandomFeature& f, uint64_t digit) {
  if (f.is_enum) return f.values[digit];
  return f.min + int64_t(digit);
}

// A random value of f as a table cell.
inline nlohmann::json random_cell(const RandomFeature& f) {
  return cell(f, *rc::gen::inRange<uint64_t>(0, uint64_t(f.size)));
}

// The old features 0..count-1 in a random order, cut into groups of one to `max_group`: the
// old features of one rule each.
inline std::vector<std::vector<size_t>> random_rule_groups(size_t count, size_t max_group) {
  std::vector<size_t> order(count);
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::shuffle(order.begin(), order.end(), std::mt19937(*rc::gen::arbitrary<uint32_t>()));
  std::vector<std::vector<size_t>> groups;
  for (size_t i = 0; i < order.size();) {
    const size_t n = std::min(order.size() - i, *any_in<size_t>(1, max_group + 1));
    groups.emplace_back(order.begin() + long(i), order.begin() + long(i + n));
    i += n;
  }
  return groups;
}

// The new features a rule over the old features `own` may copy with "same": with one old
// feature, those of its type (int or enum); with more, none.
inline std::vector<size_t> same_candidates(const std::vector<RandomFeature>& old_features,
                                           const std::vector<size_t>& own,
                                           const std::vector<RandomFeature>& new_features) {
  std::vector<size_t> out;
  for (size_t g = 0; g < new_features.size(); ++g)
    if (own.size() == 1 && new_features[g].is_enum == old_features[own[0]].is_enum)
      out.push_back(g);
  return out;
}

// Well-typed random predicates over a rule's own old features (old.o<i>) and every new feature
// (new.n<i>): comparisons, enum tests, && || ! ?:, and integer arithmetic with every operator
// and function of the expression language.
class PredicateGen {
 public:
  PredicateGen(const std::vector<RandomFeature>& old_features, const std::vector<size_t>& own,
               const std::vector<RandomFeature>& new_features)
      : old_(old_features), own_(own), new_(new_features) {}

  std::string boolean(int depth) {
    switch (*any_in(0, depth > 0 ? 7 : 3)) {
      case 0:
        return "(" + integer(depth) + ") " +
               *rc::gen::elementOf(std::vector<std::string>{"<", "<=", ">", ">=", "==", "!="}) +
               " (" + integer(depth) + ")";
      case 1:
      case 2: {
        const auto refs = enum_refs();
        if (refs.empty()) return *rc::gen::arbitrary<bool>() ? "true" : "false";
        const auto& [text, feature] = *rc::gen::elementOf(refs);
        const std::string op = *rc::gen::arbitrary<bool>() ? " == " : " != ";
        switch (*any_in(0, 3)) {
          case 0:
            return text + op + literal(*feature);
          case 1:
            return text + op + (*rc::gen::elementOf(refs)).first;
          default:
            return text + op + "((" + boolean(depth - 1) + ") ? " + literal(*feature) + " : " +
                   literal(*feature) + ")";
        }
      }
      case 3:
        return "(" + boolean(depth - 1) + ") && (" + boolean(depth - 1) + ")";
      case 4:
        return "(" + boolean(depth - 1) + ") || (" + boolean(depth - 1) + ")";
      case 5:
        return "!(" + boolean(depth - 1) + ")";
      default:
        return "(" + boolean(depth - 1) + ") ? (" + boolean(depth - 1) + ") : (" +
               boolean(depth - 1) + ")";
    }
  }

  std::string integer(int depth) {
    std::vector<std::string> refs;
    for (size_t f : own_)
      if (!old_[f].is_enum) refs.push_back("old.o" + std::to_string(f));
    for (size_t g = 0; g < new_.size(); ++g)
      if (!new_[g].is_enum) refs.push_back("new.n" + std::to_string(g));
    // std::string("("), not "(": GCC 12 warns falsely (-Wrestrict) on "(" + std::string.
    auto sub = [&] { return std::string("(") + integer(depth - 1) + ")"; };
    switch (*any_in(0, depth > 0 ? 8 : 2)) {
      case 0:
        return std::to_string(*any_in(-4, 5));
      case 1:
        return refs.empty() ? "2" : *rc::gen::elementOf(refs);
      case 2:
        return sub() + " " +
               *rc::gen::elementOf(std::vector<std::string>{"+", "-", "*", "&", "|", "^"}) + " " +
               sub();
      case 3:
        return sub() + (*rc::gen::arbitrary<bool>() ? " / " : " % ") + "(" + sub() + " | 1)";
      case 4:
        return sub() + (*rc::gen::arbitrary<bool>() ? " << " : " >> ") + "(" + sub() + " & 3)";
      case 5:
        return *rc::gen::elementOf(std::vector<std::string>{"abs", "popcount", "lowest_bit",
                                                            "highest_bit", "-", "~"}) +
               sub();
      case 6:
        return *rc::gen::elementOf(std::vector<std::string>{"min", "max"}) + "(" + sub() + ", " +
               sub() + ")";
      default:
        return "bit(" + sub() + ", " + sub() + " & 7)";
    }
  }

 private:
  std::vector<std::pair<std::string, const RandomFeature*>> enum_refs() const {
    std::vector<std::pair<std::string, const RandomFeature*>> out;
    for (size_t f : own_)
      if (old_[f].is_enum) out.emplace_back("old.o" + std::to_string(f), &old_[f]);
    for (size_t g = 0; g < new_.size(); ++g)
      if (new_[g].is_enum) out.emplace_back("new.n" + std::to_string(g), &new_[g]);
    return out;
  }
  static std::string literal(const RandomFeature& f) {
    return "'" + *rc::gen::elementOf(f.values) + "'";
  }

  const std::vector<RandomFeature>& old_;
  const std::vector<size_t>& own_;
  const std::vector<RandomFeature>& new_;
};

// A random relation (JSON text) from `old_features` (o<i>) to `new_features` (n<i>): the old
// features in rules of one to `max_group` (random_rule_groups), each any, same or a PredicateGen
// where. `narrow` prefers same (small images, so that several sources often conflict).
inline std::string random_relation_json(const std::string& from, const std::string& to,
                                        const std::vector<RandomFeature>& old_features,
                                        const std::vector<RandomFeature>& new_features,
                                        size_t max_group, bool narrow = false) {
  nlohmann::json rules = nlohmann::json::array();
  for (const std::vector<size_t>& own : random_rule_groups(old_features.size(), max_group)) {
    nlohmann::json rule;
    if (own.size() == 1) {
      rule["old"] = "o" + std::to_string(own[0]);
    } else {
      for (size_t f : own) rule["old"].push_back("o" + std::to_string(f));
    }
    const std::vector<size_t> same = same_candidates(old_features, own, new_features);
    const int kind = narrow ? *rc::gen::element(0, 1, 1, 1, 1, 2) : *any_in(0, 4);
    if (kind == 0) {
      rule["any"] = true;
    } else if (kind == 1 && !same.empty()) {
      rule["same"] = "n" + std::to_string(*rc::gen::elementOf(same));
    } else {
      rule["where"] = PredicateGen(old_features, own, new_features).boolean(*any_in(0, 4));
    }
    rules.push_back(rule);
  }
  return nlohmann::json{{"from", from}, {"to", to}, {"rules", rules}}.dump();
}

}  // namespace qmigrate::testing_common
