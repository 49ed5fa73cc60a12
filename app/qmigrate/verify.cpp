// qmigrate verify DB [TABLE] [--json]: the complete integrity check (Store::verify): checksums,
// sizes, the values' invariants, the stored schemas and lineage against their checksum, and
// the database's integrity; exit 0 only if all is intact, else 1 with each problem on stderr.
// What could not be checked (a format-1 store) is said on stderr as a note.
#include <cstdio>
#include <memory>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "qmigrate/store.h"

namespace qmigrate::cli {

namespace fs = std::filesystem;

namespace {

struct VerifyOptions {
  std::string db;
  std::optional<std::string> table;
  bool json = false;
};

void run_verify(const VerifyOptions& opt) {
  const fs::path db(opt.db);
  const Store store = with_file(db, [&] { return Store::open(db, Store::Access::kReadOnly); });
  std::optional<std::string_view> table;
  if (opt.table) table = *opt.table;
  const VerifyReport report = with_file(db, [&] { return store.verify(table); });
  if (opt.json) {
    print_json({{"db", opt.db},
                {"ok", report.ok()},
                {"tables_checked", report.tables_checked},
                {"chunks_checked", report.chunks_checked},
                {"problems", report.problems},
                {"notes", report.notes}});
  } else {
    for (const auto& note : report.notes)
      std::fprintf(stderr, "qmigrate: note: %s\n", note.c_str());
  }
  if (!opt.json && report.ok()) {
    std::printf("%s: intact (%llu table%s, %llu chunk%s checked)\n", opt.db.c_str(),
                static_cast<unsigned long long>(report.tables_checked),
                report.tables_checked == 1 ? "" : "s",
                static_cast<unsigned long long>(report.chunks_checked),
                report.chunks_checked == 1 ? "" : "s");
  }
  if (!report.ok()) {
    for (const auto& problem : report.problems) {
      print_error(problem.find(opt.db) == std::string::npos ? opt.db + ": " + problem : problem);
    }
    throw ExitStatus{kExitFailure};
  }
}

}  // namespace

void setup_verify(CLI::App& app) {
  auto opt = std::make_shared<VerifyOptions>();
  CLI::App* sub =
      app.add_subcommand("verify",
                         "Check every payload's checksums, the values' invariants, the stored "
                         "schemas and lineage, and the database's integrity");
  sub->add_option("DB", opt->db, "The store")->required();
  sub->add_option("TABLE", opt->table, "Check only this table");
  sub->add_flag("--json", opt->json, "Print the report as one JSON document");
  sub->footer(
      "Exit status 0 when all is intact, 1 otherwise.\n\nExample:\n  qmigrate verify old.db");
  sub->callback([opt] { run_verify(*opt); });
}

}  // namespace qmigrate::cli
