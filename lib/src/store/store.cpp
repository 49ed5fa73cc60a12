// The store: qmigrate's SQLite file format (store/format.h) behind qmigrate/store.h.
//
// Reading validates before it allocates: a table's schema JSON must parse and agree with the
// row's counts, and every chunk's index and length must be the ones the schema implies, before
// any buffer sized by the table is made. Each chunk's stored bytes are checked against their
// XXH3-64 checksum before anything is decoded; a raw chunk is read straight into its place in
// the result, a zstd chunk is decompressed straight into it (after its frame's content size
// was checked against the length the schema implies).
//
// Chunks flow in batches (in_batches): SQLite is used by the calling thread only, in chunk
// order, while compression, checksums and decompression of the neighbouring batch run on TBB.
#include "qmigrate/store.h"

#include <sys/stat.h>
#include <sys/statvfs.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/partitioner.h>
#include <tbb/task_arena.h>
#include <tbb/task_group.h>
#include <unistd.h>
#include <xxhash.h>
#include <zstd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cassert>
#include <chrono>
#include <cinttypes>
#include <climits>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <exception>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <system_error>
#include <utility>

#include "common/huge_pages.h"
#include "common/input_file.h"
#include "common/json_parse.h"
#include "qmigrate/error.h"
#include "qmigrate/version.h"
#include "store/format.h"
#include "store/sqlite.h"
#include "store/values.h"
#include "store/writeback.h"

namespace qmigrate {

namespace store_format = detail::store_format;
using detail::BlobReader;
using detail::Db;
using detail::Statement;

namespace {

constexpr bool kLittleEndian = std::endian::native == std::endian::little;
static_assert(kLittleEndian || std::endian::native == std::endian::big,
              "mixed-endian hosts are not supported");

std::string hex64(uint64_t value) {
  char text[17];
  std::snprintf(text, sizeof text, "%016" PRIx64, value);
  return text;
}

// Canonical (big-endian) form, as printed by `xxhsum -H2`.
std::string hex128(XXH128_hash_t hash) { return hex64(hash.high64) + hex64(hash.low64); }

std::string checksum_of(const std::byte* data, size_t size) {
  return hex64(XXH3_64bits(data, size));
}

std::string in_quotes(std::string_view name) {
  std::string text;  // built by appending: GCC 12 warns (-Wrestrict) falsely on "'" + std::string
  text.reserve(name.size() + 2);
  text += '\'';
  text += name;
  text += '\'';
  return text;
}

// Converts `count` elements of `size` bytes between little-endian and native order, in place
// (big-endian hosts only: its calls are discarded elsewhere).
[[maybe_unused]] void swap_elements(std::byte* data, size_t count, size_t size) {
  for (size_t i = 0; i < count; ++i) std::reverse(data + i * size, data + (i + 1) * size);
}

// XORs `length` bytes of `other` into `bytes` (a kXorQ chunk's frame, decoded, with q's chunk).
void xor_into(std::byte* bytes, const std::byte* other, size_t length) {
  for (size_t i = 0; i < length; ++i) bytes[i] ^= other[i];
}

// The raw bytes of a kMidrange chunk of `length` bytes from those of its lo and hi chunks (all
// little-endian float64).
void derive_midrange(const std::byte* lo, const std::byte* hi, std::byte* q, size_t length) {
  const size_t count = length / sizeof(double);
  const auto value_at = [](const std::byte* bytes, size_t i) {
    uint64_t bits;
    std::memcpy(&bits, bytes + i * sizeof bits, sizeof bits);
    if constexpr (!kLittleEndian) bits = __builtin_bswap64(bits);
    return std::bit_cast<double>(bits);
  };
  for (size_t i = 0; i < count; ++i) {
    uint64_t bits =
        std::bit_cast<uint64_t>(store_format::midrange(value_at(lo, i), value_at(hi, i)));
    if constexpr (!kLittleEndian) bits = __builtin_bswap64(bits);
    std::memcpy(q + i * sizeof bits, &bits, sizeof bits);
  }
}

bool is_chunked_hash(std::string_view content_hash) {
  return content_hash.starts_with(store_format::kChunkedHashPrefix);
}

// The XXH3-128 content hash of a table's payload, fed its raw chunks in field and chunk order:
// of their bytes, or (chunked, format 4) of each chunk's canonical XXH3-64, which for a chunk
// stored raw is its checksum.
class ContentHash {
 public:
  explicit ContentHash(bool chunked = false) : chunked_(chunked), state_(XXH3_createState()) {
    if (state_ == nullptr) throw std::bad_alloc();
    XXH3_128bits_reset(state_.get());
  }
  static uint64_t digest(const std::byte* data, size_t size) { return XXH3_64bits(data, size); }
  bool chunked() const { return chunked_; }
  void update(const std::byte* data, size_t size) {
    if (chunked_) {
      add_digest(digest(data, size));
    } else {
      XXH3_128bits_update(state_.get(), data, size);
    }
  }
  void add_digest(uint64_t digest) {
    XXH64_canonical_t canonical;
    XXH64_canonicalFromHash(&canonical, digest);
    XXH3_128bits_update(state_.get(), canonical.digest, sizeof canonical.digest);
  }
  std::string hex() const {
    const std::string hash = hex128(XXH3_128bits_digest(state_.get()));
    return chunked_ ? std::string(store_format::kChunkedHashPrefix) + hash : hash;
  }

 private:
  struct Free {
    void operator()(XXH3_state_t* state) const noexcept { XXH3_freeState(state); }
  };
  bool chunked_;
  std::unique_ptr<XXH3_state_t, Free> state_;
};

// A read snapshot across several statements; joins an open transaction.
class ReadScope {
 public:
  explicit ReadScope(const Db& db) : db_(db), owner_(sqlite3_get_autocommit(db.get()) != 0) {
    if (owner_) db_.exec("BEGIN", "starting a read transaction");
  }
  ~ReadScope() {
    if (owner_) db_.exec_noexcept("COMMIT");  // ends a read transaction; cannot lose data
  }
  ReadScope(const ReadScope&) = delete;
  ReadScope& operator=(const ReadScope&) = delete;

 private:
  const Db& db_;
  bool owner_;
};

// One write: BEGIN IMMEDIATE ... COMMIT on its own, or a SAVEPOINT inside an open transaction
// (Store::Transaction), so that a failed write leaves the outer transaction as it was.
class WriteScope {
 public:
  WriteScope(const Db& db, std::string what) : db_(db), what_(std::move(what)) {
    nested_ = sqlite3_get_autocommit(db.get()) == 0;
    db_.exec(nested_ ? "SAVEPOINT qmigrate_write" : "BEGIN IMMEDIATE", what_);
  }
  ~WriteScope() {
    if (done_) return;
    if (nested_) {
      db_.exec_noexcept("ROLLBACK TO qmigrate_write");
      db_.exec_noexcept("RELEASE qmigrate_write");
    } else {
      db_.exec_noexcept("ROLLBACK");
    }
  }
  WriteScope(const WriteScope&) = delete;
  WriteScope& operator=(const WriteScope&) = delete;

  void commit() {
    db_.exec(nested_ ? "RELEASE qmigrate_write" : "COMMIT", what_);
    done_ = true;
  }

 private:
  const Db& db_;
  std::string what_;
  bool nested_ = false;
  bool done_ = false;
};

// Where damage is reported: thrown as the first problem (read) or collected (verify).
class Problems {
 public:
  explicit Problems(std::vector<std::string>* collect = nullptr) : collect_(collect) {}
  bool collecting() const { return collect_ != nullptr; }
  void add(std::string message) {
    if (collect_ == nullptr) throw Error(Error::Kind::kCorruption, std::move(message));
    // A damaged lo or hi chunk is also met through the kMidrange q chunk computed from it.
    if (std::find(collect_->begin(), collect_->end(), message) != collect_->end()) return;
    collect_->push_back(std::move(message));
  }
  // For an Error raised by SQLite or a decoder while checking.
  void add(const Error& error) {
    if (collect_ == nullptr) throw error;
    collect_->push_back(error.what());
  }

 private:
  std::vector<std::string>* collect_;
};

struct TableRow {
  int64_t id = 0;
  int64_t schema_ref = 0;
  TableInfo info;
};

struct ChunkRef {
  int64_t rowid = 0;
  uint64_t bytes = 0;                                     // raw length
  uint64_t stored = 0;                                    // length of the stored value
  store_format::Codec codec = store_format::Codec::kRaw;  // never kSameAsQ: see shared
  std::string checksum;                                   // of the stored bytes
  bool shared = false;  // a kSameAsQ chunk: this is q's chunk, read in its place
  // A kMidrange chunk: the lo and hi chunks it is computed from (both raw or zstd).
  std::shared_ptr<const std::array<ChunkRef, 2>> midrange_of;
  // A kXorQ chunk: q's chunk of the same index (raw or zstd), XORed with its decoded frame.
  std::shared_ptr<const ChunkRef> xor_of;
};

struct FieldPlan {
  size_t field = 0;  // index into store_format::kFields
  uint64_t bytes = 0;
  std::vector<ChunkRef> chunks;
};

// A table's payload layout, validated against its schema, and the rules of its values.
struct TablePlan {
  Schema schema;
  std::vector<FieldPlan> fields;
  uint64_t total_bytes = 0;
  detail::ValueRules rules;
};

// Which fields a read wants, by index into store_format::kFields.
using FieldMask = std::array<bool, 4>;

FieldMask mask_of(const ReadOptions& options) {
  return {options.q, options.lo, options.hi, options.sources};
}

// The checksum of table_checks (see store/format.h).
std::string table_checksum(const TableInfo& info, std::string_view schema_json) {
  std::string text;
  const auto add = [&](std::string_view part) {
    text += std::to_string(part.size());
    text += ':';
    text += part;
    text += '\n';
  };
  add(info.name);
  add(info.schema_id);
  add(std::to_string(info.states));
  add(std::to_string(info.actions));
  add(info.migrated ? "1" : "0");
  add(info.created);
  add(info.content_hash);
  add(info.lineage_json);
  add(schema_json);
  return checksum_of(reinterpret_cast<const std::byte*>(text.data()), text.size());
}

constexpr const char* kTableColumns =
    "SELECT id, name, schema, states, actions, migrated, created, content_hash, lineage, "
    "schema_ref FROM tables";

TableRow row_from(const Statement& st) {
  TableRow row;
  row.id = st.int_at(0, "id");
  row.info.name = st.text_at(1, "name");
  row.info.schema_id = st.text_at(2, "schema");
  const int64_t states = st.int_at(3, "states");
  const int64_t actions = st.int_at(4, "actions");
  const int64_t migrated = st.int_at(5, "migrated");
  row.info.created = st.text_at(6, "created");
  row.info.content_hash = st.text_at(7, "content_hash");
  row.info.lineage_json = st.text_at(8, "lineage");
  row.schema_ref = st.int_at(9, "schema_ref");
  if (states < 1 || actions < 1 || (migrated != 0 && migrated != 1)) {
    throw Error(Error::Kind::kCorruption,
                st.what() + ": table " + in_quotes(row.info.name) +
                    " has invalid metadata (states " + std::to_string(states) + ", actions " +
                    std::to_string(actions) + ", migrated " + std::to_string(migrated) + ")");
  }
  row.info.states = static_cast<uint64_t>(states);
  row.info.actions = static_cast<uint64_t>(actions);
  row.info.migrated = migrated == 1;
  return row;
}

// --- chunk batches and codecs ------------------------------------------------------------

// Runs items 0..count-1 of `slots.size() / 2`-sized batches through three steps: produce(i, slot)
// and consume(i, slot) on the calling thread in item order, work(slot) on TBB in parallel. Two
// batches are in flight: work on batch b overlaps producing b+1 and consuming b-1. work must
// not throw (it records its failures in the slot).
template <class Slot, class Produce, class Work, class Consume>
void in_batches(std::vector<Slot>& slots, size_t count, Produce&& produce, Work&& work,
                Consume&& consume) {
  const size_t batch = slots.size() / 2;
  assert(batch >= 1);
  const size_t batches = (count + batch - 1) / batch;
  const auto begin_of = [&](size_t b) { return b * batch; };
  const auto end_of = [&](size_t b) { return std::min(count, (b + 1) * batch); };
  const auto slot = [&](size_t i) -> Slot& { return slots[(i / batch) % 2 * batch + i % batch]; };
  tbb::task_group group;
  const auto start = [&](size_t b) {
    group.run([&, b] {
      tbb::parallel_for(
          tbb::blocked_range<size_t>(begin_of(b), end_of(b), 1),
          [&](const tbb::blocked_range<size_t>& range) {
            for (size_t i = range.begin(); i != range.end(); ++i) work(slot(i));
          },
          tbb::simple_partitioner());
    });
  };
  if (batches == 0) return;
  try {
    for (size_t i = begin_of(0); i < end_of(0); ++i) produce(i, slot(i));
    start(0);
    for (size_t b = 0; b < batches; ++b) {
      if (b + 1 < batches) {
        for (size_t i = begin_of(b + 1); i < end_of(b + 1); ++i) produce(i, slot(i));
      }
      group.wait();
      if (b + 1 < batches) start(b + 1);
      for (size_t i = begin_of(b); i < end_of(b); ++i) consume(i, slot(i));
    }
  } catch (...) {
    group.cancel();
    try {
      group.wait();
    } catch (...) {  // work does not throw; nothing to add to the first exception
    }
    throw;
  }
}

// Items per batch: one per thread of the current arena, so two batches keep 2 chunks in flight
// per thread (at most 32 in all, each at most kChunkBytes of buffers).
size_t batch_size() {
  return std::clamp<size_t>(static_cast<size_t>(tbb::this_task_arena::max_concurrency()), 1, 16);
}

// zstd level of new chunks, measured with bench/store_bench (2 cores): on a table whose values
// repeat every 4,096 pairs, level 3 (dfast) finds the 32 KiB-distant repeats (0.85 MB file,
// write 60 ms) where levels 1 and below do not (18-28 MB, write 460-700 ms); on random content
// every level costs about the same (the chunks stay raw); real migrations store ~5 KB per chunk
// at any level.
constexpr int kZstdLevel = 3;
// A large chunk is compressed at the first (fastest) of these levels whose sample comes out at
// most 10% larger than at kZstdLevel. On a migrated table's lo values (zstd 1.5, 2-core
// machine, zstd's own benchmark on one 4 MiB chunk): level 3 2.11x smaller at 120-250 MB/s,
// level 1 2.11x at 270-540 MB/s, level -1 2.02x at 560 MB/s; a table whose repeats only
// kZstdLevel finds keeps kZstdLevel. Level -3 (zstd 1.5.4, `zstd -b --fast=3`, on a 4 MiB chunk
// of a refinement's lo) is as small as -1 (2.02x) at 2.0 GB/s against 1.4 GB/s. On 32 MB of a
// coarsening's lo and of a refinement's q (`zstd -b --fast=N -B4194304`): level 3 2.07x at 290
// MB/s, -3 1.99x at 1.9 GB/s, -5 1.81x at 2.1 GB/s, -7 1.99x at 2.5 GB/s, -10 1.98x at 2.7 GB/s.
constexpr std::array<int, 5> kFastZstdLevels = {-10, -7, -3, -1, 1};
// Chunks smaller than this are kept raw (a zstd frame has ~10-20 bytes of overhead).
constexpr uint64_t kMinCompressBytes = 256;
// zstd level of kXorQ frames (mostly zero bytes): on a 4 MiB chunk, with 1/8 of its words
// random, level 1 gives 7.0x at 840 MB/s, level 3 7.0x at 560 MB/s, level -3 6.4x at 1.3 GB/s;
// with 24 random words in it, level 1 stores 558 bytes at 16 GB/s (`zstd -b`, 2-core machine).
constexpr int kXorZstdLevel = 1;

// Whether a float64 chunk is near another of `length` bytes: in every run of 4,096 elements, the
// XOR of the two changes from one element to the next at most 1,024 times (a few differing
// values, or a stretch where both are constant: an uncovered region's NaN against q's default).
// Then the XOR compresses to at most about a third of the chunk, and a lo or hi chunk near q's
// is stored as that (kXorQ). Writes the XOR to `xor_out` (when not nullptr) as far as it goes;
// a chunk that is not near is found in its first run, as a rule.
bool is_near(const std::byte* a, const std::byte* b, size_t length, std::byte* xor_out) {
  constexpr size_t kRun = 4096;
  constexpr size_t kMaxChanges = kRun / 4;
  const size_t count = length / sizeof(uint64_t);
  uint64_t before = 0;
  for (size_t first = 0; first < count; first += kRun) {
    size_t changes = 0;
    for (size_t i = first; i < std::min(count, first + kRun); ++i) {
      uint64_t x;
      uint64_t y;
      std::memcpy(&x, a + i * sizeof x, sizeof x);
      std::memcpy(&y, b + i * sizeof y, sizeof y);
      x ^= y;
      changes += x != before;
      before = x;
      if (xor_out != nullptr) std::memcpy(xor_out + i * sizeof x, &x, sizeof x);
    }
    if (changes > kMaxChanges) return false;
  }
  return true;
}

// The capacity for a compressed chunk: it is kept only when it saves at least 10%.
uint64_t packed_capacity(uint64_t length) { return length - length / 10; }

// A chunk larger than this is compressed only when its first kSampleBytes save 10% at the same
// level: on incompressible content (random Q-values) that costs 1/32 of compressing the chunk
// (180 MB/s per core at level 3 on the 2-core machine). A chunk whose redundancy lies only
// beyond its first 128 KiB is then stored raw (still correct, only larger).
constexpr uint64_t kSampleBytes = uint64_t{128} << 10;

struct ZstdFree {
  void operator()(ZSTD_CCtx* context) const noexcept { ZSTD_freeCCtx(context); }
  void operator()(ZSTD_DCtx* context) const noexcept { ZSTD_freeDCtx(context); }
};

// One compression and one decompression context per thread, reused across chunks and calls.
ZSTD_CCtx* thread_cctx() {
  thread_local std::unique_ptr<ZSTD_CCtx, ZstdFree> context(ZSTD_createCCtx());
  return context.get();
}
ZSTD_DCtx* thread_dctx() {
  thread_local std::unique_ptr<ZSTD_DCtx, ZstdFree> context(ZSTD_createDCtx());
  return context.get();
}

// A buffer that grows to the largest size asked for, without initializing its bytes. In 4 KiB
// pages: a compressed chunk touches only its own bytes of the 4 MiB bound (in 2 MiB pages, a
// table of 2^20 pairs peaked at 1.55x its payload, in 4 KiB ones 1.46x), and the buffers are
// reused block after block, so their first touches do not grow with the table.
class Buffer {
 public:
  std::byte* get(size_t size) {
    if (size > capacity_) {
      data_.reset();
      data_ = std::make_unique_for_overwrite<std::byte[]>(size);
      capacity_ = size;
    }
    return data_.get();
  }

