// qmigrate: migrate tabular Q-learning tables to new feature schemas (docs/reference.md,
// "Commands"). main only assembles the subcommands (one file each, see commands.h), rewrites the
// short form `qmigrate OLD.db NEW-SCHEMA.json ...` to `migrate`, and maps failures to exit codes:
// 0 success, 2 usage error, 1 any other error.
#include <algorithm>
#include <exception>
#include <filesystem>
#include <new>
#include <string>
#include <system_error>
#include <vector>

#include <CLI/CLI.hpp>

#include "cli_errors.h"
#include "commands.h"
#include "output.h"
#include "qmigrate/error.h"
#include "usage.h"

namespace {

using namespace qmigrate::cli;

const std::vector<std::string> kCommands{"migrate", "check",  "explain", "import",  "export",
                                         "inspect", "verify", "rm",      "relation"};

// The short form names a DB first: an existing file or something that looks like a path.
bool looks_like_path(const std::string& arg) {
  std::error_code ec;
  return arg.find_first_of("./:") != std::string::npos || std::filesystem::exists(arg, ec);
}

std::string parsed_command(const CLI::App& app) {
  for (const CLI::App* sub : app.get_subcommands()) return sub->get_name();
  return "";
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty()) {
    print_error("no command given");
    print_usage("");
    return kExitUsage;
  }
  const std::string& first = args.front();
  if (first.empty() || (first[0] != '-' &&
                        std::find(kCommands.begin(), kCommands.end(), first) == kCommands.end())) {
    if (!looks_like_path(first)) {
      print_error("unknown command '" + first + "'");
      print_usage("");
      return kExitUsage;
    }
    // qmigrate OLD.db NEW-SCHEMA.json ...  ==  qmigrate migrate --from OLD.db NEW-SCHEMA.json ...
    args.insert(args.begin(), {"migrate", "--from"});
  }

  CLI::App app{
      "qmigrate migrates a tabular Q-learning table to a new feature schema (new sensors or "
      "actuators):\n"
      "each pair of the new schema gets the interval of the old Q-values it may correspond to "
      "under a\n"
      "relation, and an initial value from it. Tables, schemas and lineage live in an SQLite "
      "store.",
      "qmigrate"};
  app.set_version_flag("--version", tool_name(), "Print the version and exit");
  app.require_subcommand(1);
  app.footer(
      "The short form  qmigrate OLD.db NEW-SCHEMA.json [--relation R.json] [-o OUT.db] [options]\n"
      "is migrate with one source.\n\n"
      "Example (the bundled crossroad upgrade):\n"
      "  qmigrate import old.db --schema schemas/crossroad-1.json --csv q.csv\n"
      "  qmigrate check schemas/crossroad-2.json --from old.db\n"
      "  qmigrate old.db schemas/crossroad-2.json\n"
      "  qmigrate inspect old.db crossroad@2\n\n"
      "Exit status: 0 success, 1 error, 2 usage error. Run 'qmigrate COMMAND --help' for a "
      "command.");
  setup_migrate(app);
  setup_check(app);
  setup_explain(app);
  setup_import(app);
  setup_export(app);
  setup_inspect(app);
  setup_verify(app);
  setup_rm(app);
  setup_relation(app);

  try {
    std::reverse(args.begin(), args.end());  // CLI11 takes the arguments last first
    app.parse(args);
    finish_stdout();  // a report that could not be written is a failure
    return kExitOk;
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --version
    print_error(e.what());
    print_usage(parsed_command(app));
    return kExitUsage;
  } catch (const UsageError& e) {
    print_error(e.what());
    print_usage(parsed_command(app));
    return kExitUsage;
  } catch (const ExitStatus& status) {
    return status.code;
  } catch (const qmigrate::Error& e) {
    print_error(e.what());
    return kExitFailure;
  } catch (const std::bad_alloc&) {
    print_error("out of memory (the table may be too large for this machine)");
    return kExitFailure;
  } catch (const std::exception& e) {
    print_error(e.what());
    return kExitFailure;
  }
}
