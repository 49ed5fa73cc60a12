// What a call throws, for tests of the library's error paths (qmigrate::Error only).
#pragma once

#include <gtest/gtest.h>

#include <functional>
#include <string>

#include "qmigrate/error.h"

namespace qmigrate::testing_common {

struct Failure {
  Error::Kind kind = Error::Kind::kInvalid;
  std::string message;
};

// The kind and message of the Error that f throws; a test failure when it throws none.
inline Failure failure_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& error) {
    return {error.kind(), error.what()};
  }
  ADD_FAILURE() << "no Error thrown";
  return {Error::Kind::kIo, "no error"};
}

inline Error::Kind kind_of(const std::function<void()>& f) { return failure_of(f).kind; }
inline std::string message_of(const std::function<void()>& f) { return failure_of(f).message; }

}  // namespace qmigrate::testing_common