 private:
  std::unique_ptr<std::byte[]> data_;
  size_t capacity_ = 0;
};

// Decompresses one zstd chunk whose stored bytes passed their checksum into `destination`
// (exactly `length` bytes). Returns a problem description, empty on success.
std::string unpack(const std::byte* stored, size_t stored_size, std::byte* destination,
                   uint64_t length) {
  const unsigned long long claimed = ZSTD_getFrameContentSize(stored, stored_size);
  if (claimed == ZSTD_CONTENTSIZE_ERROR) return "invalid zstd frame";
  if (claimed == ZSTD_CONTENTSIZE_UNKNOWN) return "zstd frame without a content size";
  if (claimed != length) {
    return "zstd frame content size " + std::to_string(claimed) + ", expected " +
           std::to_string(length);
  }
  const size_t frame = ZSTD_findFrameCompressedSize(stored, stored_size);
  if (ZSTD_isError(frame) || frame != stored_size) {
    return ZSTD_isError(frame)
               ? std::string("invalid zstd frame (") + ZSTD_getErrorName(frame) + ")"
               : "zstd frame of " + std::to_string(frame) + " bytes followed by other data";
  }
  ZSTD_DCtx* context = thread_dctx();
  if (context == nullptr) throw std::bad_alloc();
  const size_t decoded = ZSTD_decompressDCtx(context, destination, length, stored, stored_size);
  if (ZSTD_isError(decoded))
    return std::string("undecodable zstd data (") + ZSTD_getErrorName(decoded) + ")";
  if (decoded != length) {
    return "zstd data decodes to " + std::to_string(decoded) + " bytes, expected " +
           std::to_string(length);
  }
  return {};
}

// One chunk on its way into the store: loaded (in stored byte order) on the calling thread,
// packed on TBB (compressed when that saves 10%, checksummed as stored).
struct PackSlot {
  Buffer swapped;  // big-endian hosts only: the chunk in stored byte order
  Buffer packed;   // the zstd frame (also of the sample)
  uint64_t length = 0;
  const std::byte* raw = nullptr;  // the chunk's little-endian bytes
  store_format::Codec codec = store_format::Codec::kRaw;
  const std::byte* stored = nullptr;
  size_t stored_size = 0;
  std::string checksum;
  std::exception_ptr failure;
  const std::byte* native = nullptr;   // the chunk in the table's memory
  const std::byte* same_as = nullptr;  // lo and hi: q's chunk of the same index, or nullptr
  // q of a migrated table in its full form: the lo and hi chunks of the same index, or nullptr
  const std::byte* midrange_lo = nullptr;
  const std::byte* midrange_hi = nullptr;
  // A block-by-block write: the chunk's content hash (ContentHash::digest of its raw bytes).
  bool want_digest = false;
  uint64_t digest = 0;
  // The stored chunk this one replaces (only_changed_chunks), when it is as long: a chunk equal
  // to it is kept as it is, found without compressing (a raw one by its checksum, a zstd one by
  // decoding its frame, several times faster than compressing).
  store_format::Codec previous_codec = store_format::Codec::kRaw;
  const std::string* previous_checksum = nullptr;
  Buffer previous_frame;  // the replaced zstd chunk's stored bytes
  size_t previous_size = 0;
  Buffer decoded;  // ... decoded

  // `data` is the chunk in memory (native order), straight from the table; `q_chunk` the
  // chunk of q it may equal (lo and hi only).
  void load(const std::byte* data, uint64_t size, size_t element_size,
            const std::byte* q_chunk = nullptr) {
    length = size;
    raw = data;
    native = data;
    same_as = q_chunk;
    midrange_lo = midrange_hi = nullptr;
    want_digest = false;
    previous_checksum = nullptr;
    failure = nullptr;
    if constexpr (!kLittleEndian) {
      std::byte* copy = swapped.get(length);
      std::memcpy(copy, raw, length);
      swap_elements(copy, length / element_size, element_size);
      raw = copy;
    }
  }

  // Whether the chunk equals the one it replaces; then that one's stored form is kept.
  bool is_previous() {
    if (previous_codec == store_format::Codec::kRaw) {
      checksum = checksum_of(raw, length);
      return checksum == *previous_checksum;
    }
    const std::byte* frame = previous_frame.get(previous_size);
    // A replaced chunk that fails its checksum or does not decode is simply written again.
    if (checksum_of(frame, previous_size) != *previous_checksum) return false;
    std::byte* bytes = decoded.get(length);
    if (!unpack(frame, previous_size, bytes, length).empty()) return false;
    if (std::memcmp(bytes, raw, length) != 0) return false;
    codec = store_format::Codec::kZstd;
    stored = frame;
    stored_size = previous_size;
    checksum = *previous_checksum;
    return true;
  }

  // Whether the chunk is midrange(lo, hi) of its lo and hi chunks bit for bit, and neither of
  // them is a reference to it (kSameAsQ: lo or hi equal to q, kXorQ: near q, see is_near).
  bool is_midrange() const {
    if (midrange_lo == nullptr) return false;
    const size_t count = length / sizeof(double);
    const auto* q = reinterpret_cast<const double*>(native);
    const auto* lo = reinterpret_cast<const double*>(midrange_lo);
    const auto* hi = reinterpret_cast<const double*>(midrange_hi);
    // In runs, so that a chunk that is not one is found at its first run.
    constexpr size_t kRun = 256;
    for (size_t first = 0; first < count; first += kRun) {
      bool equal = true;
      for (size_t i = first; i < std::min(count, first + kRun); ++i) {
        equal &= std::bit_cast<uint64_t>(q[i]) ==
                 std::bit_cast<uint64_t>(store_format::midrange(lo[i], hi[i]));
      }
      if (!equal) return false;
    }
    return !is_near(native, midrange_lo, length, nullptr) &&
           !is_near(native, midrange_hi, length, nullptr);
  }

  // lo and hi near q's chunk (is_near): stored as the zstd frame of their XOR when it saves
  // 10%. Whether it is tried depends only on the two chunks, so q's chunk, which makes the same
  // test (is_midrange), is then stored and never computed from this one.
  bool is_xor_of_q() {
    // Per thread, not per slot: it is needed only while this chunk is packed (half the memory
    // on 2 cores, where there are 2 slots per thread).
    thread_local Buffer xored;
    std::byte* x = xored.get(length);
    if (!is_near(native, same_as, length, x)) return false;
    // The XOR of native words is that of the stored little-endian ones, in native order.
    if constexpr (!kLittleEndian) swap_elements(x, length / sizeof(double), sizeof(double));
    ZSTD_CCtx* context = thread_cctx();
    if (context == nullptr) throw std::bad_alloc();
    const size_t capacity = packed_capacity(length);
    std::byte* frame = packed.get(capacity);
    const size_t size = ZSTD_compressCCtx(context, frame, capacity, x, length, kXorZstdLevel);
    if (ZSTD_isError(size)) return false;  // dstSize_tooSmall: it would not save enough
    codec = store_format::Codec::kXorQ;
    stored = frame;
    stored_size = size;
    checksum = checksum_of(stored, stored_size);
    return true;
  }

  void pack() noexcept {
    try {
      if (want_digest) digest = ContentHash::digest(raw, length);
      if (is_midrange()) {
        codec = store_format::Codec::kMidrange;  // a midrange migration's q
        stored = nullptr;
        stored_size = 0;
        checksum.clear();
        return;
      }
      if (same_as != nullptr && (same_as == native || std::memcmp(native, same_as, length) == 0)) {
        codec = store_format::Codec::kSameAsQ;  // bit for bit: an exact migration's lo and hi
        stored = nullptr;
        stored_size = 0;
        checksum.clear();
        return;
      }
      codec = store_format::Codec::kRaw;
      stored = raw;
      stored_size = length;
      checksum.clear();  // is_previous() may leave the raw bytes' checksum here
      if (previous_checksum != nullptr && is_previous()) return;
      if (same_as != nullptr && length >= kMinCompressBytes && is_xor_of_q()) return;
      ZSTD_CCtx* context = length >= kMinCompressBytes ? thread_cctx() : nullptr;
      int level = kZstdLevel;
      if (context != nullptr && length > 2 * kSampleBytes) {
        const size_t capacity = packed_capacity(kSampleBytes);
        const size_t size = ZSTD_compressCCtx(context, packed.get(capacity), capacity, raw,
                                              kSampleBytes, kZstdLevel);
        if (ZSTD_isError(size)) {
          context = nullptr;  // the sample does not save enough
        } else {
          // The fastest level whose sample is at most 10% larger.
          const size_t fast_capacity = size + size / 10;
          for (const int fast_level : kFastZstdLevels) {
            const size_t fast = ZSTD_compressCCtx(context, packed.get(fast_capacity), fast_capacity,
                                                  raw, kSampleBytes, fast_level);
            if (!ZSTD_isError(fast)) {
              level = fast_level;
              break;
            }
          }
        }
      }
      if (context != nullptr) {
        const size_t capacity = packed_capacity(length);
        std::byte* frame = packed.get(capacity);
        const size_t size = ZSTD_compressCCtx(context, frame, capacity, raw, length, level);
        if (!ZSTD_isError(size)) {  // dstSize_tooSmall: it would not save enough
          codec = store_format::Codec::kZstd;
          stored = frame;
          stored_size = size;
        }
      }
      if (codec == store_format::Codec::kRaw && checksum.empty() && want_digest) {
        checksum = hex64(digest);  // stored == raw: its XXH3-64, computed once
      } else if (codec != store_format::Codec::kRaw || checksum.empty()) {
        checksum = checksum_of(stored, stored_size);
      }
    } catch (...) {
      failure = std::current_exception();
    }
  }
};

uint64_t chunk_count(uint64_t bytes) {
  return (bytes + store_format::kChunkBytes - 1) / store_format::kChunkBytes;
}
uint64_t chunk_length(uint64_t bytes, uint64_t chunk) {
  return std::min(store_format::kChunkBytes, bytes - chunk * store_format::kChunkBytes);
}

}  // namespace

struct Store::Impl {
  std::filesystem::path path;
  Db db;
  StoreOptions options;
  // Bounds the TBB threads of chunk work (StoreOptions::threads); all cores when unset.
  std::unique_ptr<tbb::task_arena> arena;

