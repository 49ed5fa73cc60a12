// qmigrate import DB --schema S.json (--csv FILE | --npy FILE) [--name NAME] [--replace]
#include <cstdio>
#include <memory>
#include <string>
#include <system_error>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "progress_line.h"
#include "qmigrate/io.h"
#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/version.h"
#include "sources.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

struct ImportOptions {
  std::string db;
  std::string schema;
  std::string csv;
  std::string npy;
  std::string name;  // default: NAME@VERSION of the schema
  bool replace = false;
  bool json = false;
};

void run_import(const ImportOptions& opt) {
  ProgressLine progress(!opt.json);
  const fs::path schema_path(opt.schema);
  const Schema schema = with_file(schema_path, [&] { return Schema::load_file(schema_path); });
  const bool csv = !opt.csv.empty();
  const fs::path input(csv ? opt.csv : opt.npy);
  const fs::path db(opt.db);
  const std::string name = opt.name.empty() ? schema.id() : opt.name;

  std::error_code same_ec;
  if (fs::equivalent(input, db, same_ec) && !same_ec)
    throw Error(Error::Kind::kInvalid, "the " + std::string(csv ? "CSV" : "npy") + " file " +
                                           input.string() + " is the store " + db.string() +
                                           " itself");
  // The input is read and validated completely before the DB is opened for writing, so a bad
  // file leaves the DB as it was.
  std::error_code ec;
  if (!opt.replace && fs::exists(db, ec)) {
    const Store existing = with_file(db, [&] { return Store::open(db, Store::Access::kReadOnly); });
    if (existing.find(name)) {
      throw Error(Error::Kind::kExists,
                  "a table '" + name + "' exists already in " + db.string() +
                      "; use --replace to overwrite it or --name to choose another name");
    }
  }
  QTable table{
      schema,
      with_file(input, [&] { return csv ? read_csv(input, schema) : read_npy(input, schema); }),
      {},
      {},
      {}};
  const nlohmann::json lineage{{"kind", "import"},
                               {"file", lineage_path(input)},
                               {"format", csv ? "csv" : "npy"},
                               {"time", utc_timestamp()},
                               {"tool", tool_name()}};
  {
    Store store = with_file(db, [&] { return Store::open(db, Store::Access::kReadWrite); });
    progress.set_label(db.string());
    with_file(db, [&] {
      store.write(name, table, lineage.dump(), {.replace = opt.replace}, progress.fn());
    });
  }
  progress.clear();
  if (opt.json) {
    print_json({{"table", name},
                {"db", db.string()},
                {"schema", schema.id()},
                {"pairs", schema.pair_count()},
                {"file", input.string()},
                {"format", csv ? "csv" : "npy"}});
    return;
  }
  std::printf("%s: imported %llu pairs of %s from %s into %s\n", name.c_str(),
              static_cast<unsigned long long>(schema.pair_count()), schema.id().c_str(),
              input.string().c_str(), db.string().c_str());
}

}  // namespace

void setup_import(CLI::App& app) {
  auto opt = std::make_shared<ImportOptions>();
  CLI::App* sub = app.add_subcommand(
      "import", "Store a Q-table from a CSV or npy file, with its schema, as a new table");
  sub->add_option("DB", opt->db, "The store (created if it does not exist)")->required();
  sub->add_option("--schema", opt->schema, "The table's feature schema")
      ->required()
      ->type_name("S.json");
  CLI::Option* csv =
      sub->add_option(
             "--csv", opt->csv,
             "A CSV with a header of every feature name and q (columns in any order; lo, hi, "
             "sources are ignored) and one row per pair")
          ->type_name("FILE");
  CLI::Option* npy =
      sub->add_option("--npy", opt->npy, "A float64 or float32 .npy array of shape (|S|, |A|)")
          ->type_name("FILE");
  csv->excludes(npy);
  sub->add_option("--name", opt->name, "Name of the table (default: NAME@VERSION of the schema)");
  sub->add_flag("--replace", opt->replace, "Overwrite an existing table of that name");
  sub->add_flag("--json", opt->json, "Print the report as one JSON document");
  sub->footer(
      "Examples:\n"
      "  qmigrate import old.db --schema schemas/crossroad-1.json --csv q.csv\n"
      "  qmigrate import old.db --schema schemas/crossroad-1.json --npy q.npy --name trained");
  sub->callback([opt] {
    if (opt->csv.empty() == opt->npy.empty())
      throw UsageError("import needs one of --csv FILE or --npy FILE");
    run_import(*opt);
  });
}

}  // namespace qmigrate::cli
