// Internal: whole-file reads and buffered writes for the exchange formats, with errors that
// name the file. Reads take regular files only (common/input_file.h); writes never block on a
// FIFO and never overwrite an SQLite database unless told to.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "qmigrate/io.h"

namespace qmigrate::detail {

// Writes through a large buffer; close() reports failures (disk full) as Error(kIo). A regular
// file is written as a temporary file in its directory and renamed over `path` by close()
// (OutputOptions); a writer destroyed without close() (an exception on the way) removes its
// temporary or partial file. The constructor refuses, before anything is written, an existing
// SQLite database at `path` (Error(kExists)) unless options.overwrite_database, and a FIFO
// nobody reads (Error(kIo) at once instead of waiting for a reader).
class BufferedWriter {
 public:
  BufferedWriter(const std::filesystem::path& path, const OutputOptions& options);
  ~BufferedWriter();
  BufferedWriter(const BufferedWriter&) = delete;
  BufferedWriter& operator=(const BufferedWriter&) = delete;

  void write(std::string_view bytes) {
    if (buffer_.size() - used_ < bytes.size()) flush();
    if (bytes.size() > buffer_.size()) {
      write_direct(bytes);
      return;
    }
    std::copy(bytes.begin(), bytes.end(), buffer_.begin() + static_cast<std::ptrdiff_t>(used_));
    used_ += bytes.size();
  }
  void put(char c) {
    if (used_ == buffer_.size()) flush();
    buffer_[used_++] = c;
  }
  // Room for at least `n` bytes at the returned pointer; commit(k) after writing k <= n bytes.
  char* reserve(size_t n) {
    if (buffer_.size() - used_ < n) flush();
    return buffer_.data() + used_;
  }
  void commit(size_t n) { used_ += n; }

  void close();

 private:
  void flush();
  void write_direct(std::string_view bytes);
  void discard() noexcept;

  std::filesystem::path path_;
  std::filesystem::path temporary_;  // written instead of path_, renamed by close(); or empty
  std::FILE* file_ = nullptr;
  bool remove_on_failure_ = false;  // only a regular file named directly, never /dev/stdout
  std::vector<char> buffer_;
  size_t used_ = 0;
};

std::string display(const std::filesystem::path& path);

}  // namespace qmigrate::detail