  Impl(const std::filesystem::path& file, bool read_only, const StoreOptions& store_options)
      : path(file),
        db(file, read_only, store_options.busy_timeout, read_only && store_options.immutable),
        options(store_options) {
    if (options.threads > 0) arena = std::make_unique<tbb::task_arena>(options.threads);
  }
  ~Impl() {
    // The log of a WAL writer is emptied when it closes (readers may still hold it: then the
    // next writer's checkpoint does it).
    if (!db.read_only() && options.journal == StoreOptions::Journal::kWal)
      db.exec_noexcept("PRAGMA wal_checkpoint(TRUNCATE)");
  }
  Impl(const Impl&) = delete;
  Impl& operator=(const Impl&) = delete;

  // Runs `work` in the store's arena (or the caller's).
  template <class Work>
  decltype(auto) in_arena(Work&& work) const {
    if (arena) return arena->execute(std::forward<Work>(work));
    return work();
  }

  const std::string& file() const { return db.name(); }
  std::string place(std::string_view table) const { return file() + ": table " + in_quotes(table); }
  std::string place(std::string_view table, size_t field, uint64_t chunk) const {
    return place(table) + ", field " + std::string(store_format::kFields[field].name) + ", chunk " +
           std::to_string(chunk);
  }

  void require_writable() const {
    if (db.read_only()) throw Error(Error::Kind::kIo, file() + ": the store is open read-only");
  }

  // --- opening ---------------------------------------------------------------------------

  struct Header {
    int64_t application_id = 0;
    int64_t format_version = 0;
    bool empty = false;  // no application id and no schema objects: a new file
  };

  [[noreturn]] void damaged() const {
    throw Error(Error::Kind::kCorruption,
                file() + ": damaged or truncated database (" + sqlite3_errmsg(db.get()) + ")");
  }

  // REQUIRES: inside a transaction (ReadScope or WriteScope), so that the id, the version and
  // the objects are of one state of the file, also when another process is creating it.
  Header read_header() const {
    Header header;
    try {
      header.application_id = db.query_int("PRAGMA application_id", "reading the header");
      header.format_version = db.query_int("PRAGMA user_version", "reading the header");
    } catch (const Error& error) {
      if (error.kind() == Error::Kind::kUnsupported) {
        throw Error(Error::Kind::kUnsupported,
                    file() + ": not a qmigrate store (not an SQLite database)");
      }
      if (error.kind() == Error::Kind::kCorruption) damaged();
      throw;
    }
    if (header.application_id == 0) {
      int64_t objects = 0;
      try {
        objects = db.query_int("SELECT count(*) FROM sqlite_schema", "reading the schema");
      } catch (const Error& error) {
        if (error.kind() == Error::Kind::kCorruption) damaged();
        throw Error(
            Error::Kind::kUnsupported,
            file() + ": not a qmigrate store (an SQLite database whose schema cannot be read)");
      }
      header.empty = objects == 0;
    }
    return header;
  }

  void check_header(const Header& header) const {
    if (header.application_id != store_format::kApplicationId) {
      char id[16];
      std::snprintf(id, sizeof id, "0x%08" PRIx32, static_cast<uint32_t>(header.application_id));
      throw Error(Error::Kind::kUnsupported,
                  header.application_id == 0
                      ? file() +
                            ": not a qmigrate store (an SQLite database without the qmigrate "
                            "application id)"
                      : file() + ": not a qmigrate store (SQLite application_id " + id + ")");
    }
    if (header.format_version > store_format::kFormatVersion) {
      throw Error(Error::Kind::kUnsupported,
                  file() + ": store format version " + std::to_string(header.format_version) +
                      " is newer than this qmigrate supports (version " +
                      std::to_string(store_format::kFormatVersion) + "); use a newer qmigrate");
    }
    if (header.format_version < store_format::kOldestFormatVersion) {
      throw Error(Error::Kind::kCorruption, file() + ": damaged store (invalid format version " +
                                                std::to_string(header.format_version) + ")");
    }
  }

  // The format version of the file now (another process may have upgraded it since open).
  int64_t format_version() const {
    return db.query_int("PRAGMA user_version", "reading the header");
  }

  void create_objects(size_t first, size_t end) const {
    for (size_t i = first; i < end; ++i) {
      db.exec(std::string(store_format::kSchemaObjects[i].sql).c_str(), "initializing the store");
    }
  }

  // Creates the objects in a new file. Another process may initialize it at the same time:
  // whoever gets the write lock first does it, the other finds it done.
  void initialize() const {
    db.exec("PRAGMA page_size = 65536", "initializing the store");  // before the first table
    static_assert(store_format::kPageSize == 65536);
    WriteScope scope(db, "initializing the store");
    if (!read_header().empty) {
      scope.commit();
      return;
    }
    create_objects(0, store_format::kSchemaObjects.size());
    db.exec(("PRAGMA application_id = " + std::to_string(store_format::kApplicationId)).c_str(),
            "initializing the store");
    db.exec(("PRAGMA user_version = " + std::to_string(store_format::kBaseFormatVersion)).c_str(),
            "initializing the store");
    scope.commit();
  }

  // Our objects must be exactly those of the format; other objects are ignored (triggers
  // and views are disabled on this connection, so they cannot run).
  void check_objects(int64_t version) const {
    const size_t count =
        version == 1 ? store_format::kObjectsOfVersion1 : store_format::kSchemaObjects.size();
    Statement st(db, "SELECT type, name, sql FROM sqlite_schema WHERE name = ?",
                 "reading the schema");
    for (size_t i = 0; i < count; ++i) {
      const auto& object = store_format::kSchemaObjects[i];
      st.bind_text(1, object.name);
      if (!st.step()) {
        throw Error(Error::Kind::kCorruption, file() + ": damaged store (its table " +
                                                  in_quotes(object.name) + " is missing)");
      }
      if (st.is_null(2) || st.text_at(0, "type") != object.type ||
          st.text_at(2, "sql") != object.sql) {
        throw Error(Error::Kind::kCorruption, file() + ": damaged store (its table " +
                                                  in_quotes(object.name) +
                                                  " has an unexpected definition)");
      }
      st.reset();
    }
  }

  // Inside a write transaction: brings a version-1 file to version 2 (adds the checksums of its
  // tables as they are now).
  void upgrade_format() const {
    if (format_version() >= store_format::kBaseFormatVersion) return;
    create_objects(store_format::kObjectsOfVersion1, store_format::kSchemaObjects.size());
    const std::string what = "upgrading the store to format version 2";
    Statement select(db, "SELECT json FROM schemas WHERE id = ?", what);
    for (const TableRow& row : all_rows()) {
      select.bind_int(1, row.schema_ref);
      if (!select.step()) db.fail(SQLITE_CORRUPT, what);
      put_checksum(row.id, table_checksum(row.info, select.text_at(0, "json")), what);
      select.reset();
    }
    db.exec(("PRAGMA user_version = " + std::to_string(store_format::kBaseFormatVersion)).c_str(),
            what);
  }

  // Inside a write transaction, before what a later version added: a kMidrange chunk (3), a
  // chunked content hash (4), a kXorQ chunk (5).
  void raise_format(int32_t version) const {
    assert(version <= store_format::kFormatVersion);
    if (format_version() >= version) return;
    const std::string v = std::to_string(version);
    db.exec(("PRAGMA user_version = " + v).c_str(), "raising the store to format version " + v);
  }

  // Before a chunk of `codec` is stored: the version that added it.
  void raise_format_for(store_format::Codec codec) const {
    if (codec == store_format::Codec::kMidrange) raise_format(3);
    if (codec == store_format::Codec::kXorQ) raise_format(5);
  }

  uint64_t file_bytes() const {
    std::error_code error;
    uint64_t total = 0;
    const auto main_size = std::filesystem::file_size(path, error);
    if (!error) total += main_size;
    auto wal = path;
    wal += "-wal";
    const auto wal_size = std::filesystem::file_size(wal, error);
    if (!error) total += wal_size;
    return total;
  }

  void quick_check() const {
    Statement st(db, "PRAGMA quick_check(10)", "checking the database");
    std::string problems;
    while (st.step()) {
      const std::string line = st.is_null(0) ? std::string() : st.text_at(0, "quick_check");
      if (line == "ok") continue;
      if (!problems.empty()) problems += "; ";
      problems += line;
    }
    if (!problems.empty()) {
      throw Error(Error::Kind::kCorruption,
                  file() + ": damaged database (quick_check: " + problems + ")");
    }
  }

  void open() {
    db.exec("PRAGMA cell_size_check = ON; PRAGMA mmap_size = 0; PRAGMA trusted_schema = OFF",
            "configuring the connection");
    Header header;
    {
      ReadScope scope(db);
      header = read_header();
      if (!header.empty) {
        check_header(header);
        check_objects(header.format_version);
      }
    }
    if (header.empty) {
      if (db.read_only()) {
        throw Error(Error::Kind::kUnsupported,
                    file() + ": not a qmigrate store (an empty database: no tables yet)");
      }
      initialize();
      ReadScope scope(db);
      header = read_header();
      check_header(header);
      check_objects(header.format_version);
    }
    if (file_bytes() <= store_format::kQuickCheckMaxBytes) quick_check();
    // A small page cache (2 MiB): a payload's pages are used once, so a big write spills to
    // the file (or the log) and a big read recycles its pages. 16 MiB of cache pages, fresh
    // memory in a short process, were half of a small migration's time (bench/scale.sh at
    // 2^22), and gained nothing elsewhere (bench/store_bench, the agent's save included).
    db.exec("PRAGMA cache_size = -2048; PRAGMA journal_size_limit = 67108864",
            "configuring the connection");
    if (!db.read_only()) configure_journal();
  }

  // Rollback journal: a store at rest is one file (reads on read-only media, no "-shm"), the
  // payload is written once; synchronous=FULL makes every commit durable. WAL: readers never
  // wait; synchronous=NORMAL keeps every commit atomic and the file consistent after a crash
  // or power loss (a power loss may forget the last commits before the next checkpoint).
  void configure_journal() const {
    if (options.journal == StoreOptions::Journal::kWal) {
      db.exec("PRAGMA journal_mode = WAL; PRAGMA synchronous = NORMAL",
              "configuring the connection");
      return;
    }
    // Leaving WAL needs the only connection: when another process has the file open, it stays
    // in WAL for now (readers still work) and a later writer switches it.
    db.exec_noexcept("PRAGMA journal_mode = DELETE");
    db.exec("PRAGMA synchronous = FULL", "configuring the connection");
  }

  // After a commit: WAL mode keeps its log bounded.
  void after_commit() const {
    if (options.journal == StoreOptions::Journal::kWal)
      db.exec_noexcept("PRAGMA wal_checkpoint(PASSIVE)");
  }

  // --- tables ----------------------------------------------------------------------------

  std::vector<TableRow> all_rows() const {
    Statement st(db, std::string(kTableColumns) + " ORDER BY name", "listing the tables");
    std::vector<TableRow> rows;
    while (st.step()) rows.push_back(row_from(st));
    return rows;
  }

  std::optional<TableRow> find_row(std::string_view name) const {
    Statement st(db, std::string(kTableColumns) + " WHERE name = ?",
                 "reading table " + in_quotes(name));
    st.bind_text(1, name);
    if (!st.step()) return std::nullopt;
    return row_from(st);
  }

  TableRow require_row(std::string_view name) const {
    if (auto row = find_row(name)) return *std::move(row);
    std::string names;
    for (const auto& row : all_rows()) names += (names.empty() ? "" : ", ") + row.info.name;
    throw Error(Error::Kind::kNotFound,
                file() + ": no table " + in_quotes(name) +
                    (names.empty() ? " (the store has no tables)" : " (tables: " + names + ")"));
  }

