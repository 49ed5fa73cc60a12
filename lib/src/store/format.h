// The on-disk format of a qmigrate store, format version 5 (reads versions 1 to 4).
//
// These numbers and statements are written to disk and must not be changed: a change of the
// layout is a new kFormatVersion, and readers refuse versions newer than their own.
//
// Version 2 adds, over version 1: the table `table_checks` (per table, a checksum of its
// metadata, its lineage and its stored schema JSON), and the chunk codec kSameAsQ (a lo or hi
// chunk whose bytes equal q's chunk bit for bit is not stored again). A version-1 file is read
// as it is (its schema and lineage text are then covered by no checksum: verify says so); the
// first write to it upgrades it to version 2 in the same transaction.
//
// Version 3 adds the chunk codec kMidrange (a q chunk that is the midrange of its lo and hi
// chunks, as a migration with the default estimate writes it, is not stored). New files are
// version 2; a write that stores a kMidrange chunk raises its file to 3 in its transaction, so
// a store without one stays readable by the readers of version 2 (deployed controllers).
//
// Version 4 adds the chunked content hash: a table written block by block (a migration)
// records as content_hash "chunks:" and the XXH3-128 of the canonical XXH3-64 of each raw
// chunk (for a chunk stored raw, its checksum), field by field, chunk by chunk, instead of the
// XXH3-128 of the raw bytes, so that it is computed as the chunks are produced in pair order. A
// write that stores such a table raises its file to version 4 in its transaction.
//
// Version 5 adds the chunk codec kXorQ (a lo or hi chunk that differs from q's chunk in a few
// elements, as a migration with uncovered pairs writes it, is stored as the compressed XOR of
// the two). A write that stores one raises its file to version 5 in its transaction.
#pragma once

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string_view>

