// npy import: bytes as a file read with a small fixed schema (shape (8, 2)).
#include <cmath>
#include <cstdint>
#include <cstdlib>

#include "fuzz_util.h"
#include "qmigrate/error.h"
#include "qmigrate/io.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace qmigrate;
  static fuzz::ScratchFile scratch("table.npy");
  try {
    const auto q = read_npy(scratch.write(data, size), fuzz::small_schema());
    if (q.size() != fuzz::small_schema().pair_count()) std::abort();
    for (double v : q)
      if (!std::isfinite(v)) std::abort();
  } catch (const Error&) {
  }
  return 0;
}
