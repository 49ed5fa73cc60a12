#include "io/file_util.h"

#include <cerrno>
#include <cstring>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <random>
#include <system_error>

#include "common/input_file.h"
#include "qmigrate/error.h"

namespace qmigrate::detail {

namespace {

[[noreturn]] void throw_errno(const std::filesystem::path& path, std::string_view what, int err) {
  const auto kind = (err == ENOENT || err == ENOTDIR) ? Error::Kind::kNotFound : Error::Kind::kIo;
  throw Error(kind,
              "cannot " + std::string(what) + " " + display(path) + ": " + std::strerror(err));
}

}  // namespace

std::string display(const std::filesystem::path& path) { return path.string(); }

namespace {

// `path` opened for writing in place (truncated; created with mode 0666 less the umask).
// Throws Error: kIo at once for a FIFO without a reader, else as the error says.
int open_in_place(const std::filesystem::path& path) {
  // O_NONBLOCK: opening a FIFO without a reader fails with ENXIO instead of waiting forever.
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_NONBLOCK | O_CLOEXEC, 0666);
  if (fd < 0) {
    const int err = errno;
    if (err == ENXIO)
      throw Error(Error::Kind::kIo,
                  "cannot write " + display(path) + ": it is a named pipe (FIFO) with no reader");
    throw_errno(path, "create", err);
  }
  ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);  // a pipe's reader sets the pace
  return fd;
}

// ".NAME.tmp-XXXXXXXX" next to `path`, created exclusively; -1 when the directory takes no new
// file (EACCES, EPERM, EROFS): the caller then writes in place.
int create_temporary(const std::filesystem::path& path, std::filesystem::path& temporary) {
  std::random_device random;
  for (int attempt = 0; attempt < 100; ++attempt) {
    char suffix[16];
    std::snprintf(suffix, sizeof suffix, "%08x", static_cast<unsigned>(random()));
    temporary = path.parent_path() / ("." + path.filename().string() + ".tmp-" + suffix);
    const int fd = ::open(temporary.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd >= 0) return fd;
    const int err = errno;
    if (err == EEXIST) continue;
    temporary.clear();
    if (err == EACCES || err == EPERM || err == EROFS) return -1;
    throw_errno(path, "create", err);
  }
  throw Error(Error::Kind::kIo, "cannot create a temporary file next to " + display(path));
}

}  // namespace

BufferedWriter::BufferedWriter(const std::filesystem::path& path, const OutputOptions& options)
    : path_(path), buffer_(size_t{1} << 20) {
  if (!options.overwrite_database && has_sqlite_header(path))
    throw Error(Error::Kind::kExists,
                display(path) +
                    " is an SQLite database; refusing to overwrite it (choose another file name)");
  // Only a regular file named directly (not /dev/stdout, a symlink to whatever stdout is), or a
  // new one, is replaced by a rename; the rest is written in place.
  struct stat st {};
  const bool exists = ::lstat(path.c_str(), &st) == 0;
  const bool missing = !exists && errno == ENOENT;
  int fd = -1;
  // A file we may not write stays refused (the open in place says why).
  if (missing || (exists && S_ISREG(st.st_mode) && ::access(path.c_str(), W_OK) == 0)) {
    fd = create_temporary(path, temporary_);
    if (fd >= 0 && exists) ::fchmod(fd, st.st_mode & 07777);  // the replaced file's permissions
  }
  if (fd < 0) {
    fd = open_in_place(path);
    remove_on_failure_ = ::lstat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
  }
  file_ = ::fdopen(fd, "wb");
  if (!file_) {
    const int err = errno;
    ::close(fd);
    discard();
    throw_errno(path, "create", err);
  }
}

BufferedWriter::~BufferedWriter() {
  if (file_) {
    std::fclose(file_);
    discard();
  }
}

// Removes what a failed write leaves: the temporary file, or the partial file written in place.
void BufferedWriter::discard() noexcept {
  std::error_code ec;
  if (!temporary_.empty()) {
    std::filesystem::remove(temporary_, ec);
  } else if (remove_on_failure_) {
    std::filesystem::remove(path_, ec);
  }
}

void BufferedWriter::flush() {
  if (used_ == 0) return;
  write_direct({buffer_.data(), used_});
  used_ = 0;
}

void BufferedWriter::write_direct(std::string_view bytes) {
  if (std::fwrite(bytes.data(), 1, bytes.size(), file_) != bytes.size())
    throw_errno(path_, "write", errno);
}

void BufferedWriter::close() {
  flush();
  std::FILE* f = file_;
  file_ = nullptr;
  if (std::fclose(f) != 0) {
    const int err = errno;
    discard();
    throw_errno(path_, "write", err);
  }
  if (!temporary_.empty() && ::rename(temporary_.c_str(), path_.c_str()) != 0) {
    const int err = errno;
    discard();
    throw_errno(path_, "write", err);
  }
}

}  // namespace qmigrate::detail
