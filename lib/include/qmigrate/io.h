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

// Reads a CSV whose header holds every feature name of `schema` and "q" (columns in any
// order; "lo", "hi", "sources" are ignored), one row per pair in any order. Returns q in
// index order. Throws Error(kInvalid) naming the file and the line for a missing, repeated or
// out-of-domain row, an unknown column or a value that is not a finite number.
std::vector<double> read_csv(const std::filesystem::path& path, const Schema& schema);
// Header "<state features>,<action features>,q" (plus ",lo,hi,sources" for a migrated
// table); rows in index order; enums by name; %.17g; NaN as "nan".
void write_csv(const std::filesystem::path& path, const QTable& table);

// Reads a little- or big-endian float64 or float32 C-order array of shape (|S|, |A|).
// Throws Error(kInvalid) naming the file for a wrong shape, dtype or a truncated file.
std::vector<double> read_npy(const std::filesystem::path& path, const Schema& schema);
// Writes one field of `table` as a little-endian float64 array of shape (|S|, |A|).
// REQUIRES: table.migrated() unless field == Field::kQ.
void write_npy(const std::filesystem::path& path, const QTable& table, Field field);

}  // namespace qmigrate