  // The table's schema, checked against its row. nullopt when a problem was collected.
  std::optional<Schema> load_schema(const TableRow& row, Problems& problems) const {
    const std::string where = place(row.info.name);
    std::string json;
    {
      Statement st(db, "SELECT json FROM schemas WHERE id = ?",
                   "reading table " + in_quotes(row.info.name));
      st.bind_int(1, row.schema_ref);
      if (!st.step()) {
        problems.add(where + ": its schema (id " + std::to_string(row.schema_ref) + ") is missing");
        return std::nullopt;
      }
      json = st.text_at(0, "json");
    }
    if (format_version() >= 2) {
      Statement st(db, "SELECT checksum FROM table_checks WHERE table_id = ?",
                   "reading table " + in_quotes(row.info.name));
      st.bind_int(1, row.id);
      if (!st.step()) {
        problems.add(where + ": its checksum over metadata, lineage and schema is missing");
        return std::nullopt;
      }
      const std::string stored = st.text_at(0, "checksum");
      const std::string computed = table_checksum(row.info, json);
      if (stored != computed) {
        problems.add(where + ": its metadata, lineage or stored schema were changed (checksum " +
                     stored + ", computed " + computed + ")");
        return std::nullopt;
      }
    }
    std::optional<Schema> schema;
    try {
      schema = Schema::from_json(json, where + ", stored schema");
    } catch (const Error& error) {
      problems.add(error.kind() == Error::Kind::kCorruption
                       ? std::string(error.what())
                       : where + ": invalid stored schema (" + error.what() + ")");
      return std::nullopt;
    }
    if (schema->id() != row.info.schema_id || schema->state_count() != row.info.states ||
        schema->action_count() != row.info.actions || schema->pair_count() > kMaxPairs) {
      problems.add(where + ": its metadata (" + row.info.schema_id + ", " +
                   std::to_string(row.info.states) + " x " + std::to_string(row.info.actions) +
                   ") does not match its schema (" + schema->id() + ", " +
                   std::to_string(schema->state_count()) + " x " +
                   std::to_string(schema->action_count()) + ")");
      return std::nullopt;
    }
    return schema;
  }

  // The table's lineage, parsed with a depth limit, gives the rules of its values.
  std::optional<detail::ValueRules> lineage_rules(const TableRow& row, Problems& problems) const {
    try {
      const nlohmann::json lineage =
          detail::parse_json(row.info.lineage_json, place(row.info.name) + ", lineage");
      if (!lineage.is_object()) {
        problems.add(place(row.info.name) + ": its lineage is not a JSON object");
        return std::nullopt;
      }
      return detail::value_rules(lineage);
    } catch (const Error& error) {
      problems.add(place(row.info.name) + ": unreadable lineage (" + error.what() + ")");
      return std::nullopt;
    }
  }

  // Validates the chunk layout of a table against its schema without reading payloads.
  std::optional<TablePlan> plan(const TableRow& row, Problems& problems) const {
    auto schema = load_schema(row, problems);
    if (!schema) return std::nullopt;
    auto rules = lineage_rules(row, problems);
    if (!rules) return std::nullopt;
    const int64_t version = format_version();
    const bool shared_allowed = version >= 2;
    const bool midrange_allowed = version >= 3;
    const bool xor_allowed = version >= 5;
    const std::string& name = row.info.name;
    const size_t field_count = row.info.migrated ? store_format::kFields.size() : 1;
    TablePlan result{*std::move(schema), {}, 0, *rules};
    bool intact = true;
    {
      Statement st(db, "SELECT DISTINCT field FROM chunks WHERE table_id = ?",
                   "reading table " + in_quotes(name));
      st.bind_int(1, row.id);
      while (st.step()) {
        const std::string field = st.is_null(0) ? std::string("NULL") : st.text_at(0, "field");
        const auto known =
            std::find_if(store_format::kFields.begin(),
                         store_format::kFields.begin() + static_cast<long>(field_count),
                         [&](const store_format::FieldInfo& info) { return info.name == field; });
        if (known == store_format::kFields.begin() + static_cast<long>(field_count)) {
          problems.add(place(name) + ": unexpected payload field " + in_quotes(field));
          intact = false;
        }
      }
    }
    Statement st(
        db,
        "SELECT rowid, chunk, codec, bytes, checksum, typeof(data), length(data) FROM chunks "
        "WHERE table_id = ? AND field = ? ORDER BY chunk",
        "reading table " + in_quotes(name));
    for (size_t f = 0; f < field_count; ++f) {
      FieldPlan field{f, result.schema.pair_count() * store_format::kFields[f].element_size, {}};
      const uint64_t expected = chunk_count(field.bytes);
      st.bind_int(1, row.id);
      st.bind_text(2, store_format::kFields[f].name);
      uint64_t k = 0;
      bool structure_ok = true;
      // Stops at the expected count, so the list never grows beyond what the schema implies.
      while (structure_ok && st.step()) {
        const int64_t index = st.int_at(1, "chunk");
        if (k == expected || index != static_cast<int64_t>(k)) {
          problems.add(place(name) + ", field " + std::string(store_format::kFields[f].name) +
                       ": unexpected chunk " + std::to_string(index) + " (expected chunks 0 to " +
                       std::to_string(expected - 1) + ")");
          structure_ok = false;
          break;
        }
        const uint64_t length = chunk_length(field.bytes, k);
        const int64_t codec = st.int_at(2, "codec");
        const bool shared = codec == static_cast<int64_t>(store_format::Codec::kSameAsQ) &&
                            shared_allowed && (f == 1 || f == 2);
        const bool midrange = codec == static_cast<int64_t>(store_format::Codec::kMidrange) &&
                              midrange_allowed && f == 0 && field_count > 1;
        const bool xored = codec == static_cast<int64_t>(store_format::Codec::kXorQ) &&
                           xor_allowed && (f == 1 || f == 2);
        if (codec != static_cast<int64_t>(store_format::Codec::kRaw) &&
            codec != static_cast<int64_t>(store_format::Codec::kZstd) && !shared && !midrange &&
            !xored) {
          problems.add(place(name, f, k) + ": unknown codec " + std::to_string(codec));
          structure_ok = false;
          break;
        }
        if (midrange) {
          // Its lo and hi chunks are planned after q's; see midrange_parts().
          const int64_t data = st.is_null(6) ? -1 : st.int_at(6, "length(data)");
          const int64_t recorded = st.int_at(3, "bytes");
          const std::string checksum = st.text_at(4, "checksum");
          if (data != 0 || recorded != static_cast<int64_t>(length) || !checksum.empty()) {
            problems.add(place(name, f, k) + ": invalid midrange chunk (data of length " +
                         std::to_string(data) + ", checksum '" + checksum + "', recorded " +
                         std::to_string(recorded) + "; expected 0, '' and " +
                         std::to_string(length) + ")");
            structure_ok = false;
            break;
          }
          field.chunks.push_back({st.int_at(0, "rowid"),
                                  length,
                                  0,
                                  store_format::Codec::kMidrange,
                                  "",
                                  false,
                                  {},
                                  {}});
          ++k;
          continue;
        }
        if (shared) {
          // q's chunk k has the same length (both float64) and was planned already.
          const bool empty = !st.is_null(6) && st.int_at(6, "length(data)") == 0;
          if (!empty || st.int_at(3, "bytes") != static_cast<int64_t>(length) ||
              st.text_at(4, "checksum") != "" || result.fields[0].chunks.size() <= k) {
            problems.add(place(name, f, k) + ": invalid reference to field q's chunk");
            structure_ok = false;
            break;
          }
          ChunkRef ref = result.fields[0].chunks[k];
          ref.shared = true;
          field.chunks.push_back(std::move(ref));
          ++k;
          continue;
        }
        const bool zstd = codec == static_cast<int64_t>(store_format::Codec::kZstd);
        const int64_t recorded = st.int_at(3, "bytes");
        const bool is_blob = !st.is_null(5) && st.text_at(5, "typeof(data)") == "blob";
        const int64_t actual = st.is_null(6) ? -1 : st.int_at(6, "length(data)");
        // A zstd chunk is never longer than its raw bytes (it is kept only when smaller).
        const bool actual_ok = zstd || xored ? actual >= 1 && actual <= static_cast<int64_t>(length)
                                             : actual == static_cast<int64_t>(length);
        if (!is_blob || recorded != static_cast<int64_t>(length) || !actual_ok) {
          problems.add(place(name, f, k) + ": length " + std::to_string(actual) +
                       (is_blob ? "" : " (not a blob)") + (zstd ? " (zstd)" : "") +
                       (xored ? " (xor of q)" : "") + ", recorded " + std::to_string(recorded) +
                       ", expected " + std::to_string(length));
          structure_ok = false;
          break;
        }
        std::shared_ptr<const ChunkRef> xor_of;
        if (xored) {
          // q's chunk k (planned already) is decoded first; it must be stored itself.
          const ChunkRef* q =
              result.fields[0].chunks.size() > k ? &result.fields[0].chunks[k] : nullptr;
          if (q == nullptr || q->codec == store_format::Codec::kMidrange) {
            problems.add(place(name, f, k) + ": invalid XOR with field q's chunk (" +
                         (q == nullptr ? "missing" : "computed from lo and hi") + ")");
            structure_ok = false;
            break;
          }
          xor_of = std::make_shared<const ChunkRef>(*q);
        }
        field.chunks.push_back({st.int_at(0, "rowid"),
                                length,
                                static_cast<uint64_t>(actual),
                                zstd    ? store_format::Codec::kZstd
                                : xored ? store_format::Codec::kXorQ
                                        : store_format::Codec::kRaw,
                                st.text_at(4, "checksum"),
                                false,
                                {},
                                std::move(xor_of)});
        ++k;
      }
      st.reset();
      if (structure_ok && k < expected) {
        problems.add(place(name, f, k) + ": missing (expected " + std::to_string(expected) +
                     " chunks)");
        structure_ok = false;
      }
      intact = intact && structure_ok;
      result.total_bytes += field.bytes;
      result.fields.push_back(std::move(field));
    }
    if (!intact || !midrange_parts(result, name, problems)) return std::nullopt;
    return result;
  }

  // Gives each kMidrange chunk of q its lo and hi chunks, which must be stored ones (a
  // reference to q's chunk would make q depend on itself); false after a collected problem.
  bool midrange_parts(TablePlan& plan, std::string_view name, Problems& problems) const {
    if (plan.fields.size() < 3) return true;
    for (size_t k = 0; k < plan.fields[0].chunks.size(); ++k) {
      ChunkRef& q = plan.fields[0].chunks[k];
      if (q.codec != store_format::Codec::kMidrange) continue;
      const ChunkRef& lo = plan.fields[1].chunks[k];
      const ChunkRef& hi = plan.fields[2].chunks[k];
      if (lo.shared || hi.shared || lo.xor_of || hi.xor_of) {
        problems.add(place(name, 0, k) +
                     ": invalid midrange chunk (its lo or hi chunk refers to it)");
        return false;
      }
      q.midrange_of = std::make_shared<const std::array<ChunkRef, 2>>(std::array{lo, hi});
    }
    return true;
  }

  // A chunk to read: field (index into kFields), chunk index and where it is stored.
  struct ReadItem {
    size_t field;
    uint64_t chunk;
    const ChunkRef* ref;
  };

  // The chunks of the fields in `mask` whose pairs meet [first, end), in field then chunk order.
  static std::vector<ReadItem> items_of(const TablePlan& plan, const FieldMask& mask,
                                        uint64_t first, uint64_t end) {
    std::vector<ReadItem> items;
    for (const FieldPlan& field : plan.fields) {
      if (!mask[field.field]) continue;
      const uint64_t per_chunk =
          store_format::kChunkBytes / store_format::kFields[field.field].element_size;
      for (uint64_t k = first / per_chunk; k < field.chunks.size() && k * per_chunk < end; ++k)
        items.push_back({field.field, k, &field.chunks[k]});
    }
    return items;
  }

  // One chunk in flight in read_chunks; its buffers are kept for the next chunks.
  // One stored chunk being read.
  struct ReadPart {
    Buffer packed;                      // the stored bytes of a zstd chunk
    std::byte* raw = nullptr;           // where the raw bytes go
    const std::byte* stored = nullptr;  // the stored bytes (raw or packed)
  };
  struct ReadSlot {
    Buffer scratch;  // the raw bytes when there is no destination
    const ReadItem* item = nullptr;
    ReadPart chunk;  // raw and zstd chunks
    // A kMidrange chunk: its lo and hi chunks, decoded into part_raw.
    std::array<ReadPart, 2> parts;
    std::array<Buffer, 2> part_raw;
    bool loaded = false;         // the stored bytes were read
    std::optional<Error> error;  // from SQLite, while reading
    std::string problem;         // from checking or decoding
    size_t problem_field = 0;    // the field of the chunk it is about (a part's of kMidrange)
    std::exception_ptr failure;  // anything else, rethrown in order
  };

  // Reads the stored bytes of `ref` (raw ones straight into part.raw); a problem, or "".
  static std::string load_part(BlobReader& blob, const ChunkRef& ref, ReadPart& part,
                               const std::string& where) {
    const int64_t length = blob.open(ref.rowid, where);
    if (length != static_cast<int64_t>(ref.stored))
      return "length " + std::to_string(length) + ", expected " + std::to_string(ref.stored);
    std::byte* into =
        ref.codec == store_format::Codec::kRaw ? part.raw : part.packed.get(ref.stored);
    blob.read(into, ref.stored, 0, where);
    part.stored = into;
    return {};
  }

  // Checks the stored bytes of `ref` against its checksum, then decodes them; a problem, or "".
  static std::string decode_part(const ChunkRef& ref, ReadPart& part) {
    const std::string computed = checksum_of(part.stored, ref.stored);
    if (computed != ref.checksum)
      return "checksum mismatch (stored " + ref.checksum + ", computed " + computed + ")";
    if (ref.codec == store_format::Codec::kZstd || ref.codec == store_format::Codec::kXorQ)
      return unpack(part.stored, ref.stored, part.raw, ref.bytes);
    return {};
  }

