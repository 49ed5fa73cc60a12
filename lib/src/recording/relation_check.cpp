// relation init / test / fit over paired logs (qmigrate/relation_check.h).
//
// Counting is keyed by (projection, old tuple): the mixed-radix index of the new features'
// digits and of the old features' digits. The number of keys is bounded by the schemas'
// domains, so memory does not grow with the length of the log.
#include "qmigrate/relation_check.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <numeric>
#include <set>
#include <unordered_map>

#include "qmigrate/error.h"
#include "qmigrate/paired_log.h"

namespace qmigrate {
namespace {

using ordered_json = nlohmann::ordered_json;

[[noreturn]] void invalid(const std::string& message) {
  throw Error(Error::Kind::kInvalid, message);
}

bool same_domain(const Feature& a, const Feature& b) {
  if (a.type != b.type) return false;
  if (a.type == FeatureType::kInt) return a.min == b.min && a.max == b.max;
  return a.values == b.values;
}

// Mixed-radix index of the digits of `features` (first most significant).
uint64_t index_of(const std::vector<size_t>& features, const std::vector<Feature>& defs,
                  const std::vector<uint64_t>& digits) {
  uint64_t out = 0;
  for (size_t f : features) out = out * defs[f].size() + digits[f];
  return out;
}

uint64_t domain_size(const std::vector<size_t>& features, const std::vector<Feature>& defs) {
  uint64_t out = 1;
  for (size_t f : features) out *= defs[f].size();
  return out;
}

std::vector<uint64_t> digits_of(uint64_t index, const std::vector<size_t>& features,
                                const std::vector<Feature>& defs) {
  std::vector<uint64_t> out(features.size());
  for (size_t i = features.size(); i-- > 0;) {
    out[i] = index % defs[features[i]].size();
    index /= defs[features[i]].size();
  }
  return out;
}

std::string values_text(uint64_t index, const std::vector<size_t>& features,
                        const std::vector<Feature>& defs) {
  const std::vector<uint64_t> d = digits_of(index, features, defs);
  std::string out;
  for (size_t i = 0; i < features.size(); ++i) {
    if (i) out += ", ";
    out += defs[features[i]].name + "=" + defs[features[i]].value_text(d[i]);
  }
  return out;
}

bool all_observed(const std::vector<size_t>& features, const std::vector<uint8_t>& observed) {
  return std::all_of(features.begin(), features.end(), [&](size_t f) { return observed[f] != 0; });
}

struct PairKey {
  uint64_t projection;
  uint64_t old_tuple;
  bool operator==(const PairKey&) const = default;
  bool operator<(const PairKey& o) const {
    return projection != o.projection ? projection < o.projection : old_tuple < o.old_tuple;
  }
};
struct PairKeyHash {
  size_t operator()(const PairKey& k) const {
    uint64_t x = k.projection * 0x9e3779b97f4a7c15ULL ^ (k.old_tuple + 0x632be59bd9b4e019ULL);
    x ^= x >> 31;
    x *= 0xbf58476d1ce4e5b9ULL;
    return size_t(x ^ (x >> 29));
  }
};

}  // namespace

std::string relation_scaffold(const Schema& from, const Schema& to) {
  ordered_json doc;
  doc["from"] = from.id();
  doc["to"] = to.id();
  doc["description"] = "scaffold from " + from.id() + " to " + to.id() +
                       ": replace each placeholder 'any' by what you know";
  doc["rules"] = ordered_json::array();
  for (const Feature& f : from.features()) {
    ordered_json rule;
    rule["old"] = f.name;
    auto g = to.find(f.name);
    if (g && same_domain(f, to.features()[*g])) {
      rule["same"] = f.name;
    } else {
      rule["any"] = true;
      rule["doc"] =
          "placeholder: nothing is known yet about how " + f.name + " relates to " + to.id();
    }
    doc["rules"].push_back(rule);
  }
  return doc.dump(2) + "\n";
}

RelationTestReport test_relation(const Relation& relation, const Schema& from, const Schema& to,
                                 const std::filesystem::path& log,
                                 const RelationTestOptions& options) {
  if (!(options.max_violations >= 0.0 && options.max_violations <= 1.0)) {
    invalid("--max-violations: expected a fraction between 0 and 1");
  }
  PairedLogReader reader(log, from, to);
  const size_t n = relation.rule_count();
  struct Combination {
    uint64_t count = 0;
    uint64_t first_line = 0;
    std::string error;
  };
  struct RuleState {
    std::vector<size_t> olds, news;
    bool testable = false;
    // (projection, old tuple) -> accepted? (a log repeats combinations; accepts() is the cost)
    std::unordered_map<PairKey, std::pair<bool, std::string>, PairKeyHash> verdicts;
    std::unordered_map<PairKey, Combination, PairKeyHash> violations;
  };
  std::vector<RuleState> state(n);
  RelationTestReport report;
  report.log = log.string();
  report.max_violations = options.max_violations;
  report.rules.resize(n);
  for (size_t r = 0; r < n; ++r) {
    state[r].olds = relation.rule_old_features(r);
    state[r].news = relation.rule_new_features(r);
    state[r].testable = all_observed(state[r].olds, reader.old_logged()) &&
                        all_observed(state[r].news, reader.new_logged());
    report.rules[r].label = relation.rule_label(r);
  }
  PairedLogRow row;
  while (reader.next(row)) {
    ++report.rows;
    for (size_t r = 0; r < n; ++r) {
      RuleState& s = state[r];
      if (!s.testable || !all_observed(s.olds, row.old_observed) ||
          !all_observed(s.news, row.new_observed)) {
        continue;
      }
      ++report.rules[r].rows_checked;
      const PairKey key{index_of(s.news, to.features(), row.new_digits),
                        index_of(s.olds, from.features(), row.old_digits)};
      auto it = s.verdicts.find(key);
      if (it == s.verdicts.end()) {
        std::pair<bool, std::string> verdict{true, ""};
        try {
          verdict.first = relation.accepts(r, row.new_digits, row.old_digits);
        } catch (const Error& e) {
          if (e.kind() != Error::Kind::kEvaluation) throw;
          verdict = {false, e.what()};  // a failing "where" counts as a violation
        }
        it = s.verdicts.emplace(key, std::move(verdict)).first;
      }
      if (it->second.first) continue;
      ++report.rules[r].rows_violating;
      Combination& c = s.violations[key];
      if (c.count++ == 0) {
        c.first_line = row.line;
        c.error = it->second.second;
      }
    }
  }
  for (size_t r = 0; r < n; ++r) {
    RuleTestResult& out = report.rules[r];
    std::vector<std::pair<PairKey, Combination>> all(state[r].violations.begin(),
                                                     state[r].violations.end());
    std::sort(all.begin(), all.end(), [](const auto& a, const auto& b) {
      return a.second.count != b.second.count ? a.second.count > b.second.count
                                              : a.second.first_line < b.second.first_line;
    });
    if (all.size() > options.max_combinations) all.resize(options.max_combinations);
    for (const auto& [key, c] : all) {
      out.combinations.push_back({values_text(key.projection, state[r].news, to.features()),
                                  values_text(key.old_tuple, state[r].olds, from.features()),
                                  c.count, c.first_line, c.error});
    }
    if (out.tested() &&
        double(out.rows_violating) > options.max_violations * double(out.rows_checked)) {
      report.passed = false;
    }
  }
  return report;
}

// ---- fit ----

namespace {

constexpr uint32_t kNoSlot = ~uint32_t{0};
// Projection domains up to this size get a direct projection -> slot table (4 bytes each);
// larger ones a hash map (a pair of very wide features, which the log can only cover sparsely).
constexpr uint64_t kMaxSlotTable = uint64_t{1} << 24;

// Counts of (projection, old tuple) for one candidate set of new features: each projection
// seen gets a slot of `old_tuples` counters (first-seen order), found through a direct table,
// so a row costs an array lookup and an increment. Memory: the slot table plus one counter per
// old tuple per projection seen, bounded by the domains, whatever the length of the log.
class JointCounts {
 public:
  JointCounts(uint64_t projections, uint64_t old_tuples, bool holdout)
      : old_tuples_(old_tuples), holdout_(holdout) {
    if (projections <= kMaxSlotTable) table_.assign(projections, kNoSlot);
  }

