#include "common.h"

#include <CLI/CLI.hpp>

#include <unistd.h>

#include <cstdio>
#include <ctime>
#include <fstream>
#include <iostream>
#include <sstream>

#include "qmigrate/error.h"
#include "qmigrate/install_dirs.h"
#include "qmigrate/migration.h"
#include "qmigrate/version.h"

namespace qlab {
namespace fs = std::filesystem;
using qmigrate::Error;

namespace {

bool is_data_dir(const fs::path& dir) {
  std::error_code ec;
  return fs::is_directory(dir / "schemas", ec) && fs::is_directory(dir / "migrations", ec);
}

}  // namespace

fs::path find_data_dir(const fs::path& given) {
  if (!given.empty()) {
    if (!is_data_dir(given))
      throw Error(Error::Kind::kNotFound,
                  "--data-dir " + given.string() + " has no schemas/ and migrations/ folders");
    return given;
  }
  const fs::path exe = qmigrate::executable_dir();
  const std::vector<fs::path> candidates = {fs::current_path(), exe.parent_path().parent_path(),
                                            qmigrate::installed_share_dir()};
  for (const auto& c : candidates)
    if (is_data_dir(c)) return c;
  std::string where;
  for (const auto& c : candidates) where += (where.empty() ? "" : ", ") + c.string();
  throw Error(Error::Kind::kNotFound,
              "cannot find the bundled schemas/ and migrations/ (looked in " + where +
                  "); give --data-dir");
}

std::string FusionChoice::label() const {
  if (fuse == qmigrate::Fusion::kHull) return "hull";
  return on_conflict == qmigrate::ConflictPolicy::kHull ? "intersect/hull" : "intersect/narrowest";
}

nlohmann::json stats_json(const qmigrate::TransferStats& s) {
  return {{"pairs", s.pairs},
          {"covered", s.covered},
          {"uncovered", s.pairs - s.covered},
          {"conflicts", s.conflicts},
          {"uncertainty_mean", s.uncertainty_mean},
          {"uncertainty_max", s.uncertainty_max},
          {"covered_by_source", s.covered_by_source}};
}

nlohmann::json to_json(const MigrationReport& r) {
  nlohmann::json j = {{"table", r.table}, {"seconds", r.seconds}, {"stats", stats_json(r.stats)}};
  if (!r.via.empty()) j["via"] = r.via;
  if (!r.fusion.empty()) j["fusion"] = r.fusion;
  return j;
}

qmigrate::AgentOptions agent_options(const LearnerOptions& learner, uint64_t seed,
                                     bool uncertainty_step) {
  qmigrate::AgentOptions a;
  a.policy = qmigrate::Policy::kSoftmax;
  a.temperature = learner.temperature;
  a.alpha = learner.alpha;
  a.gamma = learner.gamma;
  a.seed = seed;
  a.uncertainty_step.enabled = uncertainty_step;
  return a;
}

qmigrate::QTable zero_table(const qmigrate::Schema& schema) {
  return qmigrate::QTable{schema, std::vector<double>(schema.pair_count(), 0.0), {}, {}, {}};
}

Migration migrate(qmigrate::Store& store, const qmigrate::Schema& target,
                  const std::vector<StoredSource>& sources,
                  const qmigrate::TransferOptions& options, const std::string& name) {
  Stopwatch watch;
  qmigrate::MigrationRequest request;
  request.target = target;
  for (const auto& s : sources)
    request.sources.push_back({store.path(), s.table, {s.relation_path}});
  request.options = options;
  request.output.store = store.path();
  request.output.table = name;
  request.output.write.replace = true;
  request.keep_table = true;  // the analyses read the table
  qmigrate::MigrationReport report = qmigrate::migrate(request);
  Migration m;
  m.name = name;
  m.table = std::move(report.table_data);
  qmigrate::expand(m.table);  // the analyses index lo, hi and sources
  m.stats = std::move(report.stats);
  m.seconds = watch.seconds();
  return m;
}

void write_outputs(const CommonOptions& common, const std::string& stem, const std::string& title,
                   const std::vector<VariantResult>& variants, const std::string& reward_label) {
  write_csv(common.out / (stem + ".csv"), variants);
  if (common.no_plot) return;
  PlotSpec reward;
  reward.title = title + ": average reward (moving window " + std::to_string(common.window) + ")";
  reward.ylabel = reward_label;
  plot(common.out / (stem + "-reward"), variants, reward, common.window);
  PlotSpec regret;
  regret.title = title + ": cumulative regret";
  regret.ylabel = "cumulative regret";
  regret.regret = true;
  plot(common.out / (stem + "-regret"), variants, regret, common.window);
}

void print_table(const std::vector<VariantResult>& vs, const std::string& indent) {
  auto pm = [](const MeanCi& m, int p = 4) {
    return format_number(m.mean, p) + " +- " + format_number(m.ci95, 2);
  };
  std::printf("%s%-22s %-22s %-22s %-18s %-24s %-18s\n", indent.c_str(), "variant",
              "early reward (10%)", "final reward (10%)", "episodes to 90%", "total regret",
              "final greedy");
  for (const auto& v : vs)
    std::printf("%s%-22s %-22s %-22s %-18s %-24s %-18s\n", indent.c_str(), v.name.c_str(),
                pm(v.early_reward).c_str(), pm(v.final_reward).c_str(),
                pm(v.episodes_to_90, 3).c_str(), pm(v.total_regret, 5).c_str(),
                pm(v.final_greedy).c_str());
}

std::vector<double> parse_list(const std::string& text, const std::string& what) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw Error(Error::Kind::kInvalid, what + ": '" + item + "' is not a number");
    }
  }
  if (out.empty()) throw Error(Error::Kind::kInvalid, what + ": empty list");
  return out;
}

void add_experiment_options(CLI::App& app, CommonOptions& common, LearnerOptions& learner,
                            size_t& episodes, const std::string& episodes_help,
                            size_t& source_episodes, const std::string& source_episodes_help,
                            const std::function<void()>& add_own) {
  app.option_defaults()->always_capture_default();
  app.add_option("--runs", common.runs, "independent seeded runs per variant");
  app.add_option("--seed", common.seed, "base seed (run r uses a seed derived from it)");
  app.add_option("--threads", common.threads, "worker threads, 0 = all cores");
  app.add_option("-o,--out", common.out, "output directory");
  app.add_option("--data-dir", common.data_dir, "directory with schemas/ and migrations/");
  app.add_option("--window", common.window, "moving-average window (plots, episodes to 90%)");
  app.add_flag("--json", common.json, "print the summary as JSON on stdout");
  app.add_flag("--no-plot", common.no_plot, "do not run gnuplot");
  app.add_flag("!--no-progress", common.progress, "no progress on stderr");
  app.add_option("--episodes", episodes, episodes_help);
  app.add_option("--source-episodes", source_episodes, source_episodes_help);
  add_own();
  app.add_option("--tau-scale", learner.temperature.scale,
                 "softmax temperature: scale in scale*e^(-decay n)+floor");
  app.add_option("--tau-decay", learner.temperature.decay, "softmax temperature: decay");
  app.add_option("--tau-floor", learner.temperature.floor, "softmax temperature: floor");
  app.add_option("--alpha", learner.alpha, "learning rate");
  app.add_option("--gamma", learner.gamma, "discount factor");
  app.add_option("--eval-episodes", learner.eval_episodes, "episodes of each greedy evaluation");
}

}  // namespace qlab
