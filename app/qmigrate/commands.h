// The subcommands of qmigrate (docs/reference.md, "Commands"). Each file defines its options
// struct, a setup_x that adds the subcommand to the app, and a run_x that does the work; run_x
// reports failures by throwing (see cli_errors.h), and main maps them to exit codes.
#pragma once

#include <CLI/CLI.hpp>

namespace qmigrate::cli {

void setup_migrate(CLI::App& app);
void setup_check(CLI::App& app);
void setup_explain(CLI::App& app);
void setup_import(CLI::App& app);
void setup_export(CLI::App& app);
void setup_inspect(CLI::App& app);
void setup_verify(CLI::App& app);
void setup_rm(CLI::App& app);
void setup_relation(CLI::App& app);  // relation init|test|fit

}  // namespace qmigrate::cli
