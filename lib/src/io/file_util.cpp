#include "io/file_util.h"

#include <cerrno>
#include <cstring>
#include <memory>

#include <sys/stat.h>
#include <system_error>

#include "qmigrate/error.h"

namespace qmigrate::io_detail {

namespace {

[[noreturn]] void throw_errno(const std::filesystem::path& path, std::string_view what, int err) {
  const auto kind = (err == ENOENT || err == ENOTDIR) ? Error::Kind::kNotFound : Error::Kind::kIo;
  throw Error(kind,
              "cannot " + std::string(what) + " " + display(path) + ": " + std::strerror(err));
}

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};

}  // namespace

std::string display(const std::filesystem::path& path) { return path.string(); }

uint64_t regular_file_size(const std::filesystem::path& path) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec) throw_errno(path, "read", ec.value());
  if (std::filesystem::is_directory(status))
    throw Error(Error::Kind::kInvalid, display(path) + " is a directory, not a file");
  const auto size = std::filesystem::file_size(path, ec);
  if (ec) throw_errno(path, "read", ec.value());
  return size;
}

std::string read_file(const std::filesystem::path& path) {
  std::unique_ptr<std::FILE, FileCloser> file(std::fopen(path.c_str(), "rb"));
  if (!file) throw_errno(path, "open", errno);
  const uint64_t size = regular_file_size(path);
  std::string text;
  text.resize(size);
  const size_t got = size ? std::fread(text.data(), 1, size, file.get()) : 0;
  if (got != size) {
    if (std::ferror(file.get())) throw_errno(path, "read", errno);
    text.resize(got);  // the file shrank while we read it; parse what is there
  }
  return text;
}

BufferedWriter::BufferedWriter(const std::filesystem::path& path)
    : path_(path), buffer_(size_t{1} << 20) {
  file_ = std::fopen(path.c_str(), "wb");
  if (!file_) throw_errno(path, "create", errno);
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

}  // namespace qmigrate::io_detail
