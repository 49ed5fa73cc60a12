// The learner's per-pair arrays (visit counts, and any array a learning rule adds) as payload
// chunks next to the learner record, in the layout of a table's payload (store/format.h): the
// array's little-endian bytes cut into chunks of store_format::kChunkBytes (the last holds the
// rest), each stored as one record of kind kPayloadRecordKind, version 1, whose bytes are the
// raw chunk (Codec::kRaw) or one zstd frame of it when that saves at least 10% (Codec::kZstd).
// The store checksums every record's stored bytes; the manifest in the learner record
// (PayloadArray) holds each chunk's codec, stored length and the XXH3-64 of its raw bytes, so a
// chunk from another save, or one that does not decode to its bytes, is found on restore.
//
// A chunk's record key is "<learner record key>#<array name>.<chunk index>", for example
// "agent/crossroad#visits.0". These names and numbers are written to disk; do not change them.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "agent/learner_state.h"
#include "qmigrate/store.h"

namespace qmigrate::agent {

inline constexpr std::string_view kPayloadRecordKind = "qmigrate.agent.payload";
inline constexpr uint32_t kPayloadRecordVersion = 1;

// The record key of chunk `chunk` of array `array` of the learner record `record_key`.
std::string payload_key(std::string_view record_key, std::string_view array, uint64_t chunk);

// What write_array did.
struct PayloadWrite {
  uint64_t chunks_written = 0;
  uint64_t chunks_unchanged = 0;
};

// Writes `data` (elements of `element_size` bytes in native byte order) as the chunks of array
// `name` of record `record_key` and returns its manifest entry. With `previous` (the entry of
// the record being replaced, whose chunk records `existing` lists with their stored lengths),
// a chunk whose raw bytes have the checksum and length of the previous one is not written again.
// REQUIRES: inside a Store::Transaction, data.size() % element_size == 0.
PayloadArray write_array(Store& store, std::string_view record_key, std::string_view name,
                         std::span<const std::byte> data, uint32_t element_size,
                         const PayloadArray* previous, const std::vector<RecordInfo>& existing,
                         PayloadWrite& report);

// Removes the payload chunk records of `record_key` that `arrays` does not list (left from a
// save of a larger table, or of an array no longer saved). `existing` is store.records().
void remove_stale_chunks(Store& store, std::string_view record_key,
                         const std::vector<PayloadArray>& arrays,
                         const std::vector<RecordInfo>& existing);

// Reads array `entry` of record `record_key` into `out` (native byte order). Throws
// Error(kCorruption) naming `origin` when the entry does not describe `out` (element size,
// count, chunk layout) or a chunk is missing, of another kind, or does not decode to the bytes
// the manifest describes.
void read_array(const Store& store, std::string_view record_key, const PayloadArray& entry,
                std::span<std::byte> out, uint32_t element_size, std::string_view origin);

}  // namespace qmigrate::agent
