// Relations against recorded data: a scaffold to start from (`relation init`), a test of a
// relation's claims on a paired log (`relation test`), and rules learned from a paired log
// (`relation fit`). The log is read as a stream (qmigrate/paired_log.h); memory is bounded by
// the schemas' domains, not by the log's length.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "qmigrate/relation.h"
#include "qmigrate/schema.h"

namespace qmigrate {

// A relation from `from` to `to`, valid as written: an old feature whose name and domain equal a
// new feature's gets "same", every other old feature "any" with a "doc" saying it is a
// placeholder. Pretty-printed JSON text.
std::string relation_scaffold(const Schema& from, const Schema& to);

struct RelationTestOptions {
  // The largest share of a rule's checked rows that may violate it for the test to pass.
  // Default: 0 (every checked row must agree). REQUIRES: 0 <= max_violations <= 1.
  double max_violations = 0.0;
  // How many of the most frequent violating combinations are kept per rule. Default: 10.
  size_t max_combinations = 10;
};

struct ViolatingCombination {
  std::string new_values;  // "occ_v=3, green=V" (the new features the rule reads)
  std::string old_values;  // "dist_v=2"
  uint64_t count = 0;
  uint64_t first_line = 0;
  std::string error;  // a failing "where" evaluation, else ""
};

struct RuleTestResult {
  std::string label;  // "rules[1] (old: dist_v)"
  uint64_t rows_checked = 0;
  uint64_t rows_violating = 0;
  // The most frequent violating combinations, most frequent first (ties: first line first).
  std::vector<ViolatingCombination> combinations;
  bool tested() const { return rows_checked > 0; }
};

struct RelationTestReport {
  std::string log;
  uint64_t rows = 0;  // rows read
  std::vector<RuleTestResult> rules;
  double max_violations = 0.0;
  // Every rule's violations / rows checked <= max_violations (untested rules do not fail).
  bool passed = true;
};

// Checks every rule on every row in which all the features it reads are observed. Throws Error
// for an unreadable or malformed log (naming the line and column).
RelationTestReport test_relation(const Relation& relation, const Schema& from, const Schema& to,
                                 const std::filesystem::path& log,
                                 const RelationTestOptions& options = {});

// One `--fit OLDFEATS:NEWFEATS`.
struct FitRequest {
  std::vector<std::string> old_features;
  std::vector<std::string> new_features;
};

struct RelationFitOptions {
  // Explicit fits; when empty, every old feature whose base rule is "any" and that the log
  // observes is fitted from the new features that determine it best (at most
  // max_auto_features of them). Default: none.
  std::vector<FitRequest> fits;
  // A combination becomes a row when the log shows it at least this often. Default: 1.
  uint64_t min_count = 1;
  // The share of rows held out of fitting to count the fitted rules' violations on; 0: none.
  // Rows are held out by a hash of their line number, so the split is deterministic.
  // REQUIRES: 0 <= holdout < 1. Default: 0.
  double holdout = 0.0;
  // Default: 2 (the limit of docs/reference.md, "relation fit").
  size_t max_auto_features = 2;
  // Automatic choice only: a candidate set of new features with more combinations than this
  // is not counted on the first pass over the log; that pass keeps only its rows and the
  // combinations it sees (a bit each), which bound its score from below, and a second pass
  // counts it only when that bound leaves it a chance among the five best candidates (the
  // ones reported). The result does not depend on it; memory and time do. Default: 65536.
  uint64_t first_pass_domain = uint64_t{1} << 16;
};

struct FittedRule {
  std::vector<std::string> old_features;
  std::vector<std::string> new_features;  // the table's "new" ([] when nothing determines it)
  bool automatic = false;                 // chosen by the fit, not by --fit
  uint64_t rows_used = 0;                 // fitting rows in which every feature was observed
  uint64_t combinations = 0;              // rows of the table
  double domain_coverage = 0.0;           // share of the new features' combinations with a row
  // Conditional entropy of the old values (bits) on the fitting rows: without and with the
  // new features.
  double entropy_before = 0.0;
  double entropy_after = 0.0;
  std::optional<uint64_t> holdout_rows;        // with holdout > 0
  std::optional<uint64_t> holdout_violations;  // held-out rows outside the table's rows
  // The candidates considered for an automatic choice, best first: "occ_v: 0.00 bits".
  std::vector<std::string> candidates;
};

struct RelationFitResult {
  std::string relation_json;  // the fitted relation, pretty-printed, valid against the schemas
  uint64_t rows = 0;          // rows read
  std::vector<FittedRule> rules;
  // Old features left "any": not observed, or not determined better than "any" by the log.
  std::vector<std::string> kept_any;
};

// Learns the relation from `from` to `to` on `log`, starting from `base_json` (checked against
// the schemas; nullopt: the scaffold). Throws Error for a bad base, a bad --fit (unknown
// feature, an old feature that shares a rule with an unlisted one) or a bad log.
RelationFitResult fit_relation(const Schema& from, const Schema& to,
                               const std::filesystem::path& log,
                               const std::optional<std::string>& base_json,
                               const std::string& base_origin, const RelationFitOptions& options);

}  // namespace qmigrate
