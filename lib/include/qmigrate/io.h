// Exchange formats for tables (docs/reference.md, "import" and "export"): CSV with feature names,
// and NumPy .npy arrays of shape (|S|, |A|) in the encoding of docs/reference.md, "Feature
// schemas".
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <span>
#include <vector>

#include "qmigrate/schema.h"
#include "qmigrate/table.h"

namespace qmigrate {

enum class Field { kQ, kLo, kHi, kSources };

// How write_csv and write_npy (and CsvWriter, NpyWriter) treat the file they write.
//
// A regular file (new or existing) is written as a temporary file next to it (".NAME.tmp-..."),
// renamed over `path` only when complete: a failed or interrupted write leaves an existing file
// as it was. Other outputs (standard output, a pipe, a device, a symbolic link), and an existing
// file in a directory where no file can be created, are written in place.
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

// write_csv in pieces, for a table streamed block by block (bounded memory): the header at
// construction, then the rows of the values appended, in pair order. The file is complete when
// close() returns; a writer destroyed before (an exception on the way) leaves no file.
class CsvWriter {
 public:
  // `migrated`: the rows have lo, hi and sources.
  CsvWriter(const std::filesystem::path& path, const Schema& schema, bool migrated,
            const OutputOptions& options = {});
  ~CsvWriter();
  CsvWriter(const CsvWriter&) = delete;
  CsvWriter& operator=(const CsvWriter&) = delete;
  // The rows of the next q.size() pairs; lo, hi and sources as long as q for a migrated table,
  // empty otherwise. Throws Error(kInvalid) for other lengths or more rows than pairs.
  void append(std::span<const double> q, std::span<const double> lo = {},
              std::span<const double> hi = {}, std::span<const uint32_t> sources = {});
  // Throws Error(kInvalid) unless every pair was appended, Error(kIo) when writing fails.
  void close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// write_npy in pieces: the header at construction, then the values appended in pair order
// (uint32 values as float64, as write_npy writes sources). Completion and failure as CsvWriter.
class NpyWriter {
 public:
  NpyWriter(const std::filesystem::path& path, const Schema& schema,
            const OutputOptions& options = {});
  ~NpyWriter();
  NpyWriter(const NpyWriter&) = delete;
  NpyWriter& operator=(const NpyWriter&) = delete;
  // Throws Error(kInvalid) for more values than pairs.
  void append(std::span<const double> values);
  void append(std::span<const uint32_t> values);
  // Throws Error(kInvalid) unless every pair was appended, Error(kIo) when writing fails.
  void close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qmigrate
