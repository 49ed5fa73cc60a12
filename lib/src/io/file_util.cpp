#include "io/file_util.h"

#include <cerrno>
#include <cstring>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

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

BufferedWriter::BufferedWriter(const std::filesystem::path& path, const OutputOptions& options)
    : path_(path), buffer_(size_t{1} << 20) {
  if (!options.overwrite_database && has_sqlite_header(path))
    throw Error(Error::Kind::kExists,
                display(path) +
                    " is an SQLite database; refusing to overwrite it (choose another file name)");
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
  file_ = ::fdopen(fd, "wb");
  if (!file_) {
    const int err = errno;
    ::close(fd);
    throw_errno(path, "create", err);
  }
  // Only a regular file named directly (not /dev/stdout, a symlink to whatever stdout is) is
  // ours to remove when the write fails.
  struct stat st {};
  remove_on_failure_ = ::lstat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode);
}

BufferedWriter::~BufferedWriter() {
  if (file_) {
    std::fclose(file_);
    if (remove_on_failure_) {
      std::error_code ec;
      std::filesystem::remove(path_, ec);
    }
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
    if (remove_on_failure_) {
      std::error_code ec;
      std::filesystem::remove(path_, ec);
    }
    throw_errno(path_, "write", err);
  }
}

}  // namespace qmigrate::detail
