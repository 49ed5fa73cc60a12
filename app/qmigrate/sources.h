// Where a migration's data comes from on the command line: the --from, --relation and --via
// options (each --relation belongs to the --from before it; several form a chain whose
// intermediate schemas --via may name) as the library's MigrationSource, and the choice of a table
// in a DB for the commands that read one table (docs/reference.md, "Finding relations").
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <CLI/CLI.hpp>

#include "progress_line.h"
#include "qmigrate/migration.h"
#include "qmigrate/store.h"

namespace qmigrate::cli {

// "A.db[:TABLE]": the longest prefix before a ':' that names an existing file is the DB;
// when none does, the text before the first ':' (or all of it). No relations yet.
MigrationSource parse_source(std::string_view text);

struct SourceFlags {
  std::vector<std::string> from;
  std::vector<std::string> relations;
  std::vector<std::string> via;
  CLI::Option* from_option = nullptr;
  CLI::Option* relation_option = nullptr;
  CLI::Option* via_option = nullptr;

  std::vector<std::filesystem::path> via_paths() const { return {via.begin(), via.end()}; }

  // The sources in command-line order, each with the --relation options given after it.
  // Throws UsageError for a --relation before any --from, or (when `required`) no --from.
  std::vector<MigrationSource> pair(const CLI::App& sub, bool required) const;
};

// Adds --from (repeatable when `multiple`), --relation and --via to `sub`.
void add_source_flags(CLI::App& sub, SourceFlags& flags, bool multiple);

// "./migrations, $QMIGRATE_MIGRATIONS, then /usr/local/share/qmigrate/migrations" for help texts.
std::string discovery_text();

// Progress of a library migration on `line`: its label follows the stages. `line` must
// outlive the call.
MigrationProgress migration_progress(ProgressLine& line);

// The table of a DB for export, inspect --state: `table` if given, else the DB's only table,
// else an error listing the tables.
TableInfo choose_table(const Store& store, const std::optional<std::string>& table);

}  // namespace qmigrate::cli
