// qmigrate migrate NEW-SCHEMA.json --from A.db[:TABLE] [--relation RA.json] ... [-o OUT.db]
// (and the short form `qmigrate OLD.db NEW-SCHEMA.json`, which main rewrites to this one).
#include <chrono>
#include <cstdio>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "progress_line.h"
#include "qmigrate/error.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/transfer.h"
#include "sources.h"
#include "transfer_flags.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

struct MigrateOptions {
  std::string new_schema;
  SourceFlags source_flags;
  std::vector<SourceSpec> sources;  // from source_flags, in command-line order
  std::string output;               // default: the first source's DB
  std::string name;                 // default: NAME@VERSION of the new schema
  TransferFlags transfer;
  bool replace = false;
  bool json = false;
};

bool same_file(const fs::path& a, const fs::path& b) {
  std::error_code ec;
  const bool eq = fs::equivalent(a, b, ec);
  return !ec && eq;
}

// Refuses an existing output name (without --replace) and replacing a source table before any
// work is done; the output DB is only looked at, never changed, here.
void check_output(const fs::path& db, const std::string& name, bool replace,
                  const std::vector<LoadedSource>& sources) {
  for (const auto& s : sources) {
    if (s.resolved.info.name == name && same_file(s.spec.db, db)) {
      throw Error(Error::Kind::kExists,
                  "the new table '" + name + "' would replace its source table in " + db.string() +
                      "; choose another name with --name or another DB with -o");
    }
  }
  std::error_code ec;
  if (!fs::exists(db, ec)) return;
  const Store store = with_file(db, [&] { return Store::open(db, Store::Access::kReadOnly); });
  if (!replace && store.find(name)) {
    throw Error(Error::Kind::kExists,
                "a table '" + name + "' exists already in " + db.string() +
                    "; use --replace to overwrite it or --name to choose another name");
  }
}

nlohmann::json lineage(const Schema& target, const std::vector<LoadedSource>& sources,
                       const TransferFlags& flags, const TransferStats& stats) {
  nlohmann::json list = nlohmann::json::array();
  for (const auto& s : sources) {
    list.push_back(
        {{"db", lineage_path(s.spec.db)},
         {"table", s.resolved.info.name},
         {"schema", s.resolved.info.schema_id},
         {"content_hash", s.resolved.info.content_hash},
         {"relation",
          {{"file", lineage_path(s.resolved.relation_path)}, {"text", s.relation->text()}}}});
  }
  return {{"kind", "migration"},          {"tool", tool_name()}, {"time", utc_now()},
          {"target_schema", target.id()}, {"sources", list},     {"options", flags.to_json()},
          {"stats", stats_json(stats)}};
}

void run_migrate(const MigrateOptions& opt) {
  const auto start = std::chrono::steady_clock::now();
  ProgressLine progress(!opt.json);

  const fs::path schema_path(opt.new_schema);
  const Schema target = with_file(schema_path, [&] { return Schema::load_file(schema_path); });
  const fs::path out_db = opt.output.empty() ? opt.sources.front().db : fs::path(opt.output);
  const std::string name = opt.name.empty() ? target.id() : opt.name;

  std::vector<LoadedSource> sources;
  for (const auto& spec : opt.sources) {
    progress.set_label(spec.db.string());
    sources.push_back(load_source(spec, target, true, progress.fn()));
  }
  check_output(out_db, name, opt.replace, sources);
  const double load_s = seconds_since(start);

  const auto compute_start = std::chrono::steady_clock::now();
  progress.set_label(target.id());
  TransferOptions options = opt.transfer.options();
  options.progress = progress.fn();
  const auto inputs = transfer_sources(sources);
  TransferResult result = sources.size() == 1
                              ? with_file(sources.front().resolved.relation_path,
                                          [&] { return transfer(target, inputs, options); })
                              : transfer(target, inputs, options);
  const double compute_s = seconds_since(compute_start);

  const auto store_start = std::chrono::steady_clock::now();
  progress.set_label(out_db.string());
  const std::string lineage_json = lineage(target, sources, opt.transfer, result.stats).dump();
  {
    Store out = with_file(out_db, [&] { return Store::open(out_db, Store::Access::kReadWrite); });
    with_file(out_db, [&] {
      out.write(name, result.table, lineage_json, {.replace = opt.replace}, progress.fn());
    });
  }
  const double store_s = seconds_since(store_start);
  progress.clear();
  const double total_s = seconds_since(start);

  if (opt.json) {
    nlohmann::json list = nlohmann::json::array();
    for (const auto& s : sources) {
      list.push_back({{"db", s.spec.db.string()},
                      {"table", s.resolved.info.name},
                      {"schema", s.resolved.info.schema_id},
                      {"relation", s.resolved.relation_path.string()}});
    }
    print_json(
        {{"table", name},
         {"db", out_db.string()},
         {"schema", target.id()},
         {"sources", list},
         {"options", opt.transfer.to_json()},
         {"stats", stats_json(result.stats)},
         {"timings",
          {{"load", load_s}, {"compute", compute_s}, {"store", store_s}, {"total", total_s}}}});
    return;
  }
  std::string line = name + ": " + stats_text(result.stats) + "; stored in " + out_db.string();
  char timings[128];
  std::snprintf(timings, sizeof timings, " (load %.2f s, compute %.2f s, store %.2f s)", load_s,
                compute_s, store_s);
  std::printf("%s%s\n", line.c_str(), timings);
  if (sources.size() > 1) {
    std::string by = "covered by source:";
    for (size_t i = 0; i < sources.size(); ++i) {
      by += (i ? ", " : " ") + source_label(sources[i]) + " " +
            std::to_string(result.stats.covered_by_source[i]);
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
      "Each --relation belongs to the --from before it. Without --relation, the relation is found "
      "by its\n"
      "from/to in ./migrations, $QMIGRATE_MIGRATIONS, then the installed "
      "share/qmigrate/migrations.\n\n"
      "Examples:\n"
      "  qmigrate old.db schemas/crossroad-2.json\n"
      "  qmigrate migrate schemas/robot-3.json --from r1.db --relation "
      "migrations/robot-1-to-3.json \\\n"
      "                   --from r2.db --relation migrations/robot-2-to-3.json -o r3.db --fuse "
      "hull");
  sub->callback([opt, sub] {
    opt->sources = opt->source_flags.pair(*sub, true);
    run_migrate(*opt);
  });
}

}  // namespace qmigrate::cli
