// The store: an SQLite file that holds Q-tables with their schemas, payloads and lineage.
// Payloads are little-endian float64 (sources: uint32) in checksummed chunks; every chunk is
// verified when it is read, so damaged bytes are reported as Error(kCorruption), never
// returned as data. Every read also checks the values' invariants (finite q; lo and hi NaN
// exactly where no source covers a pair; source counts in range; lo <= q <= hi for a migration)
// and the checksum over the table's metadata, lineage and stored schema. Files from elsewhere
// are opened defensively; a newer or foreign file is refused. The file format and the choices
// below are described in docs/reference.md and docs/reliability.md.
//
// Thread safety: a Store object is used by one thread at a time. Several processes may use
// one file: readers see the last committed state while a writer works.
//
// Journal and durability (StoreOptions::journal): by default a rollback journal. A write is
// atomic also when the process is killed, the payload is written once, and a store at rest is
// one file that reads on read-only media; readers that arrive while a large write spills to
// the file wait for it (busy_timeout). kWal lets readers run during writes without waiting, at
// the cost of writing every page twice (log, then checkpoint); its log is checkpointed after
// every write and truncated when the writer closes the store.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "qmigrate/error.h"
#include "qmigrate/progress.h"
#include "qmigrate/schema.h"
#include "qmigrate/table.h"

