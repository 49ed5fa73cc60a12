// qmigrate relation test R.json --log LOG.csv [--old-schema O.json] [--new-schema N.json]
//                        [--max-violations FRACTION] [--json]
// Checks every rule against the rows of a paired log that observe what it reads; exit 0 when
// every rule's violations / rows checked <= --max-violations, else 1.
#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "output.h"
#include "qmigrate/relation.h"
#include "qmigrate/relation_check.h"
#include "relation_common.h"

namespace qmigrate::cli {

namespace {

struct RelationTestCliOptions {
  std::string relation;
  std::string log;
  std::optional<std::string> old_schema;
  std::optional<std::string> new_schema;
  double max_violations = 0.0;
  bool json = false;
};

nlohmann::json report_json(const RelationTestCliOptions& opt, const RelationTestReport& report) {
  nlohmann::json rules = nlohmann::json::array();
  nlohmann::json untested = nlohmann::json::array();
  for (const RuleTestResult& rule : report.rules) {
    nlohmann::json combos = nlohmann::json::array();
    for (const ViolatingCombination& c : rule.combinations) {
      nlohmann::json item = {{"new", c.new_values},
                             {"old", c.old_values},
                             {"count", c.count},
                             {"first_line", c.first_line}};
      if (!c.error.empty()) item["error"] = c.error;
      combos.push_back(item);
    }
    rules.push_back({{"rule", rule.label},
                     {"rows_checked", rule.rows_checked},
                     {"rows_violating", rule.rows_violating},
                     {"violations", combos}});
    if (!rule.tested()) untested.push_back(rule.label);
  }
  return {{"relation", opt.relation}, {"log", opt.log},
          {"rows", report.rows},      {"max_violations", report.max_violations},
          {"passed", report.passed},  {"rules", rules},
          {"untested", untested}};
}

void print_report(const RelationTestCliOptions& opt, const RelationTestReport& report) {
  std::printf("%s against %s (%llu rows): %s\n", opt.relation.c_str(), opt.log.c_str(),
              static_cast<unsigned long long>(report.rows), report.passed ? "passed" : "FAILED");
  std::string untested;
  for (const RuleTestResult& rule : report.rules) {
    if (!rule.tested()) {
      untested += (untested.empty() ? "" : ", ") + rule.label;
      continue;
    }
    std::printf("  %s: %llu rows checked, %llu violating (%s)\n", rule.label.c_str(),
                static_cast<unsigned long long>(rule.rows_checked),
                static_cast<unsigned long long>(rule.rows_violating),
                percent(rule.rows_violating, rule.rows_checked).c_str());
    for (const ViolatingCombination& c : rule.combinations) {
      std::printf("    new %s -> old %s: %llu rows, first at line %llu%s%s\n",
                  c.new_values.empty() ? "(any)" : c.new_values.c_str(), c.old_values.c_str(),
                  static_cast<unsigned long long>(c.count),
                  static_cast<unsigned long long>(c.first_line), c.error.empty() ? "" : "; ",
                  c.error.c_str());
    }
  }
  if (!untested.empty()) {
    std::printf("  untested (no row observes what they read): %s\n", untested.c_str());
  }
}

void run_relation_test(const RelationTestCliOptions& opt) {
  const RelationHeader header = Relation::read_header(opt.relation);
  const Schema from = schema_by_identity(header.from, opt.old_schema);
  const Schema to = schema_by_identity(header.to, opt.new_schema);
  const Relation relation = Relation::load_file(opt.relation, from, to);
  RelationTestOptions options;
  options.max_violations = opt.max_violations;
  const RelationTestReport report = test_relation(relation, from, to, opt.log, options);
  if (opt.json) {
    print_json(report_json(opt, report));
  } else {
    print_report(opt, report);
  }
  if (std::fflush(stdout) != 0 || std::ferror(stdout)) {
    throw Error(Error::Kind::kIo, "stdout: cannot write the report");
  }
  if (!report.passed) throw ExitStatus{kExitFailure};
}

}  // namespace

void setup_relation_test(CLI::App& relation) {
  auto opt = std::make_shared<RelationTestCliOptions>();
  CLI::App* sub = relation.add_subcommand("test", "Check a relation's rules against a paired log");
  sub->add_option("RELATION", opt->relation, "The relation (JSON)")->required();
  sub->add_option("--log", opt->log, "The paired log (CSV with old.X and new.Y columns)")
      ->required();
  sub->add_option("--old-schema", opt->old_schema,
                  "The relation's source schema (default: found by its identity)");
  sub->add_option("--new-schema", opt->new_schema,
                  "The relation's target schema (default: found by its identity)");
  sub->add_option("--max-violations", opt->max_violations,
                  "The share of a rule's checked rows that may violate it (default 0)")
      ->check(CLI::Range(0.0, 1.0));
  sub->add_flag("--json", opt->json, "Print the report as one JSON document");
  sub->footer(
      "Schemas are found by identity in ./schemas, $QMIGRATE_SCHEMAS, then the share "
      "directory.\nExit status 0 when every rule passes, 1 otherwise.\n\nExample:\n"
      "  qmigrate relation test migrations/crossroad-1-to-2.json --log paired.csv");
  sub->callback([opt] { run_relation_test(*opt); });
}

}  // namespace qmigrate::cli
