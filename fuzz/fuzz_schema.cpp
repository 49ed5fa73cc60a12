// Schema JSON: parsing, validation, and the law that a schema reads back equal from its
// to_json() text.
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "qmigrate/error.h"
#include "qmigrate/schema.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace qmigrate;
  try {
    const Schema schema =
        Schema::from_json(std::string_view(reinterpret_cast<const char*>(data), size), "fuzz.json");
    const Schema again = Schema::from_json(schema.to_json(), "round trip");
    if (!(again == schema) || again.pair_count() != schema.pair_count()) std::abort();
    if (schema.pair_count() > 0) (void)schema.format_pair(schema.pair_count() - 1);
  } catch (const Error&) {
  }
  return 0;
}
