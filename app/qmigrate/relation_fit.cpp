// qmigrate relation fit OLD-SCHEMA.json NEW-SCHEMA.json --log LOG.csv [--base R.json]
//                       [--fit OLDFEATS:NEWFEATS]... [--min-count N] [--holdout FRACTION]
//                       [-o R.json] [--replace] [--json]
// Learns table rules from a paired log; the relation goes to -o or stdout, the report to stderr
// (or with --json to stdout, then -o is required).
#include <cstdio>
#include <fstream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "output.h"
#include "qmigrate/error.h"
#include "qmigrate/relation_check.h"
#include "relation_common.h"

namespace qmigrate::cli {

namespace {

struct RelationFitCliOptions {
  std::string old_schema;
  std::string new_schema;
  std::string log;
  std::optional<std::string> base;
  std::vector<std::string> fits;
  uint64_t min_count = 1;
  double holdout = 0.0;
  std::optional<std::string> output;
  bool replace = false;
  bool json = false;
};

std::vector<std::string> split_names(const std::string& text) {
  std::vector<std::string> out;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) out.push_back(item);
  if (!text.empty() && text.back() == ',') out.emplace_back();
  return out;
}

FitRequest parse_fit(const std::string& text) {
  const size_t colon = text.find(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == text.size()) {
    throw UsageError("--fit " + text + ": expected OLDFEATS:NEWFEATS, e.g. dist_v:occ_v");
  }
  FitRequest fit{split_names(text.substr(0, colon)), split_names(text.substr(colon + 1))};
  for (const auto& names : {fit.old_features, fit.new_features}) {
    for (const std::string& name : names) {
      if (name.empty()) throw UsageError("--fit " + text + ": an empty feature name");
    }
  }
  return fit;
}

std::string read_text_file(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw Error(std::filesystem::exists(path, ec) ? Error::Kind::kInvalid : Error::Kind::kNotFound,
                path + (std::filesystem::exists(path, ec) ? ": not a regular file"
                                                          : ": no such relation file"));
  }
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  if (!in) throw Error(Error::Kind::kIo, path + ": cannot read the relation file");
  return out.str();
}

nlohmann::json rule_json(const FittedRule& rule) {
  nlohmann::json out = {{"old", rule.old_features},
                        {"new", rule.new_features},
                        {"automatic", rule.automatic},
                        {"rows_used", rule.rows_used},
                        {"combinations", rule.combinations},
                        {"domain_coverage", rule.domain_coverage},
                        {"entropy_before_bits", rule.entropy_before},
                        {"entropy_after_bits", rule.entropy_after}};
  if (rule.holdout_rows) {
    out["holdout_rows"] = *rule.holdout_rows;
    out["holdout_violations"] = *rule.holdout_violations;
  }
  if (!rule.candidates.empty()) out["candidates"] = rule.candidates;
  return out;
}

std::string joined(const std::vector<std::string>& names) {
  std::string out;
  for (const std::string& n : names) out += (out.empty() ? "" : ",") + n;
  return out.empty() ? "(none)" : out;
}

void print_report(const RelationFitCliOptions& opt, const RelationFitResult& result) {
  std::fprintf(stderr, "fitted from %s (%llu rows)\n", opt.log.c_str(),
               static_cast<unsigned long long>(result.rows));
  for (const FittedRule& rule : result.rules) {
    std::fprintf(stderr,
                 "  %s <- %s%s: %llu rows used, %llu combinations, %s of the new features' "
                 "domain covered, H(old) %.3f -> %.3f bits",
                 joined(rule.old_features).c_str(), joined(rule.new_features).c_str(),
                 rule.automatic ? " (chosen)" : "", static_cast<unsigned long long>(rule.rows_used),
                 static_cast<unsigned long long>(rule.combinations),
                 (human(100.0 * rule.domain_coverage) + "%").c_str(), rule.entropy_before,
                 rule.entropy_after);
    if (rule.holdout_rows) {
      std::fprintf(stderr, "; held out: %llu rows, %llu violating (%s)",
                   static_cast<unsigned long long>(*rule.holdout_rows),
                   static_cast<unsigned long long>(*rule.holdout_violations),
                   percent(*rule.holdout_violations, *rule.holdout_rows).c_str());
    }
    std::fprintf(stderr, "\n");
    for (const std::string& c : rule.candidates)
      std::fprintf(stderr, "      candidate %s\n", c.c_str());
  }
  if (!result.kept_any.empty()) {
    std::fprintf(stderr, "  kept any: %s\n", joined(result.kept_any).c_str());
  }
}

void run_relation_fit(const RelationFitCliOptions& opt) {
  if (opt.json && !opt.output)
    throw UsageError("--json prints the report: give -o for the relation");
  RelationFitOptions options;
  for (const std::string& fit : opt.fits) options.fits.push_back(parse_fit(fit));
  options.min_count = opt.min_count;
  options.holdout = opt.holdout;
  const Schema from = Schema::load_file(opt.old_schema);
  const Schema to = Schema::load_file(opt.new_schema);
  std::optional<std::string> base;
  if (opt.base) base = read_text_file(*opt.base);
  const RelationFitResult result =
      fit_relation(from, to, opt.log, base, opt.base.value_or(""), options);
  write_relation(result.relation_json, opt.output, opt.replace);
  if (opt.json) {
    nlohmann::json rules = nlohmann::json::array();
    for (const FittedRule& rule : result.rules) rules.push_back(rule_json(rule));
    print_json({{"log", opt.log},
                {"rows", result.rows},
                {"output", *opt.output},
                {"rules", rules},
                {"kept_any", result.kept_any}});
  } else {
    print_report(opt, result);
  }
}

}  // namespace

void setup_relation_fit(CLI::App& relation) {
  auto opt = std::make_shared<RelationFitCliOptions>();
  CLI::App* sub =
      relation.add_subcommand("fit", "Learn a relation's unknown rules from a paired log");
  sub->add_option("OLD-SCHEMA", opt->old_schema, "The source schema (JSON)")->required();
  sub->add_option("NEW-SCHEMA", opt->new_schema, "The target schema (JSON)")->required();
  sub->add_option("--log", opt->log, "The paired log (CSV with old.X and new.Y columns)")
      ->required();
  sub->add_option("--base", opt->base, "Start from this relation (default: the init scaffold)");
  sub->add_option("--fit", opt->fits,
                  "OLDFEATS:NEWFEATS: replace those old features' rule by a table over those new "
                  "features (repeatable; without it every 'any' rule the log observes is fitted)");
  sub->add_option("--min-count", opt->min_count,
                  "Rows a combination needs to become a table row (default 1)")
      ->check(CLI::PositiveNumber);
  sub->add_option("--holdout", opt->holdout,
                  "Share of rows held out to count the fitted rules' violations (default 0)")
      ->check(CLI::Range(0.0, 0.99));
  sub->add_option("-o", opt->output, "Write the relation here (default: stdout)");
  sub->add_flag("--replace", opt->replace, "Overwrite an existing -o file");
  sub->add_flag("--json", opt->json, "Print the report as one JSON document on stdout (needs -o)");
  sub->footer(
      "Example:\n  qmigrate relation fit schemas/crossroad-1.json schemas/crossroad-2.json "
      "--log paired.csv --fit dist_v:occ_v --fit dist_h:occ_h -o fitted.json");
  sub->callback([opt] { run_relation_fit(*opt); });
}

}  // namespace qmigrate::cli
