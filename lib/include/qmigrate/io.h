// Exchange formats for tables (docs/reference.md, "import" and "export"): CSV with feature names,
// and NumPy .npy arrays of shape (|S|, |A|) in the encoding of docs/reference.md, "Feature
// schemas".
#pragma once

#include <cstdint>
#include <filesystem>
#include <span>
#include <vector>

#include "qmigrate/schema.h"
#include "qmigrate/table.h"

namespace qmigrate {

enum class Field { kQ, kLo, kHi, kSources };

// How write_csv and write_npy treat the file they write.
struct OutputOptions {
  // Overwrite `path` even when it is an SQLite database (its first 16 bytes are "SQLite format
  // 3\0"): a store named as the output by mistake is otherwise refused with Error(kExists)
  // before anything is written. Default: false.
  bool overwrite_database = false;
};

// Reads a CSV whose header holds every feature name of `schema` and "q" (columns in any
// order; "lo", "hi", "sources" are ignored), one row per pair in any order. Returns q in
// index order. Throws Error(kInvalid) naming the file and the line for a missing, repeated or
// out-of-domain row, an unknown column or a value that is not a finite float64 (infinite, NaN,
// beyond the range, or nonzero but too small: 1e-400 underflows). The file must be a regular
// file (a FIFO or a device is refused without reading).
std::vector<double> read_csv(const std::filesystem::path& path, const Schema& schema);
// Header "<state features>,<action features>,q" (plus ",lo,hi,sources" for a migrated
// table); rows in index order; enums by name; %.17g; NaN as "nan".
// Writing to a FIFO without a reader fails at once (Error(kIo)).
void write_csv(const std::filesystem::path& path, const QTable& table,
               const OutputOptions& options = {});

// Reads a little- or big-endian float64 or float32 C-order array of shape (|S|, |A|).
// Throws Error(kInvalid) naming the file for a wrong shape, dtype or a truncated file.
std::vector<double> read_npy(const std::filesystem::path& path, const Schema& schema);
// Writes one field of `table` as a little-endian float64 array of shape (|S|, |A|).
// REQUIRES: table.migrated() unless field == Field::kQ.
void write_npy(const std::filesystem::path& path, const QTable& table, Field field,
               const OutputOptions& options = {});

}  // namespace qmigrate
