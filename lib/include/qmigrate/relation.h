// Feature relations, "migrations" (docs/reference.md, "Relations"): the paper's one-to-many mapping
// K from a target (new) feature vector to the source (old) feature vectors it may correspond to. A
// relation is parsed and type-checked against both schemas when it is loaded, so every error of the
// predicate language is reported before any table is read.
//
// Thread safety: immutable after loading; all const methods may be called concurrently.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "qmigrate/schema.h"

namespace qmigrate {

// The identity part of a relation file, readable without the schemas (relation discovery).
struct RelationHeader {
  std::string from;  // "name@version"
  std::string to;
  std::string description;
};

class Relation {
 public:
  enum class RuleKind { kSame, kAny, kWhere, kTable };

  // Reads only "from", "to" and "description". Throws Error naming the file.
  static RelationHeader read_header(const std::filesystem::path& path);

  // Parses and checks `json_text` against the source schema `from` and target schema `to`.
  // Throws Error (kInvalid) naming `origin`, the rule ("rules[3]") and, for predicates, the
  // column in the expression; a relation whose from/to ids differ from the schemas' ids is
  // refused.
  static Relation from_json(std::string_view json_text, std::string_view origin, const Schema& from,
                            const Schema& to);
  static Relation load_file(const std::filesystem::path& path, const Schema& from,
                            const Schema& to);

  Relation(Relation&&) noexcept;
  Relation& operator=(Relation&&) noexcept;
  ~Relation();

  const std::string& from_id() const;
  const std::string& to_id() const;
  const std::string& description() const;
  const std::string& origin() const;
  // The file's text, verbatim (kept in the lineage of migrated tables).
  const std::string& text() const;

  size_t rule_count() const;
  RuleKind rule_kind(size_t rule) const;
  // Short label for messages: "rules[2] (old: dist_v)".
  std::string rule_label(size_t rule) const;
  // Indices into from().features() that the rule relates (its "old"), ascending.
  const std::vector<size_t>& rule_old_features(size_t rule) const;
  // Indices into to().features() that the rule reads ("same" target, every new.X, or a table's
  // "new"), ascending.
  const std::vector<size_t>& rule_new_features(size_t rule) const;
  // The rule's optional "doc" text ("" when it has none).
  const std::string& rule_doc(size_t rule) const;
  // What tabulating a "where" rule costs when its predicate does not let qmigrate solve it
  // (docs/reference.md, "Predicate language", Cost): the evaluations of trying every old value
  // at every combination of the new values it reads, summed over the rule's separable parts
  // that are not solved (at most UINT64_MAX). 0 when every part is solved, and for "same",
  // "any" and "table" rules, whose sets are read off directly.
  uint64_t rule_unsolved_evaluations(size_t rule) const;

  // "table" rules (REQUIRES: rule_kind(rule) == kTable).
  size_t table_row_count(size_t rule) const;
  bool table_otherwise_any(size_t rule) const;
  // The rows (indices in file order) whose new part equals these digits of every target
  // feature. A lookup, not a scan of the rows.
  std::vector<size_t> table_rows_matching(size_t rule, std::span<const uint64_t> new_digits) const;
  // A row's values by feature name: "occ_v=3 -> dist_v=2" (new part, then old part).
  std::string table_row_text(size_t rule, size_t row) const;

  // The definition, one rule at a time: does the rule accept this combination?
  // `new_digits` has a digit for every target feature, `old_digits` for every source feature
  // (only the rule's own old features and the new features it reads are looked at).
  // Throws Error (kEvaluation) naming the rule and the values on division by zero, overflow
  // or a bad shift count.
  bool accepts(size_t rule, std::span<const uint64_t> new_digits,
               std::span<const uint64_t> old_digits) const;

  struct Impl;
  const Impl& impl() const { return *impl_; }
  // Internal: a relation built by the library (loaded, or composed from a chain). Impl is
  // defined only inside the library.
  explicit Relation(std::unique_ptr<Impl> impl);

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace qmigrate
