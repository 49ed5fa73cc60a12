// The migration use case in one call: read stored source tables, load (or discover) their
// relations, transfer to the target schema and store the result with its lineage, committed
// whole or not at all. The qmigrate and qlab executables are built on it, so a controller that
// migrates in-process gets the same table, byte for byte, as the command line.
//
//   qmigrate::MigrationRequest request;
//   request.target = qmigrate::Schema::load_file("schemas/crossroad-2.json");
//   request.sources.push_back({"plant.db", std::nullopt, {}});  // its only table, relation found
//   const qmigrate::MigrationReport report = qmigrate::migrate(request);
//   // report.table: the migrated table, stored in plant.db as "crossroad@2"
//
// Thread safety: the calls share no state; each opens its own store connections.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "qmigrate/lineage.h"
#include "qmigrate/progress.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/schema_search.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"
#include "qmigrate/transfer.h"

namespace qmigrate {

// One source of a migration: a stored table and the relations from its schema to the target.
struct MigrationSource {
  // The store (DB file) that holds the table; opened read-only unless it is also the output.
  std::filesystem::path store;
  // The table's name. Empty: the store's only table, else the only one whose schema is the
  // `from` of the (given or discovered) relation, else Error (kInvalid) listing the tables.
  std::optional<std::string> table;
  // The relation files from the table's schema to the target schema, in order: one relation,
  // or a chain whose each relation's `to` is the next one's `from` (docs/reference.md,
  // "Chains"). Empty: found by discover_chain().
  std::vector<std::filesystem::path> relations;
};

// Where the migrated table goes.
struct MigrationOutput {
  // The output store (created if missing). Default: empty, the first source's store.
  std::filesystem::path store;
  // The new table's name. Default: empty, NAME@VERSION of the target schema.
  std::string table;
  // write.replace: overwrite an existing table of that name (never a source table).
  // Default: WriteOptions{} (no replacing).
  WriteOptions write;
};

struct MigrationRequest {
  Schema target;
  std::vector<MigrationSource> sources;  // at least one; fused in this order
  TransferOptions options;               // options.progress is replaced by the call's progress
  MigrationOutput output;
  // Schema files for the intermediate steps of chains (--via), taken by their identity before
  // the schema search (schema_search.h). Each must be a schema that some step goes through.
  // Default: none.
  std::vector<std::filesystem::path> via;
  // Also return the migrated table's values (MigrationReport::table_data), held whole in memory.
  // Default: false: the table is computed block by block as it is written, so memory is bounded
  // by the sources (and the engine's tables), not by the output.
  bool keep_table = false;
};

// A chain of relations, loaded: one relation, or several with their intermediate schemas and
// their composition (the one relation equal to the chain, that the transfer uses).
struct RelationChain {
  std::vector<std::filesystem::path> relation_files;  // the chain used, given or discovered
  std::vector<Relation> relations;                    // loaded, in the same order
  // The intermediate schemas, relations[k].to_id() for k < relations.size() - 1, and the --via
  // file each came from (empty when it was found by identity).
  std::vector<Schema> via;
  std::vector<std::filesystem::path> via_files;
  // The composition of a chain of several relations; empty for one relation.
  std::optional<Relation> composition;

  // The relation from the first schema to the last: relations.front() or the composition.
  const Relation& relation() const { return composition ? *composition : relations.front(); }
};

// A source as the migration resolved it.
struct ResolvedSource : RelationChain {
  std::filesystem::path store;
  TableInfo table;  // name, schema id, content hash as read
  Schema schema;

