// The library's version and the timestamps it records (lineage, `created`).
#pragma once

#include <string>
#include <string_view>

namespace qmigrate {

// "0.1.0": the version of the library that was linked.
std::string_view version();
// The current UTC time, ISO 8601 to the second: "2026-12-14T17:30:00Z".
std::string utc_timestamp();

}  // namespace qmigrate
