// Internal: chains of relations for one migration (docs/reference.md, "Chains"): the --via
// schemas of the request, loading and composing a chain, and the intermediate pairs that
// `explain` shows.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string_view>
#include <utility>
#include <vector>

#include "qmigrate/migration.h"

namespace qmigrate::migration {

// The --via schema files of a request, by identity, with a note of which ones a step used.
class ViaSchemas {
 public:
  // Loads every file (errors name it). Error (kInvalid) for two files of one identity, or one
  // with the target's identity but another content.
  ViaSchemas(const std::vector<std::filesystem::path>& files, const Schema& target);

  // The --via schema of this identity, now marked used; nullptr when none was given.
  const std::pair<std::filesystem::path, Schema>* take(std::string_view id);
  // Error (kInvalid) when a --via schema has the identity of `source` (a chain's first schema,
  // named `where` in the message) but another content.
  void check_end(const Schema& source, std::string_view where) const;
  // Error (kInvalid) naming the first file that no step of any chain went through.
  void check_all_used() const;

 private:
  std::vector<std::pair<std::filesystem::path, Schema>> schemas_;
  std::vector<bool> used_;
};

// load_chain() of qmigrate/migration.h with the request's --via schemas. `files` is not empty.
RelationChain load_chain(const Schema& from, const Schema& to,
                         const std::vector<std::filesystem::path>& files, ViaSchemas& via,
                         int threads);

// For a chain of several relations: per intermediate schema, the pairs that `pair` of the
// target reaches there (its image under the relations after that schema, by the definition).
std::vector<IntermediatePairs> intermediate_pairs(const RelationChain& chain, const Schema& to,
                                                  uint64_t pair, int threads);

}  // namespace qmigrate::migration
