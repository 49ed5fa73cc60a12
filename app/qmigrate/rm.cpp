// qmigrate rm DB TABLE... [--force] [--json]: removes the named tables and their payloads in
// one transaction; an unknown name, or a table a stored learner record refers to (without
// --force), is an error and nothing is removed.
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "qmigrate/store.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

struct RmOptions {
  std::string db;
  std::vector<std::string> tables;
  bool force = false;
  bool json = false;
};

void run_rm(const RmOptions& opt) {
  const fs::path db(opt.db);
  // An existing store only: rm never creates one.
  with_file(db, [&] { Store::open(db, Store::Access::kReadOnly); });
  Store store = with_file(db, [&] { return Store::open(db, Store::Access::kReadWrite); });
  with_file(db, [&] { store.remove(opt.tables, opt.force); });
  if (opt.json) {
    print_json({{"db", opt.db}, {"removed", opt.tables}});
  } else {
    for (const auto& table : opt.tables) std::printf("removed %s\n", table.c_str());
  }
}

}  // namespace

void setup_rm(CLI::App& app) {
  auto opt = std::make_shared<RmOptions>();
  CLI::App* sub = app.add_subcommand("rm", "Remove tables and their payloads from a store");
  sub->add_option("DB", opt->db, "The store")->required();
  sub->add_option("TABLE", opt->tables, "The tables to remove")->required();
  sub->add_flag("--force", opt->force,
                "Also remove a table that a stored learner record refers to");
  sub->add_flag("--json", opt->json, "Print the report as one JSON document");
  sub->footer(
      "All named tables are removed in one transaction, or none: an unknown name is an error. "
      "Freed space is reused by later writes.\n\nExample:\n  qmigrate rm plant.db crossroad@2");
  sub->callback([opt] { run_rm(*opt); });
}

}  // namespace qmigrate::cli
