// Helpers of the store tests: temporary directories, small schemas and tables, raw SQLite access
// to damage files on purpose.
#pragma once

#include <sqlite3.h>
#include <xxhash.h>

#include <atomic>
#include <bit>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "qmigrate/error.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"

namespace qmigrate::store_test {

// A fresh directory under the system temp dir, removed with everything in it.
class TempDir {
 public:
  TempDir() {
    static std::atomic<int> counter{0};
    std::random_device random;
    path_ = std::filesystem::temp_directory_path() /
            ("qmigrate-store-" + std::to_string(random()) + "-" + std::to_string(counter++));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ignored;
    std::filesystem::remove_all(path_, ignored);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

// A schema with `a` x `b` states and 2 actions.
inline Schema grid_schema(const std::string& name, int version, int a, int b) {
  const std::string json =
      R"({"name": ")" + name + R"(", "version": )" + std::to_string(version) +
      R"(, "state": [{"name": "x", "type": "int", "min": 0, "max": )" + std::to_string(a - 1) +
      R"(}, {"name": "y", "type": "int", "min": 1, "max": )" + std::to_string(b) +
      R"(}], "action": [{"name": "act", "type": "enum", "values": ["C", "N"]}]})";
  return Schema::from_json(json, "test schema");
}

inline double from_bits(uint64_t bits) { return std::bit_cast<double>(bits); }

// A plain table whose values are a seeded pseudo-random sequence of finite values (every q a
// store holds is finite) plus special values at the start (-0.0, denormals, the extremes).
inline QTable plain_table(const Schema& schema, uint32_t seed = 1) {
  QTable table{schema, {}, {}, {}, {}};
  std::mt19937_64 random(seed);
  table.q.resize(schema.pair_count());
  for (auto& v : table.q) v = from_bits(random() & 0xbfefffffffffffffULL);  // finite
  const double special[] = {-0.0,
                            std::numeric_limits<double>::max(),
                            -std::numeric_limits<double>::max(),
                            -std::numeric_limits<double>::denorm_min(),
                            std::numeric_limits<double>::min(),
                            std::numeric_limits<double>::denorm_min()};
  for (size_t i = 0; i < std::size(special) && i < table.q.size(); ++i) table.q[i] = special[i];
  return table;
}

inline QTable migrated_table(const Schema& schema, uint32_t seed = 2) {
  QTable table = plain_table(schema, seed);
  std::mt19937_64 random(seed + 100);
  const size_t n = schema.pair_count();
  table.lo.resize(n);
  table.hi.resize(n);
  table.sources.resize(n);
  for (size_t i = 0; i < n; ++i) {
    const uint64_t r = random();
    if (r % 5 == 0) {
      table.lo[i] = from_bits(0x7ff8000000000000ULL | (r >> 20));  // NaN with payload bits
      table.hi[i] = from_bits(0xfff4000000000001ULL);              // signalling NaN, sign set
      table.sources[i] = 0;
    } else {
      table.lo[i] = -static_cast<double>(r % 1000) / 7.0;
      table.hi[i] = (r % 7 == 0) ? -0.0 : static_cast<double>(r % 977) / 3.0;
      table.sources[i] = static_cast<uint32_t>(r % 5 + 1);
    }
  }
  return table;
}

inline bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() &&
         (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0);
}

inline bool same_table(const QTable& a, const QTable& b) {
  return a.schema == b.schema && same_bits(a.q, b.q) && same_bits(a.lo, b.lo) &&
         same_bits(a.hi, b.hi) && a.sources == b.sources;
}

inline std::vector<char> file_bytes(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::vector<char> bytes(std::filesystem::file_size(path));
  in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return bytes;
}

inline void write_bytes(const std::filesystem::path& path, const std::vector<char>& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// A plain sqlite3 connection, for tampering with a store the way another program could.
class RawDb {
 public:
  explicit RawDb(const std::filesystem::path& path) {
    if (sqlite3_open(path.string().c_str(), &db_) != SQLITE_OK)
      throw std::runtime_error("cannot open");
  }
  ~RawDb() { sqlite3_close(db_); }
  RawDb(const RawDb&) = delete;
  RawDb& operator=(const RawDb&) = delete;

  void exec(const std::string& sql) {
    char* message = nullptr;
    if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &message) != SQLITE_OK) {
      std::string text = message != nullptr ? message : "?";
      sqlite3_free(message);
      throw std::runtime_error(sql + ": " + text);
    }
  }
  int64_t query_int(const std::string& sql) {
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &st, nullptr) != SQLITE_OK)
      throw std::runtime_error(sql);
    int64_t value = -1;
    if (sqlite3_step(st) == SQLITE_ROW) value = sqlite3_column_int64(st, 0);
    sqlite3_finalize(st);
    return value;
  }
  std::string query_text(const std::string& sql) {
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &st, nullptr) != SQLITE_OK)
      throw std::runtime_error(sql);
    std::string value;
    if (sqlite3_step(st) == SQLITE_ROW && sqlite3_column_text(st, 0) != nullptr) {
      value = reinterpret_cast<const char*>(sqlite3_column_text(st, 0));
    }
    sqlite3_finalize(st);
    return value;
  }
  std::vector<unsigned char> query_blob(const std::string& sql) {
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(db_, sql.c_str(), -1, &st, nullptr) != SQLITE_OK)
      throw std::runtime_error(sql);
    std::vector<unsigned char> value;
    if (sqlite3_step(st) == SQLITE_ROW) {
      const auto* data = static_cast<const unsigned char*>(sqlite3_column_blob(st, 0));
      value.assign(data, data + sqlite3_column_bytes(st, 0));
    }
    sqlite3_finalize(st);
    return value;
  }
  // Replaces a chunk's stored bytes and checksum (XXH3-64 hex of `data`), as a crafted file could.
  void set_chunk_data(int64_t rowid, const std::vector<unsigned char>& data,
                      const std::string& checksum) {
    sqlite3_stmt* st = nullptr;
    const char* sql = "UPDATE chunks SET data = ?, checksum = ? WHERE rowid = ?";
    if (sqlite3_prepare_v2(db_, sql, -1, &st, nullptr) != SQLITE_OK) throw std::runtime_error(sql);
    sqlite3_bind_blob64(st, 1, data.data(), data.size(), SQLITE_TRANSIENT);
    sqlite3_bind_text(st, 2, checksum.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_int64(st, 3, rowid);
    const int rc = sqlite3_step(st);
    sqlite3_finalize(st);
    if (rc != SQLITE_DONE) throw std::runtime_error(sql);
  }
  // XORs one byte of a BLOB value in place (incremental blob I/O: no checksum is updated).
  void flip_blob_byte(const char* table, const char* column, int64_t rowid, int offset) {
    sqlite3_blob* blob = nullptr;
    if (sqlite3_blob_open(db_, "main", table, column, rowid, 1, &blob) != SQLITE_OK) {
      throw std::runtime_error("blob open");
    }
    unsigned char byte = 0;
    sqlite3_blob_read(blob, &byte, 1, offset);
    byte ^= 0x10;
    sqlite3_blob_write(blob, &byte, 1, offset);
    sqlite3_blob_close(blob);
  }

 private:
  sqlite3* db_ = nullptr;
};

