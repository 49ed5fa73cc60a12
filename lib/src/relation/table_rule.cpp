// The "table" rule: parsing with errors that name the rule and the row, and the sorted lookup
// (projection -> old tuples) that tabulate() and accepts() use instead of a scan of the rows.
#include "relation/table_rule.h"

#include <algorithm>
#include <map>

#include "qmigrate/error.h"

namespace qmigrate::detail {
namespace {

using nlohmann::json;

[[noreturn]] void invalid(const std::string& origin, const std::string& message) {
  throw Error(Error::Kind::kInvalid, origin + ": " + message);
}

std::string domain_text(const Feature& f) {
  if (f.type == FeatureType::kInt) return std::to_string(f.min) + ".." + std::to_string(f.max);
  std::string out;
  for (size_t i = 0; i < f.values.size() && i < 8; ++i) out += (i ? ", " : "") + f.values[i];
  if (f.values.size() > 8) out += ", ...";
  return out;
}

// The digit of a row cell for feature f, or an error naming the cell.
uint64_t cell_digit(const json& cell, const Feature& f, const std::string& side,
                    const std::string& path, const std::string& origin) {
  const std::string what = path + ": " + side + "." + f.name;
  if (f.type == FeatureType::kInt) {
    if (cell.is_number_integer()) {
      if (cell.is_number_unsigned()) {
        const uint64_t v = cell.get<uint64_t>();
        if (f.max >= 0 && v <= uint64_t(f.max) && int64_t(v) >= f.min) return v - uint64_t(f.min);
      } else {
        const int64_t v = cell.get<int64_t>();
        if (v >= f.min && v <= f.max) return uint64_t(v) - uint64_t(f.min);
      }
      invalid(origin, what + " = " + cell.dump() + " is outside its domain " + domain_text(f));
    }
    invalid(origin, what + ": expected an integer (an int feature)");
  }
  if (!cell.is_string()) invalid(origin, what + ": expected a value name in quotes (an enum)");
  const std::string value = cell.get<std::string>();
  auto d = f.digit_of(value);
  if (!d) {
    invalid(origin, what + " = \"" + value.substr(0, 60) + "\" is not one of its values (" +
                        domain_text(f) + ")");
  }
  return *d;
}

}  // namespace

void parse_table(const json& body, const std::string& path, const std::vector<size_t>& old_listed,
                 const Schema& to, Rule& rule, const std::string& origin) {
  if (!body.is_object()) {
    invalid(origin, path + ": expected an object with \"new\", \"rows\" and \"otherwise\"");
  }
  for (const auto& [key, value] : body.items()) {
    if (key != "new" && key != "rows" && key != "otherwise") {
      invalid(origin,
              path + ": unknown key \"" + key.substr(0, 60) + "\" (expected new, rows, otherwise)");
    }
  }
  // "new": the target features, listed order -> ascending order.
  auto new_it = body.find("new");
  if (new_it == body.end()) invalid(origin, path + ": missing key \"new\"");
  if (!new_it->is_array()) invalid(origin, path + ".new: expected a list of target feature names");
  std::vector<size_t> new_listed;
  for (size_t i = 0; i < new_it->size(); ++i) {
    const json& name = (*new_it)[i];
    const std::string at = path + ".new[" + std::to_string(i) + "]";
    if (!name.is_string()) invalid(origin, at + ": expected a target feature name");
    auto g = to.find(name.get<std::string>());
    if (!g) {
      invalid(origin, at + ": '" + name.get<std::string>().substr(0, 60) +
                          "' is not a feature of the target schema " + to.id());
    }
    if (std::find(new_listed.begin(), new_listed.end(), *g) != new_listed.end()) {
      invalid(origin, at + ": target feature '" + to.features()[*g].name + "' is listed twice");
    }
    new_listed.push_back(*g);
  }
  rule.new_features = new_listed;
  std::sort(rule.new_features.begin(), rule.new_features.end());
  rule.new_defs.clear();
  for (size_t g : rule.new_features) rule.new_defs.push_back(to.features()[g]);

  // Weights of each listed cell in the row's (projection, old tuple), mixed radix over the
  // ascending features, the first most significant.
  auto weights = [](const std::vector<size_t>& sorted, const std::vector<Feature>& defs,
                    const std::vector<size_t>& listed) {
    std::vector<uint64_t> by_sorted(sorted.size(), 1);
    for (size_t i = sorted.size(); i-- > 1;) by_sorted[i - 1] = by_sorted[i] * defs[i].size();
    std::vector<uint64_t> out;
    for (size_t f : listed) {
      out.push_back(
          by_sorted[size_t(std::lower_bound(sorted.begin(), sorted.end(), f) - sorted.begin())]);
    }
    return out;
  };
  const std::vector<uint64_t> new_weights = weights(rule.new_features, rule.new_defs, new_listed);
  const std::vector<uint64_t> old_weights = weights(rule.old_features, rule.old_defs, old_listed);

  auto rows_it = body.find("rows");
  if (rows_it == body.end()) invalid(origin, path + ": missing key \"rows\"");
  if (!rows_it->is_array()) invalid(origin, path + ".rows: expected a list of rows");
  const size_t width = new_listed.size() + old_listed.size();
  rule.table_rows.reserve(rows_it->size());
  for (size_t r = 0; r < rows_it->size(); ++r) {
    const json& row = (*rows_it)[r];
    const std::string at = path + ".rows[" + std::to_string(r) + "]";
    if (!row.is_array() || row.size() != width) {
      invalid(origin, at + ": expected a list of " + std::to_string(width) + " values (" +
                          std::to_string(new_listed.size()) + " new, then " +
                          std::to_string(old_listed.size()) + " old)" +
                          (row.is_array() ? ", got " + std::to_string(row.size()) : ""));
    }
    uint64_t projection = 0, old_tuple = 0;
    for (size_t i = 0; i < new_listed.size(); ++i) {
      projection += new_weights[i] * cell_digit(row[i], to.features()[new_listed[i]], "new",
                                                at + "[" + std::to_string(i) + "]", origin);
    }
    for (size_t i = 0; i < old_listed.size(); ++i) {
      const size_t k = size_t(
          std::lower_bound(rule.old_features.begin(), rule.old_features.end(), old_listed[i]) -
          rule.old_features.begin());
      const size_t cell = new_listed.size() + i;
      old_tuple += old_weights[i] * cell_digit(row[cell], rule.old_defs[k], "old",
                                               at + "[" + std::to_string(cell) + "]", origin);
    }
    rule.table_rows.emplace_back(projection, old_tuple);
  }
  rule.table_lookup = rule.table_rows;
  std::sort(rule.table_lookup.begin(), rule.table_lookup.end());
  auto dup = std::adjacent_find(rule.table_lookup.begin(), rule.table_lookup.end());
  if (dup != rule.table_lookup.end()) {
    std::vector<size_t> where;
    for (size_t r = 0; r < rule.table_rows.size(); ++r) {
      if (rule.table_rows[r] == *dup) where.push_back(r);
    }
    invalid(origin, path + ".rows[" + std::to_string(where[1]) + "]: repeats rows[" +
                        std::to_string(where[0]) + "]");
  }

  rule.table_otherwise_any = false;
  if (auto it = body.find("otherwise"); it != body.end()) {
    if (!it->is_string() || (*it != "none" && *it != "any")) {
      invalid(origin, path + ".otherwise: expected \"none\" or \"any\"");
    }
    rule.table_otherwise_any = *it == "any";
  }
}

uint64_t Rule::table_projection(std::span<const uint64_t> new_digits) const {
  uint64_t p = 0;
  for (size_t i = 0; i < new_features.size(); ++i)
    p = p * new_defs[i].size() + new_digits[new_features[i]];
  return p;
}

uint64_t Rule::table_old_tuple(std::span<const uint64_t> old_digits) const {
  uint64_t t = 0;
  for (size_t i = 0; i < old_features.size(); ++i)
    t = t * old_defs[i].size() + old_digits[old_features[i]];
  return t;
}

std::span<const std::pair<uint64_t, uint64_t>> Rule::table_rows_of(uint64_t projection) const {
  auto lo = std::lower_bound(table_lookup.begin(), table_lookup.end(),
                             std::pair<uint64_t, uint64_t>(projection, 0));
  auto hi =
      std::lower_bound(lo, table_lookup.end(), std::pair<uint64_t, uint64_t>(projection + 1, 0));
  return {lo, hi};
}

}  // namespace qmigrate::detail
