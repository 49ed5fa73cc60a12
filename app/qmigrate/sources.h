// Where a migration's data comes from: the --from/--relation options (each --relation pairs
// with the --from before it), the choice of the table in a DB, and relation discovery in
// ./migrations, $QMIGRATE_MIGRATIONS and the installed share directory (docs/reference.md, "Finding
// relations").
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <CLI/CLI.hpp>

#include "qmigrate/progress.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"
#include "qmigrate/transfer.h"

namespace qmigrate::cli {

// One --from argument, "A.db[:TABLE]", and the --relation that followed it, if any.
struct SourceSpec {
  std::filesystem::path db;
  std::optional<std::string> table;
  std::optional<std::filesystem::path> relation;
};

// "A.db[:TABLE]": the longest prefix before a ':' that names an existing file is the DB;
// when none does, the text before the first ':' (or all of it).
SourceSpec parse_source(std::string_view text);

struct SourceFlags {
  std::vector<std::string> from;
  std::vector<std::string> relations;
  CLI::Option* from_option = nullptr;
  CLI::Option* relation_option = nullptr;

  // The sources in command-line order, each with the --relation given after it. Throws
  // UsageError for a --relation before any --from, two for one --from, or (when `required`)
  // no --from at all.
  std::vector<SourceSpec> pair(const CLI::App& sub, bool required) const;
};

// Adds --from (repeatable when `multiple`) and --relation to `sub`.
void add_source_flags(CLI::App& sub, SourceFlags& flags, bool multiple);

// The relation file from `from_id` to `to_id`: the first of ./migrations, the directories of
// $QMIGRATE_MIGRATIONS and the share directory that holds one. Throws Error (kNotFound) when
// none does or (kInvalid) when that directory holds several, saying where it looked.
std::filesystem::path discover_relation(const std::string& from_id, const std::string& to_id);

// The table of a source, its schema and the relation file to use; no payload is read.
struct ResolvedSource {
  TableInfo info;
  Schema schema;
  std::filesystem::path relation_path;
};
// Without spec.table: the DB's only table, else the only one whose schema is the relation's
// `from` (the given relation's, or one that discovery finds), else an error listing the tables.
ResolvedSource resolve_source(const Store& store, const SourceSpec& spec, const Schema& target);

// The relation for a known source schema: `given`, or discovered.
std::filesystem::path relation_path_for(const std::optional<std::filesystem::path>& given,
                                        const Schema& from, const Schema& to);

// A source ready for the transfer engine.
struct LoadedSource {
  SourceSpec spec;
  ResolvedSource resolved;
  std::optional<Relation> relation;
  QTable table;  // empty q unless the payload was read
};

// Opens spec.db read-only, chooses the table, loads the relation against both schemas and,
// when `read_payload`, reads the table.
LoadedSource load_source(const SourceSpec& spec, const Schema& target, bool read_payload,
                         const ProgressFn& progress);
std::vector<TransferSource> transfer_sources(const std::vector<LoadedSource>& sources);

// "a.db:crossroad@1".
std::string source_label(const LoadedSource& source);

// The table of a DB for export, inspect --state: `table` if given, else the DB's only table,
// else an error listing the tables.
TableInfo choose_table(const Store& store, const std::optional<std::string>& table);
// "crossroad@1 (crossroad@1), old (crossroad@1)".
std::string list_tables(const std::vector<TableInfo>& tables);

// A path for the lineage: absolute and normalized.
std::string lineage_path(const std::filesystem::path& path);

}  // namespace qmigrate::cli
