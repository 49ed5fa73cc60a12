// The automatic and explicit relation fit as first written (hash maps of (projection, old
// tuple) counts for every candidate, one pass): the reference that the counting fit of
// lib/src/recording/relation_check.cpp must equal (fit_property_test.cpp).
#include "fit_reference.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <numeric>
#include <set>
#include <unordered_map>

#include "qmigrate/error.h"
#include "qmigrate/paired_log.h"

namespace qmigrate::reference {
namespace {

using ordered_json = nlohmann::ordered_json;

[[noreturn]] void invalid(const std::string& message) {
  throw Error(Error::Kind::kInvalid, message);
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

// ---- fit ----

namespace {

// A rule to learn: old features (in the order they will be listed) and the candidate sets of
// new features (one for --fit; the empty set, singles and pairs for an automatic choice).
struct FitTask {
  std::vector<size_t> olds;
  std::vector<std::vector<size_t>> candidates;
  bool automatic = false;
  // Per candidate: counts of (projection, old tuple) on fitting and held-out rows.
  std::vector<std::unordered_map<PairKey, uint64_t, PairKeyHash>> fit_counts, held_counts;
  std::vector<uint64_t> fit_rows, held_rows;
};

uint64_t splitmix64(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// H(old | new) in bits from joint counts.
double conditional_entropy(const std::unordered_map<PairKey, uint64_t, PairKeyHash>& counts,
                           uint64_t rows) {
  if (rows == 0) return 0.0;
  std::unordered_map<uint64_t, uint64_t> marginal;
  for (const auto& [key, c] : counts) marginal[key.projection] += c;
  double h = 0.0;
  for (const auto& [key, c] : counts) {
    h -= double(c) * std::log2(double(c) / double(marginal[key.projection]));
  }
  return h / double(rows);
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

}  // namespace

RelationFitResult reference_fit_relation(const Schema& from, const Schema& to,
                                         const std::filesystem::path& log,
                                         const std::optional<std::string>& base_json,
                                         const std::string& base_origin,
                                         const RelationFitOptions& options) {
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
  for (FitTask& t : tasks) {
    t.fit_counts.resize(t.candidates.size());
    t.held_counts.resize(t.candidates.size());
    t.fit_rows.assign(t.candidates.size(), 0);
    t.held_rows.assign(t.candidates.size(), 0);
  }

  // One pass over the log.
  RelationFitResult result;
  const uint64_t holdout_threshold =
      options.holdout > 0 ? uint64_t(options.holdout * 18446744073709551616.0) : 0;
  PairedLogRow row;
  while (reader.next(row)) {
    ++result.rows;
    const bool held = options.holdout > 0 && splitmix64(row.line) < holdout_threshold;
    for (FitTask& t : tasks) {
      if (!all_observed(t.olds, row.old_observed)) continue;
      const uint64_t old_tuple = index_of(t.olds, src, row.old_digits);
      for (size_t c = 0; c < t.candidates.size(); ++c) {
        if (!all_observed(t.candidates[c], row.new_observed)) continue;
        const PairKey key{index_of(t.candidates[c], dst, row.new_digits), old_tuple};
        ++(held ? t.held_counts : t.fit_counts)[c][key];
        ++(held ? t.held_rows : t.fit_rows)[c];
      }
    }
  }

  // Choose, tabulate and report each task.
  std::vector<ordered_json> fitted_rules;
  std::vector<std::string> rows_texts;
  for (FitTask& t : tasks) {
    size_t chosen = 0;
    FittedRule out;
    for (size_t f : t.olds) out.old_features.push_back(src[f].name);
    out.automatic = t.automatic;
    const double old_domain_bits = std::log2(double(domain_size(t.olds, src)));
    if (t.automatic) {
      // Bayesian information criterion (bits): n * H(old | S) plus half a log2(n) per free
      // parameter (seen combinations of S times old values - 1); "any" costs n * log2 |old|.
      // Ties go to the smaller set, then to the earlier features.
      std::vector<std::pair<double, size_t>> scored;
      for (size_t c = 0; c < t.candidates.size(); ++c) {
        const double rows = double(t.fit_rows[c]);
        if (rows == 0) continue;
        std::set<uint64_t> seen;
        for (const auto& [key, count] : t.fit_counts[c]) seen.insert(key.projection);
        const double params = double(seen.size()) * (std::exp2(old_domain_bits) - 1);
        scored.emplace_back(rows * conditional_entropy(t.fit_counts[c], t.fit_rows[c]) +
                                0.5 * params * std::log2(rows),
                            c);
      }
      std::stable_sort(scored.begin(), scored.end(),
                       [](const auto& a, const auto& b) { return a.first < b.first - 1e-9; });
      const double any_cost = double(t.fit_rows[0]) * old_domain_bits;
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
        std::snprintf(buf, sizeof buf, ": H(old | new) = %.3f bits",
                      conditional_entropy(t.fit_counts[c], t.fit_rows[c]));
        out.candidates.push_back(names + buf);
      }
    }
    const std::vector<size_t>& news = t.candidates[chosen];
    for (size_t g : news) out.new_features.push_back(dst[g].name);
    out.rows_used = t.fit_rows[chosen];
    out.entropy_after = conditional_entropy(t.fit_counts[chosen], t.fit_rows[chosen]);
    {
      std::unordered_map<PairKey, uint64_t, PairKeyHash> marginal_old;
      for (const auto& [key, c] : t.fit_counts[chosen]) marginal_old[{0, key.old_tuple}] += c;
      out.entropy_before = conditional_entropy(marginal_old, t.fit_rows[chosen]);
    }
    std::vector<PairKey> rows;
    for (const auto& [key, c] : t.fit_counts[chosen]) {
      if (c >= options.min_count) rows.push_back(key);
    }
    std::sort(rows.begin(), rows.end());
    out.combinations = rows.size();
    std::set<uint64_t> covered;
    for (const PairKey& k : rows) covered.insert(k.projection);
    out.domain_coverage = double(covered.size()) / double(domain_size(news, dst));
    if (options.holdout > 0) {
      uint64_t violations = 0;
      for (const auto& [key, c] : t.held_counts[chosen]) {
        if (covered.count(key.projection) && !std::binary_search(rows.begin(), rows.end(), key)) {
          violations += c;
        }
      }
      out.holdout_rows = t.held_rows[chosen];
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
      const auto nd = digits_of(rows[k].projection, news, dst);
      for (size_t i = 0; i < news.size(); ++i) cells.push_back(cell(dst[news[i]], nd[i]));
      const auto od = digits_of(rows[k].old_tuple, t.olds, src);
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

}  // namespace qmigrate::reference