  // Reads and checks the chunks `items` of a validated plan. `destination(field, chunk)` gives
  // where the chunk's raw bytes go (at least kChunkBytes), or nullptr for a scratch buffer
  // (verify). The stored bytes of every chunk are checked against their checksum before they
  // are decoded; with `check_hash` (items are all chunks in order), the content hash too.
  // Returns whether every chunk was intact.
  template <class Destination>
  bool read_chunks(const TableRow& row, const std::vector<ReadItem>& items, bool check_hash,
                   Destination destination, Problems& problems, uint64_t* chunks_checked,
                   const ProgressFn& progress, std::string_view phase) const {
    std::vector<ReadSlot> slots(2 * batch_size());
    return read_chunks(row, items, check_hash, destination, problems, chunks_checked, progress,
                       phase, slots);
  }

  // The same with the slots (and their buffers) of the caller, who reads in several calls
  // (stream_blocks): a block's chunks then need no fresh memory.
  template <class Destination>
  bool read_chunks(const TableRow& row, const std::vector<ReadItem>& items, bool check_hash,
                   Destination destination, Problems& problems, uint64_t* chunks_checked,
                   const ProgressFn& progress, std::string_view phase,
                   std::vector<ReadSlot>& slots) const {
    using Item = ReadItem;
    using Slot = ReadSlot;
    uint64_t total_bytes = 0;
    for (const Item& item : items) total_bytes += item.ref->bytes;
    BlobReader blob(db, "chunks", "data");
    ContentHash content(is_chunked_hash(row.info.content_hash));
    bool intact = true;
    uint64_t done = 0;
    const auto where_of = [&](const Item& item) {
      return place(row.info.name, item.field, item.chunk);
    };
    in_batches(
        slots, items.size(),
        [&](size_t i, Slot& slot) {  // the calling thread: SQLite
          const Item& item = items[i];
          const ChunkRef& ref = *item.ref;
          slot.item = &item;
          slot.loaded = false;
          slot.error.reset();
          slot.problem.clear();
          slot.problem_field = item.field;
          slot.failure = nullptr;
          const std::string where = where_of(item);
          try {
            slot.chunk.raw = destination(item.field, item.chunk);
            if (slot.chunk.raw == nullptr)
              slot.chunk.raw = slot.scratch.get(store_format::kChunkBytes);
            if (ref.codec == store_format::Codec::kMidrange) {
              for (size_t j = 0; j < 2; ++j) {
                slot.parts[j].raw = slot.part_raw[j].get(store_format::kChunkBytes);
                const std::string problem =
                    load_part(blob, (*ref.midrange_of)[j], slot.parts[j], where);
                if (!problem.empty()) {
                  slot.problem = problem;
                  slot.problem_field = 1 + j;
                  return;
                }
              }
            } else {
              if (ref.xor_of) {
                slot.parts[0].raw = slot.part_raw[0].get(store_format::kChunkBytes);
                slot.problem = load_part(blob, *ref.xor_of, slot.parts[0], where);
                if (!slot.problem.empty()) {
                  slot.problem_field = 0;
                  return;
                }
              }
              slot.problem = load_part(blob, ref, slot.chunk, where);
              if (!slot.problem.empty()) return;
            }
            slot.loaded = true;
          } catch (const Error& error) {
            slot.error = error;
          }
        },
        [](Slot& slot) noexcept {  // TBB: checksum, then decode
          if (!slot.loaded) return;
          try {
            const ChunkRef& ref = *slot.item->ref;
            if (ref.xor_of) {
              slot.problem = decode_part(*ref.xor_of, slot.parts[0]);
              if (!slot.problem.empty()) {
                slot.problem_field = 0;
                return;
              }
              slot.problem = decode_part(ref, slot.chunk);
              if (slot.problem.empty()) xor_into(slot.chunk.raw, slot.parts[0].raw, ref.bytes);
              return;
            }
            if (ref.codec != store_format::Codec::kMidrange) {
              slot.problem = decode_part(ref, slot.chunk);
              return;
            }
            for (size_t j = 0; j < 2; ++j) {
              const std::string problem = decode_part((*ref.midrange_of)[j], slot.parts[j]);
              if (!problem.empty()) {
                slot.problem = problem;
                slot.problem_field = 1 + j;
                return;
              }
            }
            derive_midrange(slot.parts[0].raw, slot.parts[1].raw, slot.chunk.raw, ref.bytes);
          } catch (...) {
            slot.failure = std::current_exception();
          }
        },
        [&](size_t, Slot& slot) {  // the calling thread, in chunk order
          const Item& item = *slot.item;
          if (slot.failure) std::rethrow_exception(slot.failure);
          if (slot.loaded && chunks_checked != nullptr && !item.ref->shared &&
              item.ref->codec != store_format::Codec::kMidrange)
            ++*chunks_checked;
          if (slot.error) {
            problems.add(*slot.error);
            intact = false;
          } else if (!slot.problem.empty()) {
            problems.add(place(row.info.name, slot.problem_field, item.chunk) + ": " +
                         slot.problem);
            intact = false;
          } else if (content.chunked() && item.ref->codec == store_format::Codec::kRaw) {
            // Stored raw (also q's chunk in place of a kSameAsQ one): its checksum, verified
            // above, is the XXH3-64 of its raw bytes.
            content.add_digest(std::stoull(item.ref->checksum, nullptr, 16));
          } else {
            content.update(slot.chunk.raw, item.ref->bytes);
          }
          done += item.ref->bytes;
          if (progress)
            progress(phase, static_cast<double>(done) / static_cast<double>(total_bytes));
        });
    if (check_hash && intact && content.hex() != row.info.content_hash) {
      problems.add(place(row.info.name) + ": content hash mismatch (stored " +
                   row.info.content_hash + ", computed " + content.hex() + ")");
      intact = false;
    }
    return intact;
  }

  void delete_table(const TableRow& row) const {
    const std::string what = "removing table " + in_quotes(row.info.name);
    Statement chunks(db, "DELETE FROM chunks WHERE table_id = ?", what);
    chunks.bind_int(1, row.id);
    chunks.step();
    if (format_version() >= 2) {
      Statement check(db, "DELETE FROM table_checks WHERE table_id = ?", what);
      check.bind_int(1, row.id);
      check.step();
    }
    Statement table(db, "DELETE FROM tables WHERE id = ?", what);
    table.bind_int(1, row.id);
    table.step();
    Statement schema(db,
                     "DELETE FROM schemas WHERE id = ?1 AND NOT EXISTS (SELECT 1 FROM tables WHERE "
                     "schema_ref = ?1)",
                     what);
    schema.bind_int(1, row.schema_ref);
    schema.step();
  }

  // Pairs per block of stream_blocks and write_blocks: two float64 chunks, one uint32 chunk (so
  // every field's chunks of a block lie in it).
  static constexpr uint64_t kBlockPairs = store_format::kChunkBytes / 4;

  // Reads the pairs of `ranges` (ascending, disjoint) in blocks of at most kBlockPairs, reading
  // only the chunks that hold them, checks each block's values and passes it to `visit`.
  // Memory: one block of each field.
  template <class Visit>
  void stream_blocks(const TableRow& row, const TablePlan& plan, const FieldMask& mask,
                     std::span<const PairRange> ranges, Problems& problems, Visit&& visit) const {
    std::array<std::vector<std::byte>, 4> buffers;
    for (size_t f = 0; f < buffers.size(); ++f) {
      if (mask[f]) buffers[f].resize(kBlockPairs * store_format::kFields[f].element_size);
    }
    std::vector<ReadSlot> slots(2 * batch_size());
    for (const PairRange& range : ranges) {
      if (!stream_range(row, plan, mask, range, buffers, slots, problems, visit)) return;
    }
  }

  // One range of stream_blocks; false after a collected problem.
  template <class Visit>
  bool stream_range(const TableRow& row, const TablePlan& plan, const FieldMask& mask,
                    const PairRange& range, std::array<std::vector<std::byte>, 4>& buffers,
                    std::vector<ReadSlot>& slots, Problems& problems, Visit&& visit) const {
    constexpr uint64_t kFloatPairs = store_format::kChunkBytes / 8;
    const uint64_t end = range.first + range.count;
    for (uint64_t block = range.first / kBlockPairs; block * kBlockPairs < end; ++block) {
      const uint64_t block_first = block * kBlockPairs;
      const uint64_t first = std::max(range.first, block_first);
      const uint64_t last = std::min(end, block_first + kBlockPairs);
      const auto items = items_of(plan, mask, first, last);
      const bool intact = read_chunks(
          row, items, false,
          [&](size_t field, uint64_t chunk) {
            const uint64_t chunk_first =
                chunk * (field == 3 ? kBlockPairs : kFloatPairs);  // pair of its first value
            return buffers[field].data() +
                   (chunk_first - block_first) * store_format::kFields[field].element_size;
          },
          problems, nullptr, {}, "read", slots);
      if (!intact) return false;  // collected (verify); a read has thrown
      const uint64_t offset = first - block_first;
      const uint64_t size = last - first;
      const auto doubles = [&](size_t f) {
        if (!mask[f]) return std::span<const double>();
        auto* data = reinterpret_cast<double*>(buffers[f].data()) + offset;
        if constexpr (!kLittleEndian) swap_elements(reinterpret_cast<std::byte*>(data), size, 8);
        return std::span<const double>(data, size);
      };
      std::span<const uint32_t> sources;
      if (mask[3]) {
        auto* data = reinterpret_cast<uint32_t*>(buffers[3].data()) + offset;
        if constexpr (!kLittleEndian) swap_elements(reinterpret_cast<std::byte*>(data), size, 4);
        sources = {data, size};
      }
      const detail::ValueBlock values{first, size, doubles(0), doubles(1), doubles(2), sources};
      if (const auto problem = detail::check_values(values, plan.rules, plan.schema)) {
        problems.add(place(row.info.name) + ": " + *problem);
        return false;
      }
      visit(values);
    }
    return true;
  }

  // --- writing ---------------------------------------------------------------------------

  // What a write must not store: an invalid name, a lineage that is not a JSON object.
  // The name and the lineage of a table to write; the value rules its lineage implies.
  detail::ValueRules check_name_and_lineage(std::string_view name,
                                            std::string_view lineage_json) const {
    if (name.empty() || std::any_of(name.begin(), name.end(),
                                    [](char c) { return static_cast<unsigned char>(c) < 0x20; })) {
      throw Error(Error::Kind::kInvalid, file() + ": invalid table name " + in_quotes(name));
    }
    nlohmann::json lineage;
    try {
      lineage = detail::parse_json(lineage_json, place(name) + ", lineage");
    } catch (const Error& error) {
      throw Error(Error::Kind::kInvalid, place(name) + ": invalid lineage (" + error.what() + ")");
    }
    if (!lineage.is_object())
      throw Error(Error::Kind::kInvalid, place(name) + ": the lineage is not a JSON object");
    return detail::value_rules(lineage);
  }

  // The writer guarantees what every read checks. `exact_sources` >= 1: lo = hi = q and every
  // pair has that source count (the spans lo, hi and sources are then not read).
  void check_block(std::string_view name, const Schema& schema, const detail::ValueBlock& block,
                   uint32_t exact_sources, const detail::ValueRules& rules) const {
    std::optional<std::string> problem;
    if (exact_sources > rules.max_sources) {
      problem = "every pair has a source count of " + std::to_string(exact_sources) +
                ", more than the " + std::to_string(rules.max_sources) + " sources of its lineage";
    } else if (exact_sources > 0) {
      // lo = hi = q, covered: every rule holds exactly when q is finite, so q alone is checked.
      problem =
          detail::check_values({block.first_pair, block.size, block.q, {}, {}, {}}, rules, schema);
    } else {
      problem = detail::check_values(block, rules, schema);
    }
    if (problem) {
      throw Error(Error::Kind::kInvalid, place(name) + ": not written: " + *problem);
    }
  }

  void check_writable(std::string_view name, const QTable& table,
                      std::string_view lineage_json) const {
    const uint64_t pairs = table.schema.pair_count();
    assert(pairs >= 1 && pairs <= kMaxPairs);
    assert(table.q.size() == pairs);
    assert(table.migrated() && !table.compact()
               ? table.lo.size() == pairs && table.hi.size() == pairs &&
                     table.sources.size() == pairs
               : table.lo.empty() && table.hi.empty() && table.sources.empty());
    const detail::ValueRules rules = check_name_and_lineage(name, lineage_json);
    check_block(name, table.schema, {0, pairs, table.q, table.lo, table.hi, table.sources},
                table.exact_sources, rules);
  }

  void put_checksum(int64_t table_id, const std::string& checksum, const std::string& what) const {
    Statement insert(db, "INSERT OR REPLACE INTO table_checks (table_id, checksum) VALUES (?, ?)",
                     what);
    insert.bind_int(1, table_id);
    insert.bind_text(2, checksum);
    insert.step();
  }

  // The table's row, with its content hash still empty; returns its id.
  int64_t insert_table_row(std::string_view name, const Schema& schema, bool migrated,
                           std::string_view lineage_json, const std::string& created,
                           const std::string& what) const {
    const int64_t schema_ref = put_schema(schema, what);
    Statement insert(db,
                     "INSERT INTO tables (name, schema, states, actions, migrated, created, "
                     "content_hash, schema_ref, lineage) VALUES (?, ?, ?, ?, ?, ?, '', ?, ?)",
                     what);
    insert.bind_text(1, name);
    insert.bind_text(2, schema.id());
    insert.bind_int(3, static_cast<int64_t>(schema.state_count()));
    insert.bind_int(4, static_cast<int64_t>(schema.action_count()));
    insert.bind_int(5, migrated ? 1 : 0);
    insert.bind_text(6, created);
    insert.bind_int(7, schema_ref);
    insert.bind_text(8, lineage_json);
    insert.step();
    return sqlite3_last_insert_rowid(db.get());
  }

  void set_content_hash(int64_t table_id, const std::string& hash, const std::string& what) const {
    Statement update(db, "UPDATE tables SET content_hash = ? WHERE id = ?", what);
    update.bind_text(1, hash);
    update.bind_int(2, table_id);
    update.step();
  }

