// qlab farm (paper Section 7.1, Figures 3-4). See docs/experiments.md for the metrics.
#include "farm.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <limits>
#include <optional>
#include <string>

#include "qmigrate/error.h"
#include "qmigrate/keep_best.h"
#include "qmigrate/sim/farm.h"

namespace qlab {
namespace {

namespace fs = std::filesystem;
using qmigrate::Agent;
using qmigrate::AgentOptions;
using qmigrate::sim::Farm;
using qmigrate::sim::Robot;

constexpr uint64_t kEvalPurpose = 7;
constexpr uint64_t kSourcePurpose = 9;
constexpr uint64_t kAgentPurpose = 2;

uint64_t episode_seed(uint64_t seed, uint64_t episode) {
  return splitmix64(seed ^ splitmix64(episode + 1));
}

qmigrate::sim::FarmOptions world_options(const FarmExperimentOptions& o) {
  qmigrate::sim::FarmOptions f;
  f.size = o.size;
  f.crops_per_kind = o.crops_per_kind;
  f.puddle_density = o.puddle_density;
  f.layout_seed = o.layout_seed;
  f.max_steps = o.max_steps;
  return f;
}

AgentOptions agent_options(const FarmExperimentOptions& o, uint64_t seed, bool ustep = false,
                           const qmigrate::LearnerOptions& learner = {}) {
  AgentOptions a;
  a.learner = learner;
  a.policy = qmigrate::Policy::kSoftmax;
  a.temperature = o.temperature;
  a.alpha = o.alpha;
  a.gamma = o.gamma;
  a.seed = seed;
  a.uncertainty_step.enabled = ustep;
  return a;
}

struct EpisodeOutcome {
  double ret = 0;
  bool truncated = false;
  uint64_t start_world_state = 0;  // robot 3's observation of the start (for V*)
};

EpisodeOutcome play(Farm& farm, Agent& agent, Robot robot, uint64_t seed, bool learn) {
  farm.reseed(seed);
  farm.reset();
  EpisodeOutcome out;
  out.start_world_state = farm.observe(Robot::k3);
  const EpisodeReturn r = run_agent_episode(agent, farm.observe(robot), learn,
                                            [&](uint64_t a) { return farm.step(robot, a); });
  out.ret = r.ret;
  out.truncated = r.truncated;
  return out;
}

struct Eval {
  double mean_return = 0;
  double optimal_return = 0;  // V* over the same starts
  double success = 0;
};

Eval evaluate(Farm& farm, Agent& agent, Robot robot, const std::vector<double>& vstar,
              size_t episodes, uint64_t base) {
  Eval e;
  for (size_t i = 0; i < episodes; ++i) {
    const auto o = play(farm, agent, robot, episode_seed(sub_seed(base, kEvalPurpose), i), false);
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

nlohmann::json eval_json(const Eval& e) {
  return {
      {"mean_return", e.mean_return}, {"optimal_return", e.optimal_return}, {"success", e.success}};
}

std::vector<double> optimal_values(const Farm& farm) {
  const size_t n = farm.state_count(Robot::k3);
  const size_t m = Farm::action_count(Robot::k3);
  std::vector<uint64_t> next(n * m);
  std::vector<double> reward(n * m);
  std::vector<uint8_t> terminal(n * m);
  for (size_t s = 0; s < n; ++s)
    for (size_t a = 0; a < m; ++a) {
      const auto t = farm.transition(Robot::k3, s, a);
      next[s * m + a] = t.next_state;
      reward[s * m + a] = t.reward;
      terminal[s * m + a] = t.terminal;
    }
  return value_iteration(n, m, next, reward, terminal);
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

}  // namespace

void setup_farm(CLI::App& app, FarmExperimentOptions& o) {
  o.common.runs = 50;
  o.common.out = "qlab-out/farm";
  o.common.window = 10;
  add_common_options(app, o.common);
  app.add_option("--episodes", o.episodes, "target (robot 3) episodes per run");
  app.add_option("--source-episodes", o.source_episodes, "training episodes of robots 1 and 2");
  app.add_option("--size", o.size, "farm cells per side");
  app.add_option("--crops", o.crops_per_kind, "crop beds of each kind");
  app.add_option("--puddles", o.puddle_density, "fraction of free cells that are puddles");
  app.add_option("--layout-seed", o.layout_seed, "seed of the farm layout");
  app.add_option("--max-steps", o.max_steps, "steps after which an episode is truncated");
  add_learning_options(app, o.temperature, o.alpha, o.gamma, o.eval_episodes);
  app.add_flag("--uncertainty-step", o.uncertainty_step,
               "also run the fused start with the interval-driven step size");
}

int run_farm(const FarmExperimentOptions& o) {
  Stopwatch watch;
  fs::create_directories(o.common.out);
  const uint64_t base = o.common.seed;
  const Farm farm(world_options(o));
  const qmigrate::Schema schema1 = qmigrate::Schema::load_file(
      data_file(o, "schemas", "robot-1.json", farm.schema_json(Robot::k1)));
  const qmigrate::Schema schema2 = qmigrate::Schema::load_file(
      data_file(o, "schemas", "robot-2.json", farm.schema_json(Robot::k2)));
  const qmigrate::Schema schema3 = qmigrate::Schema::load_file(
      data_file(o, "schemas", "robot-3.json", farm.schema_json(Robot::k3)));
  const fs::path rel1 = data_file(o, "migrations", "robot-1-to-3.json",
                                  qmigrate::sim::farm_relation_json(Robot::k1, o.size));
  const fs::path rel2 = data_file(o, "migrations", "robot-2-to-3.json",
                                  qmigrate::sim::farm_relation_json(Robot::k2, o.size));

  // The optimal values of robot 3 (= of the abstract MDP) for the regret.
  Stopwatch vi_watch;
  const std::vector<double> vstar = optimal_values(farm);
  const double vi_seconds = vi_watch.seconds();

  // 1. Sources: robots 1 and 2 learn source_episodes each and are stored.
  auto store = qmigrate::Store::open(o.common.out / "farm.db", qmigrate::Store::Access::kReadWrite);
  nlohmann::json sources = nlohmann::json::object();
  auto train = [&](Robot robot, const qmigrate::Schema& schema, const std::string& name,
                   uint64_t purpose) {
    Stopwatch w;
    qmigrate::QTable zeros{schema, std::vector<double>(schema.pair_count(), 0.0), {}, {}, {}};
    Agent agent = Agent::create(std::move(zeros), agent_options(o, sub_seed(base, purpose)));
    Farm world(world_options(o));
    std::vector<double> returns;
    for (size_t e = 0; e < o.source_episodes; ++e)
      returns.push_back(
          play(world, agent, robot, episode_seed(sub_seed(base, purpose), e), true).ret);
    agent.save(store, name, "agent/" + name, /*replace=*/true);
    const Eval ev = evaluate(world, agent, robot, vstar, o.eval_episodes, base);
    double qmin = std::numeric_limits<double>::infinity(), qmax = -qmin;
    for (double q : agent.table().q) qmin = std::min(qmin, q), qmax = std::max(qmax, q);
    sources[name] = {{"episodes", o.source_episodes},
                     {"greedy", eval_json(ev)},
                     {"last_10pct_training_return", mean_of_last(returns, 0.1)},
                     {"q_min", qmin},
                     {"q_max", qmax},
                     {"seconds", w.seconds()}};
  };
  train(Robot::k1, schema1, "robot1@1", kSourcePurpose);
  train(Robot::k2, schema2, "robot2@1", kSourcePurpose + 1);

  // 2. Migrations to robot 3.
  struct VariantSpec {
    std::string name;
    qmigrate::QTable start;
    std::string from;
    bool ustep = false;
    qmigrate::LearnerOptions learner = {};
    size_t base = 0;  // the variant with the same start and the plain rule (learner variants)
  };
  std::vector<VariantSpec> specs;
  nlohmann::json migrations = nlohmann::json::object();
  specs.push_back(
      {"no transfer",
       qmigrate::QTable{schema3, std::vector<double>(schema3.pair_count(), 0.0), {}, {}, {}}, "",
       false});
  auto add_migration = [&](const std::string& variant, const std::string& table,
                           const std::vector<StoredSource>& from, const FusionChoice& fusion) {
    qmigrate::TransferOptions to;
    to.fuse = fusion.fuse;
    to.on_conflict = fusion.on_conflict;
    to.threads = o.common.threads;
    Migration m = migrate(store, schema3, from, to, table);
    migrations[variant] = {{"table", table},
                           {"fusion", fusion.label()},
                           {"seconds", m.seconds},
                           {"stats", stats_json(m.stats)}};
    specs.push_back({variant, std::move(m.table), table, false});
  };
  add_migration("robot 1", "robot3@1-from-robot1", {{"robot1@1", rel1}}, {});
  add_migration("robot 2", "robot3@1-from-robot2", {{"robot2@1", rel2}}, {});
  const std::vector<FusionChoice> fusions = {
      {qmigrate::Fusion::kIntersect, qmigrate::ConflictPolicy::kHull},
      {qmigrate::Fusion::kIntersect, qmigrate::ConflictPolicy::kNarrowest},
      {qmigrate::Fusion::kHull, qmigrate::ConflictPolicy::kHull}};
  for (const auto& f : fusions) {
    std::string tag = f.label();
    for (char& ch : tag)
      if (ch == '/') ch = '-';
    add_migration("both " + f.label(), "robot3@1-from-both-" + tag,
                  {{"robot1@1", rel1}, {"robot2@1", rel2}}, f);
  }
  if (o.uncertainty_step) {
    VariantSpec copy{"both intersect/hull +ustep", specs[3].start, specs[3].from, true};
    specs.push_back(std::move(copy));
  }
  const size_t plain_variants = specs.size();
  for (const auto& l : o.learners)
    for (size_t base : {size_t{1}, size_t{2}, size_t{4}})
      specs.push_back({specs[base].name + " + " + l.name, specs[base].start, specs[base].from,
                       false, l.options, base});

  // 3. Target learning, R runs per variant.
  Progress progress("farm", o.common.runs * o.episodes * specs.size(), o.common.progress);
  std::vector<VariantResult> variants;
  for (const auto& spec : specs) {
    Stopwatch vw;
    auto curves = run_parallel(o.common.runs, o.common.threads, base, [&](size_t, uint64_t seed) {
      Agent agent = Agent::create(
          spec.start, agent_options(o, sub_seed(seed, kAgentPurpose), spec.ustep, spec.learner),
          spec.from);
      Farm world(world_options(o));
      std::optional<qmigrate::KeepBest> keep;
      if (o.keep_best_block > 0) keep.emplace(qmigrate::KeepBestOptions{o.keep_best_block});
      RunCurves c;
      for (size_t e = 0; e < o.episodes; ++e) {
        const auto out = play(world, agent, Robot::k3, episode_seed(seed, e), true);
        if (keep) keep->record(agent, out.ret);
        c.reward.push_back(out.ret);
        c.regret.push_back(vstar[out.start_world_state] - out.ret);
        progress.add(1);
      }
      const Eval final_eval = evaluate(world, agent, Robot::k3, vstar, o.eval_episodes, base);
      c.final_greedy = final_eval.mean_return;
      c.measures = {{"final_greedy_success", final_eval.success}};
      if (keep && keep->best()) {
        Agent best = *keep->best();
        c.measures.emplace_back(
            "final_greedy_keep_best",
            evaluate(world, best, Robot::k3, vstar, o.eval_episodes, base).mean_return);
      }
      return c;
    });
    VariantResult v = aggregate(spec.name, std::move(curves), o.common.window);
    v.wall_seconds = vw.seconds();
    if (migrations.contains(spec.name)) v.extra["migration"] = migrations[spec.name];
    variants.push_back(std::move(v));
  }

  // 4. Paired comparisons on the same seeds.
  nlohmann::json paired = nlohmann::json::object();
  auto early = [](const RunCurves& c) { return mean_of_first(c.reward, 0.1); };
  auto total = [](const RunCurves& c) {
    double s = 0;
    for (double x : c.regret) s += x;
    return s;
  };
  for (size_t i = 1; i < variants.size(); ++i)
    paired[variants[i].name + " - no transfer"] = {
        {"early_reward", to_json(paired_difference(variants[0], variants[i], early))},
        {"total_regret", to_json(paired_difference(variants[0], variants[i], total))}};
  for (size_t i = 4; i < std::min<size_t>(variants.size(), 6); ++i)
    paired[variants[i].name + " - " + variants[3].name] = {
        {"early_reward", to_json(paired_difference(variants[3], variants[i], early))},
        {"total_regret", to_json(paired_difference(variants[3], variants[i], total))}};
  for (size_t i = 3; i < std::min<size_t>(variants.size(), 6); ++i)
    for (size_t single = 1; single <= 2; ++single)
      paired[variants[i].name + " - " + variants[single].name] = {
          {"early_reward", to_json(paired_difference(variants[single], variants[i], early))},
          {"total_regret", to_json(paired_difference(variants[single], variants[i], total))}};

  for (size_t i = plain_variants; i < variants.size(); ++i) {
    const auto& base = variants[specs[i].base];
    paired[variants[i].name + " - " + base.name] = {
        {"early_reward", to_json(paired_difference(base, variants[i], early))},
        {"total_regret", to_json(paired_difference(base, variants[i], total))},
        {"final_greedy", to_json(paired_difference(base, variants[i], [](const RunCurves& c) {
           return c.final_greedy;
         }))}};
  }
  double vstar_mean = 0;
  {
    Farm world(world_options(o));
    for (size_t i = 0; i < 1000; ++i) {
      world.reseed(episode_seed(sub_seed(base, 11), i));
      world.reset();
      vstar_mean += vstar[world.observe(Robot::k3)];
    }
    vstar_mean /= 1000;
  }
  nlohmann::json summary = {
      {"experiment", "farm"},
      {"size", o.size},
      {"runs", o.common.runs},
      {"episodes", o.episodes},
      {"optimal_mean_return_random_start", vstar_mean},
      {"value_iteration_seconds", vi_seconds},
      {"temperature", {{"start", o.temperature.tau(0)}, {"floor", o.temperature.floor}}},
      {"sources", sources},
      {"variants", nlohmann::json::array()},
      {"paired", paired},
      {"wall_seconds", watch.seconds()}};
  for (const auto& v : variants) summary["variants"].push_back(summary_json(v));
  write_outputs(o.common, "farm", "Farm robot 3", variants, "reward per episode");
  summary["wall_seconds"] = watch.seconds();
  std::ofstream(o.common.out / "farm-summary.json") << summary.dump(2) << "\n";
  if (o.common.json) {
    std::cout << summary.dump(2) << "\n";
    return 0;
  }
  std::printf("farm %dx%d, %zu runs x %zu episodes; optimal return from a random start %.1f\n",
              o.size, o.size, o.common.runs, o.episodes, vstar_mean);
  for (auto& [name, s] : sources.items())
    std::printf(
        "  source %s (%zu episodes): greedy return %.1f (optimal %.1f, success %.0f%%), Q in "
        "[%.1f, %.1f]\n",
        name.c_str(), o.source_episodes, static_cast<double>(s["greedy"]["mean_return"]),
        static_cast<double>(s["greedy"]["optimal_return"]),
        100 * static_cast<double>(s["greedy"]["success"]), static_cast<double>(s["q_min"]),
        static_cast<double>(s["q_max"]));
  for (auto& [name, m] : migrations.items())
    std::printf(
        "  migration %-26s %llu pairs, %llu uncovered, %llu conflicts, uncertainty mean %.3g\n",
        name.c_str(), static_cast<unsigned long long>(m["stats"]["pairs"]),
        static_cast<unsigned long long>(m["stats"]["uncovered"]),
        static_cast<unsigned long long>(m["stats"]["conflicts"]),
        static_cast<double>(m["stats"]["uncertainty_mean"]));
  print_table(variants);
  std::printf("wall time %.1f s\n", watch.seconds());
  return 0;
}

}  // namespace qlab
