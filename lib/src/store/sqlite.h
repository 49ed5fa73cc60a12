// Small RAII wrappers over the sqlite3 C API, private to the store. Every failure becomes a
// qmigrate::Error whose message names the file and what was being done.
#pragma once

#include <sqlite3.h>

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>

#include "qmigrate/error.h"

namespace qmigrate::detail {

// The error kind for an SQLite result code.
Error::Kind kind_of(int rc);

// One connection. Not copyable; used by one thread at a time.
class Db {
 public:
  // Opens `path` (read-only, or read-write creating it) and applies the defensive settings.
  // Does not read the file yet. Throws Error(kIo) when SQLite cannot open it. Waits up to
  // `busy_timeout` for another connection's lock. `immutable` (read-only only): no locks and
  // no side files, for a file on read-only media (SQLite's URI parameter immutable=1).
  Db(const std::filesystem::path& path, bool read_only, std::chrono::milliseconds busy_timeout,
     bool immutable = false);

  sqlite3* get() const { return db_.get(); }
  // The file as it is named in messages.
  const std::string& name() const { return name_; }
  bool read_only() const { return read_only_; }

  // Throws Error "<file>: <what>: <sqlite message>" of the kind for `rc`.
  [[noreturn]] void fail(int rc, std::string_view what) const;
  // The SQLite result code of the last failure (extended).
  int last_error() const { return sqlite3_extended_errcode(db_.get()); }
  // Runs SQL without results; throws on failure.
  void exec(const char* sql, std::string_view what) const;
  // Runs SQL and ignores failure: for cleanup in destructors.
  void exec_noexcept(const char* sql) const noexcept;
  // A pragma or query whose first column of the first row is an integer.
  int64_t query_int(const char* sql, std::string_view what) const;

 private:
  struct Closer {
    void operator()(sqlite3* db) const noexcept { sqlite3_close_v2(db); }
  };
  std::unique_ptr<sqlite3, Closer> db_;
  std::string name_;
  bool read_only_;
  std::chrono::milliseconds busy_timeout_;
};

// A prepared statement. Column accessors check the stored type, so a crafted file cannot
// pass text where the format has an integer.
class Statement {
 public:
  // `what` names the operation in error messages ("reading table 'x'").
  Statement(const Db& db, std::string_view sql, std::string what);
  ~Statement();
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  // Parameters are 1-based.
  void bind_int(int index, int64_t value);
  void bind_text(int index, std::string_view value);  // copied by SQLite
  // Binds without copying. REQUIRES: `data` stays valid until the next step() or reset().
  void bind_blob_static(int index, const void* data, size_t size);

  // True when a row is available, false when done; throws on failure.
  bool step();
  // Resets for the next execution and clears the bindings.
  void reset() noexcept;

  // Columns are 0-based; `column` names it in messages. Throw Error(kCorruption) on a type
  // other than the one asked for.
  int64_t int_at(int index, std::string_view column) const;
  std::string text_at(int index, std::string_view column) const;
  bool is_null(int index) const;

  const std::string& what() const { return what_; }

 private:
  const Db& db_;
  sqlite3_stmt* stmt_ = nullptr;
  std::string what_;
};

// Incremental reads of one BLOB column, row by row (sqlite3_blob_open/reopen). Reads straight
// into the caller's memory, without SQLite materializing the value.
class BlobReader {
 public:
  BlobReader(const Db& db, const char* table, const char* column);
  ~BlobReader();
  BlobReader(const BlobReader&) = delete;
  BlobReader& operator=(const BlobReader&) = delete;

  // Opens the value of row `rowid` and returns its length in bytes.
  int64_t open(int64_t rowid, std::string_view what);
  // REQUIRES: open() succeeded and offset + size <= its length.
  void read(void* destination, size_t size, size_t offset, std::string_view what);

 private:
  const Db& db_;
  const char* table_;
  const char* column_;
  sqlite3_blob* blob_ = nullptr;
};

}  // namespace qmigrate::detail
