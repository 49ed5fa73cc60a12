// Relation::from_json on arbitrary bytes, between the bundled crossroad schemas; a relation that
// loads and is small enough is also tabulated with and without the predicate solver
// (relation/predicate_solver.h), which must give the same sets and the same error.
#include <cstdint>
#include <string>
#include <string_view>

#include "fuzz_util.h"
#include "qmigrate/error.h"
#include "qmigrate/relation.h"
#include "relation/value_sets.h"

namespace {

// Predicate evaluations of a full tabulation: per rule, projections x old tuples.
uint64_t tabulation_work(const qmigrate::Relation& relation, const qmigrate::Schema& from,
                         const qmigrate::Schema& to) {
  uint64_t work = 0;
  for (size_t r = 0; r < relation.rule_count(); ++r) {
    uint64_t n = 1;
    for (size_t f : relation.rule_old_features(r)) n *= from.features()[f].size();
    for (size_t g : relation.rule_new_features(r)) n *= to.features()[g].size();
    work += n;
  }
  return work;
}

std::string outcome(const qmigrate::Relation& relation, const qmigrate::Schema& from,
                    const qmigrate::Schema& to, bool solve) {
  try {
    std::string out;
    for (const auto& rule : qmigrate::detail::tabulate(relation, from, to, 1, solve)) {
      for (uint32_t id : rule.set_of_projection) out += std::to_string(id) + ",";
      for (const auto& set : rule.sets) {
        out += "|";
        for (uint64_t offset : set) out += std::to_string(offset) + ",";
      }
      out += "\n";
    }
    return out;
  } catch (const qmigrate::Error& e) {
    return std::string("error: ") + e.what();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace qmigrate;
  static const Schema from = fuzz::repo_schema("crossroad-1.json");
  static const Schema to = fuzz::repo_schema("crossroad-2.json");
  try {
    const Relation relation = Relation::from_json(
        std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.json", from, to);
    (void)relation.description();
    if (tabulation_work(relation, from, to) <= (uint64_t{1} << 16) &&
        outcome(relation, from, to, true) != outcome(relation, from, to, false))
      __builtin_trap();
  } catch (const Error&) {
    // Refusing the input with a message is the expected outcome for most inputs.
  }
  return 0;
}