  void add(uint64_t projection, uint64_t old_tuple, bool held) {
    uint32_t& slot =
        table_.empty() ? map_.try_emplace(projection, kNoSlot).first->second : table_[projection];
    if (slot == kNoSlot) {
      if (projection_of_.size() >= kNoSlot - 1) {
        throw Error(Error::Kind::kUnsupported, "relation fit: too many distinct combinations");
      }
      slot = uint32_t(projection_of_.size());
      projection_of_.push_back(projection);
      fit_.resize(fit_.size() + old_tuples_, 0);
      if (holdout_) held_.resize(held_.size() + old_tuples_, 0);
    }
    ++(held ? held_ : fit_)[slot * old_tuples_ + old_tuple];
    ++(held ? held_rows : fit_rows);
  }

  // Visits every projection seen (on any row), ascending, with its fitting and held-out
  // counters per old tuple (`held` is null without a holdout).
  template <class Visit>
  void for_each(Visit&& visit) const {
    std::vector<std::pair<uint64_t, uint32_t>> order(projection_of_.size());
    for (size_t k = 0; k < order.size(); ++k) order[k] = {projection_of_[k], uint32_t(k)};
    std::sort(order.begin(), order.end());
    for (const auto& [projection, slot] : order) {
      visit(projection, fit_.data() + size_t(slot) * old_tuples_,
            holdout_ ? held_.data() + size_t(slot) * old_tuples_ : nullptr);
    }
  }

