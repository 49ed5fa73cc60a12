// qlab crossroad / qlab demo (paper Section 7.2, Figures 6-7). See docs/experiments.md for
// the metrics and the regret reference.
#include "crossroad.h"

#include <bit>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <limits>
#include <string>

#include "qmigrate/error.h"
#include "qmigrate/sim/crossroad.h"

namespace qlab {
namespace {

namespace fs = std::filesystem;
using qmigrate::Agent;
using qmigrate::AgentOptions;
using qmigrate::sim::Crossroad;
using qmigrate::sim::CrossroadSensor;
using qmigrate::sim::Lane;

constexpr uint64_t kEvalPurpose = 7;
constexpr uint64_t kSelectPurpose = 8;
constexpr uint64_t kSourcePurpose = 9;
constexpr uint64_t kAgentPurpose = 2;

// The episode's arrival seed: a function of the run seed and the episode only, so that every
// variant and the reference policy see the same arrival draws in episode e of run r.
uint64_t episode_seed(uint64_t seed, uint64_t episode) {
  return splitmix64(seed ^ splitmix64(episode + 1));
}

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

// One episode of `agent` on `view`; learns when `learn`, else acts greedily.
EpisodeOutcome play_agent(Crossroad& world, Agent& agent, CrossroadSensor view, uint64_t seed,
                          bool learn) {
  world.reseed(seed);
  world.reset();
  EpisodeOutcome out;
  const EpisodeReturn r = run_agent_episode(agent, world.observe(view), learn, [&](uint64_t a) {
    out.changes +=
        world.state().switch_remaining == 0 && Crossroad::is_change(view, a, world.state().green);
    ++out.steps;
    return world.step(view, a);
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

nlohmann::json eval_json(const Eval& e) {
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

AgentOptions agent_options(const CrossroadExperimentOptions& o, uint64_t seed) {
  AgentOptions a;
  a.policy = qmigrate::Policy::kSoftmax;
  a.temperature = o.temperature;
  a.alpha = o.alpha;
  a.gamma = o.gamma;
  a.seed = seed;
  return a;
}

qmigrate::QTable zero_table(const qmigrate::Schema& schema) {
  qmigrate::QTable t{schema, std::vector<double>(schema.pair_count(), 0.0), {}, {}, {}};
  return t;
}

// Everything one arrival rate produces.
struct RateResult {
  double arrival = 0;
  std::vector<VariantResult> variants;
  nlohmann::json info;  // source quality, reference, transfer statistics, temperatures
};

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
                      const std::string& name, nlohmann::json& report) {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return false;
  const fs::path tool = exe.parent_path() / "qmigrate";
  if (!fs::exists(tool, ec)) return false;
  const std::string cmd = "'" + tool.string() + "' migrate '" + paths.schema2.string() +
                          "' --from '" + db.string() + ":" + source_table + "' --relation '" +
                          paths.relation.string() + "' -o '" + db.string() + "' --name '" + name +
                          "' --replace --json";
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

RateResult run_rate(const CrossroadExperimentOptions& o, double arrival, size_t runs,
                    size_t episodes, qmigrate::Store& store, const Paths& paths,
                    const std::string& suffix, bool allow_cli) {
  RateResult result;
  result.arrival = arrival;
  Stopwatch watch;
  const qmigrate::Schema schema1 = qmigrate::Schema::load_file(paths.schema1);
  const qmigrate::Schema schema2 = qmigrate::Schema::load_file(paths.schema2);
  const uint64_t base = o.common.seed;

  // 1. The old controller: crossroad@1, trained and stored (same API as a deployed one).
  Agent source =
      Agent::create(zero_table(schema1), agent_options(o, sub_seed(base, kSourcePurpose)));
  {
    Crossroad world(world_options(arrival));
    for (size_t e = 0; e < o.source_episodes; ++e)
      play_agent(world, source, CrossroadSensor::kDistance,
                 episode_seed(sub_seed(base, kSourcePurpose), e), true);
  }
  const std::string source_name = "crossroad@1" + suffix;
  source.save(store, source_name, "agent/" + source_name, /*replace=*/true);
  Crossroad eval_world(world_options(arrival));
  const Eval source_eval = evaluate(o.eval_episodes, base, [&](uint64_t s) {
    return play_agent(eval_world, source, CrossroadSensor::kDistance, s, false);
  });
  const double source_seconds = watch.seconds();

  // 2. The regret reference: the best hand-written camera policy of a small family.
  const Heuristic reference =
      select_reference(arrival, base, std::max<size_t>(20, o.eval_episodes / 2));
  const Eval reference_eval = evaluate(
      o.eval_episodes, base, [&](uint64_t s) { return play_heuristic(eval_world, reference, s); });
  const Eval never_eval = evaluate(o.eval_episodes, base, [&](uint64_t s) {
    return play_heuristic(eval_world, Heuristic{}, s);
  });

  // 3. The upgrade: migrate crossroad@1 -> crossroad@2.
  const std::string target_name = "crossroad@2" + suffix;
  nlohmann::json migration_info;
  Migration migration;
  nlohmann::json cli_report;
  Stopwatch migration_watch;
  if (allow_cli && o.use_cli &&
      migrate_with_cli(store.path(), paths, source_name, target_name, cli_report)) {
    // The statistics from the stored table (one source: no conflicts).
    migration.name = target_name;
    migration.table = store.read(target_name);
    auto& st = migration.stats;
    st.pairs = migration.table.schema.pair_count();
    double width_sum = 0;
    for (size_t i = 0; i < migration.table.sources.size(); ++i) {
      if (migration.table.sources[i] == 0) continue;
      ++st.covered;
      const double w = migration.table.hi[i] - migration.table.lo[i];
      width_sum += w;
      st.uncertainty_max = std::max(st.uncertainty_max, w);
    }
    st.uncertainty_mean = st.covered ? width_sum / static_cast<double>(st.covered) : 0.0;
    st.covered_by_source = {st.covered};
    migration_info["via"] = "qmigrate binary";
    migration_info["qmigrate_report"] = cli_report;
    migration.seconds = migration_watch.seconds();
  } else {
    migration = migrate(store, schema2, {{source_name, paths.relation}},
                        qmigrate::TransferOptions{}, target_name);
    migration_info["via"] = "library (qmigrate::migrate)";
  }
  migration_info["table"] = target_name;
  migration_info["seconds"] = migration.seconds;
  migration_info["stats"] = stats_json(migration.stats);

  // 4. Target learning with and without the migrated start, R runs each.
  struct VariantSpec {
    std::string name;
    const qmigrate::QTable* start;
    std::string from;
  };
  const qmigrate::QTable zeros = zero_table(schema2);
  const std::vector<VariantSpec> specs = {{"no transfer", &zeros, ""},
                                          {"transfer", &migration.table, target_name}};
  Progress progress("crossroad arrival " + fmt(arrival), runs * episodes * specs.size(),
                    o.common.progress);
  for (const auto& spec : specs) {
    Stopwatch vw;
    auto curves = run_parallel(runs, o.common.threads, base, [&](size_t, uint64_t seed) {
      Agent agent =
          Agent::create(*spec.start, agent_options(o, sub_seed(seed, kAgentPurpose)), spec.from);
      Crossroad world(world_options(arrival));
      Crossroad ref_world(world_options(arrival));
      RunCurves c;
      c.reward.reserve(episodes);
      c.regret.reserve(episodes);
      for (size_t e = 0; e < episodes; ++e) {
        const uint64_t es = episode_seed(seed, e);
        const double ref = play_heuristic(ref_world, reference, es).ret;
        const double got = play_agent(world, agent, CrossroadSensor::kCamera, es, true).ret;
        c.reward.push_back(got);
        c.regret.push_back(ref - got);
        if ((e & 63) == 63) progress.add(64);
      }
      progress.add(episodes & 63);
      const Eval final_eval = evaluate(o.eval_episodes, base, [&](uint64_t s) {
        return play_agent(world, agent, CrossroadSensor::kCamera, s, false);
      });
      c.final_greedy = final_eval.mean_return;
      c.measures = {{"final_greedy_changes_per_100_steps", final_eval.changes_per_100_steps},
                    {"final_greedy_truncated", final_eval.truncated}};
      return c;
    });
    VariantResult v = aggregate(spec.name, std::move(curves), o.common.window);
    v.wall_seconds = vw.seconds();
    result.variants.push_back(std::move(v));
  }
  const auto& a = result.variants[0];
  const auto& b = result.variants[1];
  const MeanCi early_gain =
      paired_difference(a, b, [](const RunCurves& c) { return mean_of_first(c.reward, 0.1); });
  const MeanCi regret_gain = paired_difference(a, b, [](const RunCurves& c) {
    double s = 0;
    for (double x : c.regret) s += x;
    return s;
  });
  // Q-value scale: the spread of the source's values against the temperature.
  double qmin = std::numeric_limits<double>::infinity(), qmax = -qmin;
  for (double q : source.table().q) qmin = std::min(qmin, q), qmax = std::max(qmax, q);
  result.info = {
      {"arrival", arrival},
      {"runs", runs},
      {"episodes", episodes},
      {"source",
       {{"table", source_name},
        {"episodes", o.source_episodes},
        {"greedy", eval_json(source_eval)},
        {"q_min", qmin},
        {"q_max", qmax},
        {"seconds", source_seconds}}},
      {"reference", {{"policy", reference.name()}, {"greedy", eval_json(reference_eval)}}},
      {"never_switch", eval_json(never_eval)},
      {"temperature",
       {{"start", o.temperature.tau(0)},
        {"after_50", o.temperature.tau(50)},
        {"floor", o.temperature.floor}}},
      {"migration", migration_info},
      {"paired_gain_transfer_minus_none",
       {{"early_reward", to_json(early_gain)}, {"total_regret", to_json(regret_gain)}}},
      {"wall_seconds", watch.seconds()}};
  return result;
}

void print_rate(const RateResult& r) {
  const auto& i = r.info;
  std::printf("arrival %.3g per lane and step, %zu runs x %zu episodes\n", r.arrival,
              static_cast<size_t>(i["runs"]), static_cast<size_t>(i["episodes"]));
  std::printf(
      "  old controller crossroad@1 (%zu episodes): greedy return %.1f, %.2f changes/100 steps\n",
      static_cast<size_t>(i["source"]["episodes"]),
      static_cast<double>(i["source"]["greedy"]["mean_return"]),
      static_cast<double>(i["source"]["greedy"]["changes_per_100_steps"]));
  std::printf("  reference policy '%s': return %.1f; never switching: %.1f\n",
              std::string(i["reference"]["policy"]).c_str(),
              static_cast<double>(i["reference"]["greedy"]["mean_return"]),
              static_cast<double>(i["never_switch"]["mean_return"]));
  const auto& st = i["migration"]["stats"];
  std::printf(
      "  migration (%s): %llu pairs, %llu uncovered, %llu conflicts, uncertainty mean %.3g max "
      "%.3g, %.1f s\n",
      std::string(i["migration"]["via"]).c_str(), static_cast<unsigned long long>(st["pairs"]),
      static_cast<unsigned long long>(st["uncovered"]),
      static_cast<unsigned long long>(st["conflicts"]), static_cast<double>(st["uncertainty_mean"]),
      static_cast<double>(st["uncertainty_max"]), static_cast<double>(i["migration"]["seconds"]));
  std::printf("  source Q range [%.1f, %.1f], temperature %.2f -> %.2f\n",
              static_cast<double>(i["source"]["q_min"]), static_cast<double>(i["source"]["q_max"]),
              static_cast<double>(i["temperature"]["start"]),
              static_cast<double>(i["temperature"]["floor"]));
  print_table(r.variants);
  for (const auto& v : r.variants)
    if (v.extra.contains("per_run"))
      std::printf(
          "  %s: final greedy policy changes the light %.2f times per 100 steps\n", v.name.c_str(),
          static_cast<double>(v.extra["per_run"]["final_greedy_changes_per_100_steps"]["mean"]));
}

nlohmann::json rate_json(const RateResult& r) {
  nlohmann::json j = r.info;
  j["variants"] = nlohmann::json::array();
  for (const auto& v : r.variants) j["variants"].push_back(summary_json(v));
  return j;
}

void add_crossroad_options(CLI::App& app, CrossroadExperimentOptions& o) {
  add_common_options(app, o.common);
  app.add_option("--episodes", o.episodes, "target learning episodes per run");
  app.add_option("--source-episodes", o.source_episodes, "training episodes of the old controller");
  app.add_option("--arrival", o.arrival, "car arrival probability per step and lane")
      ->check(CLI::Range(0.0, 1.0));
  add_learning_options(app, o.temperature, o.alpha, o.gamma, o.eval_episodes);
}

int finish(const CrossroadExperimentOptions& o, const std::string& stem, const std::string& title,
           const std::vector<RateResult>& rates, const nlohmann::json& extra, double seconds) {
  nlohmann::json summary = {
      {"experiment", stem}, {"wall_seconds", seconds}, {"rates", nlohmann::json::array()}};
  for (const auto& r : rates) summary["rates"].push_back(rate_json(r));
  for (auto& [k, v] : extra.items()) summary[k] = v;
  write_outputs(o.common, stem, title, rates.front().variants,
                "reward per episode (- cars waiting, summed)");
  std::ofstream(o.common.out / (stem + "-summary.json")) << summary.dump(2) << "\n";
  if (o.common.json) std::cout << summary.dump(2) << "\n";
  return 0;
}

}  // namespace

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
  o.eval_episodes = 20;
  add_crossroad_options(app, o);
  app.add_flag("!--no-cli", o.use_cli,
               "migrate with the library even when the qmigrate binary is there");
}

int run_crossroad(const CrossroadExperimentOptions& o) {
  Stopwatch watch;
  fs::create_directories(o.common.out);
  const Paths paths = find_paths(o.common);
  auto store =
      qmigrate::Store::open(o.common.out / "crossroad.db", qmigrate::Store::Access::kReadWrite);
  std::vector<RateResult> rates;
  rates.push_back(run_rate(o, o.arrival, o.common.runs, o.episodes, store, paths, "", false));
  if (!o.common.json) print_rate(rates.back());
  nlohmann::json extra = nlohmann::json::object();
  if (!o.sweep_rates.empty()) {
    CrossroadExperimentOptions so = o;
    so.common.out = o.common.out / "sweep";
    fs::create_directories(so.common.out);
    std::vector<RateResult> sweep;
    std::ofstream csv(so.common.out / "sweep.csv");
    csv << "arrival,variant,early_reward,early_ci95,final_reward,final_ci95,episodes_to_90,"
           "episodes_to_90_ci95,total_regret,total_regret_ci95,final_greedy,final_greedy_ci95,"
           "source_greedy,reference_return,never_switch_return,final_greedy_changes_per_100_steps,"
           "source_changes_per_100_steps,reference_changes_per_100_steps\n";
    for (double rate : o.sweep_rates) {
      const std::string suffix = "-arrival" + fmt(rate);
      RateResult r =
          run_rate(so, rate, o.sweep_runs, o.sweep_episodes, store, paths, suffix, false);
      if (!o.common.json) print_rate(r);
      write_outputs(so.common, "sweep" + suffix, "crossroad, arrival " + fmt(rate), r.variants,
                    "reward per episode");
      for (const auto& v : r.variants)
        csv << rate << ',' << v.name << ',' << v.early_reward.mean << ',' << v.early_reward.ci95
            << ',' << v.final_reward.mean << ',' << v.final_reward.ci95 << ','
            << v.episodes_to_90.mean << ',' << v.episodes_to_90.ci95 << ',' << v.total_regret.mean
            << ',' << v.total_regret.ci95 << ',' << v.final_greedy.mean << ','
            << v.final_greedy.ci95 << ','
            << static_cast<double>(r.info["source"]["greedy"]["mean_return"]) << ','
            << static_cast<double>(r.info["reference"]["greedy"]["mean_return"]) << ','
            << static_cast<double>(r.info["never_switch"]["mean_return"]) << ','
            << static_cast<double>(v.extra["per_run"]["final_greedy_changes_per_100_steps"]["mean"])
            << ',' << static_cast<double>(r.info["source"]["greedy"]["changes_per_100_steps"])
            << ',' << static_cast<double>(r.info["reference"]["greedy"]["changes_per_100_steps"])
            << '\n';
      sweep.push_back(std::move(r));
    }
    extra["sweep"] = nlohmann::json::array();
    for (const auto& r : sweep) extra["sweep"].push_back(rate_json(r));
  }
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
    print_rate(r);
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
        std::string(r.info["reference"]["policy"]).c_str(), a.total_regret.mean,
        b.total_regret.mean, pct(a.total_regret.mean, b.total_regret.mean));
    std::printf("plot: %s\n", (o.common.out / "demo-reward.png").c_str());
    std::printf("csv: %s, store: %s\n", (o.common.out / "demo.csv").c_str(), db.c_str());
    std::printf("wall time %.1f s\n", watch.seconds());
  }
  return rc;
}

}  // namespace qlab