  std::string label() const;  // "plant.db:crossroad@1"
};

// Loads the chain of relation files from `from` to `to` (discovered by discover_chain() when
// `relation_files` is empty), its intermediate schemas from `via` or by identity, and composes
// it. Throws Error (kInvalid) naming the files when the chain does not connect (a relation's
// `to` is not the next one's `from`, or the last `to` is not `to`), when a --via file is not a
// schema, conflicts with another of the same identity or with the end schemas, or is used by no
// step; (kNotFound) for an intermediate schema found nowhere (saying where it looked);
// (kUnsupported) for a composition beyond the supported size; and the relation loader's errors.
RelationChain load_chain(const Schema& from, const Schema& to,
                         const std::vector<std::filesystem::path>& relation_files,
                         const std::vector<std::filesystem::path>& via = {}, int threads = 0);

struct MigrationTimings {
  double load = 0;     // seconds resolving and reading the sources
  double compute = 0;  // seconds in the transfer engine
  double store = 0;    // seconds writing the table (0 for a dry run)
  double total = 0;
};

struct MigrationReport {
  std::vector<ResolvedSource> sources;
  TransferStats stats;
  MigrationTimings seconds;
  std::filesystem::path store;       // the output store (the one a dry run would write)
  std::string table;                 // the output table's name
  std::optional<TableInfo> written;  // the stored table's info; empty for a dry run
  // With request.keep_table, the migrated table (in compact form when exact:
  // QTable::compact(), expand()); else, and for a dry run, its schema without values.
  QTable table_data;
  Lineage lineage;  // as stored (a dry run: as it would be stored)
};

// Observes a migration. `subject` is told what the next phases work on (a source's label,
// the target schema's id, the output store) and `progress` gets the phases of the store and
// the engine ("load", "compute", "store"). Both are optional; they are called on the calling
// thread, except `progress` during "compute" (see ProgressFn).
struct MigrationProgress {
  std::function<void(std::string_view subject)> subject;
  ProgressFn progress;
};

// Validates the request, resolves and reads the sources, transfers, and writes the table with
// its lineage in one Store::Transaction. Nothing is written when anything fails: Error
// (kInvalid) for a request without sources or with bad options, (kNotFound) for a missing
// store, table, relation or intermediate schema, (kExists) for an existing output name without
// replace or an output that would replace a source table, the errors of load_chain(), and the
// errors of the store, the relation loader and transfer(). Messages name the file.
MigrationReport migrate(const MigrationRequest& request, const MigrationProgress& progress = {});

// The same without writing (request.output is used only to name the would-be table): the
// statistics of the migrate() call, computed without keeping the per-pair arrays.
MigrationReport dry_run(const MigrationRequest& request, const MigrationProgress& progress = {});

// The intermediate pairs of a chain that a target pair reaches at one intermediate schema:
// its image under the rest of the chain (the relations after that schema, composed).
struct IntermediatePairs {
  std::string schema;           // the intermediate schema's id
  uint64_t count = 0;           // how many pairs
  std::vector<uint64_t> pairs;  // ascending; empty when count > kMaxListedIntermediatePairs
};
inline constexpr uint64_t kMaxListedIntermediatePairs = uint64_t{1} << 16;

// One target pair, explained (see qmigrate::explain) with the request's sources and options.
struct PairReport {
  std::vector<ResolvedSource> sources;
  PairExplanation explanation;
  // Per source, per intermediate schema of its chain (in chain order); empty for one relation.
  std::vector<std::vector<IntermediatePairs>> intermediate;
};
PairReport explain_pair(const MigrationRequest& request, uint64_t pair,
                        const MigrationProgress& progress = {});

// Relation discovery. The directories searched, in order: ./migrations, the directories of
// $QMIGRATE_MIGRATIONS (colon-separated), then installed_migrations_dir().
std::vector<std::filesystem::path> relation_search_path();
// The migrations directory of the installed share directory.
std::filesystem::path installed_migrations_dir();
// The relation file from `from_id` to `to_id` ("name@version"): the one in the first
// directory of relation_search_path() that holds any. Throws Error (kNotFound) when none does,
// (kInvalid) when that directory holds several; both say where it looked and what it found.
std::filesystem::path discover_relation(std::string_view from_id, std::string_view to_id);
// The relation, or where no directory holds a direct one, the shortest chain of relations of
// one directory (the first directory that has a chain), in order. Throws Error (kInvalid) for
// two shortest chains in that directory (listing both), (kNotFound) saying where it looked.
std::vector<std::filesystem::path> discover_chain(std::string_view from_id, std::string_view to_id);

// The schema directories searched for intermediate schemas by identity: ./schemas,
// $QMIGRATE_SCHEMAS (colon-separated), then the installed share directory's schemas/.
SchemaSearch schema_search_path();

// The table of `store` a source means (the rules of MigrationSource::table); `relation` is the
// first relation file given for it, if any. Throws Error (kNotFound, kInvalid) naming the store
// and listing its tables.
TableInfo choose_source_table(const Store& store, const std::optional<std::string>& table,
                              const std::optional<std::filesystem::path>& relation,
                              const Schema& target);

// "crossroad@1 (crossroad@1), old (crossroad@1)", at most ten, for messages.
std::string list_tables(const std::vector<TableInfo>& tables);

}  // namespace qmigrate
