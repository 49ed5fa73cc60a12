// The short usage printed with a usage error (docs/reference.md, "Exit status").
#pragma once

#include <string_view>

namespace qmigrate::cli {

// Prints "usage: ..." for `command` (all commands when empty or unknown) on stderr and a hint
// to --help.
void print_usage(std::string_view command);

}  // namespace qmigrate::cli
