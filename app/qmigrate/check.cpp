// qmigrate check NEW-SCHEMA.json [--from OLD.db[:TABLE] | --old-schema OLD.json] [--relation
// R.json] Validates the schema and the relation against both schemas; with --from also a dry run.
#include <cstdio>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "progress_line.h"
#include "qmigrate/migration.h"
#include "qmigrate/relation.h"
#include "qmigrate/schema.h"
#include "sources.h"
#include "transfer_flags.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

struct CheckOptions {
  std::string new_schema;
  SourceFlags source_flags;
  std::string old_schema;
  TransferFlags transfer;
  bool json = false;
};

std::string schema_summary(const Schema& s) {
  const auto plural = [](size_t n, const char* word) {
    return std::to_string(n) + " " + word + (n == 1 ? "" : "s");
  };
  return plural(s.state_feature_count(), "state feature") + ", " +
         plural(s.action_feature_count(), "action feature") + "; " +
         std::to_string(s.state_count()) + " states x " + std::to_string(s.action_count()) +
         " actions = " + std::to_string(s.pair_count()) + " pairs";
}

nlohmann::json schema_json(const fs::path& file, const Schema& s) {
  return {{"file", file.string()},
          {"id", s.id()},
          {"states", s.state_count()},
          {"actions", s.action_count()},
          {"pairs", s.pair_count()}};
}

// A rule tried at every old value with at least this many evaluations gets a line of its own
// (about a second and more).
constexpr uint64_t kSlowEvaluations = 100'000'000;

// A rule tried at every old value: its label and predicate evaluations.
struct UnsolvedRule {
  std::string label;
  uint64_t evaluations = 0;
};

// Asked once per relation: the answer makes the rule's solver (and may tabulate its functions).
std::vector<UnsolvedRule> unsolved_rules(const Relation& r) {
  std::vector<UnsolvedRule> out;
  for (size_t k = 0; k < r.rule_count(); ++k) {
    if (const uint64_t n = r.rule_unsolved_evaluations(k); n > 0)
      out.push_back({r.rule_label(k), n});
  }
  return out;
}

nlohmann::json relation_json(const fs::path& file, const Relation& r,
                             const std::vector<UnsolvedRule>& unsolved) {
  nlohmann::json rules = nlohmann::json::array();
  for (const UnsolvedRule& u : unsolved)
    rules.push_back({{"rule", u.label}, {"evaluations", u.evaluations}});
  return {{"file", file.string()},
          {"from", r.from_id()},
          {"to", r.to_id()},
          {"rules", r.rule_count()},
          {"unsolved_rules", rules}};
}

// The relation's line, and one for each rule that will be slow to tabulate.
std::vector<std::string> relation_lines(const fs::path& file, const Relation& r,
                                        const std::vector<UnsolvedRule>& unsolved,
                                        const std::string& suffix) {
  std::vector<std::string> lines{file.string() + ": relation " + r.from_id() + " -> " + r.to_id() +
                                 " is valid: " + std::to_string(r.rule_count()) +
                                 (r.rule_count() == 1 ? " rule" : " rules") + suffix};
  for (const UnsolvedRule& u : unsolved) {
    if (u.evaluations < kSlowEvaluations) continue;
    lines.push_back(file.string() + ": " + u.label +
                    " is tried at every old value: " + std::to_string(u.evaluations) +
                    " evaluations of its predicate (slow; see \"Cost\" in docs/reference.md for "
                    "the forms that are solved)");
  }
  return lines;
}

// The lines and JSON of a relation or a chain: each step, and for a chain its schemas and the
// size of its composition.
void add_chain(const RelationChain& chain, const std::string& suffix, nlohmann::json& doc,
               std::vector<std::string>& lines) {
  for (size_t k = 0; k < chain.relations.size(); ++k) {
    const std::vector<UnsolvedRule> unsolved = unsolved_rules(chain.relations[k]);
    doc["relations"].push_back(
        relation_json(chain.relation_files[k], chain.relations[k], unsolved));
    for (std::string& line :
         relation_lines(chain.relation_files[k], chain.relations[k], unsolved, suffix))
      lines.push_back(std::move(line));
  }
  if (chain.relations.size() < 2) return;
  std::string path = chain.relations.front().from_id();
  nlohmann::json via = nlohmann::json::array();
  for (size_t k = 0; k < chain.via.size(); ++k) {
    path += " -> " + chain.via[k].id() +
            (chain.via_files[k].empty() ? "" : " (" + chain.via_files[k].string() + ")");
    via.push_back(
        {{"schema", chain.via[k].id()},
         {"file", chain.via_files[k].empty() ? nlohmann::json(nullptr)
                                             : nlohmann::json(chain.via_files[k].string())}});
  }
  path += " -> " + chain.relations.back().to_id();
  doc["chains"].push_back({{"steps", chain.relations.size()},
                           {"via", via},
                           {"composed_rules", chain.relation().rule_count()}});
  lines.push_back("chain " + path + " connects: composed into " +
                  std::to_string(chain.relation().rule_count()) + " rules" + suffix);
}

