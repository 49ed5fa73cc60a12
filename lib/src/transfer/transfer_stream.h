// Internal: transfer() block by block, for a consumer that takes the table in blocks (the
// migration's streamed store write), so that the target table is never held whole in memory.
#pragma once

#include <cstdint>
#include <memory>
#include <span>

#include "qmigrate/transfer.h"

namespace qmigrate::detail {

class TransferStream {
 public:
  // Validates and tabulates as transfer() does (the same errors); borrows the source tables'
  // values, which must outlive the stream. options.progress is not called.
  TransferStream(const Schema& target, std::span<const TransferSource> sources,
                 const TransferOptions& options);
  TransferStream(const TransferStream&) = delete;
  TransferStream& operator=(const TransferStream&) = delete;
  ~TransferStream();

  // Computes pairs [first, first + q.size()) as transfer() computes them. Returns 0 when it
  // wrote every span; k >= 1 when the block is exact and it wrote q alone (lo and hi equal q,
  // every pair has the k sources). REQUIRES: first is a multiple of 2^14 (the engine's block),
  // lo, hi and sources as long as q.
  uint32_t fill(uint64_t first, std::span<double> q, std::span<double> lo, std::span<double> hi,
                std::span<uint32_t> sources);

  // The statistics of the whole table, once every pair was filled.
  TransferStats stats() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace qmigrate::detail
