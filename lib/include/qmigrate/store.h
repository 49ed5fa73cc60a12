// The store: an SQLite file that holds Q-tables with their schemas, payloads and lineage.
// Payloads are little-endian float64 (sources: uint32) in checksummed chunks; every chunk is
// verified when it is read, so damaged bytes are reported as Error(kCorruption), never
// returned as data. Files from elsewhere are opened defensively. The file carries its own
// application id and format version; a newer or foreign file is refused.
//
// Thread safety: a Store object is used by one thread at a time. Several processes may use
// one file (WAL mode): readers see the last committed state while a writer works.
//
// Durability: a write is atomic also when the process is killed. Read-write connections run
// WAL with synchronous=NORMAL: after a power loss the file is consistent, but the last commits
// before the next checkpoint (at the latest when the writer closes the store) may be lost.
// Read-only access never writes the database file; SQLite may leave empty "-wal" and "-shm"
// side files next to it, which the next read-write close removes.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <filesystem>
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
  std::string
      content_hash;  // hex XXH3-128 of the payload bytes, fields in order q, lo, hi, sources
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
  bool ok() const { return problems.empty(); }
};

// How a store is opened (LevelDB style: every field has its documented default).
struct StoreOptions {
  // How long an operation waits for another process's lock (a writer holds it for the store
  // phase of one migration or save) before it fails with Error(kIo) saying the store is busy.
  // Default: 10 s.
  std::chrono::milliseconds busy_timeout{10000};
  // Threads for checksums, compression and decompression of payload chunks (a TBB arena of
  // this many threads, the calling thread included). 0 = all cores.
  // Default: 0.
  int threads = 0;
};

// How Store::write writes a table.
struct WriteOptions {
  // An existing table of the same name is replaced (in the same transaction); otherwise it is
  // Error(kExists).
  // Default: false.
  bool replace = false;
};

// What Store::write did.
struct WriteReport {
  uint64_t chunks_written = 0;  // payload chunks stored by this write
  uint64_t bytes_written = 0;   // their stored (possibly compressed) bytes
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
  // Reads and verifies every chunk of the table.
  QTable read(std::string_view table, const ProgressFn& progress = {}) const;

  // Writes a table in one transaction (committed whole or not at all). An existing name is
  // Error(kExists) unless options.replace. `lineage_json` must be a JSON object.
  // REQUIRES: table.q.size() == table.schema.pair_count() (and lo, hi, sources if migrated).
  WriteReport write(std::string_view name, const QTable& table, std::string_view lineage_json,
                    const WriteOptions& options = {}, const ProgressFn& progress = {});

  void put_record(std::string_view key, const StoredRecord& record);
  std::optional<StoredRecord> get_record(std::string_view key) const;

  // Reads every payload of one table (or of all tables) and checks checksums, sizes and the
  // database's integrity.
  VerifyReport verify(std::optional<std::string_view> table = std::nullopt) const;

  // Groups several writes in one transaction: BEGIN IMMEDIATE in the constructor, rollback in
  // the destructor unless commit() was called. write() and put_record() join it.
  class Transaction {
   public:
    explicit Transaction(Store& store);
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
