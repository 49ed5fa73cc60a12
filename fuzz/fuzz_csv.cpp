// CSV import: bytes as a file read with a small fixed schema; an accepted table must export and
// read back bit-identical.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>

#include "fuzz_util.h"
#include "qmigrate/error.h"
#include "qmigrate/io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace qmigrate;
  static fuzz::ScratchFile scratch("table.csv");
  static fuzz::ScratchFile copy("copy.csv");
  const Schema& schema = fuzz::small_schema();
  try {
    const auto q = read_csv(scratch.write(data, size), schema);
    for (double v : q)
      if (!std::isfinite(v)) std::abort();
    const auto& again_path = copy.write(nullptr, 0);
    write_csv(again_path, QTable{schema, q, {}, {}, {}});
    const auto again = read_csv(again_path, schema);
    if (again.size() != q.size() || std::memcmp(again.data(), q.data(), q.size() * 8) != 0)
      std::abort();
  } catch (const Error&) {
  }
  return 0;
}