namespace qmigrate {

struct TableInfo {
  std::string name;
  std::string schema_id;  // "name@version"
  uint64_t states = 0;
  uint64_t actions = 0;
  bool migrated = false;
  std::string created;  // UTC, ISO 8601 ("2026-12-14T17:30:00Z")
  // Hex XXH3-128 of the payload bytes, fields in order q, lo, hi, sources; or, for a table
  // written block by block, "chunks:" and the hex XXH3-128 of the XXH3-64 of each 4 MiB chunk
  // of those bytes, in the same order (format 4).
  std::string content_hash;
  std::string lineage_json;  // a JSON object; "{}" when the table has no lineage
};

// A versioned binary record (for example an agent's learner state), checksummed like payloads.
struct StoredRecord {
  std::string kind;
  uint32_t version = 0;
  std::vector<std::byte> bytes;
};

struct VerifyReport {
  uint64_t tables_checked = 0;
  uint64_t chunks_checked = 0;
  std::vector<std::string> problems;  // one sentence each; empty when all is intact
  // What could not be checked (a version-1 file has no checksum over schemas and lineage).
  std::vector<std::string> notes;
  bool ok() const { return problems.empty(); }
};

// How a store is opened (LevelDB style: every field has its documented default).
struct StoreOptions {
  // How long an operation waits for another process's lock (a writer holds it for the store
  // phase of one migration or save) before it fails with Error(kBusy) saying the store is busy.
  // Default: 10 s.
  std::chrono::milliseconds busy_timeout{10000};
  // Threads for checksums, compression and decompression of payload chunks (a TBB arena of
  // this many threads, the calling thread included). 0 = all cores.
  // Default: 0.
  int threads = 0;
  enum class Journal {
    kRollback,  // one file at rest; readers wait while a large write spills
    kWal,       // readers never wait; pages are written twice
  };
  // The journal of read-write connections; ignored by read-only ones.
  // Default: kRollback.
  Journal journal = Journal::kRollback;
  // Read-only access only: the file is on read-only media and nobody changes it, so it is read
  // without locks and without "-shm" or "-journal" side files (SQLite's immutable=1). Set
  // automatically when a read-only open fails because the medium or directory is not
  // writable.
  // Default: false.
  bool immutable = false;
};

// How Store::write writes a table.
struct WriteOptions {
  // An existing table of the same name is replaced (in the same transaction); otherwise it is
  // Error(kExists).
  // Default: false.
  bool replace = false;
  // With replace: the chunks of the existing table whose content is unchanged (same length,
  // same checksum of their raw bytes) are kept as they are and only the others are written, so
  // saving a table of which few states changed costs little. The result is the same table as
  // a full write.
  // Default: false.
  bool only_changed_chunks = false;
};

// What Store::write did.
struct WriteReport {
  uint64_t chunks_written = 0;    // payload chunks stored by this write
  uint64_t chunks_unchanged = 0;  // chunks kept from the replaced table (only_changed_chunks)
  uint64_t chunks_shared = 0;     // lo or hi chunks equal to q's, stored as a reference
  uint64_t chunks_derived = 0;    // q chunks equal to the midrange of lo's and hi's, not stored
  uint64_t bytes_written = 0;     // the stored (possibly compressed) bytes written
};

// A contiguous range of pairs (pair index s * |A| + a).
struct PairRange {
  uint64_t first = 0;
  uint64_t count = 0;
};

// What Store::read and Store::for_each_block read.
struct ReadOptions {
  // The fields to read; lo, hi and sources exist only for a migrated table (ignored
  // otherwise). A field not read stays empty, so reading only q of a migrated table gives
  // a QTable with migrated() false.
  // Default: all.
  bool q = true;
  bool lo = true;
  bool hi = true;
  bool sources = true;
  // for_each_block only: the pairs to visit; only the chunks that hold them are read.
  // Default: all pairs.
  std::optional<PairRange> pairs;
};

// One block of a table's values, pairs [first_pair, first_pair + size): the spans of the
// fields read, empty for the others. Valid during the callback only.
struct PairBlock {
  uint64_t first_pair = 0;
  uint64_t size = 0;
  std::span<const double> q;
  std::span<const double> lo;
  std::span<const double> hi;
  std::span<const uint32_t> sources;
};

// Where a table's producer writes one block of its values (Store::write of TableBlocks):
// pairs [first_pair, first_pair + size), each span `size` long (lo, hi and sources empty for a
// trained table).
struct PairBlockOut {
  uint64_t first_pair = 0;
  uint64_t size = 0;
  std::span<double> q;
  std::span<double> lo;
  std::span<double> hi;
  std::span<uint32_t> sources;
};

// A table handed to Store::write block by block, so that it is never held whole in memory
// (a migration's engine computes into the store's buffers as they are written).
struct TableBlocks {
  Schema schema;
  bool migrated = false;  // q, lo, hi and sources; else q alone (a trained table)
  // Writes one block's values and returns 0; or, for a migrated table whose block is exact,
  // writes q alone and returns k >= 1: lo and hi equal q and every pair has k sources. Called
  // on the calling thread once per block, in pair order; what it throws ends the write with
  // nothing written.
  std::function<uint32_t(const PairBlockOut&)> fill;
  // The lineage to store, asked for after the last block (it may record what the blocks
  // found); empty: the lineage given to write(). It must have the sources and kind of that one.
  std::function<std::string()> final_lineage;
};

// The values of chosen pairs of a table (Store::read_pairs): element i of a field is the value
// of the i-th pair asked for; a field not read is empty.
struct PairValues {
  std::vector<double> q;
  std::vector<double> lo;
  std::vector<double> hi;
  std::vector<uint32_t> sources;
};

// A stored record without its bytes.
struct RecordInfo {
  std::string key;
  std::string kind;
  uint32_t version = 0;
  uint64_t bytes = 0;
};

class Store {
 public:
  enum class Access {
    kReadOnly,   // the file must exist; nothing is written
    kReadWrite,  // creates the file if it does not exist
  };

  // Throws Error: kNotFound (read-only and missing), kUnsupported (not a qmigrate store, or a
  // newer format version), kCorruption (damaged file), kIo.
  static Store open(const std::filesystem::path& path, Access access,
                    const StoreOptions& options = {});

  Store(Store&&) noexcept;
  Store& operator=(Store&&) noexcept;
  ~Store();

  const std::filesystem::path& path() const;

