// qlab farm (paper Section 7.1, Figures 3-4). See docs/experiments.md for the metrics.
// Stages: the files, the optimum, the sources, the migrations, target learning, the paired
// comparisons, the summary.
#include "farm.h"

#include <algorithm>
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
#include "qmigrate/sim/farm.h"
#include "registry.h"

namespace qlab {
namespace {

namespace fs = std::filesystem;
using qmigrate::Agent;
using qmigrate::sim::Farm;
using qmigrate::sim::FarmEnvironment;
using qmigrate::sim::Robot;

constexpr uint64_t kEvalPurpose = 7;
constexpr uint64_t kSourcePurpose = 9;
constexpr uint64_t kAgentPurpose = 2;
constexpr uint64_t kStartPurpose = 11;  // the random starts of the optimal mean return

qmigrate::sim::FarmOptions world_options(const FarmExperimentOptions& o) {
  return farm_world_options(o);
}

struct EpisodeOutcome {
  double ret = 0;
  bool truncated = false;
  uint64_t start_world_state = 0;  // robot 3's observation of the start (for V*)
};

EpisodeOutcome play(FarmEnvironment& env, Agent& agent, uint64_t seed, bool learn) {
  env.reseed(seed);
  const uint64_t start = env.reset();
  EpisodeOutcome out;
  out.start_world_state = env.world().observe(Robot::k3);
  const EpisodeReturn r =
      run_agent_episode(agent, start, learn, [&](uint64_t a) { return env.step(a); });
  out.ret = r.ret;
  out.truncated = r.truncated;
  return out;
}

struct Eval {
  double mean_return = 0;
  double optimal_return = 0;  // V* over the same starts
  double success = 0;
};

Eval evaluate(FarmEnvironment& env, Agent& agent, const std::vector<double>& vstar, size_t episodes,
              uint64_t base) {
  Eval e;
  for (size_t i = 0; i < episodes; ++i) {
    const auto o = play(env, agent, episode_seed(sub_seed(base, kEvalPurpose), i), false);
    e.mean_return += o.ret;
    e.optimal_return += vstar[o.start_world_state];
    e.success += !o.truncated;
  }
  const double n = static_cast<double>(episodes);
  e.mean_return /= n;
  e.optimal_return /= n;
  e.success /= n;
  return e;
}

nlohmann::json to_json(const Eval& e) {
  return {
      {"mean_return", e.mean_return}, {"optimal_return", e.optimal_return}, {"success", e.success}};
}

// The bundled file when the farm is the bundled 50x50 one, else the simulator's text written
// to <out>/generated/.
fs::path data_file(const FarmExperimentOptions& o, const std::string& sub, const std::string& file,
                   const std::string& text) {
  if (o.size == 50) {
    try {
      const fs::path p = find_data_dir(o.common.data_dir) / sub / file;
      if (fs::exists(p)) return p;
    } catch (const qmigrate::Error&) {
    }
  }
  const fs::path dir = o.common.out / "generated" / sub;
  fs::create_directories(dir);
  const fs::path p = dir / file;
  std::ofstream(p) << text;
  return p;
}

struct FarmFiles {
  qmigrate::Schema schema1, schema2, schema3;
  fs::path relation1, relation2;  // robot 1 -> 3, robot 2 -> 3
};

FarmFiles load_files(const FarmExperimentOptions& o, const Farm& farm) {
  auto schema = [&](Robot r, const std::string& file) {
    return qmigrate::Schema::load_file(data_file(o, "schemas", file, farm.schema_json(r)));
  };
  auto relation = [&](Robot r, const std::string& file) {
    return data_file(o, "migrations", file, qmigrate::sim::farm_relation_json(r, o.size));
  };
  return {schema(Robot::k1, "robot-1.json"), schema(Robot::k2, "robot-2.json"),
          schema(Robot::k3, "robot-3.json"), relation(Robot::k1, "robot-1-to-3.json"),
          relation(Robot::k2, "robot-2-to-3.json")};
}

// A source robot after training.
struct SourceReport {
  std::string table;
  size_t episodes = 0;
  Eval greedy;
  double last_10pct_training_return = 0;
  double q_min = 0, q_max = 0;
  double seconds = 0;
};

nlohmann::json to_json(const SourceReport& s) {
  return {{"episodes", s.episodes},
          {"greedy", to_json(s.greedy)},
          {"last_10pct_training_return", s.last_10pct_training_return},
          {"q_min", s.q_min},
          {"q_max", s.q_max},
          {"seconds", s.seconds}};
}

// Robot `robot` learns source_episodes from zeros and is stored as `name`.
SourceReport train_source(const FarmExperimentOptions& o, qmigrate::Store& store, Robot robot,
                          const qmigrate::Schema& schema, const std::string& name, uint64_t purpose,
                          const std::vector<double>& vstar) {
  Stopwatch w;
  const uint64_t base = o.common.seed;
  Agent agent =
      Agent::create(zero_table(schema), agent_options(o.learner, sub_seed(base, purpose)));
  FarmEnvironment env(world_options(o), robot);
  std::vector<double> returns;
  for (size_t e = 0; e < o.source_episodes; ++e)
    returns.push_back(play(env, agent, episode_seed(sub_seed(base, purpose), e), true).ret);
  agent.save(store, name, "agent/" + name, {.replace = true});
  SourceReport r;
  r.table = name;
  r.episodes = o.source_episodes;
  r.greedy = evaluate(env, agent, vstar, o.learner.eval_episodes, base);
  r.last_10pct_training_return = mean_of_last(returns, 0.1);
  const auto [lo, hi] = std::minmax_element(agent.table().q.begin(), agent.table().q.end());
  r.q_min = *lo;
  r.q_max = *hi;
  r.seconds = w.seconds();
  return r;
}

// One start of robot 3: zeros or a migrated table.
struct Start {
  std::string name;
  qmigrate::QTable table;
  std::string from;  // the stored table it came from, empty for zeros
  bool uncertainty_step = false;
  std::optional<MigrationReport> migration;
  qmigrate::LearnerOptions rule = {};
};

// Robot 3's starts: no transfer, from robot 1, from robot 2, from both with every fusion policy
// (and, with --uncertainty-step, the first fused start once more with the interval-driven step).
std::vector<Start> make_starts(const FarmExperimentOptions& o, qmigrate::Store& store,
                               const FarmFiles& files) {
  std::vector<Start> starts;
  starts.push_back({"no transfer", zero_table(files.schema3), "", false, std::nullopt});
  auto add = [&](const std::string& variant, const std::string& table,
                 const std::vector<StoredSource>& from, const FusionChoice& fusion) {
    qmigrate::TransferOptions to;
    to.fuse = fusion.fuse;
    to.on_conflict = fusion.on_conflict;
    to.threads = o.common.threads;
    Migration m = migrate(store, files.schema3, from, to, table);
    MigrationReport report{table, "", fusion.label(), m.seconds, m.stats};
    starts.push_back({variant, std::move(m.table), table, false, std::move(report)});
  };
  add("robot 1", "robot3@1-from-robot1", {{"robot1@1", files.relation1}}, {});
  add("robot 2", "robot3@1-from-robot2", {{"robot2@1", files.relation2}}, {});
  const std::vector<FusionChoice> fusions = {
      {qmigrate::Fusion::kIntersect, qmigrate::ConflictPolicy::kHull},
      {qmigrate::Fusion::kIntersect, qmigrate::ConflictPolicy::kNarrowest},
      {qmigrate::Fusion::kHull, qmigrate::ConflictPolicy::kHull}};
  for (const auto& f : fusions) {
    std::string tag = f.label();
    std::replace(tag.begin(), tag.end(), '/', '-');
    add("both " + f.label(), "robot3@1-from-both-" + tag,
        {{"robot1@1", files.relation1}, {"robot2@1", files.relation2}}, f);
  }
  if (o.uncertainty_step) {
    const Start& fused = starts[3];
    starts.push_back({"both intersect/hull +ustep", fused.table, fused.from, true, std::nullopt});
  }
  if (!o.fitted_relation2.empty()) {
    add("robot 2 (fitted)", "robot3@1-from-robot2-fitted", {{"robot2@1", o.fitted_relation2}}, {});
    for (size_t i = 0; i < 2; ++i) {
      std::string tag = fusions[i].label();
      std::replace(tag.begin(), tag.end(), '/', '-');
      add("both (fitted) " + fusions[i].label(), "robot3@1-from-both-fitted-" + tag,
          {{"robot1@1", files.relation1}, {"robot2@1", o.fitted_relation2}}, fusions[i]);
    }
  }
  for (const RuleVariant& rule : o.rules.variants()) {
    for (size_t base : {size_t{1}, size_t{2}, size_t{3}}) {
      const Start& from = starts[base];
      starts.push_back({from.name + " + " + rule.name, from.table, from.from, false, std::nullopt,
                        rule.options});
    }
  }
  return starts;
}

// Robot 3 learns from each start, R runs each, with regret against V*.
std::vector<VariantResult> learn_robot3(const FarmExperimentOptions& o,
                                        const std::vector<Start>& starts,
                                        const std::vector<double>& vstar) {
  Progress progress("farm", o.common.runs * o.episodes * starts.size(), o.common.progress);
  const uint64_t base = o.common.seed;
  return run_variants(
      starts, o.common.runs, o.common.threads, base, o.common.window,
      [&](const Start& start, uint64_t seed) {
        qmigrate::AgentOptions options =
            agent_options(o.learner, sub_seed(seed, kAgentPurpose), start.uncertainty_step);
        options.learner = start.rule;
        Agent agent = Agent::create(start.table, options, start.from);
        KeepBestRun keep(o.rules.keep_best_block);
        FarmEnvironment env(world_options(o), Robot::k3);
        RunCurves c;
        for (size_t e = 0; e < o.episodes; ++e) {
          const auto out = play(env, agent, episode_seed(seed, e), true);
          c.reward.push_back(out.ret);
          c.regret.push_back(vstar[out.start_world_state] - out.ret);
          keep.record(agent, out.ret);
          progress.add(1);
        }
        const Eval final_eval = evaluate(env, agent, vstar, o.learner.eval_episodes, base);
        c.final_greedy = final_eval.mean_return;
        c.measures = {{"final_greedy_success", final_eval.success}};
        if (keep.enabled()) {
          Agent best = keep.best_or(agent);
          c.measures.emplace_back(
              "keep_best_final_greedy",
              evaluate(env, best, vstar, o.learner.eval_episodes, base).mean_return);
        }
        return c;
      });
}

// Paired differences on the same seeds: every start against no transfer, the other fusion
// policies against intersect/hull, and each fused start against each single source.
nlohmann::json paired_comparisons(const std::vector<VariantResult>& v) {
  nlohmann::json paired = nlohmann::json::object();
  auto early = [](const RunCurves& c) { return mean_of_first(c.reward, 0.1); };
  auto total = [](const RunCurves& c) {
    double s = 0;
    for (double x : c.regret) s += x;
    return s;
  };
  auto compare = [&](size_t a, size_t b) {
    paired[v[b].name + " - " + v[a].name] = {
        {"early_reward", to_json(paired_difference(v[a], v[b], early))},
        {"total_regret", to_json(paired_difference(v[a], v[b], total))}};
  };
  for (size_t i = 1; i < v.size(); ++i) compare(0, i);
  for (size_t i = 4; i < std::min<size_t>(v.size(), 6); ++i) compare(3, i);
  for (size_t i = 3; i < std::min<size_t>(v.size(), 6); ++i)
    for (size_t single = 1; single <= 2; ++single) compare(single, i);
  // With a fitted relation: it against the declared one, and its fused starts against each
  // single source and the declared fused start.
  auto find = [&](const std::string& name) {
    for (size_t i = 0; i < v.size(); ++i)
      if (v[i].name == name) return i;
    return v.size();
  };
  const size_t fitted2 = find("robot 2 (fitted)");
  if (fitted2 < v.size()) {
    compare(2, fitted2);
    for (size_t i = fitted2 + 1; i < v.size(); ++i) {
      compare(1, i);
      compare(fitted2, i);
      const std::string declared = "both " + v[i].name.substr(std::string("both (fitted) ").size());
      if (find(declared) < v.size()) compare(find(declared), i);
    }
  }
  return paired;
}

// V* averaged over 1000 random starts.
double mean_optimal_return(const FarmExperimentOptions& o, const std::vector<double>& vstar) {
  FarmEnvironment env(world_options(o), Robot::k3);
  double sum = 0;
  for (size_t i = 0; i < 1000; ++i) {
    env.reseed(episode_seed(sub_seed(o.common.seed, kStartPurpose), i));
    sum += vstar[env.reset()];
  }
  return sum / 1000;
}

void print_summary(const FarmExperimentOptions& o, double vstar_mean,
                   const std::vector<SourceReport>& sources, const std::vector<Start>& starts,
                   const std::vector<VariantResult>& variants, double seconds) {
  std::printf("farm %dx%d, %zu runs x %zu episodes; optimal return from a random start %.1f\n",
              o.size, o.size, o.common.runs, o.episodes, vstar_mean);
  for (const auto& s : sources)
    std::printf(
        "  source %s (%zu episodes): greedy return %.1f (optimal %.1f, success %.0f%%), Q in "
        "[%.1f, %.1f]\n",
        s.table.c_str(), s.episodes, s.greedy.mean_return, s.greedy.optimal_return,
        100 * s.greedy.success, s.q_min, s.q_max);
  for (const auto& start : starts) {
    if (!start.migration) continue;
    const qmigrate::TransferStats& st = start.migration->stats;
    std::printf(
        "  migration %-26s %llu pairs, %llu uncovered, %llu conflicts, uncertainty mean %.3g\n",
        start.name.c_str(), static_cast<unsigned long long>(st.pairs),
        static_cast<unsigned long long>(st.pairs - st.covered),
        static_cast<unsigned long long>(st.conflicts), st.uncertainty_mean);
  }
  print_table(variants);
  std::printf("wall time %.1f s\n", seconds);
}

void setup_farm(CLI::App& app, FarmExperimentOptions& o) {
  o.common.runs = 50;
  o.common.out = "qlab-out/farm";
  o.common.window = 10;
  add_experiment_options(
      app, o.common, o.learner, o.episodes, "target (robot 3) episodes per run", o.source_episodes,
      "training episodes of robots 1 and 2", [&] {
        app.add_option("--size", o.size, "farm cells per side");
        app.add_option("--crops", o.crops_per_kind, "crop beds of each kind");
        app.add_option("--puddles", o.puddle_density, "fraction of free cells that are puddles");
        app.add_option("--layout-seed", o.layout_seed, "seed of the farm layout");
        app.add_option("--max-steps", o.max_steps, "steps after which an episode is truncated");
      });
  app.add_flag("--uncertainty-step", o.uncertainty_step,
               "also run the fused start with the interval-driven step size");
  add_rule_options(app, o.rules,
                   "episodes per block of a keep-best monitor in every run (0: none)");
}

const Registration kRegistration{{"farm", "paper Figures 3-4 and the fusion policies",
                                  [](CLI::App& app) -> std::function<int()> {
                                    auto o = std::make_shared<FarmExperimentOptions>();
                                    setup_farm(app, *o);
                                    return [o] { return run_farm(*o); };
                                  }}};

}  // namespace

qmigrate::sim::FarmOptions farm_world_options(const FarmExperimentOptions& o) {
  qmigrate::sim::FarmOptions f;
  f.size = o.size;
  f.crops_per_kind = o.crops_per_kind;
  f.puddle_density = o.puddle_density;
  f.layout_seed = o.layout_seed;
  f.max_steps = o.max_steps;
  return f;
}

int run_farm(const FarmExperimentOptions& o) {
  Stopwatch watch;
  fs::create_directories(o.common.out);
  const Farm farm(world_options(o));
  const FarmFiles files = load_files(o, farm);

  // The optimal values of robot 3 (= of the abstract MDP) for the regret.
  Stopwatch vi_watch;
  const std::vector<double> vstar = qmigrate::sim::optimal_values(farm, Robot::k3);
  const double vi_seconds = vi_watch.seconds();

  auto store = qmigrate::Store::open(o.common.out / "farm.db", qmigrate::Store::Access::kReadWrite);
  const std::vector<SourceReport> sources = {
      train_source(o, store, Robot::k1, files.schema1, "robot1@1", kSourcePurpose, vstar),
      train_source(o, store, Robot::k2, files.schema2, "robot2@1", kSourcePurpose + 1, vstar)};
  const std::vector<Start> starts = make_starts(o, store, files);
  const std::vector<VariantResult> variants = learn_robot3(o, starts, vstar);
  const double vstar_mean = mean_optimal_return(o, vstar);

  nlohmann::json summary = {
      {"experiment", "farm"},
      {"size", o.size},
      {"runs", o.common.runs},
      {"episodes", o.episodes},
      {"optimal_mean_return_random_start", vstar_mean},
      {"value_iteration_seconds", vi_seconds},
      {"temperature",
       {{"start", o.learner.temperature.tau(0)}, {"floor", o.learner.temperature.floor}}},
      {"sources", nlohmann::json::object()},
      {"variants", nlohmann::json::array()},
      {"paired", paired_comparisons(variants)},
      {"paired_rules_minus_q_learning",
       rule_comparisons(variants, {"robot 1", "robot 2", "both intersect/hull"})}};
  for (const auto& s : sources) summary["sources"][s.table] = to_json(s);
  for (size_t i = 0; i < variants.size(); ++i) {
    nlohmann::json v = summary_json(variants[i]);
    if (starts[i].migration) v["migration"] = to_json(*starts[i].migration);
    summary["variants"].push_back(std::move(v));
  }
  write_outputs(o.common, "farm", "Farm robot 3", variants, "reward per episode");
  summary["wall_seconds"] = watch.seconds();
  std::ofstream(o.common.out / "farm-summary.json") << summary.dump(2) << "\n";
  if (o.common.json)
    std::cout << summary.dump(2) << "\n";
  else
    print_summary(o, vstar_mean, sources, starts, variants, watch.seconds());
  return 0;
}

}  // namespace qlab