  // A stored chunk of the table being replaced, by (field, chunk).
  struct StoredChunk {
    int64_t rowid = 0;
    int64_t codec = 0;
    std::string checksum;
    int64_t stored = 0;
  };
  using StoredChunks = std::map<std::pair<std::string, int64_t>, StoredChunk>;

  StoredChunks stored_chunks(int64_t table_id, const std::string& what) const {
    Statement st(db,
                 "SELECT field, chunk, rowid, codec, checksum, length(data) FROM chunks WHERE "
                 "table_id = ?",
                 what);
    st.bind_int(1, table_id);
    StoredChunks chunks;
    while (st.step()) {
      if (st.is_null(0) || st.is_null(5)) continue;  // damaged: rewritten below
      chunks[{st.text_at(0, "field"), st.int_at(1, "chunk")}] = {
          st.int_at(2, "rowid"), st.int_at(3, "codec"), st.text_at(4, "checksum"),
          st.int_at(5, "length(data)")};
    }
    return chunks;
  }

  // Compresses (where it pays), checksums and stores every payload chunk of `table`; returns
  // the content hash of the raw bytes. With `previous` (the chunks of the same table before,
  // same layout), a chunk whose stored form is unchanged is kept, a changed one updated.
  std::string write_chunks(int64_t table_id, const QTable& table, const std::string& what,
                           const ProgressFn& progress, WriteReport& report,
                           const StoredChunks* previous = nullptr) const {
    const uint64_t pairs = table.schema.pair_count();
    const auto* q = reinterpret_cast<const std::byte*>(table.q.data());
    // A compact table's lo and hi are q's chunks; its sources chunks are all one constant.
    std::vector<uint32_t> constant_sources;
    if (table.compact())
      constant_sources.assign(store_format::kChunkBytes / sizeof(uint32_t), table.exact_sources);
    const std::array<const std::byte*, 4> bases = {
        q, table.compact() ? q : reinterpret_cast<const std::byte*>(table.lo.data()),
        table.compact() ? q : reinterpret_cast<const std::byte*>(table.hi.data()),
        reinterpret_cast<const std::byte*>(table.sources.data())};
    const auto chunk_data = [&](size_t field, uint64_t chunk) {
      if (field == 3 && table.compact())
        return reinterpret_cast<const std::byte*>(constant_sources.data());
      return bases[field] + chunk * store_format::kChunkBytes;
    };
    const size_t field_count = table.migrated() ? store_format::kFields.size() : 1;
    struct Item {
      size_t field;
      uint64_t chunk;
    };
    std::vector<Item> items;
    uint64_t total = 0;
    for (size_t f = 0; f < field_count; ++f) {
      const uint64_t bytes = pairs * store_format::kFields[f].element_size;
      total += bytes;
      for (uint64_t k = 0; k < chunk_count(bytes); ++k) items.push_back({f, k});
    }
    std::vector<PackSlot> slots(2 * batch_size());
    ContentHash content;
    uint64_t done = 0;
    uint64_t written_before = report.bytes_written;  // what the writeback hint has counted
    detail::EarlyWriteback writeback = writeback_of_chunks();
    Statement insert = chunk_insert(what);
    Statement update(db,
                     "UPDATE chunks SET codec = ?, bytes = ?, checksum = ?, data = ? WHERE "
                     "rowid = ?",
                     what);
    // The chunk each item replaces (only_changed_chunks), looked up before it is packed.
    const auto previous_of = [&](const Item& item) -> const StoredChunk* {
      if (previous == nullptr) return nullptr;
      const auto found = previous->find(
          {std::string(store_format::kFields[item.field].name), static_cast<int64_t>(item.chunk)});
      return found == previous->end() ? nullptr : &found->second;
    };
    std::vector<const StoredChunk*> befores(slots.size(), nullptr);  // by slot
    std::optional<BlobReader> previous_blob;  // reads the replaced zstd chunks
    if (previous != nullptr) previous_blob.emplace(db, "chunks", "data");
    const auto slot_index = [&](const PackSlot& slot) { return &slot - slots.data(); };
    in_batches(
        slots, items.size(),
        [&](size_t i, PackSlot& slot) {
          const Item& item = items[i];
          const size_t size = store_format::kFields[item.field].element_size;
          const bool interval = item.field == 1 || item.field == 2;
          const uint64_t length = chunk_length(pairs * size, item.chunk);
          const StoredChunk* before = previous_of(item);
          befores[slot_index(slot)] = before;
          slot.load(chunk_data(item.field, item.chunk), length, size,
                    interval ? chunk_data(0, item.chunk) : nullptr);
          if (item.field == 0 && field_count > 1 && !table.compact()) {
            slot.midrange_lo = chunk_data(1, item.chunk);
            slot.midrange_hi = chunk_data(2, item.chunk);
          }
          if (before == nullptr) return;
          if (before->codec == static_cast<int64_t>(store_format::Codec::kRaw) &&
              before->stored == static_cast<int64_t>(length)) {
            slot.previous_codec = store_format::Codec::kRaw;
            slot.previous_checksum = &before->checksum;
          } else if (before->codec == static_cast<int64_t>(store_format::Codec::kZstd) &&
                     before->stored > 0 && before->stored < static_cast<int64_t>(length)) {
            const auto stored = static_cast<size_t>(before->stored);
            if (previous_blob->open(before->rowid, what) != before->stored) return;
            previous_blob->read(slot.previous_frame.get(stored), stored, 0, what);
            slot.previous_codec = store_format::Codec::kZstd;
            slot.previous_size = stored;
            slot.previous_checksum = &before->checksum;
          }
        },
        [](PackSlot& slot) noexcept { slot.pack(); },
        [&](size_t i, PackSlot& slot) {
          if (slot.failure) std::rethrow_exception(slot.failure);
          const Item& item = items[i];
          content.update(slot.raw, slot.length);
          const StoredChunk* before = befores[slot_index(slot)];
          if (before != nullptr && before->codec == static_cast<int64_t>(slot.codec) &&
              before->checksum == slot.checksum &&
              before->stored == static_cast<int64_t>(slot.stored_size)) {
            ++report.chunks_unchanged;
          } else if (before != nullptr) {
            raise_format_for(slot.codec);
            update.bind_int(1, static_cast<int64_t>(slot.codec));
            update.bind_int(2, static_cast<int64_t>(slot.length));
            update.bind_text(3, slot.checksum);
            update.bind_blob_static(4, slot.stored, slot.stored_size);
            update.bind_int(5, before->rowid);
            update.step();
            update.reset();
            count_written(slot, report);
          } else {
            insert_chunk(insert, table_id, item.field, item.chunk, slot, report);
          }
          done += slot.length;
          writeback.wrote(report.bytes_written - written_before);
          written_before = report.bytes_written;
          if (progress) progress("store", static_cast<double>(done) / static_cast<double>(total));
        });
    return content.hex();
  }

  // SQLite writes the pages of new chunks as its cache spills: the rollback journal's into the
  // store itself, WAL's into its log.
  detail::EarlyWriteback writeback_of_chunks() const {
    return detail::EarlyWriteback(options.journal == StoreOptions::Journal::kWal
                                      ? std::filesystem::path(path.string() + "-wal")
                                      : path);
  }

  Statement chunk_insert(const std::string& what) const {
    return Statement(db,
                     "INSERT INTO chunks (table_id, field, chunk, codec, bytes, checksum, data) "
                     "VALUES (?, ?, ?, ?, ?, ?, ?)",
                     what);
  }

  // Stores one packed chunk of a new table (insert: chunk_insert()).
  void insert_chunk(Statement& insert, int64_t table_id, size_t field, uint64_t chunk,
                    const PackSlot& slot, WriteReport& report) const {
    raise_format_for(slot.codec);
    insert.bind_int(1, table_id);
    insert.bind_text(2, store_format::kFields[field].name);
    insert.bind_int(3, static_cast<int64_t>(chunk));
    insert.bind_int(4, static_cast<int64_t>(slot.codec));
    insert.bind_int(5, static_cast<int64_t>(slot.length));
    insert.bind_text(6, slot.checksum);
    insert.bind_blob_static(7, slot.stored, slot.stored_size);
    insert.step();
    insert.reset();
    count_written(slot, report);
  }

  // One block of a block-by-block write, reused: its fields (lo, hi, sources empty for a
  // trained table) and whether it is exact (lo = hi = q, sources constant).
  // Allocated at its first use and left untouched until the producer writes it, so an exact
  // block's lo and hi, never written, cost no memory, and a small table allocates one block.
  struct BlockBuffer {
    detail::HugeArray<double> q, lo, hi;
    detail::HugeArray<uint32_t> sources;
    uint32_t exact = 0;
    uint32_t constant_sources = 0;  // the value every element of `sources` has, if not 0

    void allocate(uint64_t pairs, bool migrated) {
      if (q) return;
      const auto fresh = [pairs](auto& values) {
        values = detail::huge_array<typename std::decay_t<decltype(values)>::element_type>(pairs);
      };
      fresh(q);
      if (!migrated) return;
      fresh(lo);
      fresh(hi);
      fresh(sources);
    }
  };

  // Writes the chunks of a table produced block by block, in pair order: each block is filled
  // into one of a ring of buffers on the calling thread while the chunks before are packed on
  // TBB and stored; returns the chunked content hash.
  std::string write_blocks(int64_t table_id, std::string_view name, const TableBlocks& table,
                           const detail::ValueRules& rules, const std::string& what,
                           const ProgressFn& progress, WriteReport& report) const {
    const uint64_t pairs = table.schema.pair_count();
    const size_t field_count = table.migrated ? store_format::kFields.size() : 1;
    const uint64_t blocks = (pairs + kBlockPairs - 1) / kBlockPairs;
    struct Item {
      size_t field;
      uint64_t chunk;
      uint64_t block;
    };
    std::vector<Item> items;
    std::array<std::vector<uint64_t>, store_format::kFields.size()> digests;
    size_t items_per_block = 0;  // of a whole block
    uint64_t total = 0;
    for (size_t f = 0; f < field_count; ++f) {
      const uint64_t bytes = pairs * store_format::kFields[f].element_size;
      digests[f].resize(chunk_count(bytes));
      items_per_block +=
          kBlockPairs * store_format::kFields[f].element_size / store_format::kChunkBytes;
      total += bytes;
    }
    for (uint64_t b = 0; b < blocks; ++b) {
      for (size_t f = 0; f < field_count; ++f) {
        const uint64_t per_block =
            kBlockPairs * store_format::kFields[f].element_size / store_format::kChunkBytes;
        const uint64_t end = std::min<uint64_t>(digests[f].size(), (b + 1) * per_block);
        for (uint64_t k = b * per_block; k < end; ++k) items.push_back({f, k, b});
      }
    }
    std::vector<PackSlot> slots(2 * batch_size());
    // in_batches holds at most slots.size() items between the one produced and the oldest not
    // yet stored: they lie in at most slots.size() / items_per_block + 2 consecutive blocks.
    std::vector<BlockBuffer> ring(std::min<uint64_t>(blocks, slots.size() / items_per_block + 2));
    const auto fill = [&](uint64_t b) {
      BlockBuffer& buffer = ring[b % ring.size()];
      buffer.allocate(std::min(pairs, kBlockPairs), table.migrated);
      const uint64_t first = b * kBlockPairs;
      const uint64_t count = std::min(kBlockPairs, pairs - first);
      const auto part = [count](auto& values) {
        using T = typename std::decay_t<decltype(values)>::element_type;
        return values ? std::span<T>(values.get(), count) : std::span<T>();
      };
      const PairBlockOut out{first,           count,           part(buffer.q),
                             part(buffer.lo), part(buffer.hi), part(buffer.sources)};
      buffer.exact = table.fill(out);
      if (buffer.exact != 0 && !table.migrated)
        throw Error(Error::Kind::kInvalid,
                    place(name) + ": not written: a block of a trained table cannot be exact");
      check_block(name, table.schema,
                  {first, count, out.q, out.lo, out.hi,
                   std::span<const uint32_t>(out.sources.data(), out.sources.size())},
                  buffer.exact, rules);
      if (buffer.exact != 0 && buffer.constant_sources != buffer.exact) {
        std::fill_n(buffer.sources.get(), count, buffer.exact);
        buffer.constant_sources = buffer.exact;
      } else if (buffer.exact == 0) {
        buffer.constant_sources = 0;
      }
    };
    // A chunk's bytes in its block's buffer.
    const auto chunk_data = [&](size_t field, uint64_t chunk, uint64_t b) {
      const BlockBuffer& buffer = ring[b % ring.size()];
      const size_t size = store_format::kFields[field].element_size;
      const uint64_t offset = chunk * store_format::kChunkBytes - b * kBlockPairs * size;
      const bool same_as_q = buffer.exact != 0 && (field == 1 || field == 2);
      const auto* base =
          field == 3 ? reinterpret_cast<const std::byte*>(buffer.sources.get())
          : same_as_q || field == 0
              ? reinterpret_cast<const std::byte*>(buffer.q.get())
              : reinterpret_cast<const std::byte*>((field == 1 ? buffer.lo : buffer.hi).get());
      return base + offset;
    };
    detail::EarlyWriteback writeback = writeback_of_chunks();
    Statement insert = chunk_insert(what);
    uint64_t done = 0;
    uint64_t written_before = report.bytes_written;
    // Filling a block (the producer's work: the engine, on all cores) overlaps packing the
    // chunks before on TBB. It runs here, on the calling thread: on a thread of its own, ahead,
    // the engine took 3x the CPU per pair on the crossroad migration (0.30 s against 0.10 s)
    // and gained nothing at 2^24-2^26 pairs (0.89-1.01x the wall time on the calling thread).
    in_batches(
        slots, items.size(),
        [&](size_t i, PackSlot& slot) {
          const Item& item = items[i];
          if (i == 0 || items[i - 1].block != item.block) fill(item.block);
          const size_t size = store_format::kFields[item.field].element_size;
          const bool interval = item.field == 1 || item.field == 2;
          slot.load(chunk_data(item.field, item.chunk, item.block),
                    chunk_length(pairs * size, item.chunk), size,
                    interval ? chunk_data(0, item.chunk, item.block) : nullptr);
          slot.want_digest = true;
          if (item.field == 0 && table.migrated && ring[item.block % ring.size()].exact == 0) {
            slot.midrange_lo = chunk_data(1, item.chunk, item.block);
            slot.midrange_hi = chunk_data(2, item.chunk, item.block);
          }
        },
        [](PackSlot& slot) noexcept { slot.pack(); },
        [&](size_t i, PackSlot& slot) {
          if (slot.failure) std::rethrow_exception(slot.failure);
          const Item& item = items[i];
          digests[item.field][item.chunk] = slot.digest;
          insert_chunk(insert, table_id, item.field, item.chunk, slot, report);
          done += slot.length;
          writeback.wrote(report.bytes_written - written_before);
          written_before = report.bytes_written;
          if (progress) progress("store", static_cast<double>(done) / static_cast<double>(total));
        });
    ContentHash content(true);
    for (const auto& field : digests)
      for (const uint64_t digest : field) content.add_digest(digest);
    raise_format(4);
    return content.hex();
  }

