// Paired logs: bytes as a recording read with the small fixed schema as both the old and the new
// suite. Every row the reader accepts must have one digit per feature, inside its domain, and
// 0 where the feature was not observed; anything else is a finding.
#include <cstdint>
#include <cstdlib>

#include "fuzz_util.h"
#include "qmigrate/error.h"
#include "qmigrate/paired_log.h"

namespace {

void check_row(const std::vector<uint64_t>& digits, const std::vector<uint8_t>& observed,
               const qmigrate::Schema& schema) {
  const auto& features = schema.features();
  if (digits.size() != features.size() || observed.size() != features.size()) std::abort();
  for (size_t f = 0; f < features.size(); ++f) {
    if (digits[f] >= features[f].size()) std::abort();
    if (!observed[f] && digits[f] != 0) std::abort();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace qmigrate;
  static fuzz::ScratchFile scratch("log.csv");
  const Schema& schema = fuzz::small_schema();
  try {
    PairedLogReader reader(scratch.write(data, size), schema, schema,
                           PairedLogOptions{.max_line_bytes = 4096});
    PairedLogRow row;
    while (reader.next(row)) {
      check_row(row.old_digits, row.old_observed, schema);
      check_row(row.new_digits, row.new_observed, schema);
    }
  } catch (const Error&) {
  }
  return 0;
}
