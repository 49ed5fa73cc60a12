// The one error type of the library. Expected failures (bad input files, damaged databases,
// evaluation errors of a relation) are thrown as qmigrate::Error and caught at the API
// boundary (app/ maps them to exit code 1 and prints what()). Programmer errors are asserts.
// The library never exits the process.
#pragma once

#include <filesystem>
#include <stdexcept>
#include <string>
#include <string_view>

namespace qmigrate {

class Error : public std::runtime_error {
 public:
  enum class Kind {
    kInvalid,      // malformed or inconsistent input: a schema, relation, CSV, npy, option value
    kNotFound,     // a file, table, feature or relation that does not exist
    kExists,       // an output name that exists already (see --replace)
    kCorruption,   // stored bytes fail a checksum or a structural check
    kUnsupported,  // a newer file format, a foreign database, a size beyond the tool's limits
    kIo,           // the operating system or SQLite refused an operation
    kEvaluation,   // a relation predicate failed while evaluating (division by zero, overflow)
    kBusy,         // another connection holds the store's lock (longer than the busy timeout,
                   // or at all for a call that does not wait): nothing was changed, retry later
  };

  // `message` is one sentence that names the file and the place, without a trailing period.
  Error(Kind kind, std::string message) : std::runtime_error(std::move(message)), kind_(kind) {}

  Kind kind() const noexcept { return kind_; }

 private:
  Kind kind_;
};

// Runs `fn`; an Error whose message does not name `file` is rethrown with "FILE: " in front, so
// that every message names the file it is about.
template <class Fn>
decltype(auto) with_file(const std::filesystem::path& file, Fn&& fn) {
  try {
    return fn();
  } catch (const Error& e) {
    const std::string name = file.string();
    if (std::string_view(e.what()).find(name) != std::string_view::npos) throw;
    throw Error(e.kind(), name + ": " + e.what());
  }
}

}  // namespace qmigrate
