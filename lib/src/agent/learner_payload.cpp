// Payload chunks of the learner's per-pair arrays (format in agent/learner_payload.h).
#include "agent/learner_payload.h"

#include <xxhash.h>
#include <zstd.h>

#include <algorithm>
#include <bit>
#include <cassert>
#include <cstring>
#include <memory>
#include <new>
#include <set>

#include "qmigrate/error.h"
#include "store/format.h"

namespace qmigrate::agent {
namespace {

namespace store_format = detail::store_format;

// The table chunks' rules (lib/src/store/store.cpp): zstd level 3, chunks below 256 bytes kept
// raw, a frame kept only when it saves at least 10%.
constexpr int kZstdLevel = 3;
constexpr uint64_t kMinCompressBytes = 256;
constexpr uint32_t kCodecRaw = static_cast<uint32_t>(store_format::Codec::kRaw);
constexpr uint32_t kCodecZstd = static_cast<uint32_t>(store_format::Codec::kZstd);

uint64_t chunk_count(uint64_t bytes) {
  return (bytes + store_format::kChunkBytes - 1) / store_format::kChunkBytes;
}

// Native <-> little-endian, in place (a no-op on little-endian hosts).
void to_little_endian(std::byte* data, size_t size, uint32_t element_size) {
  if constexpr (std::endian::native == std::endian::little) return;
  for (size_t i = 0; i + element_size <= size; i += element_size) {
    std::reverse(data + i, data + i + element_size);
  }
}

struct ZstdCFree {
  void operator()(ZSTD_CCtx* c) const noexcept { ZSTD_freeCCtx(c); }
};
struct ZstdDFree {
  void operator()(ZSTD_DCtx* c) const noexcept { ZSTD_freeDCtx(c); }
};

}  // namespace

std::string payload_key(std::string_view record_key, std::string_view array, uint64_t chunk) {
  return std::string(record_key) + "#" + std::string(array) + "." + std::to_string(chunk);
}

PayloadArray write_array(Store& store, std::string_view record_key, std::string_view name,
                         std::span<const std::byte> data, uint32_t element_size,
                         const PayloadArray* previous, const std::vector<RecordInfo>& existing,
                         PayloadWrite& report) {
  assert(element_size > 0 && data.size() % element_size == 0);
  PayloadArray entry;
  entry.name = std::string(name);
  entry.element_size = element_size;
  entry.elements = data.size() / element_size;
  const uint64_t chunks = chunk_count(data.size());
  const bool comparable = previous != nullptr && previous->name == name &&
                          previous->element_size == element_size &&
                          previous->elements == entry.elements && previous->chunks.size() == chunks;
  std::unique_ptr<ZSTD_CCtx, ZstdCFree> context(ZSTD_createCCtx());
  if (!context) throw std::bad_alloc();
  std::vector<std::byte> little;  // the chunk in little-endian order (big-endian hosts only)
  std::vector<std::byte> frame;
  for (uint64_t c = 0; c < chunks; ++c) {
    const uint64_t first = c * store_format::kChunkBytes;
    const uint64_t length = std::min<uint64_t>(store_format::kChunkBytes, data.size() - first);
    const std::byte* raw = data.data() + first;
    if constexpr (std::endian::native != std::endian::little) {
      little.assign(raw, raw + length);
      to_little_endian(little.data(), little.size(), element_size);
      raw = little.data();
    }
    PayloadChunk chunk;
    chunk.checksum = XXH3_64bits(raw, length);
    const std::string key = payload_key(record_key, name, c);
    if (comparable && previous->chunks[c].checksum == chunk.checksum) {
      const auto kept = std::find_if(existing.begin(), existing.end(),
                                     [&](const RecordInfo& r) { return r.key == key; });
      if (kept != existing.end() && kept->kind == kPayloadRecordKind &&
          kept->bytes == previous->chunks[c].stored_bytes) {
        entry.chunks.push_back(previous->chunks[c]);
        ++report.chunks_unchanged;
        continue;
      }
    }
    StoredRecord record;
    record.kind = std::string(kPayloadRecordKind);
    record.version = kPayloadRecordVersion;
    chunk.codec = kCodecRaw;
    if (length >= kMinCompressBytes) {
      frame.resize(length - length / 10);
      const size_t size =
          ZSTD_compressCCtx(context.get(), frame.data(), frame.size(), raw, length, kZstdLevel);
      if (!ZSTD_isError(size)) {  // dstSize_tooSmall: it would not save enough
        chunk.codec = kCodecZstd;
        record.bytes.assign(frame.begin(), frame.begin() + static_cast<std::ptrdiff_t>(size));
      }
    }
    if (chunk.codec == kCodecRaw) record.bytes.assign(raw, raw + length);
    chunk.stored_bytes = record.bytes.size();
    store.put_record(key, record);
    entry.chunks.push_back(chunk);
    ++report.chunks_written;
  }
  return entry;
}

void remove_stale_chunks(Store& store, std::string_view record_key,
                         const std::vector<PayloadArray>& arrays,
                         const std::vector<RecordInfo>& existing) {
  std::set<std::string> current;
  for (const PayloadArray& a : arrays) {
    for (uint64_t c = 0; c < a.chunks.size(); ++c)
      current.insert(payload_key(record_key, a.name, c));
  }
  const std::string prefix = std::string(record_key) + "#";
  std::vector<std::string> stale;
  for (const RecordInfo& r : existing) {
    if (r.kind != kPayloadRecordKind || !r.key.starts_with(prefix) || current.contains(r.key))
      continue;
    // Only "<key>#<name>.<digits>" with a name free of '#' and '.': never another record's
    // chunk (whose key has more after the prefix).
    const std::string_view rest = std::string_view(r.key).substr(prefix.size());
    const size_t dot = rest.find('.');
    if (dot == std::string_view::npos || dot == 0 || rest.substr(0, dot).find('#') != rest.npos)
      continue;
    const std::string_view digits = rest.substr(dot + 1);
    if (digits.empty() ||
        !std::all_of(digits.begin(), digits.end(), [](char ch) { return ch >= '0' && ch <= '9'; }))
      continue;
    stale.push_back(r.key);
  }
  if (!stale.empty()) store.remove_records(stale);
}

void read_array(const Store& store, std::string_view record_key, const PayloadArray& entry,
                std::span<std::byte> out, uint32_t element_size, std::string_view origin) {
  const auto corrupt = [&](const std::string& why) {
    return Error(Error::Kind::kCorruption, std::string(origin) + ": the learner record's array " +
                                               entry.name + " is damaged (" + why + ")");
  };
  if (entry.element_size != element_size || out.size() % element_size != 0 ||
      entry.elements != out.size() / element_size) {
    throw corrupt("it holds " + std::to_string(entry.elements) + " elements of " +
                  std::to_string(entry.element_size) + " bytes, the table needs " +
                  std::to_string(out.size() / element_size) + " of " +
                  std::to_string(element_size));
  }
  if (entry.chunks.size() != chunk_count(out.size())) {
    throw corrupt(std::to_string(entry.chunks.size()) + " chunks, expected " +
                  std::to_string(chunk_count(out.size())));
  }
  std::unique_ptr<ZSTD_DCtx, ZstdDFree> context(ZSTD_createDCtx());
  if (!context) throw std::bad_alloc();
  for (uint64_t c = 0; c < entry.chunks.size(); ++c) {
    const PayloadChunk& chunk = entry.chunks[c];
    const std::string key = payload_key(record_key, entry.name, c);
    const uint64_t first = c * store_format::kChunkBytes;
    const uint64_t length = std::min<uint64_t>(store_format::kChunkBytes, out.size() - first);
    std::byte* destination = out.data() + first;
    const std::optional<StoredRecord> record = store.get_record(key);  // checksum verified
    if (!record) throw corrupt("its chunk record '" + key + "' is missing");
    if (record->kind != kPayloadRecordKind || record->version != kPayloadRecordVersion) {
      throw corrupt("'" + key + "' is a '" + record->kind + "' record of version " +
                    std::to_string(record->version));
    }
    if (record->bytes.size() != chunk.stored_bytes) {
      throw corrupt("chunk " + std::to_string(c) + " has " + std::to_string(record->bytes.size()) +
                    " bytes, the manifest says " + std::to_string(chunk.stored_bytes));
    }
    if (chunk.codec == kCodecRaw) {
      if (record->bytes.size() != length) {
        throw corrupt("raw chunk " + std::to_string(c) + " is not " + std::to_string(length) +
                      " bytes long");
      }
      std::memcpy(destination, record->bytes.data(), length);
    } else if (chunk.codec == kCodecZstd) {
      const std::byte* stored = record->bytes.data();
      const size_t size = record->bytes.size();
      if (ZSTD_getFrameContentSize(stored, size) != length ||
          ZSTD_findFrameCompressedSize(stored, size) != size) {
        throw corrupt("chunk " + std::to_string(c) + " is not one zstd frame of " +
                      std::to_string(length) + " bytes");
      }
      const size_t decoded = ZSTD_decompressDCtx(context.get(), destination, length, stored, size);
      if (ZSTD_isError(decoded) || decoded != length) {
        throw corrupt("chunk " + std::to_string(c) + " does not decode");
      }
    } else {
      throw corrupt("chunk " + std::to_string(c) + " has the unknown codec " +
                    std::to_string(chunk.codec));
    }
    if (XXH3_64bits(destination, length) != chunk.checksum) {
      throw corrupt("chunk " + std::to_string(c) + " does not match its checksum");
    }
    to_little_endian(destination, length, element_size);  // little-endian -> native: the same swap
  }
}

}  // namespace qmigrate::agent