namespace qmigrate::detail::store_format {

// PRAGMA application_id: 'QMIG'.
inline constexpr int32_t kApplicationId = 0x514D4947;
// PRAGMA user_version: the newest format version this code reads and writes.
inline constexpr int32_t kFormatVersion = 5;
// The version of a new file and of an upgraded version-1 file (see above for version 3).
inline constexpr int32_t kBaseFormatVersion = 2;
// The oldest version it reads (and upgrades on the first write).
inline constexpr int32_t kOldestFormatVersion = 1;

// Every payload chunk but the last of a field holds exactly kChunkBytes (512Ki float64 or
// 1Mi uint32); the last holds the rest. Fixed for format 1, so a reader derives every chunk's
// length from the schema alone.
inline constexpr uint64_t kChunkBytes = uint64_t{4} << 20;

// How a chunk's bytes are stored (chunks.codec). chunks.bytes is always the raw length (the one
// the schema implies); chunks.checksum is the XXH3-64 of the STORED bytes (chunks.data), so
// damage is found before anything is decoded; the table's content hash is over the raw bytes
// and does not depend on the codec.
enum class Codec : int64_t {
  kRaw = 0,       // data is the chunk's little-endian bytes; length(data) = bytes
  kZstd = 1,      // data is one zstd frame (with its content size, = bytes) of those bytes;
                  // 0 < length(data) <= bytes
  kSameAsQ = 2,   // since version 2, fields lo and hi only: the raw bytes are those of field q's
                  // chunk with the same index; data is empty and checksum is "" (q's chunk
                  // carries the checksum)
  kMidrange = 3,  // since version 3, field q of a migrated table only: the raw bytes are, element
                  // by element, midrange(lo, hi) of the lo and hi chunks with the same index,
                  // which are stored (raw or zstd, not kSameAsQ); data is empty and checksum is
                  // "" (lo's and hi's chunks carry the checksums)
  kXorQ = 4,      // since version 5, fields lo and hi of a migrated table only: data is one zstd
                  // frame (with its content size, = bytes) of the byte-wise XOR of the chunk's
                  // raw bytes with those of field q's chunk of the same index, which is stored
                  // (raw or zstd, not kMidrange); 0 < length(data) <= bytes; checksum as kZstd
};

// The value of a kMidrange chunk's element: (lo + hi) / 2, or lo / 2 + hi / 2 when lo + hi is
// not finite, in IEEE 754 binary64 arithmetic rounded to nearest. Part of the format: a writer
// stores a chunk as kMidrange only when this reproduces it bit for bit, whatever made it.
inline double midrange(double lo, double hi) {
  const double sum = lo + hi;
  return std::isfinite(sum) ? sum / 2 : lo / 2 + hi / 2;
}

// Bound on a pair's source count when the lineage does not list its sources (a trained table):
// far above any migration's number of sources, low enough that a crafted count cannot make a
// reader size anything by it.
inline constexpr uint32_t kMaxSources = 1024;

// Page size of new files: large pages keep the overflow chains of 4 MiB blobs short.
inline constexpr int kPageSize = 65536;

// The largest value SQLite may hold for us (SQLITE_LIMIT_LENGTH): bounds every allocation
// SQLite makes from a crafted file. Records are at most this long.
inline constexpr int kMaxValueBytes = 256 << 20;

// Files up to this size (database plus WAL) get PRAGMA quick_check on open: it reads every
// page, 10-20 ms of CPU for 64 MiB in the page cache on the reference machine (2 cores), so
// opening stays cheap; larger files rely on the per-chunk checksums and verify(), which always
// runs the full integrity_check.
inline constexpr uint64_t kQuickCheckMaxBytes = uint64_t{64} << 20;

// The prefix of a chunked content hash (version 4).
inline constexpr std::string_view kChunkedHashPrefix = "chunks:";

// Payload fields in their stored order (also the order of the content hash).
struct FieldInfo {
  std::string_view name;  // the value of chunks.field
  size_t element_size;    // bytes per pair: float64 or uint32, little-endian
};
inline constexpr std::array<FieldInfo, 4> kFields = {
    {{"q", 8}, {"lo", 8}, {"hi", 8}, {"sources", 4}}};

// The schema objects of format 1, in creation order. Opening compares them with sqlite_schema
// verbatim, so the text is part of the format.
struct SchemaObject {
  std::string_view type;
  std::string_view name;
  std::string_view sql;
};
inline constexpr std::array<SchemaObject, 5> kSchemaObjects = {{
    {"table", "schemas",
     "CREATE TABLE schemas (\n"
     "  id INTEGER PRIMARY KEY,\n"
     "  schema TEXT NOT NULL,\n"
     "  json TEXT NOT NULL UNIQUE\n"
     ")"},
    {"table", "tables",
     "CREATE TABLE tables (\n"
     "  id INTEGER PRIMARY KEY,\n"
     "  name TEXT NOT NULL UNIQUE,\n"
     "  schema TEXT NOT NULL,\n"
     "  states INTEGER NOT NULL,\n"
     "  actions INTEGER NOT NULL,\n"
     "  migrated INTEGER NOT NULL,\n"
     "  created TEXT NOT NULL,\n"
     "  content_hash TEXT NOT NULL,\n"
     "  schema_ref INTEGER NOT NULL REFERENCES schemas(id),\n"
     "  lineage TEXT NOT NULL\n"
     ")"},
    {"table", "chunks",
     "CREATE TABLE chunks (\n"
     "  table_id INTEGER NOT NULL REFERENCES tables(id),\n"
     "  field TEXT NOT NULL,\n"
     "  chunk INTEGER NOT NULL,\n"
     "  codec INTEGER NOT NULL,\n"
     "  bytes INTEGER NOT NULL,\n"
     "  checksum TEXT NOT NULL,\n"
     "  data BLOB NOT NULL,\n"
     "  UNIQUE (table_id, field, chunk)\n"
     ")"},
    {"table", "records",
     "CREATE TABLE records (\n"
     "  key TEXT NOT NULL UNIQUE,\n"
     "  kind TEXT NOT NULL,\n"
     "  version INTEGER NOT NULL,\n"
     "  bytes INTEGER NOT NULL,\n"
     "  checksum TEXT NOT NULL,\n"
     "  data BLOB NOT NULL\n"
     ")"},
    // Since version 2. checksum: XXH3-64 (16 hex digits) of the table's row and stored schema,
    // see table_checksum() in store.cpp: each of name, schema, states, actions, migrated,
    // created, content_hash, lineage and the schema's JSON as "<decimal length>:<text>\n".
    {"table", "table_checks",
     "CREATE TABLE table_checks (\n"
     "  table_id INTEGER PRIMARY KEY REFERENCES tables(id),\n"
     "  checksum TEXT NOT NULL\n"
     ")"},
}};
// The objects of each version: the first kObjectsOfVersion1 for version 1, all for version 2.
inline constexpr size_t kObjectsOfVersion1 = 4;

}  // namespace qmigrate::detail::store_format
