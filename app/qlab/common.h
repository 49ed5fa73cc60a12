// Shared parts of the qlab experiments: common options, locating the bundled schemas and
// relations, migrating stored tables through the library's migration call (qmigrate/migration.h,
// the same as the qmigrate tool's, lineage included), and the outputs (CSV, plots, summary JSON,
// the printed table).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "experiment.h"
#include "qmigrate/agent.h"
#include "qmigrate/schema.h"
#include "qmigrate/sim/environment.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"
#include "qmigrate/transfer.h"

namespace CLI {
class App;
}

namespace qlab {

// The sum of rewards of one episode of `agent` from `state`, and whether the step limit cut
// it. Learns when `learn` (softmax by the agent's options), else acts greedily. `step(a)`
// applies action a and returns the simulator's StepResult (qmigrate/sim/common.h); a
// truncated episode is not terminal for the update.
struct EpisodeReturn {
  double ret = 0;
  bool truncated = false;
};
template <class Step>
EpisodeReturn run_agent_episode(qmigrate::Agent& agent, uint64_t state, bool learn, Step&& step) {
  EpisodeReturn out;
  if (learn) agent.begin_episode();
  while (true) {
    const uint64_t a = learn ? agent.act(state) : agent.greedy_action(state);
    const auto r = step(a);
    if (learn) agent.learn(state, a, r.reward, r.state, r.done && !r.truncated);
    out.ret += r.reward;
    state = r.state;
    if (r.done) {
      out.truncated = r.truncated;
      break;
    }
  }
  if (learn) agent.end_episode();
  return out;
}

// One episode of `agent` on `env` from the start that `seed` draws (reseed, reset).
inline EpisodeReturn play_episode(qmigrate::Agent& agent, qmigrate::sim::Environment& env,
                                  uint64_t seed, bool learn) {
  env.reseed(seed);
  const uint64_t start = env.reset();
  return run_agent_episode(agent, start, learn, [&](uint64_t a) { return env.step(a); });
}

// The learner of every experiment: softmax Q-learning with the paper's parameters unless the
// command line changes them.
struct LearnerOptions {
  // Softmax schedule tau = scale e^(-decay n) + floor. Set per experiment.
  qmigrate::TemperatureSchedule temperature = qmigrate::kFarmTemperature;
  double alpha = qmigrate::kPaperAlpha;  // Default: 0.1
  double gamma = qmigrate::kPaperGamma;  // Default: 0.9
  // Episodes of each greedy evaluation. Set per experiment.
  size_t eval_episodes = 100;
};

// The agent options of `learner` with `seed`; `uncertainty_step` turns on the agent's
// interval-driven step size.
qmigrate::AgentOptions agent_options(const LearnerOptions& learner, uint64_t seed,
                                     bool uncertainty_step = false);

// A table of zeros: the start without transfer.
qmigrate::QTable zero_table(const qmigrate::Schema& schema);

struct CommonOptions {
  // Independent seeded runs per variant. Set per experiment.
  size_t runs = 50;
  // Base seed; run r uses run_seed(seed, r). Default: 1.
  uint64_t seed = 1;
  // Worker threads; 0: all cores. Default: 0.
  int threads = 0;
  // Output directory (created). Set per experiment.
  std::filesystem::path out;
  // Where schemas/ and migrations/ are; empty: search (see find_data_dir). Default: empty.
  std::filesystem::path data_dir;
  // Print the summary as JSON on stdout instead of the table. Default: false.
  bool json = false;
  // Progress on stderr when it is a terminal. Default: true.
  bool progress = true;
  // Window of the moving average (plots, episodes-to-90%). Set per experiment.
  size_t window = 50;
  // Skip gnuplot. Default: false.
  bool no_plot = false;
};

// The options of every experiment, in the order of its help: the common options (--runs,
// --seed, --threads, -o, --data-dir, --window, --json, --no-plot, --no-progress), --episodes
// and --source-episodes (the help texts say whose episodes), the experiment's own options
// (what `add_own` adds), then the learner's (--tau-scale, --tau-decay, --tau-floor, --alpha,
// --gamma, --eval-episodes). Each is bound to its field; its default is the field's value now.
void add_experiment_options(CLI::App& app, CommonOptions& common, LearnerOptions& learner,
                            size_t& episodes, const std::string& episodes_help,
                            size_t& source_episodes, const std::string& source_episodes_help,
                            const std::function<void()>& add_own);

// The directory holding schemas/ and migrations/: `given` if not empty, else the first of
// the current directory, the executable's ../.. (a build tree inside the source tree) and
// the installed share directory (qmigrate/install_dirs.h). Throws qmigrate::Error(kNotFound) saying
// where it looked.
std::filesystem::path find_data_dir(const std::filesystem::path& given);

// The options of a transfer as qlab names them on its command line.
struct FusionChoice {
  qmigrate::Fusion fuse = qmigrate::Fusion::kIntersect;
  qmigrate::ConflictPolicy on_conflict = qmigrate::ConflictPolicy::kHull;
  std::string label() const;  // "intersect/hull", "intersect/narrowest", "hull"
};

struct StoredSource {
  std::string table;                    // name in the store
  std::filesystem::path relation_path;  // a relation file (docs/reference.md, "Relations")
};

struct Migration {
  std::string name;  // the table written to the store
  qmigrate::QTable table;
  qmigrate::TransferStats stats;
  double seconds = 0;
};

// Migrates the source tables of `store` to `target` with qmigrate::migrate and stores the
// result in `store` as `name` (replacing it), with the library's lineage.
Migration migrate(qmigrate::Store& store, const qmigrate::Schema& target,
                  const std::vector<StoredSource>& sources,
                  const qmigrate::TransferOptions& options, const std::string& name);

nlohmann::json stats_json(const qmigrate::TransferStats& stats);

// What the summary of an experiment says about one migration.
struct MigrationReport {
  std::string table;   // the table written to the store
  std::string via;     // how it was migrated (crossroad demo: the qmigrate binary or the library)
  std::string fusion;  // FusionChoice::label(); empty when there is one source
  double seconds = 0;
  qmigrate::TransferStats stats;
};
nlohmann::json to_json(const MigrationReport& report);

// Greedy-policy evaluation result.
struct GreedyEval {
  double mean_return = 0;
  double success = 0;  // fraction of episodes that ended by the task, not by truncation
};

// Writes <out>/<stem>.csv, <stem>-reward.png and <stem>-regret.png.
void write_outputs(const CommonOptions& common, const std::string& stem, const std::string& title,
                   const std::vector<VariantResult>& variants, const std::string& reward_label);

// A human-readable table of the summary metrics.
void print_table(const std::vector<VariantResult>& variants, const std::string& indent = "  ");

// Splits "0.1,0.2" into numbers. Throws qmigrate::Error(kInvalid).
std::vector<double> parse_list(const std::string& text, const std::string& what);

}  // namespace qlab
