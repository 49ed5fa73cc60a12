// The lineage of a migrated table: where it came from (source tables with their content hash,
// the relations verbatim), how (the transfer options, the tool's version, the time) and what
// came out (the summary statistics). The library writes it as one versioned JSON object next
// to the table (docs/lineage.md describes the shape) and parses it back, also the two shapes
// written before the format had a version.
//
// Lineages of other kinds (an import, a training run) are written by their own code; they
// are kept here by kind, tool and time, with the object verbatim in `other_json`.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "qmigrate/transfer.h"

namespace qmigrate {

// The version of the shape that to_json() writes. 0 is the name of the unversioned shapes
// read by parse_lineage (qmigrate 0.1.0's and qlab 0.1.0's).
inline constexpr int kLineageFormatVersion = 1;

// One relation as it was used: its file (absolute, may be empty) and its text verbatim, and the
// schema ids it maps between (empty when read from a lineage written before qmigrate 0.3.0).
struct LineageRelation {
  std::string file;
  std::string text;
  std::string from;
  std::string to;
};

// An intermediate schema of a chain: its id, the --via file it came from (absolute; empty when
// it was found by identity) and its canonical JSON text (Schema::to_json).
struct LineageSchema {
  std::string id;
  std::string file;
  std::string text;
};

struct LineageSource {
  std::string store;  // the source's DB, an absolute path at the time of the migration
  std::string table;
  std::string schema;        // "name@version"
  std::string content_hash;  // TableInfo::content_hash of the source table when it was read
  // The chain of relations from the source's schema to the target schema, in order; one
  // relation for a direct migration.
  std::vector<LineageRelation> relations;
  // The intermediate schemas of a chain (relations[k].to for k < relations.size() - 1), in
  // order; empty for a direct migration.
  std::vector<LineageSchema> via;
};

// The transfer options that decide the values (threads and progress do not).
struct LineageOptions {
  Fusion fuse = Fusion::kIntersect;
  ConflictPolicy on_conflict = ConflictPolicy::kNarrowest;
  Estimate estimate = Estimate::kMidrange;
  double default_value = 0.0;

  static LineageOptions of(const TransferOptions& options);
};

struct Lineage {
  // The version of the shape this was read from (0: written before versioning).
  int format_version = kLineageFormatVersion;
  // "migration" for the lineages of this header; "import", "training", ... for others (then
  // only tool, created and other_json are set); empty when the table has no lineage ("{}").
  std::string kind;
  std::string target_schema;  // "name@version"
  std::vector<LineageSource> sources;
  LineageOptions options;
  std::string tool;     // "qmigrate 0.2.0", "qlab 0.2.0"
  std::string created;  // UTC, ISO 8601 ("2026-12-14T17:30:00Z")
  TransferStats stats;
  // For a kind other than "migration": the whole object, verbatim.
  std::string other_json;

  bool is_migration() const { return kind == "migration"; }
  // The JSON object: for a migration the current shape (format_version kLineageFormatVersion,
  // also when this was read from an older one); for other kinds other_json.
  std::string to_json() const;
};

// Parses a stored lineage of any shape written so far. `origin` names the table in messages
// ("old.db: table 'crossroad@2'"). Safe against hostile text: the size is limited, nesting
// deeper than 64 levels and duplicate keys are refused while parsing (before any recursion),
// every field is type- and range-checked. Throws Error (kInvalid) for text that is not JSON,
// (kCorruption) naming `origin` and the JSON path ("$.sources[1].relations[0].text") of a
// field that cannot be read, (kUnsupported) for a format_version newer than this library's.
Lineage parse_lineage(std::string_view json_text, std::string_view origin = "the lineage");

// How a lineage names a file: absolute and normalized ("/data/plant.db").
std::string lineage_path(const std::filesystem::path& path);

}  // namespace qmigrate
