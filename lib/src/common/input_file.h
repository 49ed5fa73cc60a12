// Internal: reading the files a user names as input. Only regular files are read: a FIFO, a
// device (/dev/zero) or a directory is refused at once, without blocking, and a file larger than
// the cap of its kind is refused unread. Every error names the file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>

namespace qmigrate::detail {

// Cap for the JSON documents a user writes (schemas, relations): real ones are a few KiB.
inline constexpr uint64_t kMaxJsonFileBytes = uint64_t{16} << 20;

// The whole content of `path`, a regular file of at most `max_bytes`. `what` names the kind of
// file in messages ("schema file"). Throws Error(kNotFound) when it does not exist,
// Error(kInvalid) when it is not a regular file or too large, Error(kIo) when reading fails.
std::string read_regular_file(const std::filesystem::path& path, std::string_view what,
                              uint64_t max_bytes);

// Size of `path` after checking, without opening it, that it exists and is a regular file (a
// FIFO would block an open). Throws like read_regular_file.
uint64_t require_regular_file(const std::filesystem::path& path, std::string_view what);

// True when `path` is a file whose first 16 bytes are SQLite's header "SQLite format 3\0".
// False for a missing or unreadable file, and for anything not a regular file.
bool has_sqlite_header(const std::filesystem::path& path);

// "a directory", "a named pipe (FIFO)", ... for a stat mode that is not a regular file.
std::string_view file_kind_text(unsigned mode);

}  // namespace qmigrate::detail