void run_check(const CheckOptions& opt, std::vector<MigrationSource> sources,
               const std::vector<std::string>& standalone_relation) {
  ProgressLine progress(!opt.json);
  const fs::path schema_path(opt.new_schema);
  const Schema target = with_file(schema_path, [&] { return Schema::load_file(schema_path); });
  nlohmann::json doc{{"schema", schema_json(schema_path, target)},
                     {"relations", nlohmann::json::array()},
                     {"chains", nlohmann::json::array()},
                     {"dry_run", nullptr}};
  std::vector<std::string> lines{schema_path.string() + ": schema " + target.id() +
                                 " is valid: " + schema_summary(target)};

  if (!opt.old_schema.empty()) {
    const fs::path old_path(opt.old_schema);
    const Schema old = with_file(old_path, [&] { return Schema::load_file(old_path); });
    lines.push_back(old_path.string() + ": schema " + old.id() +
                    " is valid: " + schema_summary(old));
    const std::vector<fs::path> files(standalone_relation.begin(), standalone_relation.end());
    const RelationChain chain = load_chain(old, target, files, opt.source_flags.via_paths(),
                                           opt.transfer.options().threads);
    add_chain(chain, "", doc, lines);
  } else if (!sources.empty()) {
    MigrationRequest request;
    request.target = target;
    request.sources = std::move(sources);
    request.options = opt.transfer.options();
    request.via = opt.source_flags.via_paths();
    const MigrationReport report = dry_run(request, migration_progress(progress));
    progress.clear();
    for (const auto& s : report.sources) add_chain(s, " (source " + s.label() + ")", doc, lines);
    doc["dry_run"] = stats_json(report.stats);
    doc["options"] = options_json(request.options);
    lines.push_back("dry run: " + stats_text(report.stats) + "; nothing was written");
  }

  if (opt.json) {
    print_json(doc);
    return;
  }
  for (const auto& line : lines) std::printf("%s\n", line.c_str());
}

}  // namespace

void setup_check(CLI::App& app) {
  auto opt = std::make_shared<CheckOptions>();
  CLI::App* sub = app.add_subcommand("check",
                                     "Validate a schema and a relation against both schemas; with "
                                     "--from, also a dry run that writes nothing");
  sub->add_option("NEW-SCHEMA.json", opt->new_schema, "The schema of the new controller")
      ->required();
  add_source_flags(*sub, opt->source_flags, true);
  CLI::Option* old_option =
      sub->add_option("--old-schema", opt->old_schema, "The old schema, instead of a stored table")
          ->type_name("OLD.json");
  old_option->excludes(opt->source_flags.from_option);
  add_transfer_flags(*sub, opt->transfer);
  sub->add_flag("--json", opt->json, "Print the report as one JSON document");
  sub->footer(
      "Examples:\n"
      "  qmigrate check schemas/crossroad-2.json\n"
      "  qmigrate check schemas/crossroad-2.json --old-schema schemas/crossroad-1.json\n"
      "  qmigrate check schemas/crossroad-2.json --old-schema schemas/crossroad-1.json \\\n"
      "      --relation migrations/crossroad-1-to-cam.json --relation "
      "migrations/crossroad-cam-to-2.json\n"
      "  qmigrate check schemas/crossroad-2.json --from old.db      (dry run: coverage, conflicts, "
      "uncertainty)");
  sub->callback([opt, sub] {
    std::vector<std::string> standalone;
    std::vector<MigrationSource> sources;
    if (!opt->old_schema.empty()) {
      standalone = opt->source_flags.relations;  // one relation, or a chain
    } else {
      sources = opt->source_flags.pair(*sub, false);
      if (sources.empty() && !opt->source_flags.relations.empty()) {
        throw UsageError(
            "--relation needs the old schema: give --from OLD.db or --old-schema OLD.json");
      }
    }
    run_check(*opt, std::move(sources), standalone);
  });
}

}  // namespace qmigrate::cli
