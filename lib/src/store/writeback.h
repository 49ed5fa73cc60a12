// Internal: starts the kernel's writeback of a file while a large write to it goes on, so that
// the disk works while the rest of the payload is still being packed and handed to SQLite; the
// commit's fsync then waits for what is left, not for all of it. Only a hint: durability stays
// the commit's fsync, a failure is ignored, and where sync_file_range does not exist (not
// Linux) nothing happens. Measured in docs/performance.md ("What the disk allows").
#pragma once

#include <cstdint>
#include <filesystem>

namespace qmigrate::detail {

class EarlyWriteback {
 public:
  // Bytes handed to the file between two starts of its writeback.
  static constexpr uint64_t kEvery = uint64_t{32} << 20;

  // Hints for `file`, opened for reading at the first hint (the writeback is the inode's,
  // whoever opened it); a file that cannot be opened gets no hints.
  explicit EarlyWriteback(std::filesystem::path file);
  ~EarlyWriteback();
  EarlyWriteback(const EarlyWriteback&) = delete;
  EarlyWriteback& operator=(const EarlyWriteback&) = delete;

  // Counts `bytes` handed to the writer of the file; every kEvery bytes, starts the writeback
  // of the pages the file has dirty, without waiting for it.
  void wrote(uint64_t bytes);

 private:
  std::filesystem::path file_;
  int fd_ = -1;
  uint64_t pending_ = 0;
};

}  // namespace qmigrate::detail
