#include "sources.h"

#include <algorithm>
#include <cstdlib>
#include <map>
#include <system_error>

#include "cli_errors.h"
#include "qmigrate/install_dirs.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

SourceSpec parse_source(std::string_view text) {
  SourceSpec spec;
  std::error_code ec;
  if (fs::is_regular_file(fs::path(text), ec)) {
    spec.db = fs::path(text);
    return spec;
  }
  for (size_t colon = text.rfind(':'); colon != std::string_view::npos && colon > 0;
       colon = text.rfind(':', colon - 1)) {
    if (fs::is_regular_file(fs::path(text.substr(0, colon)), ec)) {
      spec.db = fs::path(text.substr(0, colon));
      spec.table = std::string(text.substr(colon + 1));
      return spec;
    }
  }
  const size_t colon = text.find(':');
  spec.db = fs::path(text.substr(0, colon));
  if (colon != std::string_view::npos) spec.table = std::string(text.substr(colon + 1));
  return spec;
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
                                         "The relation file for the --from before it (default: "
                                         "found by from/to in ./migrations, "
                                         "$QMIGRATE_MIGRATIONS, then the installed "
                                         "share/qmigrate/migrations)")
                              ->expected(1)
                              ->allow_extra_args(false)
                              ->take_all()
                              ->type_name("R.json");
}

std::vector<SourceSpec> SourceFlags::pair(const CLI::App& sub, bool required) const {
  std::vector<SourceSpec> specs;
  std::vector<bool> has_relation;
  size_t next_from = 0, next_relation = 0;
  for (const CLI::Option* opt : sub.parse_order()) {
    if (opt == from_option && next_from < from.size()) {
      specs.push_back(parse_source(from[next_from++]));
      has_relation.push_back(false);
    } else if (opt == relation_option && next_relation < relations.size()) {
      const std::string& rel = relations[next_relation++];
      if (specs.empty())
        throw UsageError("--relation " + rel +
                         " comes before any --from; put it after the --from it belongs to");
      if (has_relation.back()) {
        throw UsageError("two --relation options for --from " + from[next_from - 1] +
                         "; give one --relation after each --from");
      }
      specs.back().relation = fs::path(rel);
      has_relation.back() = true;
    }
  }
  if (required && specs.empty()) throw UsageError("--from is required");
  return specs;
}

namespace {

struct DirectoryScan {
  std::string dir;  // as shown in messages
  bool exists = false;
  std::vector<std::pair<fs::path, RelationHeader>> relations;  // readable *.json, by name
  size_t unreadable = 0;
};

std::vector<std::string> discovery_directories() {
  std::vector<std::string> dirs{"./migrations"};
  if (const char* env = std::getenv("QMIGRATE_MIGRATIONS")) {
    std::string_view rest(env);
    while (!rest.empty()) {
      const size_t colon = rest.find(':');
      const std::string_view item = rest.substr(0, colon);
      if (!item.empty()) dirs.emplace_back(item);
      if (colon == std::string_view::npos) break;
      rest.remove_prefix(colon + 1);
    }
  }
  if (const fs::path share = installed_share_dir(); !share.empty())
    dirs.push_back(share / "migrations");
  return dirs;
}

// Scans each directory once per process.
const std::vector<DirectoryScan>& scans() {
  static const std::vector<DirectoryScan> result = [] {
    std::vector<DirectoryScan> out;
    for (const auto& dir : discovery_directories()) {
      DirectoryScan scan;
      scan.dir = dir;
      std::error_code ec;
      scan.exists = fs::is_directory(dir, ec);
      if (scan.exists) {
        std::vector<fs::path> files;
        for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
          if (it->path().extension() == ".json" && it->is_regular_file(ec))
            files.push_back(it->path());
        }
        std::sort(files.begin(), files.end());
        for (const auto& file : files) {
          try {
            scan.relations.emplace_back(file, Relation::read_header(file));
          } catch (const Error&) {
            ++scan.unreadable;  // not a relation (or broken): not a candidate
          }
        }
      }
      out.push_back(std::move(scan));
    }
    return out;
  }();
  return result;
}

// The matches in the first directory that has any.
std::vector<fs::path> find_relations(const std::string& from_id, const std::string& to_id,
                                     std::string* dir_out) {
  for (const auto& scan : scans()) {
    std::vector<fs::path> matches;
    for (const auto& [file, header] : scan.relations) {
      if (header.from == from_id && header.to == to_id) matches.push_back(file);
    }
    if (!matches.empty()) {
      if (dir_out) *dir_out = scan.dir;
      return matches;
    }
  }
  return {};
}

std::string looked_where() {
  std::string s;
  for (const auto& scan : scans()) {
    if (!s.empty()) s += ", ";
    s += scan.dir;
    if (!scan.exists) {
      s += " (no such directory)";
      continue;
    }
    if (scan.relations.empty()) {
      s += " (no relations)";
      continue;
    }
    s += " (";
    for (size_t i = 0; i < scan.relations.size() && i < 5; ++i) {
      const auto& [file, header] = scan.relations[i];
      s += (i ? ", " : "") + file.filename().string() + ": " + header.from + " -> " + header.to;
    }
    if (scan.relations.size() > 5)
      s += ", and " + std::to_string(scan.relations.size() - 5) + " more";
    s += ")";
  }
  return s;
}

