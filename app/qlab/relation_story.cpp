// qlab relation-crossroad and qlab relation-farm: relations from recorded data on both case
// studies (docs/results.md, "Relations from recorded data"). Each one records a paired log in
// which the old and the new sensor suites observe the same runs, learns the unknown rules from
// it with qmigrate::fit_relation, tests the bundled hand-written relation against it with
// qmigrate::test_relation, and then runs the case study's learning experiment with the
// declared and with the fitted relation side by side (same seeds, so the comparison is paired).
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "crossroad.h"
#include "farm.h"
#include "qmigrate/error.h"
#include "qmigrate/paired_log.h"
#include "qmigrate/relation.h"
#include "qmigrate/relation_check.h"
#include "qmigrate/sim/crossroad.h"
#include "qmigrate/sim/farm.h"
#include "registry.h"

namespace qlab {
namespace {

namespace fs = std::filesystem;
using qmigrate::Schema;
using qmigrate::sim::Crossroad;
using qmigrate::sim::CrossroadSensor;
using qmigrate::sim::Farm;
using qmigrate::sim::Robot;

constexpr uint64_t kLogPurpose = 13;  // the seeds of the recorded trial

// ---- what both stories print and save ----

nlohmann::json to_json(const qmigrate::RelationTestReport& r) {
  nlohmann::json rules = nlohmann::json::array();
  for (const auto& rule : r.rules) {
    nlohmann::json combos = nlohmann::json::array();
    for (const auto& c : rule.combinations)
      combos.push_back({{"new", c.new_values},
                        {"old", c.old_values},
                        {"count", c.count},
                        {"first_line", c.first_line}});
    rules.push_back({{"rule", rule.label},
                     {"rows_checked", rule.rows_checked},
                     {"rows_violating", rule.rows_violating},
                     {"violations", combos}});
  }
  return {{"log", r.log}, {"rows", r.rows}, {"passed", r.passed}, {"rules", rules}};
}

nlohmann::json to_json(const qmigrate::RelationFitResult& r) {
  nlohmann::json rules = nlohmann::json::array();
  for (const auto& f : r.rules) {
    nlohmann::json j = {{"old", f.old_features},
                        {"new", f.new_features},
                        {"automatic", f.automatic},
                        {"rows_used", f.rows_used},
                        {"combinations", f.combinations},
                        {"domain_coverage", f.domain_coverage},
                        {"entropy_before", f.entropy_before},
                        {"entropy_after", f.entropy_after},
                        {"candidates", f.candidates}};
    if (f.holdout_rows) {
      j["holdout_rows"] = *f.holdout_rows;
      j["holdout_violations"] = *f.holdout_violations;
    }
    rules.push_back(std::move(j));
  }
  return {{"rows", r.rows}, {"rules", rules}, {"kept_any", r.kept_any}};
}

std::string joined(const std::vector<std::string>& names) {
  std::string s;
  for (const auto& n : names) s += (s.empty() ? "" : ",") + n;
  return s.empty() ? "(none)" : s;
}

void print_fit(const qmigrate::RelationFitResult& r) {
  for (const auto& f : r.rules) {
    std::printf(
        "  fitted %s from %s: %llu rows, %llu combinations, %.1f%% of the domain, "
        "H(old) %.3f -> %.3f bits",
        joined(f.old_features).c_str(), joined(f.new_features).c_str(),
        static_cast<unsigned long long>(f.rows_used),
        static_cast<unsigned long long>(f.combinations), 100 * f.domain_coverage, f.entropy_before,
        f.entropy_after);
    if (f.holdout_rows)
      std::printf(", held-out violations %llu of %llu",
                  static_cast<unsigned long long>(*f.holdout_violations),
                  static_cast<unsigned long long>(*f.holdout_rows));
    std::printf("\n");
  }
  if (!r.kept_any.empty()) std::printf("  left 'any': %s\n", joined(r.kept_any).c_str());
}

void print_test(const std::string& what, const qmigrate::RelationTestReport& r) {
  std::printf("  relation test of %s on %llu rows: %s\n", what.c_str(),
              static_cast<unsigned long long>(r.rows), r.passed ? "passed" : "FAILED");
  for (const auto& rule : r.rules) {
    std::printf("    %-28s %llu rows checked, %llu violating\n", rule.label.c_str(),
                static_cast<unsigned long long>(rule.rows_checked),
                static_cast<unsigned long long>(rule.rows_violating));
    for (const auto& c : rule.combinations)
      std::printf("      %s -> %s: %llu rows, first line %llu\n", c.new_values.c_str(),
                  c.old_values.c_str(), static_cast<unsigned long long>(c.count),
                  static_cast<unsigned long long>(c.first_line));
  }
}

nlohmann::json read_json(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw qmigrate::Error(qmigrate::Error::Kind::kIo, "cannot read " + path.string());
  return nlohmann::json::parse(in);
}

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream out(path);
  out << text;
  if (!out) throw qmigrate::Error(qmigrate::Error::Kind::kIo, "cannot write " + path.string());
}

// Sends what the inner experiment prints to stderr while it lives (with --json, stdout is the
// story's one JSON document).
class StdoutToStderr {
 public:
  explicit StdoutToStderr(bool active) {
    if (!active) return;
    std::fflush(stdout);
    std::cout.flush();
    saved_ = ::dup(1);
    if (saved_ >= 0) ::dup2(2, 1);
  }
  ~StdoutToStderr() {
    if (saved_ < 0) return;
    std::fflush(stdout);
    std::cout.flush();
    ::dup2(saved_, 1);
    ::close(saved_);
  }
  StdoutToStderr(const StdoutToStderr&) = delete;
  StdoutToStderr& operator=(const StdoutToStderr&) = delete;

