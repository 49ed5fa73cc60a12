// qlab learners (see learning_rules.h). docs/results.md, section "Learning after the upgrade",
// holds the results; docs/experiments.md defines the metrics.
#include "learning_rules.h"

#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>

#include "crossroad.h"
#include "farm.h"
#include "qmigrate/error.h"
#include "qmigrate/store.h"

namespace qlab {
namespace {

namespace fs = std::filesystem;

std::vector<LearnerVariant> variants_of(const std::vector<std::string>& rules) {
  std::vector<LearnerVariant> out;
  for (const auto& name : rules) {
    const auto rule = qmigrate::parse_learning_rule(name.c_str());
    if (!rule || *rule == qmigrate::LearningRule::kQLearning) {
      throw qmigrate::Error(qmigrate::Error::Kind::kInvalid,
                            "--rules: '" + name + "' is not prior-residual or guarded");
    }
    LearnerVariant v;
    v.name = name;
    v.options.rule = *rule;
    out.push_back(v);
  }
  return out;
}

double total_of(const RunCurves& c) {
  double s = 0;
  for (double x : c.regret) s += x;
  return s;
}

double measure(const RunCurves& c, const std::string& name) {
  for (const auto& [n, x] : c.measures)
    if (n == name) return x;
  return 0;
}

std::string pm(const MeanCi& m, int precision = 5) {
  return fmt(m.mean, precision) + " +- " + fmt(m.ci95, 2);
}

// Final greedy reward against arrival, one curve per variant, with the old controller and
// the reference policy: <out>/learners-final-greedy.png.
void plot_rates(const fs::path& out, const std::vector<double>& rates,
                const std::vector<CrossroadRate>& results) {
  const fs::path dat = out / "learners-final-greedy.dat", gp = out / "learners-final-greedy.gp";
  const size_t n = results.front().variants.size();
  {
    std::ofstream d(dat);
    for (size_t v = 0; v < n; ++v) {
      d << "# " << results.front().variants[v].name << "\n";
      for (size_t i = 0; i < rates.size(); ++i)
        d << rates[i] << ' ' << results[i].variants[v].final_greedy.mean << ' '
          << results[i].variants[v].final_greedy.ci95 << '\n';
      d << "\n\n";
    }
    d << "# old controller\n";
    for (size_t i = 0; i < rates.size(); ++i)
      d << rates[i] << ' '
        << static_cast<double>(results[i].info["source"]["greedy"]["mean_return"]) << " 0\n";
    d << "\n\n# reference\n";
    for (size_t i = 0; i < rates.size(); ++i)
      d << rates[i] << ' '
        << static_cast<double>(results[i].info["reference"]["greedy"]["mean_return"]) << " 0\n";
  }
  std::ofstream g(gp);
  const std::string terminal = gnuplot_terminal();
  g << "set terminal " << terminal << " size 1000,620\nset output '"
    << (out / "learners-final-greedy.png").string() << "'\n"
    << "set title 'Crossroad: final greedy reward by arrival rate (95% CI over runs)'\n"
    << "set xlabel 'arrival probability per lane and step'\nset ylabel 'greedy reward per "
       "episode'\nset key bottom left box opaque\nset grid\nset offsets 0.02, 0.02, 0, 0\n"
    << "plot ";
  for (size_t v = 0; v < n; ++v)
    g << "'" << dat.string() << "' index " << v << " using 1:2:3 with yerrorlines lw 2 title '"
      << results.front().variants[v].name << "', ";
  g << "'" << dat.string() << "' index " << n
    << " using 1:2 with lines dt 2 lw 2 lc rgb 'black' title 'old controller', '" << dat.string()
    << "' index " << n + 1
    << " using 1:2 with lines dt 3 lw 2 lc rgb 'gray40' title 'reference "
       "(gap/lead policy)'\n";
  g.close();
  const std::string cmd = "gnuplot '" + gp.string() + "' 2>&1";
  if (std::system(cmd.c_str()) != 0)
    std::fprintf(stderr, "qlab: gnuplot failed for %s\n", gp.c_str());
}

}  // namespace

void setup_learners(CLI::App& app, LearnersExperimentOptions& o) {
  app.option_defaults()->always_capture_default();
  app.add_option("--runs", o.runs, "crossroad runs per variant and rate");
  app.add_option("--episodes", o.episodes, "crossroad episodes per run");
  app.add_option("--rates", o.rates, "crossroad arrival rates")->delimiter(',');
  app.add_option("--source-episodes", o.source_episodes, "old controller's training episodes");
  app.add_option("--eval-episodes", o.eval_episodes, "episodes of each greedy evaluation");
  app.add_option("--farm-runs", o.farm_runs, "farm runs per variant (0: no farm)");
  app.add_option("--farm-episodes", o.farm_episodes, "farm episodes per run");
  app.add_option("--rules", o.rules, "learning rules beside q-learning")->delimiter(',');
  app.add_option("--keep-best-block", o.keep_best_block, "crossroad: episodes per keep-best block");
  app.add_option("--farm-keep-best-block", o.farm_keep_best_block,
                 "farm: episodes per keep-best block");
  app.add_option("--seed", o.seed, "base seed");
  app.add_option("--threads", o.threads, "worker threads, 0 = all cores");
  app.add_option("-o,--out", o.out, "output directory");
  app.add_flag("--no-plot", o.no_plot, "do not run gnuplot");
  app.add_flag("!--no-progress", o.progress, "no progress on stderr");
}

int run_learners(const LearnersExperimentOptions& o) {
  Stopwatch watch;
  const std::vector<LearnerVariant> learners = variants_of(o.rules);
  const fs::path out = o.out;
  fs::create_directories(out);
  nlohmann::json summary = {{"experiment", "learners"}, {"rates", nlohmann::json::array()}};

  // Crossroad, one rate at a time.
  CrossroadExperimentOptions c;
  c.common.runs = o.runs;
  c.common.seed = o.seed;
  c.common.threads = o.threads;
  c.common.out = out / "crossroad";
  c.common.window = 50;
  c.common.no_plot = o.no_plot;
  c.common.progress = o.progress;
  c.episodes = o.episodes;
  c.source_episodes = o.source_episodes;
  c.eval_episodes = o.eval_episodes;
  c.learners = learners;
  c.keep_best_block = o.keep_best_block;
  fs::create_directories(c.common.out);
  auto store =
      qmigrate::Store::open(c.common.out / "crossroad.db", qmigrate::Store::Access::kReadWrite);
  std::ofstream csv(out / "learners-crossroad.csv");
  csv << "arrival,variant,early_reward,early_ci95,final_greedy,final_greedy_ci95,"
         "greedy_minus_old,regret_vs_reference,regret_vs_reference_ci95,regret_vs_old,"
         "regret_vs_old_ci95,regret_vs_none,regret_vs_none_ci95,greedy_vs_transfer,"
         "greedy_vs_transfer_ci95,keep_best_greedy,keep_best_greedy_ci95,old_controller,reference,"
         "reference_policy\n";
  std::vector<CrossroadRate> results;
  for (double rate : o.rates) {
    const std::string suffix = "-arrival" + fmt(rate);
    CrossroadRate r = run_crossroad_rate(c, rate, store, suffix);
    write_outputs(c.common, "learners" + suffix, "crossroad, arrival " + fmt(rate), r.variants,
                  "reward per episode");
    const double old = r.info["source"]["greedy"]["mean_return"];
    const double ref = r.info["reference"]["greedy"]["mean_return"];
    const std::string ref_name = r.info["reference"]["policy"];
    std::printf(
        "crossroad arrival %.3g, %zu runs x %zu episodes: old controller %.0f, reference "
        "'%s' %.0f\n",
        rate, o.runs, o.episodes, old, ref_name.c_str(), ref);
    std::printf("  %-16s %-18s %-18s %-24s %-24s %-24s %-16s %-16s\n", "variant", "early reward",
                "final greedy", "regret vs reference", "regret vs old", "regret vs none",
                "greedy - transfer", "keep-best greedy");
    nlohmann::json rate_json = {{"arrival", rate}, {"info", r.info}, {"variants", {}}};
    const VariantResult& none = r.variants[0];
    const VariantResult& transfer = r.variants[1];
    for (const VariantResult& v : r.variants) {
      std::vector<double> vs_old;
      for (const auto& run : v.runs) vs_old.push_back(measure(run, "total_regret_vs_old"));
      const MeanCi regret_old = mean_ci(vs_old);
      const MeanCi regret_none = paired_difference(none, v, total_of);
      const MeanCi greedy_gain =
          paired_difference(transfer, v, [](const RunCurves& run) { return run.final_greedy; });
      std::vector<double> kept;
      for (const auto& run : v.runs) kept.push_back(measure(run, "final_greedy_keep_best"));
      const MeanCi keep_best = mean_ci(kept);
      std::printf("  %-16s %-18s %-18s %-24s %-24s %-24s %-16s %-16s\n", v.name.c_str(),
                  pm(v.early_reward, 4).c_str(), pm(v.final_greedy, 4).c_str(),
                  pm(v.total_regret).c_str(), pm(regret_old).c_str(), pm(regret_none).c_str(),
                  pm(greedy_gain, 3).c_str(), pm(keep_best, 4).c_str());
      csv << rate << ',' << v.name << ',' << v.early_reward.mean << ',' << v.early_reward.ci95
          << ',' << v.final_greedy.mean << ',' << v.final_greedy.ci95 << ','
          << v.final_greedy.mean - old << ',' << v.total_regret.mean << ',' << v.total_regret.ci95
          << ',' << regret_old.mean << ',' << regret_old.ci95 << ',' << regret_none.mean << ','
          << regret_none.ci95 << ',' << greedy_gain.mean << ',' << greedy_gain.ci95 << ',' << old
          << ',' << ref << ',' << ref_name << '\n';
      nlohmann::json j = summary_json(v);
      j["total_regret_vs_old"] = to_json(regret_old);
      j["total_regret_vs_none_paired"] = to_json(regret_none);
      j["final_greedy_minus_transfer_paired"] = to_json(greedy_gain);
      j["final_greedy_keep_best"] = to_json(keep_best);
      rate_json["variants"].push_back(j);
    }
    summary["rates"].push_back(rate_json);
    results.push_back(std::move(r));
  }
  if (!o.no_plot && !results.empty()) plot_rates(out, o.rates, results);

  // Farm: every start with every rule (regret against the optimum).
  if (o.farm_runs > 0) {
    FarmExperimentOptions f;
    f.common.runs = o.farm_runs;
    f.common.seed = o.seed;
    f.common.threads = o.threads;
    f.common.out = out / "farm";
    f.common.window = 10;
    f.common.no_plot = o.no_plot;
    f.common.progress = o.progress;
    f.episodes = o.farm_episodes;
    f.learners = learners;
    f.keep_best_block = o.farm_keep_best_block;
    run_farm(f);
    summary["farm_summary"] = (out / "farm" / "farm-summary.json").string();
  }
  summary["wall_seconds"] = watch.seconds();
  std::ofstream(out / "learners-summary.json") << summary.dump(2) << "\n";
  std::printf("wall time %.1f s; %s\n", watch.seconds(), (out / "learners-crossroad.csv").c_str());
  return 0;
}

}  // namespace qlab