[[noreturn]] void throw_ambiguous_table(const Store& store, const std::vector<TableInfo>& tables,
                                        const std::string& why) {
  throw Error(Error::Kind::kInvalid, store.path().string() + " holds " +
                                         std::to_string(tables.size()) + " tables, " +
                                         list_tables(tables) + ", and " + why + "; name one as " +
                                         store.path().string() + ":TABLE");
}

}  // namespace

fs::path discover_relation(const std::string& from_id, const std::string& to_id) {
  std::string dir;
  const auto matches = find_relations(from_id, to_id, &dir);
  if (matches.empty()) {
    throw Error(Error::Kind::kNotFound, "no relation from " + from_id + " to " + to_id +
                                            " found; looked in " + looked_where() +
                                            "; give one with --relation");
  }
  if (matches.size() > 1) {
    std::string names;
    for (const auto& m : matches) names += (names.empty() ? "" : ", ") + m.filename().string();
    throw Error(Error::Kind::kInvalid, "several relations from " + from_id + " to " + to_id +
                                           " in " + dir + " (" + names +
                                           "); choose one with --relation");
  }
  return matches.front();
}

fs::path relation_path_for(const std::optional<fs::path>& given, const Schema& from,
                           const Schema& to) {
  return given ? *given : discover_relation(from.id(), to.id());
}

std::string list_tables(const std::vector<TableInfo>& tables) {
  std::string s;
  for (size_t i = 0; i < tables.size() && i < 10; ++i) {
    s += (i ? ", " : "") + tables[i].name + " (" + tables[i].schema_id + ")";
  }
  if (tables.size() > 10) s += ", and " + std::to_string(tables.size() - 10) + " more";
  return s;
}

ResolvedSource resolve_source(const Store& store, const SourceSpec& spec, const Schema& target) {
  const std::string db = store.path().string();
  std::optional<TableInfo> info;
  if (spec.table) {
    info = store.find(*spec.table);
    if (!info) {
      const auto tables = store.tables();
      throw Error(Error::Kind::kNotFound,
                  "no table '" + *spec.table + "' in " + db +
                      (tables.empty() ? std::string(", which holds no tables")
                                      : "; it holds " + list_tables(tables)));
    }
  } else {
    const auto tables = store.tables();
    if (tables.empty()) throw Error(Error::Kind::kNotFound, db + " holds no tables");
    if (tables.size() == 1) {
      info = tables.front();
    } else if (spec.relation) {
      const RelationHeader header = Relation::read_header(*spec.relation);
      std::vector<TableInfo> candidates;
      for (const auto& t : tables) {
        if (t.schema_id == header.from) candidates.push_back(t);
      }
      if (candidates.size() != 1) {
        throw_ambiguous_table(
            store, tables,
            (candidates.empty() ? std::string("none") : std::to_string(candidates.size())) +
                " of them have the schema " + header.from + " of " + spec.relation->string());
      }
      info = candidates.front();
    } else {
      std::vector<TableInfo> candidates;
      std::map<std::string, bool> has_relation;  // by schema id
      for (const auto& t : tables) {
        auto [it, inserted] = has_relation.try_emplace(t.schema_id, false);
        if (inserted) it->second = !find_relations(t.schema_id, target.id(), nullptr).empty();
        if (it->second) candidates.push_back(t);
      }
      if (candidates.size() != 1) {
        throw_ambiguous_table(
            store, tables,
            (candidates.empty() ? std::string("none") : std::to_string(candidates.size())) +
                " of them have a relation to " + target.id() + " in " + looked_where());
      }
      info = candidates.front();
    }
  }
  ResolvedSource resolved{
      *info, with_file(store.path(), [&] { return store.schema(info->name); }), {}};
  resolved.relation_path = relation_path_for(spec.relation, resolved.schema, target);
  return resolved;
}

LoadedSource load_source(const SourceSpec& spec, const Schema& target, bool read_payload,
                         const ProgressFn& progress) {
  const Store store =
      with_file(spec.db, [&] { return Store::open(spec.db, Store::Access::kReadOnly); });
  ResolvedSource resolved = resolve_source(store, spec, target);
  QTable empty{resolved.schema, {}, {}, {}, {}};
  LoadedSource source{spec, std::move(resolved), std::nullopt, std::move(empty)};
  source.relation.emplace(with_file(source.resolved.relation_path, [&] {
    return Relation::load_file(source.resolved.relation_path, source.resolved.schema, target);
  }));
  if (read_payload) {
    source.table =
        with_file(spec.db, [&] { return store.read(source.resolved.info.name, progress); });
  }
  return source;
}

std::vector<TransferSource> transfer_sources(const std::vector<LoadedSource>& sources) {
  std::vector<TransferSource> out;
  for (const auto& s : sources) out.push_back({&s.table, &*s.relation});
  return out;
}

std::string source_label(const LoadedSource& source) {
  return source.spec.db.string() + ":" + source.resolved.info.name;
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

std::string lineage_path(const fs::path& path) {
  std::error_code ec;
  const fs::path abs = fs::absolute(path, ec);
  return (ec ? path : abs).lexically_normal().string();
}

}  // namespace qmigrate::cli
