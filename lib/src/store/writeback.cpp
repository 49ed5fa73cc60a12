// EarlyWriteback (store/writeback.h).
#include "store/writeback.h"

#include <utility>

#if defined(__linux__)
#include <fcntl.h>
#include <unistd.h>
#endif

namespace qmigrate::detail {

EarlyWriteback::EarlyWriteback(std::filesystem::path file) : file_(std::move(file)) {}

EarlyWriteback::~EarlyWriteback() {
#if defined(__linux__)
  if (fd_ >= 0) ::close(fd_);
#endif
}

void EarlyWriteback::wrote(uint64_t bytes) {
  pending_ += bytes;
  if (pending_ < kEvery) return;
  pending_ = 0;
#if defined(__linux__)
  // Opened at the first step only: a small write (an agent's save) costs nothing.
  if (fd_ == -1) fd_ = ::open(file_.c_str(), O_RDONLY | O_CLOEXEC);
  // SYNC_FILE_RANGE_WRITE alone: start writing the dirty pages back, wait for nothing.
  if (fd_ >= 0) (void)::sync_file_range(fd_, 0, 0, SYNC_FILE_RANGE_WRITE);
#endif
}

}  // namespace qmigrate::detail
