// Progress reporting for long work (loading, computing, storing).
#pragma once

#include <functional>
#include <string_view>

namespace qmigrate {

// Called with a phase name ("load", "compute", "store") and the fraction done in [0, 1].
// May be called from any thread, but never concurrently with itself. Keep it cheap.
using ProgressFn = std::function<void(std::string_view phase, double fraction)>;

}  // namespace qmigrate
