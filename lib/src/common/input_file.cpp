#include "common/input_file.h"

#include <cerrno>
#include <cstring>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include "qmigrate/error.h"

namespace qmigrate::detail {
namespace {

[[noreturn]] void fail_errno(const std::filesystem::path& path, std::string_view what, int err) {
  const auto kind = (err == ENOENT || err == ENOTDIR) ? Error::Kind::kNotFound : Error::Kind::kIo;
  throw Error(kind,
              path.string() + ": cannot read the " + std::string(what) + ": " + std::strerror(err));
}

void check_regular(const std::filesystem::path& path, std::string_view what,
                   const struct stat& st) {
  if (!S_ISREG(st.st_mode))
    throw Error(Error::Kind::kInvalid, path.string() + ": cannot read the " + std::string(what) +
                                           ": it is " + std::string(file_kind_text(st.st_mode)) +
                                           ", not a regular file");
}

void check_size(const std::filesystem::path& path, std::string_view what, uint64_t size,
                uint64_t max_bytes) {
  if (size > max_bytes)
    throw Error(Error::Kind::kInvalid, path.string() + ": the " + std::string(what) + " has " +
                                           std::to_string(size) + " bytes, more than the " +
                                           std::to_string(max_bytes) + " accepted");
}

class Fd {
 public:
  explicit Fd(int fd) : fd_(fd) {}
  ~Fd() {
    if (fd_ >= 0) ::close(fd_);
  }
  Fd(const Fd&) = delete;
  Fd& operator=(const Fd&) = delete;
  int get() const { return fd_; }

 private:
  int fd_;
};

}  // namespace

std::string_view file_kind_text(unsigned mode) {
  if (S_ISDIR(mode)) return "a directory";
  if (S_ISFIFO(mode)) return "a named pipe (FIFO)";
  if (S_ISCHR(mode)) return "a character device";
  if (S_ISBLK(mode)) return "a block device";
  if (S_ISSOCK(mode)) return "a socket";
  return "not a regular file";
}

std::string read_regular_file(const std::filesystem::path& path, std::string_view what,
                              uint64_t max_bytes) {
  // O_NONBLOCK: opening a FIFO without a writer would otherwise wait forever. fstat on the open
  // descriptor then decides, so a file swapped after a stat cannot slip through.
  Fd fd(::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC));
  if (fd.get() < 0) fail_errno(path, what, errno);
  struct stat st {};
  if (::fstat(fd.get(), &st) != 0) fail_errno(path, what, errno);
  check_regular(path, what, st);
  check_size(path, what, uint64_t(st.st_size), max_bytes);
  std::string text(size_t(st.st_size), '\0');
  size_t got = 0;
  while (got < text.size()) {
    const ssize_t n = ::read(fd.get(), text.data() + got, text.size() - got);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) fail_errno(path, what, errno);
    if (n == 0) break;  // the file shrank while we read it; the parser judges what is there
    got += size_t(n);
  }
  text.resize(got);
  // A file that grew past the cap since fstat is read up to the cap and refused.
  char extra = 0;
  if (got == text.size() && got == max_bytes && ::read(fd.get(), &extra, 1) == 1)
    check_size(path, what, max_bytes + 1, max_bytes);
  return text;
}

uint64_t require_regular_file(const std::filesystem::path& path, std::string_view what) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) fail_errno(path, what, errno);
  check_regular(path, what, st);
  return uint64_t(st.st_size);
}

bool has_sqlite_header(const std::filesystem::path& path) {
  static constexpr char kHeader[16] = {'S', 'Q', 'L', 'i', 't', 'e', ' ', 'f',
                                       'o', 'r', 'm', 'a', 't', ' ', '3', '\0'};
  Fd fd(::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC));
  if (fd.get() < 0) return false;
  struct stat st {};
  if (::fstat(fd.get(), &st) != 0 || !S_ISREG(st.st_mode)) return false;
  char head[16];
  size_t got = 0;
  while (got < sizeof head) {
    const ssize_t n = ::read(fd.get(), head + got, sizeof head - got);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    got += size_t(n);
  }
  return got == sizeof head && std::memcmp(head, kHeader, sizeof head) == 0;
}

}  // namespace qmigrate::detail