inline std::string hex64(uint64_t value) {
  char text[17];
  std::snprintf(text, sizeof text, "%016llx", static_cast<unsigned long long>(value));
  return text;
}

// A chunk's checksum: the XXH3-64 of its stored bytes, in hex.
inline std::string checksum_of(const std::vector<unsigned char>& data) {
  return hex64(XXH3_64bits(data.data(), data.size()));
}

// The codec of each chunk of `table`, as "q0:1 q1:3 lo0:0 ...", in stored order.
inline std::string chunk_codecs(const std::filesystem::path& db, const std::string& table) {
  RawDb raw(db);
  return raw.query_text(
      "SELECT group_concat(field || chunk || ':' || codec, ' ') FROM (SELECT field, chunk, codec "
      "FROM chunks c JOIN tables t ON t.id = c.table_id WHERE t.name = '" +
      table + "' ORDER BY c.rowid)");
}

// The rowid of one chunk of `table`.
inline int64_t chunk_rowid(const std::filesystem::path& db, const std::string& table,
                           const std::string& field, int chunk) {
  RawDb raw(db);
  return raw.query_int(
      "SELECT c.rowid FROM chunks c JOIN tables t ON t.id = c.table_id WHERE t.name = '" + table +
      "' AND field = '" + field + "' AND chunk = " + std::to_string(chunk));
}

// Recomputes the checksum over a table's metadata, lineage and stored schema after tampering
// with them, as a crafted file would (the formula of store/format.h).
inline void recompute_table_checksum(const std::filesystem::path& db, const std::string& name) {
  RawDb raw(db);
  const auto part = [](const char* column) {
    return std::string("length(CAST(") + column + " AS BLOB)) || ':' || " + column + " || char(10)";
  };
  const std::string text = raw.query_text(
      "SELECT " + part("t.name") + " || " + part("t.schema") + " || " + part("t.states") + " || " +
      part("t.actions") + " || " + part("t.migrated") + " || " + part("t.created") + " || " +
      part("t.content_hash") + " || " + part("t.lineage") + " || " + part("s.json") +
      " FROM tables t JOIN schemas s ON s.id = t.schema_ref WHERE t.name = '" + name + "'");
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx",
                static_cast<unsigned long long>(XXH3_64bits(text.data(), text.size())));
  raw.exec(std::string("UPDATE table_checks SET checksum = '") + hex +
           "' WHERE table_id = (SELECT id FROM tables WHERE name = '" + name + "')");
}

}  // namespace qmigrate::store_test