  uint64_t old_tuples() const { return old_tuples_; }
  uint64_t fit_rows = 0, held_rows = 0;

 private:
  uint64_t old_tuples_;
  bool holdout_;
  std::vector<uint32_t> table_;
  std::unordered_map<uint64_t, uint32_t> map_;  // only for domains above kMaxSlotTable
  std::vector<uint64_t> projection_of_;
  std::vector<uint64_t> fit_, held_;
};

// What the first pass keeps of a wide automatic candidate: its rows and the projections it
// sees on fitting rows (one bit each), which give its exact BIC penalty and so a lower bound
// of its score (the entropy term is >= 0).
struct SeenOnly {
  explicit SeenOnly(uint64_t projections)
      : bits(projections <= kMaxSlotTable ? (projections + 63) / 64 : 0, 0) {}
  void add(uint64_t projection, bool held) {
    if (held) {
      ++held_rows;
      return;
    }
    ++fit_rows;
    if (bits.empty()) return;
    uint64_t& word = bits[projection / 64];
    const uint64_t bit = uint64_t{1} << (projection % 64);
    seen += (word & bit) == 0;
    word |= bit;
  }
  std::vector<uint64_t> bits;  // empty above kMaxSlotTable: then 1 is the bound
  uint64_t seen = 0, fit_rows = 0, held_rows = 0;
};

// A rule to learn: old features (in the order they will be listed) and the candidate sets of
// new features (one for --fit; the empty set, singles and pairs for an automatic choice).
struct FitTask {
  std::vector<size_t> olds;
  std::vector<std::vector<size_t>> candidates;
  bool automatic = false;
  uint64_t old_tuples = 1;
  // Per candidate: its counts (null while it is only bounded, or once pruned), and its
  // first-pass bound (wide automatic candidates).
  std::vector<std::unique_ptr<JointCounts>> counts;
  std::vector<std::unique_ptr<SeenOnly>> bounds;
  std::vector<uint8_t> active;  // counted (or bounded) in the current pass
};

uint64_t splitmix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// What a candidate's fitting counts say: H(old | new) in bits, and the projections seen.
struct CountSummary {
  double entropy = 0.0;
  uint64_t seen = 0;
};

CountSummary summarize(const JointCounts& counts) {
  CountSummary out;
  if (counts.fit_rows == 0) return out;
  const uint64_t k = counts.old_tuples();
  double h = 0.0;
  counts.for_each([&](uint64_t, const uint64_t* fit, const uint64_t*) {
    uint64_t marginal = 0;
    for (uint64_t o = 0; o < k; ++o) marginal += fit[o];
    if (marginal == 0) return;  // seen on held-out rows only
    ++out.seen;
    for (uint64_t o = 0; o < k; ++o) {
      if (fit[o]) h -= double(fit[o]) * std::log2(double(fit[o]) / double(marginal));
    }
  });
  out.entropy = h / double(counts.fit_rows);
  return out;
}

// H(old) in bits on a candidate's fitting rows.
double old_entropy(const JointCounts& counts) {
  if (counts.fit_rows == 0) return 0.0;
  std::vector<uint64_t> marginal(counts.old_tuples(), 0);
  counts.for_each([&](uint64_t, const uint64_t* fit, const uint64_t*) {
    for (uint64_t o = 0; o < marginal.size(); ++o) marginal[o] += fit[o];
  });
  double h = 0.0;
  for (uint64_t c : marginal) {
    if (c) h -= double(c) * std::log2(double(c) / double(counts.fit_rows));
  }
  return h / double(counts.fit_rows);
}

// Bayesian information criterion (bits): n * H(old | S) plus half a log2(n) per free parameter
// (seen combinations of S times old values - 1).
double bic(double rows, double entropy, uint64_t seen, double old_domain_bits) {
  const double params = double(seen) * (std::exp2(old_domain_bits) - 1);
  return rows * entropy + 0.5 * params * std::log2(rows);
}

std::vector<size_t> feature_indices(const std::vector<std::string>& names, const Schema& schema,
                                    const std::string& what) {
  std::vector<size_t> out;
  for (const std::string& name : names) {
    auto f = schema.find(name);
    if (!f) invalid(what + ": '" + name + "' is not a feature of " + schema.id());
    if (std::find(out.begin(), out.end(), *f) != out.end()) {
      invalid(what + ": '" + name + "' is listed twice");
    }
    out.push_back(*f);
  }
  return out;
}

ordered_json cell(const Feature& f, uint64_t digit) {
  if (f.type == FeatureType::kInt) return f.value_of(digit);
  return f.values[digit];
}

std::string fmt_fraction(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", x);
  return buf;
}

// One pass over the log: every task's counted candidates get the row (and, in the first pass,
// the bounded ones their rows and projections). Returns the rows read.
uint64_t count_pass(PairedLogReader& reader, std::vector<FitTask>& tasks,
                    const std::vector<Feature>& src, const std::vector<Feature>& dst,
                    uint64_t holdout_threshold) {
  uint64_t rows = 0;
  PairedLogRow row;
  while (reader.next(row)) {
    ++rows;
    const bool held = holdout_threshold > 0 && splitmix64(row.line) < holdout_threshold;
    for (FitTask& t : tasks) {
      if (!all_observed(t.olds, row.old_observed)) continue;
      const uint64_t old_tuple = index_of(t.olds, src, row.old_digits);
      for (size_t c = 0; c < t.candidates.size(); ++c) {
        if (!t.active[c] || !all_observed(t.candidates[c], row.new_observed)) continue;
        JointCounts* counts = t.counts[c].get();
        SeenOnly* bound = t.bounds[c].get();
        const uint64_t projection = index_of(t.candidates[c], dst, row.new_digits);
        if (counts) {
          counts->add(projection, old_tuple, held);
        } else {
          bound->add(projection, held);
        }
      }
    }
  }
  return rows;
}

}  // namespace

RelationFitResult fit_relation(const Schema& from, const Schema& to,
                               const std::filesystem::path& log,
                               const std::optional<std::string>& base_json,
                               const std::string& base_origin, const RelationFitOptions& options) {
  if (!(options.holdout >= 0.0 && options.holdout < 1.0)) {
    invalid("--holdout: expected a fraction at least 0 and below 1");
  }
  if (options.min_count < 1) invalid("--min-count: expected a count of at least 1");
  const std::string base_text = base_json ? *base_json : relation_scaffold(from, to);
  const Relation base = Relation::from_json(base_text, base_origin, from, to);
  PairedLogReader reader(log, from, to);
  const auto& src = from.features();
  const auto& dst = to.features();

  // Which base rules are kept, and what is learned.
  std::vector<bool> keep_rule(base.rule_count(), true);
  std::vector<FitTask> tasks;
  std::vector<size_t> kept_any_features;  // old features of dissolved "any" rules left "any"
  std::vector<size_t> rule_of(src.size());
  for (size_t r = 0; r < base.rule_count(); ++r) {
    for (size_t f : base.rule_old_features(r)) rule_of[f] = r;
  }
  if (!options.fits.empty()) {
    std::vector<bool> taken(src.size(), false);
    for (const FitRequest& fit : options.fits) {
      const std::string what = "--fit " + [&] {
        std::string s;
        for (size_t i = 0; i < fit.old_features.size(); ++i)
          s += (i ? "," : "") + fit.old_features[i];
        s += ":";
        for (size_t i = 0; i < fit.new_features.size(); ++i)
          s += (i ? "," : "") + fit.new_features[i];
        return s;
      }();
      FitTask task;
      task.olds = feature_indices(fit.old_features, from, what);
      task.candidates = {feature_indices(fit.new_features, to, what)};
      for (size_t f : task.olds) {
        if (taken[f]) invalid(what + ": old feature '" + src[f].name + "' is fitted twice");
        taken[f] = true;
        for (size_t g : base.rule_old_features(rule_of[f])) {
          if (std::find(task.olds.begin(), task.olds.end(), g) == task.olds.end()) {
            invalid(what + ": old feature '" + src[f].name + "' shares " +
                    base.rule_label(rule_of[f]) + " with '" + src[g].name +
                    "'; list it in the same --fit");
          }
        }
        keep_rule[rule_of[f]] = false;
      }
      tasks.push_back(std::move(task));
    }
  } else {
    std::vector<size_t> logged_new;
    for (size_t g = 0; g < dst.size(); ++g) {
      if (reader.new_logged()[g]) logged_new.push_back(g);
    }
    std::vector<std::vector<size_t>> candidates{{}};
    for (size_t i = 0; i < logged_new.size(); ++i) {
      if (options.max_auto_features >= 1) candidates.push_back({logged_new[i]});
    }
    for (size_t i = 0; i < logged_new.size(); ++i) {
      for (size_t j = i + 1; j < logged_new.size(); ++j) {
        if (options.max_auto_features >= 2) candidates.push_back({logged_new[i], logged_new[j]});
      }
    }
    for (size_t r = 0; r < base.rule_count(); ++r) {
      if (base.rule_kind(r) != Relation::RuleKind::kAny) continue;
      keep_rule[r] = false;
      for (size_t f : base.rule_old_features(r)) {
        if (!reader.old_logged()[f]) {
          kept_any_features.push_back(f);
          continue;
        }
        FitTask task;
        task.olds = {f};
        task.candidates = candidates;
        task.automatic = true;
        tasks.push_back(std::move(task));
      }
    }
  }
  const bool holdout = options.holdout > 0;
  for (FitTask& t : tasks) {
    t.old_tuples = domain_size(t.olds, src);
    t.counts.resize(t.candidates.size());
    t.bounds.resize(t.candidates.size());
    t.active.assign(t.candidates.size(), 1);
    for (size_t c = 0; c < t.candidates.size(); ++c) {
      const uint64_t projections = domain_size(t.candidates[c], dst);
      if (t.automatic && projections > std::max<uint64_t>(1, options.first_pass_domain)) {
        t.bounds[c] = std::make_unique<SeenOnly>(projections);
      } else {
        t.counts[c] = std::make_unique<JointCounts>(projections, t.old_tuples, holdout);
      }
    }
  }

  // The first pass: counts of the narrow candidates and of every explicit fit; rows and seen
  // projections of the wide ones.
  RelationFitResult result;
  const uint64_t holdout_threshold =
      holdout ? uint64_t(options.holdout * 18446744073709551616.0) : 0;
  result.rows = count_pass(reader, tasks, src, dst, holdout_threshold);

  // A wide candidate is counted in a second pass only when its lower bound (the exact penalty
  // of its seen projections) leaves it a chance among the five best of its task, the ones
  // reported; the others cannot be chosen or listed.
  bool second_pass = false;
  for (FitTask& t : tasks) {
    std::fill(t.active.begin(), t.active.end(), 0);
    if (!t.automatic) continue;
    const double old_domain_bits = std::log2(double(t.old_tuples));
    std::vector<double> exact;
    for (size_t c = 0; c < t.candidates.size(); ++c) {
      if (!t.counts[c] || t.counts[c]->fit_rows == 0) continue;
      const CountSummary cs = summarize(*t.counts[c]);
      exact.push_back(bic(double(t.counts[c]->fit_rows), cs.entropy, cs.seen, old_domain_bits));
    }
    std::sort(exact.begin(), exact.end());
    const double fifth = exact.size() >= 5 ? exact[4] : std::numeric_limits<double>::infinity();
    for (size_t c = 0; c < t.candidates.size(); ++c) {
      SeenOnly* bound = t.bounds[c].get();
      if (!bound) continue;
      const double lower = bound->fit_rows == 0
                               ? std::numeric_limits<double>::infinity()
                               : bic(double(bound->fit_rows), 0.0,
                                     bound->bits.empty() ? 1 : bound->seen, old_domain_bits);
      // A margin above the reference's 1e-9 tie tolerance, so rounding cannot prune a tie.
      if (bound->fit_rows > 0 && lower <= fifth + 1e-6 * (1.0 + std::abs(fifth))) {
        t.counts[c] =
            std::make_unique<JointCounts>(domain_size(t.candidates[c], dst), t.old_tuples, holdout);
        t.active[c] = 1;
        second_pass = true;
      }
      t.bounds[c].reset();
    }
  }
  if (second_pass) {
    PairedLogReader again(log, from, to);
    count_pass(again, tasks, src, dst, holdout_threshold);
  }

  // Choose, tabulate and report each task.
  std::vector<ordered_json> fitted_rules;
  std::vector<std::string> rows_texts;
  for (FitTask& t : tasks) {
    size_t chosen = 0;
    FittedRule out;
    for (size_t f : t.olds) out.old_features.push_back(src[f].name);
    out.automatic = t.automatic;
    const double old_domain_bits = std::log2(double(t.old_tuples));
    std::vector<CountSummary> summaries(t.candidates.size());
    for (size_t c = 0; c < t.candidates.size(); ++c) {
      if (t.counts[c]) summaries[c] = summarize(*t.counts[c]);
    }
    if (t.automatic) {
      // "any" costs n * log2 |old|. Ties go to the smaller set, then to the earlier features.
      std::vector<std::pair<double, size_t>> scored;
      for (size_t c = 0; c < t.candidates.size(); ++c) {
        if (!t.counts[c] || t.counts[c]->fit_rows == 0) continue;
        scored.emplace_back(bic(double(t.counts[c]->fit_rows), summaries[c].entropy,
                                summaries[c].seen, old_domain_bits),
                            c);
      }
      std::stable_sort(scored.begin(), scored.end(),
                       [](const auto& a, const auto& b) { return a.first < b.first - 1e-9; });
      const double any_cost = double(t.counts[0]->fit_rows) * old_domain_bits;
      if (scored.empty() || scored.front().first >= any_cost) {
        kept_any_features.push_back(t.olds[0]);
        continue;
      }
      chosen = scored.front().second;
      for (size_t k = 0; k < scored.size() && k < 5; ++k) {
        const size_t c = scored[k].second;
        std::string names = t.candidates[c].empty() ? "(none)" : "";
        for (size_t i = 0; i < t.candidates[c].size(); ++i)
          names += (i ? "," : "") + dst[t.candidates[c][i]].name;
        char buf[96];
        std::snprintf(buf, sizeof buf, ": H(old | new) = %.3f bits", summaries[c].entropy);
        out.candidates.push_back(names + buf);
      }
    }
    const JointCounts& counts = *t.counts[chosen];
    const std::vector<size_t>& news = t.candidates[chosen];
    for (size_t g : news) out.new_features.push_back(dst[g].name);
    out.rows_used = counts.fit_rows;
    out.entropy_after = summaries[chosen].entropy;
    out.entropy_before = old_entropy(counts);
    // The rows (projection, old tuple) seen at least min_count times, sorted; the projections
    // they cover; held-out rows of a covered projection outside the rows are violations.
    std::vector<std::pair<uint64_t, uint64_t>> rows;
    uint64_t covered = 0, violations = 0;
    counts.for_each([&](uint64_t projection, const uint64_t* fit, const uint64_t* held) {
      const size_t before = rows.size();
      for (uint64_t o = 0; o < t.old_tuples; ++o) {
        if (fit[o] >= options.min_count) rows.emplace_back(projection, o);
      }
      if (rows.size() == before) return;
      ++covered;
      if (held) {
        for (uint64_t o = 0; o < t.old_tuples; ++o) {
          if (fit[o] < options.min_count) violations += held[o];
        }
      }
    });
    out.combinations = rows.size();
    out.domain_coverage = double(covered) / double(domain_size(news, dst));
    if (holdout) {
      out.holdout_rows = counts.held_rows;
      out.holdout_violations = violations;
    }
    ordered_json rule;
    ordered_json old_names = ordered_json::array();
    for (size_t f : t.olds) old_names.push_back(src[f].name);
    rule["old"] = t.olds.size() == 1 ? ordered_json(src[t.olds[0]].name) : old_names;
    char doc[160];
    std::snprintf(
        doc, sizeof doc,
        "fitted from %llu log rows: %llu combinations, %.1f%% of the new features' domain",
        (unsigned long long)out.rows_used, (unsigned long long)out.combinations,
        100.0 * out.domain_coverage);
    rule["doc"] = doc;
    ordered_json table;
    table["new"] = ordered_json::array();
    for (size_t g : news) table["new"].push_back(dst[g].name);
    // Rows one per line (a placeholder now, spliced into the pretty-printed text below).
    std::string rows_text = "[";
    for (size_t k = 0; k < rows.size(); ++k) {
      ordered_json cells = ordered_json::array();
      const auto nd = digits_of(rows[k].first, news, dst);
      for (size_t i = 0; i < news.size(); ++i) cells.push_back(cell(dst[news[i]], nd[i]));
      const auto od = digits_of(rows[k].second, t.olds, src);
      for (size_t i = 0; i < t.olds.size(); ++i) cells.push_back(cell(src[t.olds[i]], od[i]));
      rows_text += (k ? ",\n          " : "\n          ") + cells.dump();
    }
    rows_text += rows.empty() ? "]" : "\n        ]";
    table["rows"] = "@rows" + std::to_string(rows_texts.size()) + "@";
    rows_texts.push_back(std::move(rows_text));
    table["otherwise"] = "any";
    rule["table"] = table;
    fitted_rules.push_back(rule);
    result.rules.push_back(std::move(out));
  }

  // The relation: kept base rules in order, the features left "any", then the fitted rules.
  const ordered_json base_doc = ordered_json::parse(base_text);  // keeps the base's key order
  ordered_json doc;
  doc["from"] = from.id();
  doc["to"] = to.id();
  std::string description = "fitted from " + log.filename().string() + " (" +
                            std::to_string(result.rows) + " rows; --min-count " +
                            std::to_string(options.min_count);
  if (options.holdout > 0) description += ", --holdout " + fmt_fraction(options.holdout);
  for (const FitRequest& fit : options.fits) {
    description += ", --fit ";
    for (size_t i = 0; i < fit.old_features.size(); ++i)
      description += (i ? "," : "") + fit.old_features[i];
    description += ":";
    for (size_t i = 0; i < fit.new_features.size(); ++i)
      description += (i ? "," : "") + fit.new_features[i];
  }
  description += base_json ? "; base " + base_origin + ")" : "; base: the scaffold)";
  doc["description"] = description;
  doc["rules"] = ordered_json::array();
  for (size_t r = 0; r < base.rule_count(); ++r) {
    if (keep_rule[r]) doc["rules"].push_back(base_doc["rules"][r]);
  }
  std::sort(kept_any_features.begin(), kept_any_features.end());
  for (size_t f : kept_any_features) {
    result.kept_any.push_back(src[f].name);
    doc["rules"].push_back({{"old", src[f].name},
                            {"any", true},
                            {"doc", "not determined by the log better than 'any'"}});
  }
  for (ordered_json& rule : fitted_rules) doc["rules"].push_back(std::move(rule));
  result.relation_json = doc.dump(2) + "\n";
  for (size_t k = 0; k < rows_texts.size(); ++k) {
    const std::string placeholder = "\"@rows" + std::to_string(k) + "@\"";
    const size_t at = result.relation_json.rfind(placeholder);  // fitted rules come last
    result.relation_json.replace(at, placeholder.size(), rows_texts[k]);
  }
  Relation::from_json(result.relation_json, "the fitted relation", from, to);  // valid as written
  return result;
}

}  // namespace qmigrate