  std::vector<TableInfo> tables() const;  // by name
  std::optional<TableInfo> find(std::string_view table) const;
  // The table's schema, without reading its payload. Throws Error(kNotFound) listing the tables.
  Schema schema(std::string_view table) const;
  // Reads and verifies the chunks of the fields asked for (every pair), and checks the values'
  // invariants among the fields read.
  QTable read(std::string_view table, const ProgressFn& progress = {}) const;
  QTable read(std::string_view table, const ReadOptions& options,
              const ProgressFn& progress = {}) const;
  // Streams the table's values in pair order, in blocks of at most 1Mi pairs (bounded memory:
  // about 28 MiB whatever the table's size), reading only the chunks of options.pairs and the
  // fields asked for; each block is checked like read() before `visit` sees it. The content
  // hash over the whole table is not checked (read() and verify() do).
  void for_each_block(std::string_view table, const ReadOptions& options,
                      const std::function<void(const PairBlock&)>& visit) const;
  // The values of `pairs` (ascending, repeats allowed) for the fields asked for, reading only
  // the chunks that hold them (for a few pairs of a large table: explain). Each chunk read is
  // verified like read() does, with the same errors, and the values of each 1Mi-pair block
  // read are checked from its first to its last pair asked for; the content hash is not
  // checked. Throws Error(kInvalid) when `pairs` is not ascending, a pair is beyond the table's
  // pairs or options.pairs is set.
  PairValues read_pairs(std::string_view table, std::span<const uint64_t> pairs,
                        const ReadOptions& options = {}) const;

  // Writes a table in one transaction (committed whole or not at all). An existing name is
  // Error(kExists) unless options.replace. `lineage_json` must be a JSON object.
  // REQUIRES: table.q.size() == table.schema.pair_count() (and lo, hi, sources if migrated and
  // not compact). A compact table (QTable::compact()) is stored as its full form: lo and hi
  // as references to q's chunks, its constant sources compressed; reads give the full form.
  // A q chunk that is the midrange of its lo and hi chunks bit for bit (a migration with the
  // default estimate) is not stored but computed from them on reading, and makes the file
  // format version 3 (which readers before it refuse); a lo or hi chunk that differs from q's
  // in a few values (uncovered pairs) is stored as the compressed XOR of the two (counted in
  // chunks_written), and makes it version 5.
  WriteReport write(std::string_view name, const QTable& table, std::string_view lineage_json,
                    const WriteOptions& options = {}, const ProgressFn& progress = {});
  // The same for a table produced block by block (TableBlocks): memory stays bounded (a few
  // blocks of 1Mi pairs) whatever the table's size, and producing a block overlaps compressing
  // the ones before. `lineage_json` gives the value rules the blocks are checked
  // against. The stored table's content hash is then the hash of its chunks' hashes (prefixed
  // "chunks:"; TableInfo::content_hash), which makes the file format version 4.
  // options.only_changed_chunks does not apply (the table is written whole).
  WriteReport write(std::string_view name, const TableBlocks& table, std::string_view lineage_json,
                    const WriteOptions& options = {}, const ProgressFn& progress = {});

  // Removes the named tables (with their payloads) in one transaction. Every name must exist
  // (else Error(kNotFound), nothing removed). A table that a stored learner record refers to
  // (its lineage names a "learner_record" that exists: Agent::save writes both) is refused with
  // Error(kExists) unless `force`; the record stays. Freed pages are reused by later writes.
  void remove(const std::vector<std::string>& tables, bool force = false);

  void put_record(std::string_view key, const StoredRecord& record);
  std::optional<StoredRecord> get_record(std::string_view key) const;
  std::vector<RecordInfo> records() const;  // by key
  // Removes the records of these keys in one transaction; an unknown key is Error(kNotFound)
  // and nothing is removed.
  void remove_records(const std::vector<std::string>& keys);

  // Reads every payload of one table (or of all tables) and checks checksums, sizes and the
  // database's integrity.
  VerifyReport verify(std::optional<std::string_view> table = std::nullopt) const;

  // Groups several writes in one transaction: BEGIN IMMEDIATE in the constructor, rollback in
  // the destructor unless commit() was called. write() and put_record() join it.
  class Transaction {
   public:
    enum class Wait {
      kBusyTimeout,  // wait up to StoreOptions::busy_timeout for another writer's lock
      kNever,        // Error(kBusy) at once when another connection holds the write lock
    };
    // With kNever only taking the write lock does not wait: with the rollback journal, commit()
    // may still wait (up to the busy timeout) for readers in the middle of a read.
    explicit Transaction(Store& store, Wait wait = Wait::kBusyTimeout);
    ~Transaction();
    Transaction(const Transaction&) = delete;
    Transaction& operator=(const Transaction&) = delete;
    void commit();

   private:
    Store& store_;
    bool done_ = false;
  };

  struct Impl;

 private:
  explicit Store(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace qmigrate
