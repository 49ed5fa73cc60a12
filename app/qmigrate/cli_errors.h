// How the qmigrate command reports failures: a usage error (exit 2, with a short usage), any
// other error (exit 1, one sentence on stderr prefixed "qmigrate: "), or a command that ran
// but found problems (verify: exit 1 after printing them).
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>

#include "qmigrate/error.h"

namespace qmigrate::cli {

inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;
inline constexpr int kExitUsage = 2;

// A command line that parses but is not usable (e.g. --relation before any --from).
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Thrown by a command that has already reported what went wrong and wants this exit status.
struct ExitStatus {
  int code = kExitFailure;
};

// with_file(FILE, fn) (qmigrate/error.h) names the file in every message of fn's errors.
using qmigrate::with_file;

// Prints "qmigrate: MESSAGE" on stderr as one line (newlines in MESSAGE become spaces).
void print_error(std::string_view message);

}  // namespace qmigrate::cli
