// compose(): two relations as one (relation/compose.h), component by component.
#include "relation/compose.h"

#include <algorithm>
#include <map>
#include <numeric>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "qmigrate/error.h"
#include "relation/relation_impl.h"
#include "relation/value_sets.h"

namespace qmigrate::detail {
namespace {

struct UnionFind {
  std::vector<size_t> parent;
  explicit UnionFind(size_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  size_t find(size_t x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void unite(size_t a, size_t b) { parent[find(a)] = find(b); }
};

// One rule of the result: the R1 rules and R2 rules of a connected component, ascending.
struct Component {
  std::vector<size_t> first_rules;
  std::vector<size_t> second_rules;
};

std::string joined(const std::vector<std::string>& items, const char* sep) {
  std::string s;
  for (const auto& item : items) s += (s.empty() ? "" : sep) + item;
  return s;
}

[[noreturn]] void too_large(const Relation& first, const Relation& second, const std::string& what,
                            uint64_t limit) {
  throw Error(Error::Kind::kUnsupported,
              "the composition of " + first.origin() + " and " + second.origin() +
                  " is too large: " + what + " (more than " + std::to_string(limit) +
                  "); the relations share intermediate features across many rules, so give a "
                  "direct relation instead of the chain");
}

class Composer {
 public:
  Composer(const Relation& first, const Schema& old, const Schema& mid, const Relation& second,
           const Schema& target, int threads, const ComposeLimits& limits)
      : first_(first),
        second_(second),
        old_(old),
        mid_(mid),
        target_(target),
        limits_(limits),
        v1_(tabulate(first, old, mid, threads)),
        v2_(tabulate(second, mid, target, threads)) {}

  Relation run() {
    auto impl = std::make_unique<Relation::Impl>();
    impl->from_id = old_.id();
    impl->to_id = target_.id();
    impl->origin = first_.origin() + " then " + second_.origin();
    impl->description = "the composition of " + impl->origin;
    for (const Component& c : components()) {
      if (auto rule = rule_of(c, impl->rules.size())) impl->rules.push_back(std::move(*rule));
    }
    return Relation(std::move(impl));
  }

 private:
  // The connected components of the rule graph, ordered by their first R1 rule (then the R2
  // rules that no R1 rule reads, by their first rule).
  std::vector<Component> components() const {
    const size_t n1 = v1_.size(), n2 = v2_.size();
    std::vector<size_t> rule_of_mid(mid_.features().size());
    for (size_t j = 0; j < n2; ++j)
      for (size_t f : v2_[j].old_features) rule_of_mid[f] = j;
    UnionFind uf(n1 + n2);
    for (size_t i = 0; i < n1; ++i)
      for (size_t f : v1_[i].new_features) uf.unite(i, n1 + rule_of_mid[f]);
    std::map<size_t, size_t> index_of_root;
    std::vector<Component> out;
    for (size_t x = 0; x < n1 + n2; ++x) {
      auto [it, inserted] = index_of_root.try_emplace(uf.find(x), out.size());
      if (inserted) out.emplace_back();
      if (x < n1) {
        out[it->second].first_rules.push_back(x);
      } else {
        out[it->second].second_rules.push_back(x - n1);
      }
    }
    return out;
  }

  // The composed set (old pair-index offsets, ascending) of one combination of the component's
  // R2 set ids: the union over its intermediate tuples of the product of its R1 sets.
  std::vector<uint64_t> compose_sets(const Component& c, const std::vector<uint32_t>& ids,
                                     const std::vector<uint64_t>& read_mask_strides) {
    for (size_t j = 0; j < ids.size(); ++j) {
      if (v2_[c.second_rules[j]].sets[ids[j]].empty()) return {};
    }
    if (c.first_rules.empty()) return {0};  // only coverage: no old feature is related here
    // Per R2 rule, its tuples reduced to the intermediate features that R1 rules read
    // (distinct), so that tuples differing only in unread features are enumerated once.
    std::vector<std::vector<uint64_t>> reduced(ids.size());
    for (size_t j = 0; j < ids.size(); ++j) {
      const RuleValueSets& vs = v2_[c.second_rules[j]];
      for (uint64_t offset : vs.sets[ids[j]]) {
        uint64_t kept = 0;
        for (size_t f : vs.old_features) {
          if (read_mask_strides[f] == 0) continue;
          kept += (offset / mid_.pair_stride(f)) % mid_.features()[f].size() * mid_.pair_stride(f);
        }
        reduced[j].push_back(kept);
      }
      std::sort(reduced[j].begin(), reduced[j].end());
      reduced[j].erase(std::unique(reduced[j].begin(), reduced[j].end()), reduced[j].end());
    }
    // The distinct combinations of R1 set ids reached.
    std::set<std::vector<uint32_t>> reached;
    std::vector<size_t> position(ids.size(), 0);
    std::vector<uint32_t> key(c.first_rules.size());
    for (bool done = false; !done;) {
      uint64_t m = 0;
      for (size_t j = 0; j < ids.size(); ++j) m += reduced[j][position[j]];
      for (size_t k = 0; k < c.first_rules.size(); ++k) {
        const RuleValueSets& vs = v1_[c.first_rules[k]];
        uint64_t projection = 0;
        for (size_t n = 0; n < vs.new_features.size(); ++n) {
          const size_t f = vs.new_features[n];
          projection +=
              (m / mid_.pair_stride(f)) % mid_.features()[f].size() * vs.projection_strides[n];
        }
        key[k] = vs.set_of_projection[projection];
      }
      reached.insert(key);
      count_work(1);
      done = true;
      for (size_t j = ids.size(); j-- > 0;) {
        if (++position[j] < reduced[j].size()) {
          done = false;
          break;
        }
        position[j] = 0;
      }
    }
    std::vector<uint64_t> out;
    for (const auto& r : reached) {
      std::vector<uint64_t> product{0};
      for (size_t k = 0; k < r.size() && !product.empty(); ++k) {
        const auto set = v1_[c.first_rules[k]].sets[r[k]];
        count_work(product.size() * set.size());
        std::vector<uint64_t> next;
        next.reserve(product.size() * set.size());
        for (uint64_t base : product)
          for (uint64_t offset : set) next.push_back(base + offset);
        product = std::move(next);
      }
      out.insert(out.end(), product.begin(), product.end());
    }
    std::sort(out.begin(), out.end());
    out.erase(std::unique(out.begin(), out.end()), out.end());
    return out;
  }

  // The component's rule; nullopt for R2 rules that no R1 rule reads and that relate every
  // target pair to some intermediate tuple (they constrain nothing).
  std::optional<Rule> rule_of(const Component& c, size_t index) {
    Rule rule;
    rule.index = index;
    std::vector<std::string> old_names, sources;
    for (size_t i : c.first_rules) {
      const auto& features = v1_[i].old_features;
      rule.old_features.insert(rule.old_features.end(), features.begin(), features.end());
      sources.push_back(first_.origin() + " " + first_.rule_label(i));
    }
    std::sort(rule.old_features.begin(), rule.old_features.end());
    std::vector<uint64_t> read_mask(mid_.features().size(), 0);
    for (size_t i : c.first_rules)
      for (size_t f : v1_[i].new_features) read_mask[f] = 1;
    for (size_t j : c.second_rules) {
      const auto& features = v2_[j].new_features;
      rule.new_features.insert(rule.new_features.end(), features.begin(), features.end());
      sources.push_back(second_.origin() + " " + second_.rule_label(j));
    }
    std::sort(rule.new_features.begin(), rule.new_features.end());
    rule.new_features.erase(std::unique(rule.new_features.begin(), rule.new_features.end()),
                            rule.new_features.end());
    for (size_t f : rule.old_features) {
      rule.old_defs.push_back(old_.features()[f]);
      old_names.push_back(old_.features()[f].name);
    }
    for (size_t f : rule.new_features) rule.new_defs.push_back(target_.features()[f]);
    rule.label =
        "rules[" + std::to_string(index) + "] (old: " +
        (old_names.empty() ? std::string("none, coverage only") : joined(old_names, ", ")) + ")";
    rule.doc = "composed from " + joined(sources, " and ");

    // Every projection onto the target features read, mapped to a composed set through the
    // combination of the component's R2 set ids (projections with equal ids share a set).
    std::vector<uint64_t> sizes;
    uint64_t projections = 1;
    for (const Feature& f : rule.new_defs) {
      sizes.push_back(f.size());
      projections *= f.size();  // at most target.pair_count(): a subset of its features
    }
    std::map<std::vector<uint32_t>, uint32_t> set_of_ids;
    std::vector<std::vector<uint64_t>> sets;
    std::vector<uint32_t> set_of_projection(projections);
    std::vector<uint64_t> digits(target_.features().size(), 0);
    std::vector<uint32_t> ids(c.second_rules.size());
    for (uint64_t p = 0; p < projections; ++p) {
      uint64_t rest = p;
      for (size_t n = sizes.size(); n-- > 0;) {
        digits[rule.new_features[n]] = rest % sizes[n];
        rest /= sizes[n];
      }
      for (size_t j = 0; j < c.second_rules.size(); ++j) {
        const RuleValueSets& vs = v2_[c.second_rules[j]];
        ids[j] = vs.set_of_projection[vs.projection_of(digits.data())];
      }
      auto [it, inserted] = set_of_ids.try_emplace(ids, static_cast<uint32_t>(sets.size()));
      if (inserted) sets.push_back(compose_sets(c, ids, read_mask));
      set_of_projection[p] = it->second;
    }

    // Rows: all, or (when no projection relates to nothing) only those of the projections
    // whose set is not every old tuple, with "otherwise": "any".
    uint64_t tuples = 1;
    for (const Feature& f : rule.old_defs) tuples *= f.size();  // <= old.pair_count()
    bool any_empty = false, all_full = true, any_full = false;
    for (uint32_t id : set_of_projection) {
      any_empty |= sets[id].empty();
      const bool full = sets[id].size() == tuples;
      all_full &= full;
      any_full |= full;
    }
    if (all_full && rule.old_features.empty()) return std::nullopt;
    if (all_full) {
      rule.kind = Relation::RuleKind::kAny;
      rule.new_features.clear();
      rule.new_defs.clear();
      return rule;
    }
    rule.kind = Relation::RuleKind::kTable;
    rule.table_otherwise_any = !any_empty && any_full;
    uint64_t row_count = 0;
    for (uint32_t id : set_of_projection) {
      if (!(rule.table_otherwise_any && sets[id].size() == tuples)) row_count += sets[id].size();
    }
    rows_ += row_count;
    if (rows_ > limits_.max_rows)
      too_large(first_, second_, std::to_string(rows_) + " rows", limits_.max_rows);
    rule.table_rows.reserve(row_count);
    for (uint64_t p = 0; p < projections; ++p) {
      const std::vector<uint64_t>& set = sets[set_of_projection[p]];
      if (rule.table_otherwise_any && set.size() == tuples) continue;
      for (uint64_t offset : set) {
        uint64_t tuple = 0;
        for (size_t n = 0; n < rule.old_features.size(); ++n) {
          const size_t f = rule.old_features[n];
          tuple = tuple * rule.old_defs[n].size() +
                  (offset / old_.pair_stride(f)) % rule.old_defs[n].size();
        }
        rule.table_rows.emplace_back(p, tuple);
      }
    }
    rule.table_lookup = rule.table_rows;  // generated in (projection, tuple) order
    return rule;
  }

  void count_work(uint64_t n) {
    work_ += n;
    if (work_ > limits_.max_work)
      too_large(first_, second_,
                "more than " + std::to_string(limits_.max_work) +
                    " intermediate and old tuples to enumerate",
                limits_.max_work);
  }

  const Relation& first_;
  const Relation& second_;
  const Schema& old_;
  const Schema& mid_;
  const Schema& target_;
  ComposeLimits limits_;
  std::vector<RuleValueSets> v1_;
  std::vector<RuleValueSets> v2_;
  uint64_t rows_ = 0;
  uint64_t work_ = 0;
};

}  // namespace

Relation compose(const Relation& first, const Schema& old, const Schema& mid,
                 const Relation& second, const Schema& target, int threads,
                 const ComposeLimits& limits) {
  if (first.from_id() != old.id() || first.to_id() != mid.id() || second.from_id() != mid.id() ||
      second.to_id() != target.id()) {
    throw Error(Error::Kind::kInvalid, "the chain does not connect: " + first.origin() + " maps " +
                                           first.from_id() + " -> " + first.to_id() + ", then " +
                                           second.origin() + " maps " + second.from_id() + " -> " +
                                           second.to_id());
  }
  return Composer(first, old, mid, second, target, threads, limits).run();
}

}  // namespace qmigrate::detail
