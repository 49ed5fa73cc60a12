// qlab: the experiments of the paper's Section 7 on this machine. Subcommands:
//   qlab demo       the sensor-upgrade story on the crossroad in under two minutes
//   qlab crossroad  Figures 6-7 (with and without transfer), plus an arrival-rate sweep
//   qlab farm       Figures 3-4 (robot 3 from robot 1, robot 2, both fused)
// docs/experiments.md defines the metrics; docs/results.md holds the results.
#include <cstdio>
#include <exception>

#include <CLI/CLI.hpp>

#include "crossroad.h"
#include "farm.h"
#include "learning_rules.h"
#include "qmigrate/error.h"
#include "qmigrate/version.h"

int main(int argc, char** argv) {
  CLI::App app{"qlab: context-transfer experiments (paper Section 7)", "qlab"};
  app.set_version_flag("--version", "qlab " + std::string(qmigrate::version()));
  app.require_subcommand(1);

  qlab::CrossroadExperimentOptions demo, crossroad;
  qlab::FarmExperimentOptions farm;
  auto* demo_cmd = app.add_subcommand(
      "demo",
      "sensor upgrade on the crossroad: train, store, migrate, learn with and without transfer");
  qlab::setup_demo(*demo_cmd, demo);
  auto* crossroad_cmd = app.add_subcommand("crossroad", "paper Figures 6-7, and --sweep-rates");
  qlab::setup_crossroad(*crossroad_cmd, crossroad);
  auto* farm_cmd = app.add_subcommand("farm", "paper Figures 3-4 and the fusion policies");
  qlab::setup_farm(*farm_cmd, farm);
  qlab::LearnersExperimentOptions learners;
  auto* learners_cmd = app.add_subcommand(
      "learners", "learning rules after the upgrade: crossroad at several rates and the farm");
  qlab::setup_learners(*learners_cmd, learners);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  try {
    if (demo_cmd->parsed()) return qlab::run_demo(demo);
    if (crossroad_cmd->parsed()) return qlab::run_crossroad(crossroad);
    if (farm_cmd->parsed()) return qlab::run_farm(farm);
    if (learners_cmd->parsed()) return qlab::run_learners(learners);
  } catch (const qmigrate::Error& e) {
    std::fprintf(stderr, "qlab: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "qlab: %s\n", e.what());
    return 1;
  }
  return 2;
}
