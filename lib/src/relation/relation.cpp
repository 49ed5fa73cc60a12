// Loading and checking relation files (docs/reference.md) and the per-rule definition (accepts).
#include <algorithm>
#include <cassert>
#include <map>
#include <nlohmann/json.hpp>
#include <numeric>
#include <set>

#include "common/input_file.h"
#include "common/json_parse.h"
#include "common/names.h"
#include "qmigrate/error.h"
#include "qmigrate/relation.h"
#include "relation/equality_join.h"
#include "relation/predicate_solver.h"
#include "relation/relation_impl.h"
#include "relation/table_rule.h"
#include "relation/value_sets.h"

namespace qmigrate {

using nlohmann::json;

namespace {

[[noreturn]] void invalid(const std::string& origin, const std::string& message) {
  throw Error(Error::Kind::kInvalid, origin + ": " + message);
}

std::string read_text(const std::filesystem::path& path) {
  return detail::read_regular_file(path, "relation file", detail::kMaxJsonFileBytes);
}

// Duplicate keys, nesting deeper than a limit and nlohmann's own messages are handled there.
json parse_json(std::string_view text, const std::string& origin) {
  return detail::parse_json(text, origin);
}

std::string shown(const std::string& text) { return detail::quoted_name(text); }

std::string header_id(const json& doc, const char* key, const std::string& origin) {
  auto it = doc.find(key);
  if (it == doc.end()) invalid(origin, std::string("$: missing key \"") + key + "\"");
  if (!it->is_string()) {
    invalid(origin, std::string("$.") + key + ": expected a string \"name@version\"");
  }
  std::string id = it->get<std::string>();
  if (!detail::parse_schema_id(id)) {
    invalid(origin, std::string("$.") + key +
                        ": expected \"name@version\" (like crossroad@1), got \"" + shown(id) +
                        "\"");
  }
  return id;
}

std::string header_description(const json& doc, const std::string& origin) {
  auto it = doc.find("description");
  if (it == doc.end()) return "";
  if (!it->is_string()) invalid(origin, "$.description: expected a string");
  return it->get<std::string>();
}

std::string join_names(const std::vector<std::string>& names) {
  std::string out;
  for (size_t i = 0; i < names.size(); ++i) {
    if (i) out += ", ";
    out += names[i];
  }
  return out;
}

std::string value_list(const detail::Rule& rule, const int64_t* slots) {
  std::string out;
  auto add = [&](const Feature& f, bool old, int64_t v) {
    if (!out.empty()) out += ", ";
    out += (old ? "old." : "new.") + f.name + "=";
    out += f.type == FeatureType::kEnum ? f.values[size_t(v)] : std::to_string(v);
  };
  for (size_t i = 0; i < rule.old_defs.size(); ++i) add(rule.old_defs[i], true, slots[i]);
  for (size_t i = 0; i < rule.new_defs.size(); ++i) {
    add(rule.new_defs[i], false, slots[rule.old_defs.size() + i]);
  }
  return out;
}

using RuleKind = Relation::RuleKind;

void read_identity(const json& doc, const Schema& from, const Schema& to, Relation::Impl& impl) {
  const std::string& origin = impl.origin;
  if (!doc.is_object()) invalid(origin, "$: expected a JSON object");
  for (const auto& [key, value] : doc.items()) {
    if (key != "from" && key != "to" && key != "description" && key != "rules") {
      invalid(origin,
              "$: unknown key \"" + shown(key) + "\" (expected from, to, description, rules)");
    }
  }
  impl.from_id = header_id(doc, "from", origin);
  impl.to_id = header_id(doc, "to", origin);
  impl.description = header_description(doc, origin);
  // docs/reference.md: a relation used with schemas of other identities is refused.
  if (impl.from_id != from.id()) {
    invalid(origin, "$.from: the relation is from " + impl.from_id + " but the source schema is " +
                        from.id());
  }
  if (impl.to_id != to.id()) {
    invalid(origin,
            "$.to: the relation is to " + impl.to_id + " but the target schema is " + to.id());
  }
}

const json& rules_array(const json& doc, const std::string& origin) {
  auto it = doc.find("rules");
  if (it == doc.end()) invalid(origin, "$: missing key \"rules\"");
  if (!it->is_array() || it->empty()) {
    invalid(origin, "$.rules: expected a non-empty array of rules");
  }
  return *it;
}

// The rule's one kind key ("same", "any", "where" or "table"); checks the other keys.
std::string rule_kind_key(const json& rule, const std::string& path, const std::string& origin) {
  if (!rule.is_object()) invalid(origin, path + ": expected a rule object");
  std::vector<std::string> kinds;
  for (const auto& [key, value] : rule.items()) {
    if (key == "same" || key == "any" || key == "where" || key == "table") {
      kinds.push_back(key);
    } else if (key != "old" && key != "doc") {
      invalid(origin, path + ": unknown key \"" + shown(key) +
                          "\" (expected old, same, any, where, table or doc)");
    }
  }
  if (kinds.empty()) {
    invalid(origin, path + ": a rule needs one of \"same\", \"any\", \"where\" or \"table\"");
  }
  if (kinds.size() > 1) {
    invalid(origin, path +
                        ": a rule has exactly one of \"same\", \"any\", \"where\" or \"table\", "
                        "this one has \"" +
                        kinds[0] + "\" and \"" + kinds[1] + "\"");
  }
  return kinds[0];
}

// The "old" names in the order listed, as source feature indices; records their owner.
std::vector<size_t> parse_old(const json& rule, size_t r, const std::string& path,
                              const Schema& from, std::vector<std::optional<size_t>>& owner,
                              const std::string& origin) {
  auto old_it = rule.find("old");
  if (old_it == rule.end()) invalid(origin, path + ": missing key \"old\"");
  std::vector<std::string> names;
  if (old_it->is_string()) {
    names.push_back(old_it->get<std::string>());
  } else if (old_it->is_array() && !old_it->empty()) {
    for (size_t i = 0; i < old_it->size(); ++i) {
      if (!(*old_it)[i].is_string()) {
        invalid(origin, path + ".old[" + std::to_string(i) + "]: expected a feature name");
      }
      names.push_back((*old_it)[i].get<std::string>());
    }
  } else {
    invalid(origin, path + ".old: expected a source feature name or a non-empty list of them");
  }
  std::vector<size_t> listed;
  for (const std::string& name : names) {
    auto f = from.find(name);
    if (!f) {
      invalid(origin, path + ".old: '" + shown(name) + "' is not a feature of the source schema " +
                          from.id());
    }
    if (owner[*f]) {
      invalid(origin, path + ".old: source feature '" + name +
                          (*owner[*f] == r ? "' is listed twice"
                                           : "' is already related by rules[" +
                                                 std::to_string(*owner[*f]) + "]"));
    }
    owner[*f] = r;
    listed.push_back(*f);
  }
  return listed;
}

void parse_same(const json& body, const std::string& path, const Schema& from, const Schema& to,
                detail::Rule& out, const std::string& origin) {
  if (!body.is_string()) invalid(origin, path + ".same: expected a target feature name");
  const std::string name = body.get<std::string>();
  auto g = to.find(name);
  if (!g) {
    invalid(origin,
            path + ".same: '" + shown(name) + "' is not a feature of the target schema " + to.id());
  }
  if (out.old_features.size() != 1) {
    invalid(origin, path + ": a \"same\" rule relates exactly one old feature, this one has " +
                        std::to_string(out.old_features.size()));
  }
  const Feature& f = from.features()[out.old_features[0]];
  const Feature& gf = to.features()[*g];
  if (f.type != gf.type) {
    auto type_name = [](const Feature& x) { return x.type == FeatureType::kInt ? "int" : "enum"; };
    invalid(origin, path + ": \"same\" relates " + type_name(f) + " feature '" + f.name + "' to " +
                        type_name(gf) + " feature '" + gf.name +
                        "'; an enum matches only an enum, an int only an int");
  }
  out.new_features = {*g};
  out.new_defs = {gf};
  if (gf.type == FeatureType::kEnum) {
    for (const std::string& v : gf.values) {
      auto pos = std::find(f.values.begin(), f.values.end(), v);
      out.same_enum_old_digit.push_back(pos == f.values.end() ? -1 : pos - f.values.begin());
    }
  }
}

detail::Rule parse_rule(const json& rule, size_t r, const Schema& from, const Schema& to,
                        std::vector<std::optional<size_t>>& owner, const std::string& origin) {
  const std::string path = "$.rules[" + std::to_string(r) + "]";
  const std::string kind = rule_kind_key(rule, path, origin);
  detail::Rule out;
  out.index = r;
  const std::vector<size_t> old_listed = parse_old(rule, r, path, from, owner, origin);
  out.old_features = old_listed;
  std::sort(out.old_features.begin(), out.old_features.end());
  std::vector<std::string> sorted_names;
  for (size_t f : out.old_features) {
    out.old_defs.push_back(from.features()[f]);
    sorted_names.push_back(from.features()[f].name);
  }
  out.label = "rules[" + std::to_string(r) + "] (old: " + join_names(sorted_names) + ")";
  if (auto doc = rule.find("doc"); doc != rule.end()) {
    if (!doc->is_string()) invalid(origin, path + ".doc: expected a string");
    out.doc = doc->get<std::string>();
  }
  const json& body = rule.at(kind);
  if (kind == "any") {
    out.kind = RuleKind::kAny;
    if (!body.is_boolean() || !body.get<bool>()) invalid(origin, path + ".any: expected true");
  } else if (kind == "same") {
    out.kind = RuleKind::kSame;
    parse_same(body, path, from, to, out, origin);
  } else if (kind == "where") {
    out.kind = RuleKind::kWhere;
    if (!body.is_string()) invalid(origin, path + ".where: expected a predicate string");
    out.where_text = body.get<std::string>();
  } else {
    out.kind = RuleKind::kTable;
    detail::parse_table(body, path + ".table", old_listed, to, out, origin);
  }
  return out;
}

// docs/reference.md: every source feature appears in exactly one rule's old.
void check_every_source_feature_related(const Schema& from,
                                        const std::vector<std::optional<size_t>>& owner,
                                        const std::string& origin) {
  std::vector<std::string> missing;
  for (size_t f = 0; f < owner.size(); ++f) {
    if (!owner[f]) missing.push_back("'" + from.features()[f].name + "'");
  }
  if (!missing.empty()) {
    invalid(origin, "$.rules: source feature" + std::string(missing.size() > 1 ? "s " : " ") +
                        join_names(missing) + (missing.size() > 1 ? " are" : " is") +
                        " in no rule's \"old\"");
  }
}

void compile_where(detail::Rule& rule, const Schema& from, const Schema& to,
                   const std::vector<std::optional<size_t>>& owner, const std::string& origin) {
  detail::PredicateScope scope;
  scope.old_features = rule.old_defs;
  scope.new_features = to.features();
  scope.source_id = from.id();
  scope.target_id = to.id();
  scope.other_rule_of = [&](std::string_view name) -> std::string {
    auto f = from.find(name);
    if (!f || !owner[*f]) return "";
    return "rules[" + std::to_string(*owner[*f]) + "]";
  };
  try {
    detail::CompiledPredicate compiled = detail::compile_predicate(rule.where_text, scope);
    rule.new_features = compiled.new_features;
    for (size_t g : rule.new_features) rule.new_defs.push_back(to.features()[g]);
    rule.program = std::move(compiled.program);
    // A `where` rule of its own, from the same rule: over these of its old features (indices),
    // with this predicate.
    const auto sub_rule = [&](std::vector<detail::Rule>& into, const std::vector<size_t>& olds,
                              detail::CompiledPredicate& predicate) {
      detail::Rule& r = into.emplace_back();
      r.kind = Relation::RuleKind::kWhere;
      r.index = rule.index;
      r.label = rule.label;
      r.where_text = rule.where_text;
      for (size_t k : olds) {
        r.old_features.push_back(rule.old_features[k]);
        r.old_defs.push_back(rule.old_defs[k]);
      }
      r.new_features = predicate.new_features;
      for (size_t g : r.new_features) r.new_defs.push_back(to.features()[g]);
      r.program = std::move(predicate.program);
    };
    // Parts only where no evaluation of the body can fault (the condition of the solver), so
    // that dropping the short circuits between them changes no result and no error.
    using Solver = detail::CandidateSolver;
    if (rule.old_features.size() > 1 &&
        Solver::make(rule.program, Solver::domains_of(rule.old_defs),
                     Solver::domains_of(rule.new_defs))) {
      for (detail::PredicatePart& part : detail::split_conjunction(rule.where_text, scope))
        sub_rule(rule.parts, part.old_features, part.predicate);
    }
    // The operands of a conjunction that are one equality each, for the join to bound.
    if (!detail::equality_sides(rule.program, rule.old_features.size())) {
      std::vector<size_t> every(rule.old_features.size());
      std::iota(every.begin(), every.end(), size_t{0});
      for (detail::CompiledPredicate& operand :
           detail::conjunction_operands(rule.where_text, scope)) {
        if (detail::equality_sides(operand.program, rule.old_features.size()))
          sub_rule(rule.joined_operand, every, operand);
      }
    }
  } catch (const detail::PredicateError& e) {
    invalid(origin, "rules[" + std::to_string(rule.index) + "] \"where\", column " +
                        std::to_string(e.column) + ": " + e.message);
  }
}

}  // namespace

namespace detail {

std::optional<uint64_t> Rule::same_old_digit(uint64_t new_digit) const {
  assert(kind == Relation::RuleKind::kSame);
  const Feature& g = new_defs[0];
  const Feature& f = old_defs[0];
  if (g.type == FeatureType::kEnum) {
    const int64_t d = same_enum_old_digit[new_digit];
    if (d < 0) return std::nullopt;
    return uint64_t(d);
  }
  // By number: old digit = (g.min + new_digit) - f.min, when within f's domain.
  const int64_t value = g.value_of(new_digit);  // within g's domain, so no overflow
  if (value < f.min || value > f.max) return std::nullopt;
  return uint64_t(value) - uint64_t(f.min);  // modular arithmetic gives the exact difference
}

bool Rule::evaluate(const int64_t* slots, const HoistFaults* faults,
                    const std::string& origin) const {
  try {
    return program.run(slots, faults) != 0;
  } catch (const EvalFault& fault) {
    throw Error(Error::Kind::kEvaluation, origin + ": rules[" + std::to_string(index) +
                                              "] \"where\", column " +
                                              std::to_string(fault.column) + ": " + fault.message +
                                              ", with " + value_list(*this, slots));
  }
}

}  // namespace detail

Relation::Relation(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Relation::Relation(Relation&&) noexcept = default;
Relation& Relation::operator=(Relation&&) noexcept = default;
Relation::~Relation() = default;

RelationHeader Relation::read_header(const std::filesystem::path& path) {
  const std::string origin = path.string();
  const json doc = parse_json(read_text(path), origin);
  if (!doc.is_object()) invalid(origin, "$: expected a JSON object");
  return RelationHeader{header_id(doc, "from", origin), header_id(doc, "to", origin),
                        header_description(doc, origin)};
}

Relation Relation::load_file(const std::filesystem::path& path, const Schema& from,
                             const Schema& to) {
  return from_json(read_text(path), path.string(), from, to);
}

Relation Relation::from_json(std::string_view json_text, std::string_view origin_view,
                             const Schema& from, const Schema& to) {
  const std::string origin(origin_view);
  const json doc = parse_json(json_text, origin);
  auto impl = std::make_unique<Impl>();
  impl->origin = origin;
  impl->text = std::string(json_text);
  read_identity(doc, from, to, *impl);
  const json& rules = rules_array(doc, origin);
  // Pass 1: the shape of every rule and which rule owns each source feature, so that a
  // predicate reading another rule's old.X can say which rule that is.
  std::vector<std::optional<size_t>> owner(from.features().size());
  for (size_t r = 0; r < rules.size(); ++r) {
    impl->rules.push_back(parse_rule(rules[r], r, from, to, owner, origin));
  }
  check_every_source_feature_related(from, owner, origin);
  // Pass 2: compile the predicates.
  for (detail::Rule& rule : impl->rules) {
    if (rule.kind == RuleKind::kWhere) compile_where(rule, from, to, owner, origin);
  }
  return Relation(std::move(impl));
}

const std::string& Relation::from_id() const { return impl_->from_id; }
const std::string& Relation::to_id() const { return impl_->to_id; }
const std::string& Relation::description() const { return impl_->description; }
const std::string& Relation::origin() const { return impl_->origin; }
const std::string& Relation::text() const { return impl_->text; }
size_t Relation::rule_count() const { return impl_->rules.size(); }
Relation::RuleKind Relation::rule_kind(size_t rule) const { return impl_->rules.at(rule).kind; }
std::string Relation::rule_label(size_t rule) const { return impl_->rules.at(rule).label; }
const std::vector<size_t>& Relation::rule_old_features(size_t rule) const {
  return impl_->rules.at(rule).old_features;
}
const std::vector<size_t>& Relation::rule_new_features(size_t rule) const {
  return impl_->rules.at(rule).new_features;
}
const std::string& Relation::rule_doc(size_t rule) const { return impl_->rules.at(rule).doc; }

uint64_t Relation::rule_unsolved_evaluations(size_t rule) const {
  return detail::unsolved_evaluations(impl_->rules.at(rule));
}

namespace {
const detail::Rule& table_rule(const Relation::Impl& impl, size_t rule) {
  const detail::Rule& r = impl.rules.at(rule);
  if (r.kind != RuleKind::kTable) {
    throw Error(Error::Kind::kInvalid, impl.origin + ": " + r.label + " is not a \"table\" rule");
  }
  return r;
}
}  // namespace

size_t Relation::table_row_count(size_t rule) const {
  return table_rule(*impl_, rule).table_rows.size();
}
bool Relation::table_otherwise_any(size_t rule) const {
  return table_rule(*impl_, rule).table_otherwise_any;
}
std::vector<size_t> Relation::table_rows_matching(size_t rule,
                                                  std::span<const uint64_t> new_digits) const {
  const detail::Rule& r = table_rule(*impl_, rule);
  const uint64_t projection = r.table_projection(new_digits);
  std::vector<size_t> out;
  if (r.table_rows_of(projection).empty()) return out;
  for (size_t i = 0; i < r.table_rows.size(); ++i) {
    if (r.table_rows[i].first == projection) out.push_back(i);
  }
  return out;
}
std::string Relation::table_row_text(size_t rule, size_t row) const {
  const detail::Rule& r = table_rule(*impl_, rule);
  auto [projection, old_tuple] = r.table_rows.at(row);
  auto part = [](const std::vector<Feature>& defs, uint64_t index) {
    std::vector<std::string> items(defs.size());
    for (size_t i = defs.size(); i-- > 0;) {
      items[i] = defs[i].name + "=" + defs[i].value_text(index % defs[i].size());
      index /= defs[i].size();
    }
    return join_names(items);
  };
  return part(r.new_defs, projection) + " -> " + part(r.old_defs, old_tuple);
}

bool Relation::accepts(size_t rule_index, std::span<const uint64_t> new_digits,
                       std::span<const uint64_t> old_digits) const {
  const detail::Rule& rule = impl_->rules.at(rule_index);
  switch (rule.kind) {
    case RuleKind::kAny:
      return true;
    case RuleKind::kSame: {
      auto d = rule.same_old_digit(new_digits[rule.new_features[0]]);
      return d && *d == old_digits[rule.old_features[0]];
    }
    case RuleKind::kTable: {
      auto rows = rule.table_rows_of(rule.table_projection(new_digits));
      if (rows.empty()) return rule.table_otherwise_any;
      const uint64_t old_tuple = rule.table_old_tuple(old_digits);
      return std::any_of(rows.begin(), rows.end(),
                         [&](const auto& row) { return row.second == old_tuple; });
    }
    case RuleKind::kWhere:
      break;
  }
  const size_t n_old = rule.old_features.size();
  std::vector<int64_t> slots(rule.program.slot_count());
  for (size_t i = 0; i < n_old; ++i) {
    slots[i] = rule.old_defs[i].value_of(old_digits[rule.old_features[i]]);
  }
  for (size_t i = 0; i < rule.new_features.size(); ++i) {
    slots[n_old + i] = rule.new_defs[i].value_of(new_digits[rule.new_features[i]]);
  }
  std::optional<detail::HoistFaults> faults;
  rule.prepare(slots.data(), faults);
  return rule.evaluate(slots.data(), faults ? &*faults : nullptr, impl_->origin);
}

}  // namespace qmigrate
