// Relation discovery and the choice of a source table in a store.
#include "migration/discovery.h"

#include <algorithm>
#include <cstdlib>
#include <map>
#include <system_error>

#include "qmigrate/error.h"
#include "qmigrate/install_dirs.h"
#include "qmigrate/migration.h"

namespace qmigrate {

namespace fs = std::filesystem;

// The one place that knows where the installed relations are: relative to the running
// executable, so that a moved installation keeps finding them (install_dirs.h).
fs::path installed_migrations_dir() {
  const fs::path share = installed_share_dir();
  return share.empty() ? fs::path() : share / "migrations";
}

std::vector<fs::path> relation_search_path() {
  std::vector<fs::path> dirs{"./migrations"};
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
  if (fs::path installed = installed_migrations_dir(); !installed.empty())
    dirs.push_back(std::move(installed));
  return dirs;
}

namespace migration {

const std::vector<RelationIndex::Directory>& RelationIndex::dirs() const {
  if (dirs_) return *dirs_;
  dirs_.emplace();
  for (const auto& path : relation_search_path()) {
    Directory dir;
    dir.name = path.string();
    std::error_code ec;
    dir.exists = fs::is_directory(path, ec);
    if (dir.exists) {
      std::vector<fs::path> files;
      for (fs::directory_iterator it(path, ec), end; !ec && it != end; it.increment(ec)) {
        if (it->path().extension() == ".json" && it->is_regular_file(ec))
          files.push_back(it->path());
      }
      std::sort(files.begin(), files.end());
      for (const auto& file : files) {
        try {
          dir.relations.emplace_back(file, Relation::read_header(file));
        } catch (const Error&) {
          // not a relation (or a broken one): not a candidate
        }
      }
    }
    dirs_->push_back(std::move(dir));
  }
  return *dirs_;
}

std::vector<fs::path> RelationIndex::find(std::string_view from_id, std::string_view to_id,
                                          std::string* dir) const {
  for (const auto& d : dirs()) {
    std::vector<fs::path> matches;
    for (const auto& [file, header] : d.relations) {
      if (header.from == from_id && header.to == to_id) matches.push_back(file);
    }
    if (!matches.empty()) {
      if (dir) *dir = d.name;
      return matches;
    }
  }
  return {};
}

std::string RelationIndex::looked_where() const {
  std::string s;
  for (const auto& d : dirs()) {
    if (!s.empty()) s += ", ";
    s += d.name;
    if (!d.exists) {
      s += " (no such directory)";
      continue;
    }
    if (d.relations.empty()) {
      s += " (no relations)";
      continue;
    }
    s += " (";
    for (size_t i = 0; i < d.relations.size() && i < 5; ++i) {
      const auto& [file, header] = d.relations[i];
      s += (i ? ", " : "") + file.filename().string() + ": " + header.from + " -> " + header.to;
    }
    if (d.relations.size() > 5) s += ", and " + std::to_string(d.relations.size() - 5) + " more";
    s += ")";
  }
  return s;
}

fs::path RelationIndex::discover(std::string_view from_id, std::string_view to_id) const {
  std::string dir;
  const auto matches = find(from_id, to_id, &dir);
  const std::string between = std::string(from_id) + " to " + std::string(to_id);
  if (matches.empty()) {
    throw Error(Error::Kind::kNotFound, "no relation from " + between + " found; looked in " +
                                            looked_where() + "; give one with --relation");
  }
  if (matches.size() > 1) {
    std::string names;
    for (const auto& m : matches) names += (names.empty() ? "" : ", ") + m.filename().string();
    throw Error(Error::Kind::kInvalid, "several relations from " + between + " in " + dir + " (" +
                                           names + "); choose one with --relation");
  }
  return matches.front();
}

std::vector<std::vector<size_t>> RelationIndex::shortest_chains(const Directory& dir,
                                                                std::string_view from_id,
                                                                std::string_view to_id) {
  if (from_id == to_id) return {};  // a chain has at least one step
  // Breadth-first over schema ids; every schema is reached once, so cycles end the search.
  std::map<std::string, size_t, std::less<>> distance{{std::string(from_id), 0}};
  std::vector<std::string> frontier{std::string(from_id)};
  while (!frontier.empty() && !distance.count(to_id)) {
    std::vector<std::string> next;
    for (const auto& id : frontier) {
      for (const auto& [file, header] : dir.relations) {
        if (header.from != id || header.from == header.to) continue;
        if (distance.try_emplace(header.to, distance[id] + 1).second) next.push_back(header.to);
      }
    }
    frontier = std::move(next);
  }
  const auto reached = distance.find(to_id);
  if (reached == distance.end()) return {};
  // Every shortest chain walks the distances down from the target; stop at two.
  std::vector<std::vector<size_t>> chains;
  std::vector<size_t> steps;
  const auto walk = [&](const auto& self, const std::string& id, size_t d) -> void {
    if (chains.size() >= 2) return;
    if (d == 0) {
      chains.emplace_back(steps.rbegin(), steps.rend());
      return;
    }
    for (size_t i = 0; i < dir.relations.size(); ++i) {
      const RelationHeader& h = dir.relations[i].second;
      if (h.to != id || h.from == h.to) continue;
      const auto it = distance.find(h.from);
      if (it == distance.end() || it->second != d - 1) continue;
      steps.push_back(i);
      self(self, h.from, d - 1);
      steps.pop_back();
    }
  };
  walk(walk, reached->first, reached->second);
  return chains;
}

std::vector<fs::path> RelationIndex::discover_chain(std::string_view from_id,
                                                    std::string_view to_id) const {
  if (!find(from_id, to_id).empty()) return {discover(from_id, to_id)};
  for (const auto& d : dirs()) {
    const auto chains = shortest_chains(d, from_id, to_id);
    if (chains.empty()) continue;
    const auto text = [&](const std::vector<size_t>& chain) {
      std::string s;
      for (size_t i : chain)
        s += (s.empty() ? "" : " then ") + d.relations[i].first.filename().string();
      return s;
    };
    if (chains.size() > 1) {
      throw Error(Error::Kind::kInvalid,
                  "two shortest chains of relations from " + std::string(from_id) + " to " +
                      std::string(to_id) + " in " + d.name + ": " + text(chains[0]) + ", and " +
                      text(chains[1]) + "; choose one with --relation (repeated, in order)");
    }
    std::vector<fs::path> files;
    for (size_t i : chains.front()) files.push_back(d.relations[i].first);
    return files;
  }
  throw Error(Error::Kind::kNotFound, "no relation and no chain of relations from " +
                                          std::string(from_id) + " to " + std::string(to_id) +
                                          " found; looked in " + looked_where() +
                                          "; give one with --relation");
}

bool RelationIndex::reachable(std::string_view from_id, std::string_view to_id) const {
  if (!find(from_id, to_id).empty()) return true;
  for (const auto& d : dirs()) {
    if (!shortest_chains(d, from_id, to_id).empty()) return true;
  }
  return false;
}

namespace {

[[noreturn]] void throw_ambiguous_table(const Store& store, const std::vector<TableInfo>& tables,
                                        const std::string& why) {
  const std::string db = store.path().string();
  throw Error(Error::Kind::kInvalid, db + " holds " + std::to_string(tables.size()) + " tables, " +
                                         list_tables(tables) + ", and " + why + "; name one as " +
                                         db + ":TABLE");
}

std::string how_many(size_t n) { return n == 0 ? std::string("none") : std::to_string(n); }

}  // namespace

TableInfo choose_source_table(const Store& store, const std::optional<std::string>& table,
                              const std::optional<fs::path>& relation, const Schema& target,
                              const RelationIndex& index) {
  const std::string db = store.path().string();
  const auto tables = store.tables();
  if (table) {
    if (auto info = store.find(*table)) return *info;
    throw Error(Error::Kind::kNotFound, "no table '" + *table + "' in " + db +
                                            (tables.empty() ? std::string(", which holds no tables")
                                                            : "; it holds " + list_tables(tables)));
  }
  if (tables.empty()) throw Error(Error::Kind::kNotFound, db + " holds no tables");
  if (tables.size() == 1) return tables.front();
  std::vector<TableInfo> candidates;
  if (relation) {
    const RelationHeader header = Relation::read_header(*relation);
    for (const auto& t : tables) {
      if (t.schema_id == header.from) candidates.push_back(t);
    }
    if (candidates.size() != 1) {
      throw_ambiguous_table(store, tables,
                            how_many(candidates.size()) + " of them have the schema " +
                                header.from + " of " + relation->string());
    }
    return candidates.front();
  }
  std::map<std::string, bool> has_relation;  // by schema id
  for (const auto& t : tables) {
    auto [it, inserted] = has_relation.try_emplace(t.schema_id, false);
    if (inserted) it->second = index.reachable(t.schema_id, target.id());
    if (it->second) candidates.push_back(t);
  }
  if (candidates.size() != 1) {
    throw_ambiguous_table(store, tables,
                          how_many(candidates.size()) + " of them have a relation (or chain) to " +
                              target.id() + " in " + index.looked_where());
  }
  return candidates.front();
}

}  // namespace migration

fs::path discover_relation(std::string_view from_id, std::string_view to_id) {
  return migration::RelationIndex().discover(from_id, to_id);
}

TableInfo choose_source_table(const Store& store, const std::optional<std::string>& table,
                              const std::optional<fs::path>& relation, const Schema& target) {
  return migration::choose_source_table(store, table, relation, target, migration::RelationIndex());
}

std::string list_tables(const std::vector<TableInfo>& tables) {
  std::string s;
  for (size_t i = 0; i < tables.size() && i < 10; ++i) {
    s += (i ? ", " : "") + tables[i].name + " (" + tables[i].schema_id + ")";
  }
  if (tables.size() > 10) s += ", and " + std::to_string(tables.size() - 10) + " more";
  return s;
}

}  // namespace qmigrate
