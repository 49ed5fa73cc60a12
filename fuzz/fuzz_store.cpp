// Opening a store from bytes: read-only open, the table list, every table's schema and
// payload, and verify(). Damage must be refused with an Error, never crash or hang.
#include <cstdint>

#include "fuzz_util.h"
#include "qmigrate/error.h"
#include "qmigrate/store.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace qmigrate;
  static fuzz::ScratchFile scratch("store.db");
  const auto& path = scratch.write(data, size);
  try {
    const Store store = Store::open(path, Store::Access::kReadOnly);
    for (const TableInfo& info : store.tables()) {
      try {
        (void)store.schema(info.name);
        (void)store.read(info.name);
      } catch (const Error&) {
      }
    }
    (void)store.verify();
  } catch (const Error&) {
  }
  return 0;
}