 private:
  int saved_ = -1;
};

// ---- the crossroad ----

struct RelationCrossroadOptions {
  CrossroadExperimentOptions crossroad;
  // Rows of the recorded trial: episodes in which the old controller's commands are drawn
  // uniformly (an exploratory trial, so that every command is seen in every light state) and
  // both the distance sensor and the camera observe each step.
  uint64_t log_rows = 200000;
};

struct CrossroadLog {
  uint64_t rows = 0, episodes = 0;
  std::vector<uint8_t> seen_v, seen_h;  // camera readings (occ_v, occ_h) the log shows
};

CrossroadLog record_crossroad(const fs::path& path, const Schema& s1, const Schema& s2,
                              double arrival, uint64_t rows, uint64_t seed) {
  qmigrate::sim::CrossroadOptions wo;
  wo.arrival_v = wo.arrival_h = arrival;
  Crossroad world(wo);
  std::mt19937_64 rng(sub_seed(seed, kLogPurpose));
  qmigrate::PairedLogWriter writer(path, s1, s2);
  CrossroadLog log;
  log.seen_v.assign(1024, 0);
  log.seen_h.assign(1024, 0);
  while (writer.rows() < rows) {
    world.reseed(episode_seed(sub_seed(seed, kLogPurpose), log.episodes++));
    world.reset();
    while (!world.done() && writer.rows() < rows) {
      const uint64_t cmd = rng() % Crossroad::action_count(CrossroadSensor::kDistance);
      const bool change =
          Crossroad::is_change(CrossroadSensor::kDistance, cmd, world.state().green);
      const uint64_t act = change ? Crossroad::kCameraC : Crossroad::kCameraN;
      const uint64_t camera = world.observe(CrossroadSensor::kCamera);
      writer.write_pairs(world.observe(CrossroadSensor::kDistance) *
                                 Crossroad::action_count(CrossroadSensor::kDistance) +
                             cmd,
                         camera * Crossroad::action_count(CrossroadSensor::kCamera) + act);
      log.seen_v[Crossroad::camera_reading(world.state().occupancy[0])] = 1;
      log.seen_h[Crossroad::camera_reading(world.state().occupancy[1])] = 1;
      world.step(CrossroadSensor::kDistance, cmd);
    }
  }
  writer.close();
  log.rows = writer.rows();
  return log;
}

// Where the start tables from the declared and the fitted relation differ, and why.
nlohmann::json compare_crossroad_starts(const qmigrate::QTable& declared,
                                        const qmigrate::QTable& fitted, const CrossroadLog& log) {
  const Schema& s = declared.schema;
  const auto occ_v = *s.find("occ_v"), occ_h = *s.find("occ_h");
  std::vector<uint64_t> digits(s.features().size());
  uint64_t same = 0, differ = 0, unseen_v = 0, unseen_h = 0, unseen_both = 0, unexplained = 0,
           wider = 0;
  for (uint64_t p = 0; p < s.pair_count(); ++p) {
    if (declared.q[p] == fitted.q[p] && declared.lo_at(p) == fitted.lo_at(p) &&
        declared.hi_at(p) == fitted.hi_at(p) && declared.sources_at(p) == fitted.sources_at(p)) {
      ++same;
      continue;
    }
    ++differ;
    s.decode_pair(p, digits);
    const bool v = !log.seen_v[digits[occ_v]], h = !log.seen_h[digits[occ_h]];
    unseen_both += v && h;
    unseen_v += v && !h;
    unseen_h += h && !v;
    unexplained += !v && !h;
    wider += fitted.lo_at(p) <= declared.lo_at(p) && fitted.hi_at(p) >= declared.hi_at(p);
  }
  const auto seen = [](const std::vector<uint8_t>& xs) {
    return static_cast<uint64_t>(std::count(xs.begin(), xs.end(), 1));
  };
  return {{"pairs", s.pair_count()},
          {"identical", same},
          {"different", differ},
          {"different_occ_v_unseen_only", unseen_v},
          {"different_occ_h_unseen_only", unseen_h},
          {"different_both_unseen", unseen_both},
          {"different_with_both_seen", unexplained},
          {"different_and_fitted_interval_contains_declared", wider},
          {"occ_v_values_seen", seen(log.seen_v)},
          {"occ_h_values_seen", seen(log.seen_h)}};
}

int run_relation_crossroad(const RelationCrossroadOptions& ro) {
  Stopwatch watch;
  CrossroadExperimentOptions o = ro.crossroad;
  fs::create_directories(o.common.out);
  const fs::path dir = find_data_dir(o.common.data_dir);
  const fs::path schema1 = dir / "schemas" / "crossroad-1.json";
  const fs::path schema2 = dir / "schemas" / "crossroad-2.json";
  const fs::path declared = dir / "migrations" / "crossroad-1-to-2.json";
  const Schema s1 = Schema::load_file(schema1), s2 = Schema::load_file(schema2);

  const fs::path log_path = o.common.out / "crossroad-paired.csv";
  Stopwatch log_watch;
  const CrossroadLog log =
      record_crossroad(log_path, s1, s2, o.arrival, ro.log_rows, o.common.seed);
  const double log_seconds = log_watch.seconds();

  // The automatic choice on every row (the relation migrated with), and once more with 10% of
  // the rows held out (the evidence that the chosen rules predict rows they were not fitted on).
  Stopwatch fit_watch;
  const qmigrate::RelationFitResult fit =
      qmigrate::fit_relation(s1, s2, log_path, std::nullopt, "", {});
  const double fit_seconds = fit_watch.seconds();
  const fs::path fitted = o.common.out / "crossroad-fitted.json";
  write_text(fitted, fit.relation_json);
  qmigrate::RelationFitOptions holdout_options;
  holdout_options.holdout = 0.1;
  const qmigrate::RelationFitResult held =
      qmigrate::fit_relation(s1, s2, log_path, std::nullopt, "", holdout_options);

  Stopwatch test_watch;
  const qmigrate::RelationTestReport test =
      qmigrate::test_relation(qmigrate::Relation::load_file(declared, s1, s2), s1, s2, log_path);
  const double test_seconds = test_watch.seconds();

  if (!o.common.json) {
    std::printf("recorded %llu paired rows (%llu episodes, uniform old commands) in %s\n",
                static_cast<unsigned long long>(log.rows),
                static_cast<unsigned long long>(log.episodes), log_path.c_str());
    std::printf("fitted relation %s (%.1f s); the same with the command line:\n", fitted.c_str(),
                fit_seconds);
    std::printf("  qmigrate relation fit %s %s --log %s -o %s --replace\n", schema1.c_str(),
                schema2.c_str(), log_path.c_str(), fitted.c_str());
    print_fit(fit);
    std::printf("  with --holdout 0.1 (the same choice, fitted on 90%% of the rows):\n");
    print_fit(held);
    std::printf("  qmigrate relation test %s --log %s\n", declared.c_str(), log_path.c_str());
    print_test(declared.filename().string(), test);
    std::printf("\n");
  }

  o.fitted_relation = fitted;
  o.common.json = false;  // the story's summary is the JSON document
  int rc = 0;
  {
    const StdoutToStderr quiet(ro.crossroad.common.json);
    rc = run_crossroad(o);
  }
  if (rc != 0) return rc;

  const auto store =
      qmigrate::Store::open(o.common.out / "crossroad.db", qmigrate::Store::Access::kReadOnly);
  const nlohmann::json comparison =
      compare_crossroad_starts(store.read("crossroad@2"), store.read("crossroad@2-fitted"), log);
  const nlohmann::json crossroad = read_json(o.common.out / "crossroad-summary.json");
  const nlohmann::json& rate = crossroad["rates"][0];
  nlohmann::json summary = {
      {"experiment", "relation-crossroad"},
      {"log",
       {{"path", log_path},
        {"rows", log.rows},
        {"episodes", log.episodes},
        {"seconds", log_seconds}}},
      {"fit", to_json(fit)},
      {"fit_seconds", fit_seconds},
      {"fit_holdout", to_json(held)},
      {"test_declared", to_json(test)},
      {"test_seconds", test_seconds},
      {"start_tables", comparison},
      {"declared_migration", rate["migration"]},
      {"fitted_migration", rate["fitted_migration"]},
      {"paired_gain_fitted_minus_transfer", rate["paired_gain_fitted_minus_transfer"]},
      {"paired_gain_transfer_minus_none", rate["paired_gain_transfer_minus_none"]},
      {"variants", rate["variants"]},
      {"wall_seconds", watch.seconds()}};
  std::ofstream(o.common.out / "relation-crossroad-summary.json") << summary.dump(2) << "\n";
  if (ro.crossroad.common.json) {
    std::cout << summary.dump(2) << "\n";
  } else {
    std::printf(
        "start tables: %llu of %llu pairs identical; %llu differ, of which %llu have an "
        "occ_v and %llu an occ_h the log never showed (%llu both), %llu with both seen\n",
        comparison["identical"].get<unsigned long long>(),
        comparison["pairs"].get<unsigned long long>(),
        comparison["different"].get<unsigned long long>(),
        comparison["different_occ_v_unseen_only"].get<unsigned long long>(),
        comparison["different_occ_h_unseen_only"].get<unsigned long long>(),
        comparison["different_both_unseen"].get<unsigned long long>(),
        comparison["different_with_both_seen"].get<unsigned long long>());
    const auto& g = rate["paired_gain_fitted_minus_transfer"];
    std::printf(
        "transfer (fitted) - transfer, paired: early reward %+.1f +- %.1f, total regret "
        "%+.0f +- %.0f\n",
        g["early_reward"]["mean"].get<double>(), g["early_reward"]["ci95"].get<double>(),
        g["total_regret"]["mean"].get<double>(), g["total_regret"]["ci95"].get<double>());
    std::printf("wall time %.1f s\n", watch.seconds());
  }
  return test.passed ? 0 : 1;
}

// --log-rows of both stories.
void add_log_rows_option(CLI::App& app, uint64_t& log_rows) {
  app.add_option("--log-rows", log_rows, "rows of the recorded paired log")
      ->check(CLI::Range(uint64_t{1}, uint64_t{1} << 32));
}

void setup_relation_crossroad(CLI::App& app, RelationCrossroadOptions& ro) {
  CrossroadExperimentOptions& o = ro.crossroad;
  o.common.runs = 10;
  o.common.out = "qlab-out/relation-crossroad";
  o.common.window = 50;
  o.episodes = 4000;
  add_experiment_options(app, o.common, o.learner, o.episodes, "target learning episodes per run",
                         o.source_episodes, "training episodes of the old controller", [&] {
                           app.add_option("--arrival", o.arrival,
                                          "car arrival probability per step and lane")
                               ->check(CLI::Range(0.0, 1.0));
                           add_log_rows_option(app, ro.log_rows);
                         });
}

// ---- the farm ----

struct RelationFarmOptions {
  FarmExperimentOptions farm;
  // The recorded trial: robot 2 carries robot 3's beacons and colour-and-weight sensor as well,
  // and moves at random (uniform actions) for episodes of at most log_episode_steps steps.
  uint64_t log_rows = 200000;
  uint64_t log_episode_steps = 2000;
};

struct FarmLog {
  uint64_t rows = 0, episodes = 0;
  std::vector<uint64_t> loads;  // rows per colour-and-weight reading (Load order)
};

FarmLog record_farm(const fs::path& path, const Farm& prototype, const Schema& s2, const Schema& s3,
                    const RelationFarmOptions& ro) {
  Farm farm = prototype;
  std::mt19937_64 rng(sub_seed(ro.farm.common.seed, kLogPurpose));
  qmigrate::PairedLogWriter writer(path, s2, s3);
  FarmLog log;
  log.loads.assign(5, 0);
  const uint64_t actions = Farm::action_count(Robot::k2);  // robot 3 has the same actuators
  while (writer.rows() < ro.log_rows) {
    farm.reseed(episode_seed(sub_seed(ro.farm.common.seed, kLogPurpose), log.episodes++));
    farm.reset();
    for (uint64_t step = 0;
         step < ro.log_episode_steps && !farm.done() && writer.rows() < ro.log_rows; ++step) {
      const uint64_t a = rng() % actions;
      writer.write_pairs(farm.observe(Robot::k2) * actions + a,
                         farm.observe(Robot::k3) * actions + a);
      ++log.loads[static_cast<size_t>(farm.state().load)];
      farm.step(Robot::k2, a);
    }
  }
  writer.close();
  log.rows = writer.rows();
  return log;
}

int run_relation_farm(const RelationFarmOptions& ro) {
  Stopwatch watch;
  FarmExperimentOptions o = ro.farm;
  fs::create_directories(o.common.out);
  const Farm farm(farm_world_options(o));
  const Schema s2 = Schema::from_json(farm.schema_json(Robot::k2), "robot 2's schema");
  const Schema s3 = Schema::from_json(farm.schema_json(Robot::k3), "robot 3's schema");
  // The declared relation as bundled (migrations/robot-2-to-3.json for the 50x50 farm).
  const fs::path declared = o.common.out / "robot-2-to-3-declared.json";
  write_text(declared, qmigrate::sim::farm_relation_json(Robot::k2, o.size));

  const fs::path log_path = o.common.out / "farm-paired.csv";
  Stopwatch log_watch;
  const FarmLog log = record_farm(log_path, farm, s2, s3, ro);
  const double log_seconds = log_watch.seconds();

  // What the camera reading c means in colour-and-weight terms: a table over k, starting from
  // the declared relation (every other rule kept).
  qmigrate::RelationFitOptions fit_options;
  fit_options.fits = {{{"c"}, {"k"}}};
  fit_options.holdout = 0.1;
  std::ifstream base_in(declared);
  const std::string base_text((std::istreambuf_iterator<char>(base_in)),
                              std::istreambuf_iterator<char>());
  Stopwatch fit_watch;
  const qmigrate::RelationFitResult fit =
      qmigrate::fit_relation(s2, s3, log_path, base_text, declared.string(), fit_options);
  const double fit_seconds = fit_watch.seconds();
  const fs::path fitted = o.common.out / "robot-2-to-3-fitted.json";
  write_text(fitted, fit.relation_json);
  const qmigrate::RelationTestReport test =
      qmigrate::test_relation(qmigrate::Relation::load_file(declared, s2, s3), s2, s3, log_path);

  if (!o.common.json) {
    std::printf("recorded %llu paired rows (%llu episodes, uniform actions) in %s\n",
                static_cast<unsigned long long>(log.rows),
                static_cast<unsigned long long>(log.episodes), log_path.c_str());
    std::printf(
        "fitted relation %s (%.1f s); the same with the command line (schemas "
        "robot-2.json, robot-3.json):\n",
        fitted.c_str(), fit_seconds);
    std::printf(
        "  qmigrate relation fit robot-2.json robot-3.json --log %s --base %s --fit c:k "
        "--holdout 0.1 -o %s --replace\n",
        log_path.c_str(), declared.c_str(), fitted.c_str());
    print_fit(fit);
    std::printf("  qmigrate relation test %s --log %s\n", declared.c_str(), log_path.c_str());
    print_test("the declared relation", test);
    std::printf("\n");
  }

  o.fitted_relation2 = fitted;
  o.common.json = false;
  int rc = 0;
  {
    const StdoutToStderr quiet(ro.farm.common.json);
    rc = run_farm(o);
  }
  if (rc != 0) return rc;
  const nlohmann::json farm_summary = read_json(o.common.out / "farm-summary.json");
  nlohmann::json loads = nlohmann::json::object();
  const char* load_names[] = {"RL", "GL", "GH", "YH", "0"};
  for (size_t i = 0; i < log.loads.size(); ++i) loads[load_names[i]] = log.loads[i];
  nlohmann::json summary = {{"experiment", "relation-farm"},
                            {"log",
                             {{"path", log_path},
                              {"rows", log.rows},
                              {"episodes", log.episodes},
                              {"rows_per_load", loads},
                              {"seconds", log_seconds}}},
                            {"fit", to_json(fit)},
                            {"fit_seconds", fit_seconds},
                            {"fitted_relation", nlohmann::json::parse(fit.relation_json)},
                            {"test_declared", to_json(test)},
                            {"variants", farm_summary["variants"]},
                            {"paired", farm_summary["paired"]},
                            {"wall_seconds", watch.seconds()}};
  std::ofstream(o.common.out / "relation-farm-summary.json") << summary.dump(2) << "\n";
  if (ro.farm.common.json) {
    std::cout << summary.dump(2) << "\n";
  } else {
    for (const char* key : {"robot 2 (fitted) - robot 2", "both (fitted) intersect/hull - robot 1",
                            "both (fitted) intersect/hull - robot 2 (fitted)",
                            "both (fitted) intersect/hull - both intersect/hull"}) {
      if (!summary["paired"].contains(key)) continue;
      const auto& d = summary["paired"][key]["total_regret"];
      std::printf("%s, paired total regret: %+.0f +- %.0f\n", key, d["mean"].get<double>(),
                  d["ci95"].get<double>());
    }
    std::printf("wall time %.1f s\n", watch.seconds());
  }
  return test.passed ? 0 : 1;
}

void setup_relation_farm(CLI::App& app, RelationFarmOptions& ro) {
  FarmExperimentOptions& o = ro.farm;
  o.common.runs = 10;
  o.common.out = "qlab-out/relation-farm";
  o.common.window = 10;
  add_experiment_options(app, o.common, o.learner, o.episodes, "target (robot 3) episodes per run",
                         o.source_episodes, "training episodes of robots 1 and 2", [&] {
                           app.add_option("--size", o.size, "farm cells per side");
                           app.add_option("--crops", o.crops_per_kind, "crop beds of each kind");
                           app.add_option("--max-steps", o.max_steps,
                                          "steps after which an episode is truncated");
                           add_log_rows_option(app, ro.log_rows);
                           app.add_option("--log-episode-steps", ro.log_episode_steps,
                                          "steps per episode of the recorded trial")
                               ->check(CLI::Range(uint64_t{1}, uint64_t{1} << 32));
                         });
}

template <class Options>
Experiment story(std::string name, std::string summary, void (*setup)(CLI::App&, Options&),
                 int (*run)(const Options&)) {
  return {std::move(name), std::move(summary), [setup, run](CLI::App& app) -> std::function<int()> {
            auto o = std::make_shared<Options>();
            setup(app, *o);
            return [o, run] { return run(*o); };
          }};
}

const Registration kRelationCrossroad{
    story<RelationCrossroadOptions>("relation-crossroad",
                                    "record a paired log, fit and test the crossroad relation, "
                                    "learn from the declared and the fitted start",
                                    setup_relation_crossroad, run_relation_crossroad)};
const Registration kRelationFarm{
    story<RelationFarmOptions>("relation-farm",
                               "record a paired log on robot 2, fit what its camera means, "
                               "transfer and fuse with the declared and the fitted relation",
                               setup_relation_farm, run_relation_farm)};

}  // namespace
}  // namespace qlab
