#include "sources.h"

#include <system_error>

#include "cli_errors.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

MigrationSource parse_source(std::string_view text) {
  MigrationSource spec;
  std::error_code ec;
  if (fs::is_regular_file(fs::path(text), ec)) {
    spec.store = fs::path(text);
    return spec;
  }
  for (size_t colon = text.rfind(':'); colon != std::string_view::npos && colon > 0;
       colon = text.rfind(':', colon - 1)) {
    if (fs::is_regular_file(fs::path(text.substr(0, colon)), ec)) {
      spec.store = fs::path(text.substr(0, colon));
      spec.table = std::string(text.substr(colon + 1));
      return spec;
    }
  }
  const size_t colon = text.find(':');
  spec.store = fs::path(text.substr(0, colon));
  if (colon != std::string_view::npos) spec.table = std::string(text.substr(colon + 1));
  return spec;
}

std::string discovery_text() {
  return "./migrations, $QMIGRATE_MIGRATIONS, then " + installed_migrations_dir().string();
}

void add_source_flags(CLI::App& sub, SourceFlags& flags, bool multiple) {
  flags.from_option =
      sub.add_option("--from", flags.from,
                     multiple ? "A source table, DB[:TABLE]; repeat for several sources (TABLE may "
                                "be left out when the "
                                "DB has one table, or one with a relation to the new schema)"
                              : "The source table, DB[:TABLE] (TABLE may be left out when the DB "
                                "has one table, or "
                                "one with a relation to the new schema)")
          ->expected(1)
          ->allow_extra_args(false)
          ->take_all()
          ->type_name("DB[:TABLE]");
  flags.relation_option = sub.add_option("--relation", flags.relations,
                                         "The relation file for the --from before it; repeat for "
                                         "a chain, in order (default: the relation or shortest "
                                         "chain found by from/to in " +
                                             discovery_text() + ")")
                              ->expected(1)
                              ->allow_extra_args(false)
                              ->take_all()
                              ->type_name("R.json");
  flags.via_option = sub.add_option("--via", flags.via,
                                    "An intermediate schema of a chain; repeatable (default: found "
                                    "by identity in ./schemas, $QMIGRATE_SCHEMAS, then the share "
                                    "directory's schemas/)")
                         ->expected(1)
                         ->allow_extra_args(false)
                         ->take_all()
                         ->type_name("S.json");
}

std::vector<MigrationSource> SourceFlags::pair(const CLI::App& sub, bool required) const {
  std::vector<MigrationSource> specs;
  size_t next_from = 0, next_relation = 0;
  for (const CLI::Option* opt : sub.parse_order()) {
    if (opt == from_option && next_from < from.size()) {
      specs.push_back(parse_source(from[next_from++]));
    } else if (opt == relation_option && next_relation < relations.size()) {
      const std::string& rel = relations[next_relation++];
      if (specs.empty())
        throw UsageError("--relation " + rel +
                         " comes before any --from; put it after the --from it belongs to");
      specs.back().relations.emplace_back(rel);
    }
  }
  if (required && specs.empty()) throw UsageError("--from is required");
  return specs;
}

MigrationProgress migration_progress(ProgressLine& line) {
  return {[&line](std::string_view subject) { line.set_label(std::string(subject)); }, line.fn()};
}

TableInfo choose_table(const Store& store, const std::optional<std::string>& table) {
  const std::string db = store.path().string();
  if (table) {
    if (auto info = store.find(*table)) return *info;
    const auto tables = store.tables();
    throw Error(Error::Kind::kNotFound, "no table '" + *table + "' in " + db +
                                            (tables.empty() ? std::string(", which holds no tables")
                                                            : "; it holds " + list_tables(tables)));
  }
  const auto tables = store.tables();
  if (tables.empty()) throw Error(Error::Kind::kNotFound, db + " holds no tables");
  if (tables.size() > 1) {
    throw Error(Error::Kind::kInvalid, db + " holds " + std::to_string(tables.size()) +
                                           " tables, " + list_tables(tables) +
                                           "; name the one you mean after the DB");
  }
  return tables.front();
}

}  // namespace qmigrate::cli
