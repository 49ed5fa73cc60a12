// qmigrate migrate NEW-SCHEMA.json --from A.db[:TABLE] [--relation RA.json] ... [-o OUT.db]
// (and the short form `qmigrate OLD.db NEW-SCHEMA.json`, which main rewrites to this one).
#include <cstdio>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "progress_line.h"
#include "qmigrate/migration.h"
#include "qmigrate/schema.h"
#include "sources.h"
#include "transfer_flags.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

struct MigrateOptions {
  std::string new_schema;
  SourceFlags source_flags;
  std::string output;  // default: the first source's DB
  std::string name;    // default: NAME@VERSION of the new schema
  TransferFlags transfer;
  bool replace = false;
  bool json = false;
};

nlohmann::json sources_json(const std::vector<ResolvedSource>& sources) {
  nlohmann::json list = nlohmann::json::array();
  for (const auto& s : sources) {
    nlohmann::json relations = nlohmann::json::array();
    for (const auto& file : s.relation_files) relations.push_back(file.string());
    nlohmann::json via = nlohmann::json::array();
    for (size_t k = 0; k < s.via.size(); ++k) {
      via.push_back({{"schema", s.via[k].id()},
                     {"file", s.via_files[k].empty() ? nlohmann::json(nullptr)
                                                     : nlohmann::json(s.via_files[k].string())}});
    }
    list.push_back({{"db", s.store.string()},
                    {"table", s.table.name},
                    {"schema", s.table.schema_id},
                    {"relation", relations.size() == 1 ? relations[0] : nlohmann::json(nullptr)},
                    {"relations", relations},
                    {"via", via}});
  }
  return list;
}

// "a.json (x@1 -> y@1), then b.json (y@1 -> z@1)": every step of a chain.
std::string chain_text(const ResolvedSource& s) {
  std::string text = "chain of " + std::to_string(s.relations.size()) + " relations: ";
  for (size_t k = 0; k < s.relations.size(); ++k) {
    text += (k ? ", then " : "") + s.relation_files[k].string() + " (" + s.relations[k].from_id() +
            " -> " + s.relations[k].to_id() + ")";
  }
  return text;
}

void run_migrate(const MigrateOptions& opt, std::vector<MigrationSource> sources) {
  ProgressLine progress(!opt.json);
  const fs::path schema_path(opt.new_schema);
  MigrationRequest request;
  request.target = with_file(schema_path, [&] { return Schema::load_file(schema_path); });
  request.sources = std::move(sources);
  request.options = opt.transfer.options();
  request.output.store = opt.output;
  request.output.table = opt.name;
  request.output.write.replace = opt.replace;
  request.via = opt.source_flags.via_paths();
  const MigrationReport report = migrate(request, migration_progress(progress));
  progress.clear();

  if (opt.json) {
    print_json({{"table", report.table},
                {"db", report.store.string()},
                {"schema", request.target.id()},
                {"sources", sources_json(report.sources)},
                {"options", options_json(request.options)},
                {"stats", stats_json(report.stats)},
                {"timings",
                 {{"load", report.seconds.load},
                  {"compute", report.seconds.compute},
                  {"store", report.seconds.store},
                  {"total", report.seconds.total}}}});
    return;
  }
  std::string line =
      report.table + ": " + stats_text(report.stats) + "; stored in " + report.store.string();
  char timings[128];
  std::snprintf(timings, sizeof timings, " (load %.2f s, compute %.2f s, store %.2f s)",
                report.seconds.load, report.seconds.compute, report.seconds.store);
  std::printf("%s%s\n", line.c_str(), timings);
  for (const auto& s : report.sources) {
    if (s.relations.size() > 1)
      std::printf("source %s: %s\n", s.label().c_str(), chain_text(s).c_str());
  }
  if (report.sources.size() > 1) {
    std::string by = "covered by source:";
    for (size_t i = 0; i < report.sources.size(); ++i) {
      by += (i ? ", " : " ") + report.sources[i].label() + " " +
            std::to_string(report.stats.covered_by_source[i]);
    }
    std::printf("%s\n", by.c_str());
  }
}

}  // namespace

void setup_migrate(CLI::App& app) {
  auto opt = std::make_shared<MigrateOptions>();
  CLI::App* sub = app.add_subcommand("migrate",
                                     "Migrate one or more stored Q-tables to a new feature schema "
                                     "and store the result as a new table");
  sub->add_option("NEW-SCHEMA.json", opt->new_schema, "The schema of the new controller")
      ->required();
  add_source_flags(*sub, opt->source_flags, true);
  sub->add_option("-o,--output", opt->output,
                  "Store the new table in this DB (default: the first source's DB)")
      ->type_name("OUT.db");
  sub->add_option("--name", opt->name,
                  "Name of the new table (default: NAME@VERSION of the new schema)");
  add_transfer_flags(*sub, opt->transfer);
  sub->add_flag("--replace", opt->replace,
                "Overwrite an existing table of that name (never a source table)");
  sub->add_flag("--json", opt->json, "Print the report as one JSON document");
  sub->footer(
      "Each --relation belongs to the --from before it; several after one --from are a chain, in\n"
      "order. Without --relation, the relation is found by its from/to in\n" +
      discovery_text() +
      ", or where no directory has one, the shortest chain of one directory's relations.\n\n"
      "Examples:\n"
      "  qmigrate old.db schemas/crossroad-2.json\n"
      "  qmigrate migrate schemas/robot-3.json --from r1.db --relation "
      "migrations/robot-1-to-3.json \\\n"
      "                   --from r2.db --relation migrations/robot-2-to-3.json -o r3.db --fuse "
      "hull\n"
      "  qmigrate migrate schemas/crossroad-2.json --from old.db \\\n"
      "      --relation migrations/crossroad-1-to-cam.json --relation "
      "migrations/crossroad-cam-to-2.json");
  sub->callback([opt, sub] { run_migrate(*opt, opt->source_flags.pair(*sub, true)); });
}

}  // namespace qmigrate::cli