  static void count_written(const PackSlot& slot, WriteReport& report) {
    if (slot.codec == store_format::Codec::kSameAsQ) {
      ++report.chunks_shared;
    } else if (slot.codec == store_format::Codec::kMidrange) {
      ++report.chunks_derived;
    } else {
      ++report.chunks_written;
      report.bytes_written += slot.stored_size;
    }
  }

  // The row of a table about to be written: its info (no content hash yet) and the table of
  // that name it replaces, refused unless `replace`.
  struct NewTable {
    TableInfo info;
    std::string schema_json;
    std::optional<TableRow> existing;
  };
  NewTable new_table(std::string_view name, const Schema& schema, bool migrated,
                     std::string_view lineage_json, bool replace) const {
    NewTable t{
        TableInfo{std::string(name), schema.id(), schema.state_count(), schema.action_count(),
                  migrated, utc_timestamp(), "", std::string(lineage_json)},
        schema.to_json(), find_row(name)};
    if (t.existing && !replace) throw Error(Error::Kind::kExists, place(name) + " exists already");
    return t;
  }

  // Records the written table's content hash and checksum, and commits.
  void finish_write(int64_t table_id, const NewTable& t, WriteScope& scope,
                    const std::string& what) const {
    set_content_hash(table_id, t.info.content_hash, what);
    put_checksum(table_id, table_checksum(t.info, t.schema_json), what);
    scope.commit();
    after_commit();
  }

  // Updates the row of a table rewritten in place (only_changed_chunks).
  void update_table_row(int64_t table_id, const TableInfo& info, const std::string& what) const {
    Statement update(db, "UPDATE tables SET created = ?, lineage = ? WHERE id = ?", what);
    update.bind_text(1, info.created);
    update.bind_text(2, info.lineage_json);
    update.bind_int(3, table_id);
    update.step();
  }

  std::string schema_json_of(const TableRow& row, const std::string& what) const {
    Statement st(db, "SELECT json FROM schemas WHERE id = ?", what);
    st.bind_int(1, row.schema_ref);
    if (!st.step()) return {};
    return st.is_null(0) ? std::string() : st.text_at(0, "json");
  }

  // Stores each distinct schema once; returns its id.
  int64_t put_schema(const Schema& schema, const std::string& what) const {
    const std::string json = schema.to_json();
    Statement insert(db, "INSERT OR IGNORE INTO schemas (schema, json) VALUES (?, ?)", what);
    insert.bind_text(1, schema.id());
    insert.bind_text(2, json);
    insert.step();
    Statement select(db, "SELECT id FROM schemas WHERE json = ?", what);
    select.bind_text(1, json);
    if (!select.step()) db.fail(SQLITE_INTERNAL, what);
    return select.int_at(0, "id");
  }

  // Checks a record's stored bytes; nullopt after a collected problem.
  std::optional<StoredRecord> load_record(const Statement& st, BlobReader& blob,
                                          Problems& problems) const {
    const std::string key = st.text_at(0, "key");
    const std::string where = file() + ": record " + in_quotes(key);
    StoredRecord record;
    record.kind = st.text_at(2, "kind");
    const int64_t version = st.int_at(3, "version");
    const int64_t stored = st.int_at(4, "bytes");
    const std::string checksum = st.text_at(5, "checksum");
    const bool is_blob = !st.is_null(6) && st.text_at(6, "typeof(data)") == "blob";
    const int64_t length = st.is_null(7) ? -1 : st.int_at(7, "length(data)");
    if (version < 0 || version > int64_t{UINT32_MAX}) {
      problems.add(where + ": invalid version " + std::to_string(version));
      return std::nullopt;
    }
    if (!is_blob || length != stored || stored < 0 || stored > store_format::kMaxValueBytes) {
      problems.add(where + ": length " + std::to_string(length) + (is_blob ? "" : " (not a blob)") +
                   ", recorded " + std::to_string(stored));
      return std::nullopt;
    }
    record.version = static_cast<uint32_t>(version);
    record.bytes.resize(static_cast<size_t>(stored));
    if (stored > 0) {
      blob.open(st.int_at(1, "rowid"), where);
      blob.read(record.bytes.data(), record.bytes.size(), 0, where);
    }
    const std::string computed = checksum_of(record.bytes.data(), record.bytes.size());
    if (computed != checksum) {
      problems.add(where + ": checksum mismatch (stored " + checksum + ", computed " + computed +
                   ")");
      return std::nullopt;
    }
    return record;
  }
};

constexpr const char* kRecordColumns =
    "SELECT key, rowid, kind, version, bytes, checksum, typeof(data), length(data) FROM records";

namespace {

// Whether the directory of `path` (or the medium under it) refuses writes: then a read-only
// open of a WAL-mode file cannot make its "-shm", and immutable=1 is the way to read it.
bool on_unwritable_medium(const std::filesystem::path& path) {
  std::filesystem::path directory = path.parent_path();
  if (directory.empty()) directory = ".";
  struct statvfs medium {};
  if (statvfs(directory.c_str(), &medium) == 0 && (medium.f_flag & ST_RDONLY) != 0) return true;
  return access(directory.c_str(), W_OK) != 0;
}

}  // namespace

Store Store::open(const std::filesystem::path& path, Access access, const StoreOptions& options) {
  const bool read_only = access == Access::kReadOnly;
  if (options.threads < 0 || options.busy_timeout.count() < 0) {
    throw Error(Error::Kind::kInvalid, path.string() + ": invalid store options (threads " +
                                           std::to_string(options.threads) + ", busy timeout " +
                                           std::to_string(options.busy_timeout.count()) + " ms)");
  }
  // Only regular files: a FIFO or a device would block SQLite or feed it without end.
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    if (read_only) throw Error(Error::Kind::kNotFound, path.string() + ": no such file");
  } else if (!S_ISREG(st.st_mode)) {
    throw Error(S_ISDIR(st.st_mode) ? Error::Kind::kIo : Error::Kind::kInvalid,
                path.string() + ": is " + std::string(detail::file_kind_text(st.st_mode)) +
                    ", not a qmigrate store");
  }
  const auto open_with = [&](const StoreOptions& with) {
    auto impl = std::make_unique<Impl>(path, read_only, with);
    impl->open();
    return Store(std::move(impl));
  };
  if (!read_only || options.immutable) return open_with(options);
  try {
    return open_with(options);
  } catch (const Error& error) {
    if (error.kind() != Error::Kind::kIo && error.kind() != Error::Kind::kCorruption) throw;
    // Two reasons a readable file may fail to open read-only. A hot journal left by a killed
    // writer: a brief read-write connection rolls it back (as any writer would), then read.
    // A WAL-mode file on a medium or in a directory that refuses writes: read it immutable.
    bool retry = false;
    try {
      Db probe(path, true, options.busy_timeout);
      probe.query_int("PRAGMA user_version", "reading the header");
    } catch (const Error&) {
      retry = true;
    }
    if (!retry) throw;
    if (!on_unwritable_medium(path) && ::access(path.c_str(), W_OK) == 0) {
      try {
        Db writer(path, false, options.busy_timeout);
        writer.query_int("SELECT count(*) FROM sqlite_schema", "recovering the journal");
      } catch (const Error&) {
        throw error;
      }
      return open_with(options);
    }
    StoreOptions immutable = options;
    immutable.immutable = true;
    try {
      return open_with(immutable);
    } catch (const Error&) {
      throw error;
    }
  }
}

