// Paired logs (a recording in which the old and the new sensor suites observed the same runs):
// a CSV with columns "old.X" (features of the old schema) and "new.Y" (features of the new
// schema) in any order and any subset; other columns are ignored; an empty cell means that the
// feature was not observed in that row. Read as a stream: memory is bounded by the longest line,
// whatever the length of the log.
//
// Thread safety: a reader is used by one thread at a time.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <span>
#include <vector>

#include "qmigrate/schema.h"

namespace qmigrate {

// One observation: a digit per feature of each schema, and whether it was observed.
struct PairedLogRow {
  uint64_t line = 0;                  // 1-based line in the file (the header is line 1)
  std::vector<uint64_t> old_digits;   // per feature of the old schema; 0 where not observed
  std::vector<uint64_t> new_digits;   // per feature of the new schema; 0 where not observed
  std::vector<uint8_t> old_observed;  // 1 where the row has a value
  std::vector<uint8_t> new_observed;
};

struct PairedLogOptions {
  // The longest line accepted, in bytes (a line beyond it is an error naming it).
  // Default: 1 MiB.
  size_t max_line_bytes = size_t{1} << 20;
};

class PairedLogReader {
 public:
  // Opens `path` (a regular file) and reads its header. Throws Error naming the file: kNotFound,
  // kIo, or kInvalid with line 1 and the column for an unknown old./new. feature, a repeated
  // column, or a header without any old./new. column.
  PairedLogReader(const std::filesystem::path& path, const Schema& old_schema,
                  const Schema& new_schema, const PairedLogOptions& options = {});
  ~PairedLogReader();
  PairedLogReader(const PairedLogReader&) = delete;
  PairedLogReader& operator=(const PairedLogReader&) = delete;

  // Features that have a column (so that a rule can be known untestable before reading).
  const std::vector<uint8_t>& old_logged() const;
  const std::vector<uint8_t>& new_logged() const;

  // Reads the next row (blank lines are skipped); false at the end of the file. Throws
  // Error(kInvalid) naming the file, the line and the column for a value outside its domain or
  // a row with another number of fields than the header.
  bool next(PairedLogRow& row);

  const std::filesystem::path& path() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Writes a paired log that PairedLogReader reads back: a header "old.X,...,new.Y,..." with every
// feature of both schemas (state features, then actions, in schema order), then one row per
// observation, ints in decimal and enums by name (the recording side of a side-by-side trial:
// a simulator or a controller observes each step with both sensor suites).
class PairedLogWriter {
 public:
  // Creates or truncates `path` and writes the header. Throws Error(kIo) naming the file.
  PairedLogWriter(const std::filesystem::path& path, const Schema& old_schema,
                  const Schema& new_schema);
  ~PairedLogWriter();  // closes the file; a failure there is lost: call close() to see it
  PairedLogWriter(const PairedLogWriter&) = delete;
  PairedLogWriter& operator=(const PairedLogWriter&) = delete;

  // One row from the digits of a pair of each schema (Schema::decode_pair). Throws
  // Error(kInvalid) for a wrong digit count or a digit outside its feature's domain, Error(kIo)
  // when the file cannot be written.
  void write(std::span<const uint64_t> old_digits, std::span<const uint64_t> new_digits);
  // One row from the pair indices (Schema::encode_pair). Throws as write() and for an index
  // beyond the schema's pair count.
  void write_pairs(uint64_t old_pair, uint64_t new_pair);

  uint64_t rows() const;
  // Flushes and closes the file. Throws Error(kIo) naming the file.
  void close();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qmigrate
