// qlab: the experiments of Section 7 of Mousavi, Araabi, Nili Ahmadabadi, "Context Transfer
// in Reinforcement Learning Using Action-Value Functions" (2014), on this machine. One
// subcommand per registered experiment (registry.h), for example:
//   qlab demo       the sensor-upgrade story on the crossroad in under two minutes
//   qlab crossroad  Figures 6-7 (with and without transfer), plus an arrival-rate sweep
//   qlab farm       Figures 3-4 (robot 3 from robot 1, robot 2, both fused)
// docs/experiments.md defines the metrics; docs/results.md holds the results.
#include <cstdio>
#include <exception>
#include <functional>
#include <vector>

#include <CLI/CLI.hpp>

#include "qmigrate/error.h"
#include "qmigrate/version.h"
#include "registry.h"

int main(int argc, char** argv) {
  CLI::App app{"qlab: context-transfer experiments (paper Section 7)", "qlab"};
  app.set_version_flag("--version", "qlab " + std::string(qmigrate::version()));
  app.require_subcommand(1);

  struct Command {
    CLI::App* subcommand;
    std::function<int()> run;
  };
  std::vector<Command> commands;
  for (const qlab::Experiment& e : qlab::registered_experiments()) {
    CLI::App* sub = app.add_subcommand(e.name, e.summary);
    commands.push_back({sub, e.setup(*sub)});
  }

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  try {
    for (const Command& c : commands)
      if (c.subcommand->parsed()) return c.run();
  } catch (const std::exception& e) {  // qmigrate::Error and the rest: one sentence, exit 1
    std::fprintf(stderr, "qlab: %s\n", e.what());
    return 1;
  }
  return 2;
}