Store::Store(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Store::Store(Store&&) noexcept = default;
Store& Store::operator=(Store&&) noexcept = default;
Store::~Store() = default;

const std::filesystem::path& Store::path() const { return impl_->path; }

std::vector<TableInfo> Store::tables() const {
  std::vector<TableInfo> result;
  for (auto& row : impl_->all_rows()) result.push_back(std::move(row.info));
  return result;
}

std::optional<TableInfo> Store::find(std::string_view table) const {
  auto row = impl_->find_row(table);
  if (!row) return std::nullopt;
  return std::move(row->info);
}

Schema Store::schema(std::string_view table) const {
  ReadScope scope(impl_->db);
  const TableRow row = impl_->require_row(table);
  Problems throwing;
  return *impl_->load_schema(row, throwing);
}

QTable Store::read(std::string_view table, const ProgressFn& progress) const {
  return read(table, ReadOptions{}, progress);
}

QTable Store::read(std::string_view table, const ReadOptions& options,
                   const ProgressFn& progress) const {
  const Impl& s = *impl_;
  ReadScope scope(s.db);
  const TableRow row = s.require_row(table);
  Problems throwing;
  const TablePlan plan = *s.plan(row, throwing);
  FieldMask mask = mask_of(options);
  if (!row.info.migrated) mask = {mask[0], false, false, false};
  // Only now, with the layout checked against the schema (pair_count() <= kMaxPairs), allocate.
  QTable result{plan.schema, {}, {}, {}, {}};
  const size_t pairs = plan.schema.pair_count();
  s.in_arena([&] {  // the pages are first touched on all threads
    if (mask[0]) detail::resize_fresh(result.q, pairs);
    if (mask[1]) detail::resize_fresh(result.lo, pairs);
    if (mask[2]) detail::resize_fresh(result.hi, pairs);
    if (mask[3]) detail::resize_fresh(result.sources, pairs);
  });
  const std::array<std::byte*, 4> bases = {reinterpret_cast<std::byte*>(result.q.data()),
                                           reinterpret_cast<std::byte*>(result.lo.data()),
                                           reinterpret_cast<std::byte*>(result.hi.data()),
                                           reinterpret_cast<std::byte*>(result.sources.data())};
  const bool everything = mask[0] && (!row.info.migrated || (mask[1] && mask[2] && mask[3]));
  const auto items = Impl::items_of(plan, mask, 0, pairs);
  s.in_arena([&] {
    return s.read_chunks(
        row, items, everything,
        [&](size_t field, uint64_t chunk) {
          return bases[field] + chunk * store_format::kChunkBytes;
        },
        throwing, nullptr, progress, "load");
  });
  if constexpr (!kLittleEndian) {
    for (const FieldPlan& field : plan.fields) {
      if (!mask[field.field]) continue;
      const size_t size = store_format::kFields[field.field].element_size;
      swap_elements(bases[field.field], field.bytes / size, size);
    }
  }
  const auto problem = s.in_arena([&] {
    return detail::check_values({0, pairs, result.q, result.lo, result.hi, result.sources},
                                plan.rules, plan.schema);
  });
  if (problem) throwing.add(s.place(table) + ": " + *problem);
  return result;
}

void Store::for_each_block(std::string_view table, const ReadOptions& options,
                           const std::function<void(const PairBlock&)>& visit) const {
  const Impl& s = *impl_;
  ReadScope scope(s.db);
  const TableRow row = s.require_row(table);
  Problems throwing;
  const TablePlan plan = *s.plan(row, throwing);
  const uint64_t pairs = plan.schema.pair_count();
  const PairRange range = options.pairs.value_or(PairRange{0, pairs});
  if (range.first > pairs || range.count > pairs - range.first) {
    throw Error(Error::Kind::kInvalid, s.place(table) + ": pairs " + std::to_string(range.first) +
                                           " to " + std::to_string(range.first + range.count) +
                                           " are beyond its " + std::to_string(pairs) + " pairs");
  }
  FieldMask mask = mask_of(options);
  if (!row.info.migrated) mask = {mask[0], false, false, false};
  s.in_arena([&] { s.stream_blocks(row, plan, mask, {&range, 1}, throwing, visit); });
}

PairValues Store::read_pairs(std::string_view table, std::span<const uint64_t> pairs,
                             const ReadOptions& options) const {
  const Impl& s = *impl_;
  if (options.pairs) {
    throw Error(Error::Kind::kInvalid,
                s.place(table) + ": read_pairs takes its pairs as a list, not ReadOptions::pairs");
  }
  ReadScope scope(s.db);
  const TableRow row = s.require_row(table);
  Problems throwing;
  const TablePlan plan = *s.plan(row, throwing);
  const uint64_t count = plan.schema.pair_count();
  // One range per block that holds pairs asked for, from its first such pair to its last: only
  // the chunks meeting it are read (a float64 chunk is half a block).
  std::vector<PairRange> ranges;
  for (size_t i = 0; i < pairs.size(); ++i) {
    const uint64_t pair = pairs[i];
    if (pair >= count || (i > 0 && pair < pairs[i - 1])) {
      throw Error(Error::Kind::kInvalid,
                  s.place(table) + ": pair " + std::to_string(pair) +
                      (pair >= count ? " is beyond its " + std::to_string(count) + " pairs"
                                     : " is below the pair before it (pairs must be ascending)"));
    }
    if (!ranges.empty() && pair / Impl::kBlockPairs == ranges.back().first / Impl::kBlockPairs) {
      ranges.back().count = pair - ranges.back().first + 1;
    } else {
      ranges.push_back({pair, 1});
    }
  }
  FieldMask mask = mask_of(options);
  if (!row.info.migrated) mask = {mask[0], false, false, false};
  PairValues values;
  const auto reserve = [&](auto& field, size_t f) {
    if (mask[f]) field.reserve(pairs.size());
  };
  reserve(values.q, 0);
  reserve(values.lo, 1);
  reserve(values.hi, 2);
  reserve(values.sources, 3);
  size_t next = 0;  // the first pair asked for that is not copied yet
  s.in_arena([&] {
    s.stream_blocks(row, plan, mask, ranges, throwing, [&](const PairBlock& block) {
      for (; next < pairs.size() && pairs[next] < block.first_pair + block.size; ++next) {
        const uint64_t at = pairs[next] - block.first_pair;
        if (mask[0]) values.q.push_back(block.q[at]);
        if (mask[1]) values.lo.push_back(block.lo[at]);
        if (mask[2]) values.hi.push_back(block.hi[at]);
        if (mask[3]) values.sources.push_back(block.sources[at]);
      }
    });
  });
  return values;
}

WriteReport Store::write(std::string_view name, const QTable& table, std::string_view lineage_json,
                         const WriteOptions& options, const ProgressFn& progress) {
  const Impl& s = *impl_;
  s.require_writable();
  s.check_writable(name, table, lineage_json);
  const std::string what = "writing table " + in_quotes(name);
  WriteScope scope(s.db, what);
  s.upgrade_format();
  Impl::NewTable t =
      s.new_table(name, table.schema, table.migrated(), lineage_json, options.replace);
  const std::optional<TableRow>& existing = t.existing;
  WriteReport report;
  int64_t table_id = 0;
  if (existing && options.only_changed_chunks && existing->info.migrated == t.info.migrated &&
      s.schema_json_of(*existing, what) == t.schema_json) {
    table_id = existing->id;
    s.update_table_row(table_id, t.info, what);
    const Impl::StoredChunks previous = s.stored_chunks(table_id, what);
    t.info.content_hash = s.in_arena(
        [&] { return s.write_chunks(table_id, table, what, progress, report, &previous); });
  } else {
    if (existing) s.delete_table(*existing);
    table_id = s.insert_table_row(name, table.schema, table.migrated(), lineage_json,
                                  t.info.created, what);
    t.info.content_hash =
        s.in_arena([&] { return s.write_chunks(table_id, table, what, progress, report); });
  }
  s.finish_write(table_id, t, scope, what);
  return report;
}

WriteReport Store::write(std::string_view name, const TableBlocks& table,
                         std::string_view lineage_json, const WriteOptions& options,
                         const ProgressFn& progress) {
  const Impl& s = *impl_;
  s.require_writable();
  assert(table.fill);
  const uint64_t pairs = table.schema.pair_count();
  assert(pairs >= 1 && pairs <= kMaxPairs);
  (void)pairs;
  const detail::ValueRules rules = s.check_name_and_lineage(name, lineage_json);
  const std::string what = "writing table " + in_quotes(name);
  WriteScope scope(s.db, what);
  s.upgrade_format();
  Impl::NewTable t = s.new_table(name, table.schema, table.migrated, lineage_json, options.replace);
  if (t.existing) s.delete_table(*t.existing);
  const int64_t table_id =
      s.insert_table_row(name, table.schema, table.migrated, lineage_json, t.info.created, what);
  WriteReport report;
  t.info.content_hash = s.in_arena(
      [&] { return s.write_blocks(table_id, name, table, rules, what, progress, report); });
  if (table.final_lineage) {
    t.info.lineage_json = table.final_lineage();
    const detail::ValueRules final_rules = s.check_name_and_lineage(name, t.info.lineage_json);
    if (final_rules.max_sources != rules.max_sources ||
        final_rules.q_within_interval != rules.q_within_interval)
      throw Error(Error::Kind::kInvalid, s.place(name) +
                                             ": not written: the final lineage has other "
                                             "sources or another kind than the one checked");
    s.update_table_row(table_id, t.info, what);
  }
  s.finish_write(table_id, t, scope, what);
  return report;
}

void Store::put_record(std::string_view key, const StoredRecord& record) {
  const Impl& s = *impl_;
  s.require_writable();
  if (key.empty())
    throw Error(Error::Kind::kInvalid, s.file() + ": a record needs a non-empty key");
  if (record.bytes.size() > static_cast<size_t>(store_format::kMaxValueBytes)) {
    throw Error(Error::Kind::kUnsupported,
                s.file() + ": record " + in_quotes(key) + " is larger than " +
                    std::to_string(store_format::kMaxValueBytes) + " bytes");
  }
  const std::string what = "writing record " + in_quotes(key);
  WriteScope scope(s.db, what);
  {
    Statement remove(s.db, "DELETE FROM records WHERE key = ?", what);
    remove.bind_text(1, key);
    remove.step();
  }
  Statement insert(
      s.db,
      "INSERT INTO records (key, kind, version, bytes, checksum, data) VALUES (?, ?, ?, ?, ?, ?)",
      what);
  insert.bind_text(1, key);
  insert.bind_text(2, record.kind);
  insert.bind_int(3, record.version);
  insert.bind_int(4, static_cast<int64_t>(record.bytes.size()));
  insert.bind_text(5, checksum_of(record.bytes.data(), record.bytes.size()));
  insert.bind_blob_static(6, record.bytes.data(), record.bytes.size());
  insert.step();
  insert.reset();
  scope.commit();
  s.after_commit();
}

std::optional<StoredRecord> Store::get_record(std::string_view key) const {
  const Impl& s = *impl_;
  ReadScope scope(s.db);
  Statement st(s.db, std::string(kRecordColumns) + " WHERE key = ?",
               "reading record " + in_quotes(key));
  st.bind_text(1, key);
  if (!st.step()) return std::nullopt;
  BlobReader blob(s.db, "records", "data");
  Problems throwing;
  return s.load_record(st, blob, throwing);
}

VerifyReport Store::verify(std::optional<std::string_view> table) const {
  const Impl& s = *impl_;
  ReadScope scope(s.db);
  VerifyReport report;
  Problems collect(&report.problems);
  std::vector<TableRow> rows;
  if (table) {
    try {
      rows.push_back(s.require_row(*table));
    } catch (const Error& error) {
      if (error.kind() == Error::Kind::kNotFound)
        throw;  // an unknown table is an error, not damage
      collect.add(error);
    }
  }
  try {
    Statement st(s.db, "PRAGMA integrity_check(100)", "checking the database");
    while (st.step()) {
      const std::string line = st.is_null(0) ? std::string() : st.text_at(0, "integrity_check");
      if (line != "ok") collect.add(s.file() + ": integrity_check: " + line);
    }
    if (!table) rows = s.all_rows();
  } catch (const Error& error) {
    collect.add(error);
  }

  for (const TableRow& row : rows) {
    ++report.tables_checked;
    try {
      if (const auto plan = s.plan(row, collect)) {
        const auto items =
            Impl::items_of(*plan, {true, true, true, true}, 0, plan->schema.pair_count());
        const bool intact = s.in_arena([&] {
          return s.read_chunks(
              row, items, true, [](size_t, uint64_t) -> std::byte* { return nullptr; }, collect,
              &report.chunks_checked, {}, "verify");
        });
        // The values' invariants, in bounded memory (a second pass over the chunks).
        if (intact) {
          s.in_arena([&] {
            const PairRange all{0, plan->schema.pair_count()};
            s.stream_blocks(row, *plan,
                            {true, row.info.migrated, row.info.migrated, row.info.migrated},
                            {&all, 1}, collect, [](const detail::ValueBlock&) {});
          });
        }
      }
    } catch (const Error& error) {
      collect.add(error);
    }
  }
  try {
    if (s.format_version() < 2) {
      report.notes.push_back(s.file() +
                             ": store format version 1: the stored schemas, lineage and table "
                             "metadata are covered by no checksum and could not be checked "
                             "against one (the next write upgrades the store to version 2)");
    }
  } catch (const Error& error) {
    collect.add(error);
  }

  if (!table) {
    try {
      Statement orphans(s.db,
                        "SELECT count(*) FROM chunks WHERE table_id NOT IN (SELECT id FROM tables)",
                        "checking the payloads");
      if (orphans.step() && orphans.int_at(0, "count") > 0) {
        collect.add(s.file() + ": " + std::to_string(orphans.int_at(0, "count")) +
                    " payload chunks belong to no table");
      }
      if (s.format_version() >= 2) {
        Statement checks(
            s.db, "SELECT count(*) FROM table_checks WHERE table_id NOT IN (SELECT id FROM tables)",
            "checking the tables");
        if (checks.step() && checks.int_at(0, "count") > 0) {
          collect.add(s.file() + ": " + std::to_string(checks.int_at(0, "count")) +
                      " table checksums belong to no table");
        }
      }
      Statement st(s.db, std::string(kRecordColumns) + " ORDER BY key", "checking the records");
      BlobReader blob(s.db, "records", "data");
      while (st.step()) {
        try {
          s.load_record(st, blob, collect);
        } catch (const Error& error) {
          collect.add(error);
        }
      }
    } catch (const Error& error) {
      collect.add(error);
    }
  }
  return report;
}

void Store::remove(const std::vector<std::string>& tables, bool force) {
  const Impl& s = *impl_;
  s.require_writable();
  WriteScope scope(s.db, "removing tables");
  std::vector<TableRow> rows;
  for (const std::string& name : tables) {
    TableRow row = s.require_row(name);
    if (!force) {
      // Agent::save records which learner record belongs to the table in its lineage.
      std::string record;
      try {
        const auto lineage = detail::parse_json(row.info.lineage_json, "lineage");
        const auto key = lineage.find("learner_record");
        if (key != lineage.end() && key->is_string()) record = key->get<std::string>();
      } catch (const Error&) {  // an unreadable lineage names no record
      }
      if (!record.empty()) {
        Statement st(s.db, "SELECT 1 FROM records WHERE key = ?", "removing tables");
        st.bind_text(1, record);
        if (st.step()) {
          throw Error(Error::Kind::kExists, s.place(name) + " is the table of the learner record " +
                                                in_quotes(record) +
                                                "; nothing was removed (force it to remove it)");
        }
      }
    }
    rows.push_back(std::move(row));
  }
  for (const TableRow& row : rows) s.delete_table(row);
  scope.commit();
  s.after_commit();
}

std::vector<RecordInfo> Store::records() const {
  const Impl& s = *impl_;
  ReadScope scope(s.db);
  Statement st(s.db, "SELECT key, kind, version, bytes FROM records ORDER BY key",
               "listing the records");
  std::vector<RecordInfo> result;
  while (st.step()) {
    const int64_t version = st.int_at(2, "version");
    const int64_t bytes = st.int_at(3, "bytes");
    if (version < 0 || version > int64_t{UINT32_MAX} || bytes < 0) {
      throw Error(Error::Kind::kCorruption,
                  s.file() + ": record " + in_quotes(st.text_at(0, "key")) +
                      " has invalid metadata (version " + std::to_string(version) + ", bytes " +
                      std::to_string(bytes) + ")");
    }
    result.push_back({st.text_at(0, "key"), st.text_at(1, "kind"), static_cast<uint32_t>(version),
                      static_cast<uint64_t>(bytes)});
  }
  return result;
}

void Store::remove_records(const std::vector<std::string>& keys) {
  const Impl& s = *impl_;
  s.require_writable();
  WriteScope scope(s.db, "removing records");
  Statement remove(s.db, "DELETE FROM records WHERE key = ?", "removing records");
  for (const std::string& key : keys) {
    remove.bind_text(1, key);
    remove.step();
    const bool removed = sqlite3_changes(s.db.get()) > 0;
    remove.reset();
    if (!removed) {
      throw Error(Error::Kind::kNotFound,
                  s.file() + ": no record " + in_quotes(key) + "; nothing was removed");
    }
  }
  scope.commit();
  s.after_commit();
}

Store::Transaction::Transaction(Store& store, Wait wait) : store_(store) {
  const Db& db = store_.impl_->db;
  store_.impl_->require_writable();
  assert(sqlite3_get_autocommit(db.get()) != 0 && "Store::Transaction does not nest");
  if (wait == Wait::kBusyTimeout) {
    db.exec("BEGIN IMMEDIATE", "starting a transaction");
    return;
  }
  const auto timeout = std::clamp<std::chrono::milliseconds::rep>(
      store_.impl_->options.busy_timeout.count(), 0, INT_MAX);
  sqlite3_busy_timeout(db.get(), 0);
  const int rc = sqlite3_exec(db.get(), "BEGIN IMMEDIATE", nullptr, nullptr, nullptr);
  sqlite3_busy_timeout(db.get(), static_cast<int>(timeout));
  if ((rc & 0xff) == SQLITE_BUSY || (rc & 0xff) == SQLITE_LOCKED) {
    throw Error(Error::Kind::kBusy, store_.impl_->file() +
                                        ": the store is busy (another connection holds its write "
                                        "lock); nothing was written");
  }
  if (rc != SQLITE_OK) db.exec("BEGIN IMMEDIATE", "starting a transaction");  // its error
}

Store::Transaction::~Transaction() {
  if (!done_) store_.impl_->db.exec_noexcept("ROLLBACK");
}

void Store::Transaction::commit() {
  assert(!done_);
  store_.impl_->db.exec("COMMIT", "committing a transaction");
  done_ = true;
  store_.impl_->after_commit();
}

}  // namespace qmigrate
