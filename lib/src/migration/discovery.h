// Relation discovery for one migration: the directories of relation_search_path() scanned
// once, when first asked (each *.json read by its header only), then asked by from/to.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"

namespace qmigrate::migration {

class RelationIndex {
 public:
  // The matches in the first directory that has any (empty if none); `dir` gets that directory.
  std::vector<std::filesystem::path> find(std::string_view from_id, std::string_view to_id,
                                          std::string* dir = nullptr) const;
  // The one match, or Error (kNotFound, kInvalid) saying where it looked.
  std::filesystem::path discover(std::string_view from_id, std::string_view to_id) const;
  // The relation files from `from_id` to `to_id`: the direct relation of the first directory
  // that holds one (as discover()); when no directory does, the shortest chain of one
  // directory's relations, in the first directory that has a chain. Error (kInvalid) when that
  // directory has two shortest chains (both listed) or two direct relations, (kNotFound) saying
  // where it looked when there is neither. Relations from a schema to itself are never steps.
  std::vector<std::filesystem::path> discover_chain(std::string_view from_id,
                                                    std::string_view to_id) const;
  // Whether discover_chain() would find a direct relation or a chain (ties included).
  bool reachable(std::string_view from_id, std::string_view to_id) const;
  // "./migrations (no such directory), m (a.json: x@1 -> y@1)", for messages.
  std::string looked_where() const;

 private:
  struct Directory {
    std::string name;  // as shown in messages
    bool exists = false;
    std::vector<std::pair<std::filesystem::path, RelationHeader>> relations;  // by file name
  };
  // The shortest chains from `from_id` to `to_id` in `dir`, at most two (a tie), each as indices
  // into dir.relations.
  static std::vector<std::vector<size_t>> shortest_chains(const Directory& dir,
                                                          std::string_view from_id,
                                                          std::string_view to_id);
  // Scans on the first call; unreadable files are not candidates.
  const std::vector<Directory>& dirs() const;
  mutable std::optional<std::vector<Directory>> dirs_;
};

// choose_source_table (qmigrate/migration.h) with the index of this migration.
TableInfo choose_source_table(const Store& store, const std::optional<std::string>& table,
                              const std::optional<std::filesystem::path>& relation,
                              const Schema& target, const RelationIndex& index);

}  // namespace qmigrate::migration
