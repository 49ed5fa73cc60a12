// qlab crossroad / qlab demo (paper Section 7.2, Figures 6-7). See docs/experiments.md for
// the metrics and the regret reference. One arrival rate (run_rate) has the stages: train and
// store the old controller, choose the regret reference, migrate, learn with and without the
// migrated start.
#include "crossroad.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <functional>
#include <iostream>
#include <limits>
#include <memory>
#include <optional>
#include <string>

#include <CLI/CLI.hpp>

#include "qmigrate/error.h"
#include "qmigrate/install_dirs.h"
#include "qmigrate/sim/crossroad.h"
#include "registry.h"

namespace qlab {
namespace {

namespace fs = std::filesystem;
using qmigrate::Agent;
using qmigrate::sim::Crossroad;
using qmigrate::sim::CrossroadEnvironment;
using qmigrate::sim::CrossroadSensor;
using qmigrate::sim::Lane;

constexpr uint64_t kEvalPurpose = 7;
constexpr uint64_t kSelectPurpose = 8;
constexpr uint64_t kSourcePurpose = 9;
constexpr uint64_t kAgentPurpose = 2;

qmigrate::sim::CrossroadOptions world_options(double arrival) {
  qmigrate::sim::CrossroadOptions o;
  o.arrival_v = arrival;
  o.arrival_h = arrival;
  return o;
}

// A hand-written camera policy (the regret reference): change the light when the green lane
// has no car on its first `gap` squares (gap 0: never by this rule) while the red lane has a
// car within 10 squares, or when the red lane holds more than `lead` cars more than the green
// lane (lead < 0: never by this rule).
struct Heuristic {
  int gap = 0;
  int lead = -1;
  std::string name() const {
    if (gap == 0 && lead < 0) return "never switch";
    std::string s;
    if (gap > 0) s += "gap " + std::to_string(gap);
    if (lead >= 0) s += std::string(s.empty() ? "" : " or ") + "lead " + std::to_string(lead);
    return s;
  }
  bool change(const qmigrate::sim::CrossroadState& st) const {
    const unsigned g = st.green == Lane::kVertical ? 0 : 1;
    const uint64_t green = st.occupancy[g] & 1023u, red = st.occupancy[1 - g] & 1023u;
    if (gap > 0 && red != 0 && (green & ((uint64_t{1} << gap) - 1)) == 0) return true;
    if (lead >= 0 && std::popcount(red) > std::popcount(green) + lead) return true;
    return false;
  }
};

struct EpisodeOutcome {
  double ret = 0;
  bool truncated = false;
  uint64_t steps = 0;
  uint64_t changes = 0;
};

EpisodeOutcome play_heuristic(Crossroad& world, const Heuristic& h, uint64_t seed) {
  world.reseed(seed);
  world.reset();
  EpisodeOutcome out;
  while (true) {
    const bool change = h.change(world.state()) && world.state().switch_remaining == 0;
    out.changes += change;
    const auto r = world.step_world(change, CrossroadSensor::kCamera);
    out.ret += r.reward;
    ++out.steps;
    if (r.done) {
      out.truncated = r.truncated;
      return out;
    }
  }
}

// One episode of `agent` on `env`; learns when `learn`, else acts greedily.
EpisodeOutcome play_agent(CrossroadEnvironment& env, Agent& agent, uint64_t seed, bool learn) {
  env.reseed(seed);
  const uint64_t start = env.reset();
  EpisodeOutcome out;
  const EpisodeReturn r = run_agent_episode(agent, start, learn, [&](uint64_t a) {
    const auto& st = env.world().state();
    out.changes += st.switch_remaining == 0 && Crossroad::is_change(env.view(), a, st.green);
    ++out.steps;
    return env.step(a);
  });
  out.ret = r.ret;
  out.truncated = r.truncated;
  return out;
}

struct Eval {
  double mean_return = 0;
  double changes_per_100_steps = 0;
  double truncated = 0;
};

template <class Play>
Eval evaluate(size_t episodes, uint64_t base_seed, Play&& play) {
  Eval e;
  uint64_t steps = 0, changes = 0;
  for (size_t i = 0; i < episodes; ++i) {
    const EpisodeOutcome o = play(episode_seed(sub_seed(base_seed, kEvalPurpose), i));
    e.mean_return += o.ret;
    e.truncated += o.truncated;
    steps += o.steps;
    changes += o.changes;
  }
  e.mean_return /= static_cast<double>(episodes);
  e.truncated /= static_cast<double>(episodes);
  e.changes_per_100_steps =
      steps ? 100.0 * static_cast<double>(changes) / static_cast<double>(steps) : 0;
  return e;
}

nlohmann::json to_json(const Eval& e) {
  return {{"mean_return", e.mean_return},
          {"changes_per_100_steps", e.changes_per_100_steps},
          {"truncated_fraction", e.truncated}};
}

// The best heuristic of the family on selection episodes (seeds disjoint from the runs and
// from the evaluation episodes).
Heuristic select_reference(double arrival, uint64_t seed, size_t episodes) {
  Crossroad world(world_options(arrival));
  Heuristic best;
  double best_return = -std::numeric_limits<double>::infinity();
  for (int gap = 0; gap <= 6; ++gap)
    for (int lead = -1; lead <= 8; ++lead) {
      const Heuristic h{gap, lead};
      double total = 0;
      for (size_t i = 0; i < episodes; ++i)
        total += play_heuristic(world, h, episode_seed(sub_seed(seed, kSelectPurpose), i)).ret;
      if (total > best_return) {
        best_return = total;
        best = h;
      }
    }
  return best;
}

struct Paths {
  fs::path schema1, schema2, relation;
};

Paths find_paths(const CommonOptions& common) {
  const fs::path dir = find_data_dir(common.data_dir);
  return {dir / "schemas" / "crossroad-1.json", dir / "schemas" / "crossroad-2.json",
          dir / "migrations" / "crossroad-1-to-2.json"};
}

// Migrates with the qmigrate binary next to qlab: `qmigrate migrate NEW --from DB:TABLE
// --relation R -o DB --name NAME --replace --json`. Returns false when there is no binary.
bool migrate_with_cli(const fs::path& db, const Paths& paths, const std::string& source_table,
                      const std::string& name, qmigrate::Estimate estimate,
                      nlohmann::json& report) {
  const fs::path dir = qmigrate::executable_dir();
  if (dir.empty()) return false;
  const fs::path tool = dir / "qmigrate";
  std::error_code ec;
  if (!fs::exists(tool, ec)) return false;
  const std::string cmd = "'" + tool.string() + "' migrate '" + paths.schema2.string() +
                          "' --from '" + db.string() + ":" + source_table + "' --relation '" +
                          paths.relation.string() + "' -o '" + db.string() + "' --name '" + name +
                          "' --estimate " + std::string(qmigrate::to_string(estimate)) +
                          " --replace --json";
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return false;
  std::string text;
  char buf[4096];
  while (size_t n = std::fread(buf, 1, sizeof buf, p)) text.append(buf, n);
  const int rc = pclose(p);
  if (rc != 0) {
    std::fprintf(stderr, "qlab: '%s' failed (exit %d); migrating with the library instead\n",
                 cmd.c_str(), rc);
    return false;
  }
  report = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  report["command"] = cmd;
  return true;
}

// The old controller (crossroad@1) after training.
struct Source {
  std::string table;
  size_t episodes = 0;
  Eval greedy;
  double q_min = 0, q_max = 0;  // the spread of its values, against the temperature
  double seconds = 0;
};

// Trains the old controller from zeros and stores it (the same API as a deployed one).
Source train_source(const CrossroadExperimentOptions& o, double arrival, qmigrate::Store& store,
                    const qmigrate::Schema& schema, const std::string& name) {
  Stopwatch watch;
  const uint64_t base = o.common.seed;
  Agent agent =
      Agent::create(zero_table(schema), agent_options(o.learner, sub_seed(base, kSourcePurpose)));
  {
    CrossroadEnvironment env(world_options(arrival), CrossroadSensor::kDistance);
    for (size_t e = 0; e < o.source_episodes; ++e)
      play_agent(env, agent, episode_seed(sub_seed(base, kSourcePurpose), e), true);
  }
  agent.save(store, name, "agent/" + name, {.replace = true});
  Source s;
  s.table = name;
  s.episodes = o.source_episodes;
  CrossroadEnvironment eval_env(world_options(arrival), CrossroadSensor::kDistance);
  s.greedy = evaluate(o.learner.eval_episodes, base,
                      [&](uint64_t seed) { return play_agent(eval_env, agent, seed, false); });
  const auto [lo, hi] = std::minmax_element(agent.table().q.begin(), agent.table().q.end());
  s.q_min = *lo;
  s.q_max = *hi;
  s.seconds = watch.seconds();
  return s;
}

// The regret reference: the best hand-written camera policy of a small family.
struct Reference {
  Heuristic policy;
  Eval greedy;
  Eval never_switch;
};

Reference choose_reference(const CrossroadExperimentOptions& o, double arrival) {
  const uint64_t base = o.common.seed;
  Reference r;
  r.policy = select_reference(arrival, base, std::max<size_t>(20, o.learner.eval_episodes / 2));
  Crossroad world(world_options(arrival));
  r.greedy = evaluate(o.learner.eval_episodes, base,
                      [&](uint64_t s) { return play_heuristic(world, r.policy, s); });
  r.never_switch = evaluate(o.learner.eval_episodes, base,
                            [&](uint64_t s) { return play_heuristic(world, Heuristic{}, s); });
  return r;
}

// The statistics of a one-source migration from the stored table (no conflicts).
qmigrate::TransferStats stats_of_stored(const qmigrate::QTable& table) {
  qmigrate::TransferStats st;
  st.pairs = table.schema.pair_count();
  double width_sum = 0;
  for (size_t i = 0; i < table.sources.size(); ++i) {
    if (table.sources[i] == 0) continue;
    ++st.covered;
    const double w = table.hi[i] - table.lo[i];
    width_sum += w;
    st.uncertainty_max = std::max(st.uncertainty_max, w);
  }
  st.uncertainty_mean = st.covered ? width_sum / static_cast<double>(st.covered) : 0.0;
  st.covered_by_source = {st.covered};
  return st;
}

// The upgrade crossroad@1 -> crossroad@2: with the qmigrate binary when allowed and present,
// else through the library.
struct Upgrade {
  qmigrate::QTable table;
  MigrationReport report;
  nlohmann::json qmigrate_report;  // the binary's --json report, when it ran
};

Upgrade migrate_upgrade(const CrossroadExperimentOptions& o, qmigrate::Store& store,
                        const Paths& paths, const qmigrate::Schema& target,
                        const std::string& source_table, const std::string& name, bool allow_cli) {
  Upgrade u;
  Stopwatch watch;
  if (allow_cli && o.use_cli &&
      migrate_with_cli(store.path(), paths, source_table, name, o.estimate, u.qmigrate_report)) {
    u.table = store.read(name);
    u.report = {name, "qmigrate binary", "", watch.seconds(), stats_of_stored(u.table)};
    return u;
  }
  qmigrate::TransferOptions transfer;
  transfer.estimate = o.estimate;
  Migration m = migrate(store, target, {{source_table, paths.relation}}, transfer, name);
  u.table = std::move(m.table);
  u.report = {name, "library (qmigrate::migrate)", "", m.seconds, m.stats};
  return u;
}

// Everything one arrival rate produces.
struct RateResult {
  double arrival = 0;
  size_t runs = 0, episodes = 0;
  Source source;
  Reference reference;
  MigrationReport migration;
  nlohmann::json qmigrate_report;  // output only
  MeanCi early_gain, regret_gain;  // paired, transfer minus no transfer
  // With options.fitted_relation: its migration, and transfer (fitted) minus transfer.
  std::optional<MigrationReport> fitted_migration;
  MeanCi fitted_early_gain, fitted_regret_gain;
  double wall_seconds = 0;
  std::vector<VariantResult> variants;
};

struct Start {
  std::string name;
  const qmigrate::QTable* table;
  std::string from;
  qmigrate::LearnerOptions rule = {};
};

// The camera controller learns from each start, R runs each, with regret against the
// reference policy on the same arrivals.
std::vector<VariantResult> learn_camera(const CrossroadExperimentOptions& o, double arrival,
                                        size_t runs, size_t episodes,
                                        const std::vector<Start>& starts,
                                        const Heuristic& reference) {
  Progress progress("crossroad arrival " + format_number(arrival), runs * episodes * starts.size(),
                    o.common.progress);
  const uint64_t base = o.common.seed;
  return run_variants(
      starts, runs, o.common.threads, base, o.common.window,
      [&](const Start& start, uint64_t seed) {
        qmigrate::AgentOptions options = agent_options(o.learner, sub_seed(seed, kAgentPurpose));
        options.learner = start.rule;
        Agent agent = Agent::create(*start.table, options, start.from);
        KeepBestRun keep(o.rules.keep_best_block);
        CrossroadEnvironment env(world_options(arrival), CrossroadSensor::kCamera);
        Crossroad ref_world(world_options(arrival));
        RunCurves c;
        c.reward.reserve(episodes);
        c.regret.reserve(episodes);
        for (size_t e = 0; e < episodes; ++e) {
          const uint64_t es = episode_seed(seed, e);
          const double ref = play_heuristic(ref_world, reference, es).ret;
          const double got = play_agent(env, agent, es, true).ret;
          c.reward.push_back(got);
          c.regret.push_back(ref - got);
          keep.record(agent, got);
          if ((e & 63) == 63) progress.add(64);
        }
        progress.add(episodes & 63);
        const Eval final_eval = evaluate(o.learner.eval_episodes, base, [&](uint64_t s) {
          return play_agent(env, agent, s, false);
        });
        c.final_greedy = final_eval.mean_return;
        c.measures = {{"final_greedy_changes_per_100_steps", final_eval.changes_per_100_steps},
                      {"final_greedy_truncated", final_eval.truncated}};
        if (keep.enabled()) {
          Agent best = keep.best_or(agent);
          c.measures.emplace_back("keep_best_final_greedy",
                                  evaluate(o.learner.eval_episodes, base, [&](uint64_t s) {
                                    return play_agent(env, best, s, false);
                                  }).mean_return);
        }
        return c;
      });
}

RateResult run_rate(const CrossroadExperimentOptions& o, double arrival, size_t runs,
                    size_t episodes, qmigrate::Store& store, const Paths& paths,
                    const std::string& suffix, bool allow_cli) {
  Stopwatch watch;
  RateResult result;
  result.arrival = arrival;
  result.runs = runs;
  result.episodes = episodes;
  const qmigrate::Schema schema1 = qmigrate::Schema::load_file(paths.schema1);
  const qmigrate::Schema schema2 = qmigrate::Schema::load_file(paths.schema2);
  result.source = train_source(o, arrival, store, schema1, "crossroad@1" + suffix);
  result.reference = choose_reference(o, arrival);
  const std::string target_name = "crossroad@2" + suffix;
  Upgrade upgrade =
      migrate_upgrade(o, store, paths, schema2, result.source.table, target_name, allow_cli);
  result.migration = upgrade.report;
  result.qmigrate_report = std::move(upgrade.qmigrate_report);

  const qmigrate::QTable zeros = zero_table(schema2);
  std::vector<Start> starts = {{"no transfer", &zeros, ""},
                               {"transfer", &upgrade.table, target_name}};
  std::optional<Migration> fitted;
  if (!o.fitted_relation.empty() && suffix.empty()) {
    fitted = migrate(store, schema2, {{result.source.table, o.fitted_relation}},
                     qmigrate::TransferOptions{}, target_name + "-fitted");
    result.fitted_migration = MigrationReport{fitted->name, "library (qmigrate::migrate)", "",
                                              fitted->seconds, fitted->stats};
    starts.push_back({"transfer (fitted)", &fitted->table, fitted->name});
  }
  for (const RuleVariant& rule : o.rules.variants())
    starts.push_back({"transfer + " + rule.name, &upgrade.table, target_name, rule.options});
  result.variants = learn_camera(o, arrival, runs, episodes, starts, result.reference.policy);
  const auto& a = result.variants[0];
  const auto& b = result.variants[1];
  if (fitted) {
    const auto& f = result.variants[2];
    result.fitted_early_gain =
        paired_difference(b, f, [](const RunCurves& c) { return mean_of_first(c.reward, 0.1); });
    result.fitted_regret_gain = paired_difference(b, f, [](const RunCurves& c) {
      double s = 0;
      for (double x : c.regret) s += x;
      return s;
    });
  }
  result.early_gain =
      paired_difference(a, b, [](const RunCurves& c) { return mean_of_first(c.reward, 0.1); });
  result.regret_gain = paired_difference(a, b, [](const RunCurves& c) {
    double s = 0;
    for (double x : c.regret) s += x;
    return s;
  });
  result.wall_seconds = watch.seconds();
  return result;
}

void print_rate(const CrossroadExperimentOptions& o, const RateResult& r) {
  std::printf("arrival %.3g per lane and step, %zu runs x %zu episodes\n", r.arrival, r.runs,
              r.episodes);
  std::printf(
      "  old controller crossroad@1 (%zu episodes): greedy return %.1f, %.2f changes/100 steps\n",
      r.source.episodes, r.source.greedy.mean_return, r.source.greedy.changes_per_100_steps);
  std::printf("  reference policy '%s': return %.1f; never switching: %.1f\n",
              r.reference.policy.name().c_str(), r.reference.greedy.mean_return,
              r.reference.never_switch.mean_return);
  const auto& st = r.migration.stats;
  std::printf(
      "  migration (%s): %llu pairs, %llu uncovered, %llu conflicts, uncertainty mean %.3g max "
      "%.3g, %.1f s\n",
      r.migration.via.c_str(), static_cast<unsigned long long>(st.pairs),
      static_cast<unsigned long long>(st.pairs - st.covered),
      static_cast<unsigned long long>(st.conflicts), st.uncertainty_mean, st.uncertainty_max,
      r.migration.seconds);
  std::printf("  source Q range [%.1f, %.1f], temperature %.2f -> %.2f\n", r.source.q_min,
              r.source.q_max, o.learner.temperature.tau(0), o.learner.temperature.floor);
  print_table(r.variants);
  for (const auto& v : r.variants)
    std::printf("  %s: final greedy policy changes the light %.2f times per 100 steps\n",
                v.name.c_str(), v.measure("final_greedy_changes_per_100_steps").mean);
}

// Total regret against the old controller: its mean greedy return in every episode, minus the
// variant's return, over the runs.
MeanCi regret_vs_old(const RateResult& r, const VariantResult& v) {
  std::vector<double> per_run;
  for (const RunCurves& c : v.runs) {
    double sum = 0;
    for (double x : c.reward) sum += r.source.greedy.mean_return - x;
    per_run.push_back(sum);
  }
  return mean_ci(per_run);
}

nlohmann::json rate_json(const CrossroadExperimentOptions& o, const RateResult& r) {
  const qmigrate::TemperatureSchedule& t = o.learner.temperature;
  nlohmann::json migration = to_json(r.migration);
  if (!r.qmigrate_report.is_null()) migration["qmigrate_report"] = r.qmigrate_report;
  nlohmann::json j = {
      {"arrival", r.arrival},
      {"runs", r.runs},
      {"episodes", r.episodes},
      {"source",
       {{"table", r.source.table},
        {"episodes", r.source.episodes},
        {"greedy", to_json(r.source.greedy)},
        {"q_min", r.source.q_min},
        {"q_max", r.source.q_max},
        {"seconds", r.source.seconds}}},
      {"reference",
       {{"policy", r.reference.policy.name()}, {"greedy", to_json(r.reference.greedy)}}},
      {"never_switch", to_json(r.reference.never_switch)},
      {"temperature", {{"start", t.tau(0)}, {"after_50", t.tau(50)}, {"floor", t.floor}}},
      {"migration", migration},
      {"paired_gain_transfer_minus_none",
       {{"early_reward", to_json(r.early_gain)}, {"total_regret", to_json(r.regret_gain)}}},
      {"wall_seconds", r.wall_seconds},
      {"variants", nlohmann::json::array()}};
  for (const auto& v : r.variants) {
    nlohmann::json s = summary_json(v);
    s["total_regret_vs_old_controller"] = to_json(regret_vs_old(r, v));
    j["variants"].push_back(s);
  }
  if (r.variants.size() > 2)
    j["paired_rules_minus_q_learning"] = rule_comparisons(r.variants, {"transfer"});
  if (r.fitted_migration) {
    j["fitted_migration"] = to_json(*r.fitted_migration);
    j["paired_gain_fitted_minus_transfer"] = {{"early_reward", to_json(r.fitted_early_gain)},
                                              {"total_regret", to_json(r.fitted_regret_gain)}};
  }
  return j;
}

// One row per variant of sweep.csv.
void write_sweep_rows(std::ostream& csv, const RateResult& r) {
  for (const auto& v : r.variants)
    csv << r.arrival << ',' << v.name << ',' << v.early_reward.mean << ',' << v.early_reward.ci95
        << ',' << v.final_reward.mean << ',' << v.final_reward.ci95 << ',' << v.episodes_to_90.mean
        << ',' << v.episodes_to_90.ci95 << ',' << v.total_regret.mean << ',' << v.total_regret.ci95
        << ',' << v.final_greedy.mean << ',' << v.final_greedy.ci95 << ','
        << r.source.greedy.mean_return << ',' << r.reference.greedy.mean_return << ','
        << r.reference.never_switch.mean_return << ','
        << v.measure("final_greedy_changes_per_100_steps").mean << ','
        << r.source.greedy.changes_per_100_steps << ',' << r.reference.greedy.changes_per_100_steps
        << ',' << regret_vs_old(r, v).mean << ',' << regret_vs_old(r, v).ci95 << ','
        << (v.runs.front().measures.size() > 2 ? v.measure("keep_best_final_greedy").mean : 0.0)
        << '\n';
}

void add_crossroad_options(CLI::App& app, CrossroadExperimentOptions& o) {
  add_experiment_options(
      app, o.common, o.learner, o.episodes, "target learning episodes per run", o.source_episodes,
      "training episodes of the old controller", [&] {
        app.add_option("--arrival", o.arrival, "car arrival probability per step and lane")
            ->check(CLI::Range(0.0, 1.0));
        app.add_option_function<std::string>(
               "--estimate",
               [&o](const std::string& name) { o.estimate = *qmigrate::parse_estimate(name); },
               "start value of the migrated pairs (as qmigrate's --estimate)")
            ->check(CLI::IsMember({"midrange", "min", "max", "mean", "median"}))
            ->default_str("midrange");
      });
  add_rule_options(app, o.rules,
                   "episodes per block of a keep-best monitor in every run (0: none)");
}

int finish(const CrossroadExperimentOptions& o, const std::string& stem, const std::string& title,
           const std::vector<RateResult>& rates, const nlohmann::json& extra, double seconds) {
  nlohmann::json summary = {
      {"experiment", stem}, {"wall_seconds", seconds}, {"rates", nlohmann::json::array()}};
  for (const auto& r : rates) summary["rates"].push_back(rate_json(o, r));
  for (auto& [k, v] : extra.items()) summary[k] = v;
  write_outputs(o.common, stem, title, rates.front().variants,
                "reward per episode (- cars waiting, summed)");
  std::ofstream(o.common.out / (stem + "-summary.json")) << summary.dump(2) << "\n";
  if (o.common.json) std::cout << summary.dump(2) << "\n";
  return 0;
}

void setup_crossroad(CLI::App& app, CrossroadExperimentOptions& o) {
  o.common.runs = 50;
  o.common.out = "qlab-out/crossroad";
  o.common.window = 50;
  add_crossroad_options(app, o);
  app.add_option("--sweep-rates", o.sweep_rates, "arrival rates of the sweep, e.g. 0.1,0.2,0.3")
      ->delimiter(',');
  app.add_option("--sweep-runs", o.sweep_runs, "runs per variant in the sweep");
  app.add_option("--sweep-episodes", o.sweep_episodes, "episodes per run in the sweep");
}

void setup_demo(CLI::App& app, CrossroadExperimentOptions& o) {
  o.common.runs = 8;
  o.common.out = "qlab-out/demo";
  o.common.window = 20;
  o.episodes = 300;
  o.source_episodes = 2000;
  o.learner.eval_episodes = 20;
  add_crossroad_options(app, o);
  app.add_flag("!--no-cli", o.use_cli,
               "migrate with the library even when the qmigrate binary is there");
}

// The arrival-rate sweep of `qlab crossroad --sweep-rates`, into <out>/sweep/.
nlohmann::json run_sweep(const CrossroadExperimentOptions& o, qmigrate::Store& store,
                         const Paths& paths) {
  CrossroadExperimentOptions so = o;
  so.common.out = o.common.out / "sweep";
  fs::create_directories(so.common.out);
  std::ofstream csv(so.common.out / "sweep.csv");
  csv << "arrival,variant,early_reward,early_ci95,final_reward,final_ci95,episodes_to_90,"
         "episodes_to_90_ci95,total_regret,total_regret_ci95,final_greedy,final_greedy_ci95,"
         "source_greedy,reference_return,never_switch_return,final_greedy_changes_per_100_steps,"
         "source_changes_per_100_steps,reference_changes_per_100_steps,total_regret_vs_old,"
         "total_regret_vs_old_ci95,keep_best_final_greedy\n";
  nlohmann::json sweep = nlohmann::json::array();
  for (double rate : o.sweep_rates) {
    const std::string suffix = "-arrival" + format_number(rate);
    const RateResult r =
        run_rate(so, rate, o.sweep_runs, o.sweep_episodes, store, paths, suffix, false);
    if (!o.common.json) print_rate(so, r);
    write_outputs(so.common, "sweep" + suffix, "crossroad, arrival " + format_number(rate),
                  r.variants, "reward per episode");
    write_sweep_rows(csv, r);
    sweep.push_back(rate_json(so, r));
  }
  return sweep;
}

Experiment crossroad_experiment(std::string name, std::string summary,
                                void (*setup)(CLI::App&, CrossroadExperimentOptions&),
                                int (*run)(const CrossroadExperimentOptions&)) {
  return {std::move(name), std::move(summary), [setup, run](CLI::App& app) -> std::function<int()> {
            auto o = std::make_shared<CrossroadExperimentOptions>();
            setup(app, *o);
            return [o, run] { return run(*o); };
          }};
}

const Registration kCrossroad{crossroad_experiment(
    "crossroad", "paper Figures 6-7, and --sweep-rates", setup_crossroad, run_crossroad)};
const Registration kDemo{crossroad_experiment(
    "demo",
    "sensor upgrade on the crossroad: train, store, migrate, learn with and without transfer",
    setup_demo, run_demo)};

}  // namespace

int run_crossroad(const CrossroadExperimentOptions& o) {
  Stopwatch watch;
  fs::create_directories(o.common.out);
  const Paths paths = find_paths(o.common);
  auto store =
      qmigrate::Store::open(o.common.out / "crossroad.db", qmigrate::Store::Access::kReadWrite);
  std::vector<RateResult> rates;
  rates.push_back(run_rate(o, o.arrival, o.common.runs, o.episodes, store, paths, "", false));
  if (!o.common.json) print_rate(o, rates.back());
  nlohmann::json extra = nlohmann::json::object();
  if (!o.sweep_rates.empty()) extra["sweep"] = run_sweep(o, store, paths);
  return finish(o, "crossroad", "Crossroad", rates, extra, watch.seconds());
}

int run_demo(const CrossroadExperimentOptions& o) {
  Stopwatch watch;
  fs::create_directories(o.common.out);
  const Paths paths = find_paths(o.common);
  const fs::path db = o.common.out / "crossroad.db";
  auto store = qmigrate::Store::open(db, qmigrate::Store::Access::kReadWrite);
  if (!o.common.json)
    std::printf(
        "Sensor upgrade on the crossroad: the old controller sees the distance to the first car\n"
        "(crossroad@1), the new camera sees 10 squares per lane (crossroad@2).\n"
        "1. train the old controller %zu episodes and store it in %s\n"
        "2. migrate it to the camera schema\n"
        "3. learn %zu episodes x %zu runs with and without the migrated start\n\n",
        o.source_episodes, db.c_str(), o.episodes, o.common.runs);
  std::vector<RateResult> rates;
  rates.push_back(run_rate(o, o.arrival, o.common.runs, o.episodes, store, paths, "", true));
  const RateResult& r = rates.back();
  const int rc = finish(o, "demo", "Crossroad sensor upgrade (demo)", rates,
                        nlohmann::json::object(), watch.seconds());
  if (!o.common.json) {
    print_rate(o, r);
    const auto& a = r.variants[0];
    const auto& b = r.variants[1];
    auto pct = [](double without, double with) {
      return without != 0 ? 100.0 * (with - without) / std::abs(without) : 0.0;
    };
    std::printf(
        "\nmean reward over the first 10%% of episodes: %.0f without transfer, %.0f with "
        "transfer (%+.0f%%)\n",
        a.early_reward.mean, b.early_reward.mean, pct(a.early_reward.mean, b.early_reward.mean));
    std::printf(
        "total regret against the '%s' policy: %.0f without, %.0f with transfer (%+.0f%%)\n",
        r.reference.policy.name().c_str(), a.total_regret.mean, b.total_regret.mean,
        pct(a.total_regret.mean, b.total_regret.mean));
    std::printf("plot: %s\n", (o.common.out / "demo-reward.png").c_str());
    std::printf("csv: %s, store: %s\n", (o.common.out / "demo.csv").c_str(), db.c_str());
    std::printf("wall time %.1f s\n", watch.seconds());
  }
  return rc;
}

}  // namespace qlab
