// Relation JSON and the predicate compiler, through the public Relation::from_json with the two
// bundled crossroad schemas (the fuzzer learns their feature names from the seed corpus).
#include <cstdint>
#include <string_view>

#include "fuzz_util.h"
#include "qmigrate/error.h"
#include "qmigrate/relation.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace qmigrate;
  static const Schema from = fuzz::repo_schema("crossroad-1.json");
  static const Schema to = fuzz::repo_schema("crossroad-2.json");
  try {
    const Relation relation = Relation::from_json(
        std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.json", from, to);
    (void)relation.description();
  } catch (const Error&) {
    // Refusing the input with a message is the expected outcome for most inputs.
  }
  return 0;
}
