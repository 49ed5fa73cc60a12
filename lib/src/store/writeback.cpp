// EarlyWriteback (store/writeback.h).
#include "store/writeback.h"

#if defined(__linux__)
#include <fcntl.h>
#include <unistd.h>
#endif

namespace qmigrate::detail {

EarlyWriteback::EarlyWriteback(const std::filesystem::path& file) {
#if defined(__linux__)
  fd_ = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
#else
  (void)file;
#endif
}

EarlyWriteback::~EarlyWriteback() {
#if defined(__linux__)
  if (fd_ >= 0) ::close(fd_);
#endif
}

void EarlyWriteback::wrote(uint64_t bytes) {
  pending_ += bytes;
  if (pending_ < kEvery || fd_ < 0) return;
  pending_ = 0;
#if defined(__linux__)
  // SYNC_FILE_RANGE_WRITE alone: start writing the dirty pages back, wait for nothing.
  (void)::sync_file_range(fd_, 0, 0, SYNC_FILE_RANGE_WRITE);
#endif
}

}  // namespace qmigrate::detail
