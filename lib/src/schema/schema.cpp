// Feature schemas: loading, validation (docs/reference.md, "Feature schemas") and the mixed-radix
// encoding.
#include "qmigrate/schema.h"

#include <cassert>
#include <charconv>
#include <limits>
#include <set>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/input_file.h"
#include "common/json_parse.h"
#include "common/names.h"
#include "qmigrate/error.h"

namespace qmigrate {
namespace {

using nlohmann::json;

[[noreturn]] void fail(std::string_view origin, const std::string& path, const std::string& what) {
  throw Error(Error::Kind::kInvalid, std::string(origin) + ": " + path + ": " + what);
}

std::string type_name(const json& value) {
  if (value.is_number_integer()) return "an integer";
  if (value.is_number()) return "a number";
  return std::string("a ") + value.type_name();
}

using detail::is_identifier;
using detail::is_schema_name;
using detail::quoted_name;

void check_keys(const json& object, std::initializer_list<const char*> allowed,
                std::string_view origin, const std::string& path) {
  for (const auto& [key, value] : object.items()) {
    bool known = false;
    for (const char* a : allowed) known = known || key == a;
    if (!known) fail(origin, path, "unknown key '" + key + "'");
  }
}

const json& require(const json& object, const char* key, std::string_view origin,
                    const std::string& path) {
  auto it = object.find(key);
  if (it == object.end()) fail(origin, path, std::string("missing key '") + key + "'");
  return *it;
}

std::string require_string(const json& object, const char* key, std::string_view origin,
                           const std::string& path) {
  const json& v = require(object, key, origin, path);
  if (!v.is_string()) fail(origin, path + "." + key, "expected a string, found " + type_name(v));
  return v.get<std::string>();
}

int64_t require_int(const json& object, const char* key, std::string_view origin,
                    const std::string& path) {
  const json& v = require(object, key, origin, path);
  if (!v.is_number_integer())
    fail(origin, path + "." + key, "expected an integer, found " + type_name(v));
  if (v.is_number_unsigned() && v.get<uint64_t>() > uint64_t(std::numeric_limits<int64_t>::max()))
    fail(origin, path + "." + key, "integer out of the 64-bit signed range");
  return v.get<int64_t>();
}

std::string optional_string(const json& object, const char* key, std::string_view origin,
                            const std::string& path) {
  auto it = object.find(key);
  if (it == object.end()) return {};
  if (!it->is_string())
    fail(origin, path + "." + key, "expected a string, found " + type_name(*it));
  return it->get<std::string>();
}

Feature parse_feature(const json& j, bool is_state, std::string_view origin,
                      const std::string& path) {
  if (!j.is_object()) fail(origin, path, "expected an object, found " + type_name(j));
  Feature f;
  f.is_state = is_state;
  f.name = require_string(j, "name", origin, path);
  if (!is_identifier(f.name))
    fail(origin, path + ".name",
         "'" + quoted_name(f.name) + "' is not an identifier ([A-Za-z_][A-Za-z0-9_]*, at most " +
             std::to_string(detail::kMaxNameLength) + " characters)");
  f.doc = optional_string(j, "doc", origin, path);
  const std::string type = require_string(j, "type", origin, path);
  if (type == "int") {
    check_keys(j, {"name", "type", "min", "max", "doc"}, origin, path);
    f.type = FeatureType::kInt;
    f.min = require_int(j, "min", origin, path);
    f.max = require_int(j, "max", origin, path);
    if (f.min > f.max)
      fail(origin, path,
           "empty domain: min " + std::to_string(f.min) + " > max " + std::to_string(f.max));
    // The domain size must fit the encoding (max - min wraps only for the full int64 range).
    const uint64_t span = uint64_t(f.max) - uint64_t(f.min);
    if (span >= kMaxPairs)
      fail(origin, path,
           "domain of " + std::to_string(f.min) + ".." + std::to_string(f.max) +
               " exceeds the supported " + std::to_string(kMaxPairs) + " values");
  } else if (type == "enum") {
    check_keys(j, {"name", "type", "values", "doc"}, origin, path);
    f.type = FeatureType::kEnum;
    const json& values = require(j, "values", origin, path);
    if (!values.is_array())
      fail(origin, path + ".values", "expected an array, found " + type_name(values));
    if (values.empty())
      fail(origin, path + ".values", "empty domain: an enum needs at least one value");
    if (values.size() > kMaxPairs) fail(origin, path + ".values", "too many values");
    std::set<std::string> seen;
    for (size_t i = 0; i < values.size(); ++i) {
      const std::string vpath = path + ".values[" + std::to_string(i) + "]";
      if (!values[i].is_string())
        fail(origin, vpath, "expected a string, found " + type_name(values[i]));
      std::string v = values[i].get<std::string>();
      if (v.empty()) fail(origin, vpath, "an enum value must not be empty");
      if (v.find_first_of(",='\"\n\r") != std::string::npos)
        fail(origin, vpath, "enum value '" + v + "' contains one of , = ' \" or a newline");
      if (!seen.insert(v).second) fail(origin, vpath, "duplicate enum value '" + v + "'");
      f.values.push_back(std::move(v));
    }
  } else {
    fail(origin, path + ".type",
         "unknown feature type '" + type + "' (expected \"int\" or \"enum\")");
  }
  return f;
}

// An exact product of domain sizes of any magnitude, for the message of a schema above the
// limit: decimal limbs of 9 digits, least significant first.
class ExactCount {
 public:
  void multiply(uint64_t factor) {  // REQUIRES: factor < 2^32 (a domain is at most kMaxPairs)
    uint64_t carry = 0;
    for (uint64_t& limb : limbs_) {
      const uint64_t product = limb * factor + carry;
      limb = product % kBase;
      carry = product / kBase;
    }
    for (; carry != 0; carry /= kBase) limbs_.push_back(carry % kBase);
  }
  bool above(uint64_t limit) const {
    uint64_t value = 0;  // the leading limbs' value: it only grows
    for (size_t i = limbs_.size(); i-- > 0;) {
      value = value * kBase + limbs_[i];
      if (value > limit) return true;  // so value * kBase (value <= 2^28) never overflows
    }
    return false;
  }
  std::string text() const {
    std::string text = std::to_string(limbs_.back());
    for (size_t i = limbs_.size() - 1; i-- > 0;) {
      const std::string digits = std::to_string(limbs_[i]);
      text += std::string(9 - digits.size(), '0') + digits;
    }
    return text;
  }

 private:
  static constexpr uint64_t kBase = 1000000000;
  std::vector<uint64_t> limbs_{1};
};

// Refuses a schema of more than kMaxPairs pairs, naming its actual size.
void check_pair_count(const std::vector<Feature>& features, size_t state_features,
                      std::string_view origin) {
  ExactCount states, actions, pairs;
  for (size_t i = 0; i < features.size(); ++i) {
    (i < state_features ? states : actions).multiply(features[i].size());
    pairs.multiply(features[i].size());
  }
  if (!pairs.above(kMaxPairs)) return;
  fail(origin, "$",
       states.text() + " states x " + actions.text() + " actions = " + pairs.text() +
           " pairs exceeds the supported " + std::to_string(kMaxPairs) + " pairs");
}

}  // namespace

uint64_t Feature::size() const {
  return type == FeatureType::kInt ? uint64_t(max - min) + 1 : values.size();
}

std::string Feature::value_text(uint64_t digit) const {
  assert(digit < size());
  return type == FeatureType::kInt ? std::to_string(min + int64_t(digit)) : values[digit];
}

std::optional<uint64_t> Feature::digit_of(std::string_view text) const {
  if (type == FeatureType::kEnum) {
    for (size_t i = 0; i < values.size(); ++i)
      if (values[i] == text) return i;
    return std::nullopt;
  }
  int64_t v = 0;
  const char* end = text.data() + text.size();
  const char* begin = text.data();
  if (begin != end && *begin == '+') ++begin;
  auto [ptr, ec] = std::from_chars(begin, end, v);
  if (ec != std::errc() || ptr != end || text.empty()) return std::nullopt;
  if (v < min || v > max) return std::nullopt;
  return uint64_t(v - min);
}

Schema Schema::from_json(std::string_view json_text, std::string_view origin) {
  const json j = detail::parse_json(json_text, origin);
  if (!j.is_object()) fail(origin, "$", "expected an object, found " + type_name(j));
  check_keys(j, {"name", "version", "description", "state", "action"}, origin, "$");

  Schema s;
  s.name_ = require_string(j, "name", origin, "$");
  if (!is_schema_name(s.name_))
    fail(origin, "$.name",
         "'" + quoted_name(s.name_) + "' is not a valid name ([a-z0-9_-]+, at most " +
             std::to_string(detail::kMaxNameLength) + " characters)");
  s.version_ = require_int(j, "version", origin, "$");
  if (s.version_ < 1) fail(origin, "$.version", "version must be an integer >= 1");
  s.description_ = optional_string(j, "description", origin, "$");

  std::set<std::string> names;
  for (const char* part : {"state", "action"}) {
    const std::string path = std::string("$.") + part;
    const json& list = require(j, part, origin, "$");
    if (!list.is_array()) fail(origin, path, "expected an array, found " + type_name(list));
    if (list.empty()) fail(origin, path, "must not be empty");
    for (size_t i = 0; i < list.size(); ++i) {
      const std::string fpath = path + "[" + std::to_string(i) + "]";
      Feature f = parse_feature(list[i], part[0] == 's', origin, fpath);
      if (!names.insert(f.name).second)
        fail(origin, fpath + ".name", "duplicate feature name '" + f.name + "'");
      s.features_.push_back(std::move(f));
    }
    if (part[0] == 's') s.state_feature_count_ = s.features_.size();
  }

  check_pair_count(s.features_, s.state_feature_count_, origin);  // so no product overflows
  s.state_count_ = 1;
  for (size_t i = 0; i < s.state_feature_count_; ++i) s.state_count_ *= s.features_[i].size();
  s.action_count_ = 1;
  for (size_t i = s.state_feature_count_; i < s.features_.size(); ++i)
    s.action_count_ *= s.features_[i].size();

  // Strides in the flat pair index: actions are the fastest digits, then the state digits.
  s.pair_strides_.assign(s.features_.size(), 0);
  uint64_t stride = 1;
  for (size_t i = s.features_.size(); i-- > s.state_feature_count_;) {
    s.pair_strides_[i] = stride;
    stride *= s.features_[i].size();
  }
  for (size_t i = s.state_feature_count_; i-- > 0;) {
    s.pair_strides_[i] = stride;
    stride *= s.features_[i].size();
  }
  return s;
}

Schema Schema::load_file(const std::filesystem::path& path) {
  return from_json(detail::read_regular_file(path, "schema file", detail::kMaxJsonFileBytes),
                   path.string());
}

std::string Schema::to_json() const {
  json j = json::object();
  j["name"] = name_;
  j["version"] = version_;
  if (!description_.empty()) j["description"] = description_;
  j["state"] = json::array();
  j["action"] = json::array();
  for (const Feature& f : features_) {
    json jf = json::object();
    jf["name"] = f.name;
    if (f.type == FeatureType::kInt) {
      jf["type"] = "int";
      jf["min"] = f.min;
      jf["max"] = f.max;
    } else {
      jf["type"] = "enum";
      jf["values"] = f.values;
    }
    if (!f.doc.empty()) jf["doc"] = f.doc;
    j[f.is_state ? "state" : "action"].push_back(std::move(jf));
  }
  return j.dump();
}

std::string Schema::id() const { return name_ + "@" + std::to_string(version_); }

std::optional<size_t> Schema::find(std::string_view feature_name) const {
  for (size_t i = 0; i < features_.size(); ++i)
    if (features_[i].name == feature_name) return i;
  return std::nullopt;
}

uint64_t Schema::encode_pair(std::span<const uint64_t> digits) const {
  assert(digits.size() == features_.size());
  uint64_t index = 0;
  for (size_t i = 0; i < features_.size(); ++i) {
    assert(digits[i] < features_[i].size());
    index += digits[i] * pair_strides_[i];
  }
  return index;
}

void Schema::decode_pair(uint64_t pair, std::span<uint64_t> digits) const {
  assert(digits.size() == features_.size() && pair < pair_count());
  for (size_t i = 0; i < features_.size(); ++i) {
    digits[i] = pair / pair_strides_[i];
    pair %= pair_strides_[i];
  }
}

uint64_t Schema::encode_state(std::span<const uint64_t> digits) const {
  assert(digits.size() == state_feature_count_);
  uint64_t index = 0;
  for (size_t i = 0; i < state_feature_count_; ++i) index = index * features_[i].size() + digits[i];
  return index;
}

void Schema::decode_state(uint64_t state, std::span<uint64_t> digits) const {
  assert(digits.size() == state_feature_count_ && state < state_count_);
  for (size_t i = state_feature_count_; i-- > 0;) {
    digits[i] = state % features_[i].size();
    state /= features_[i].size();
  }
}

uint64_t Schema::encode_action(std::span<const uint64_t> digits) const {
  assert(digits.size() == action_feature_count());
  uint64_t index = 0;
  for (size_t i = 0; i < digits.size(); ++i)
    index = index * features_[state_feature_count_ + i].size() + digits[i];
  return index;
}

void Schema::decode_action(uint64_t action, std::span<uint64_t> digits) const {
  assert(digits.size() == action_feature_count() && action < action_count_);
  for (size_t i = digits.size(); i-- > 0;) {
    const uint64_t size = features_[state_feature_count_ + i].size();
    digits[i] = action % size;
    action /= size;
  }
}

std::vector<uint64_t> Schema::parse_assignment(std::string_view text, bool with_actions,
                                               std::string_view what) const {
  const size_t count = with_actions ? features_.size() : state_feature_count_;
  std::vector<uint64_t> digits(count, 0);
  std::vector<bool> seen(count, false);
  auto invalid = [&](const std::string& msg) {
    throw Error(Error::Kind::kInvalid,
                std::string(what) + " \"" + std::string(text) + "\": " + msg);
  };
  size_t start = 0;
  while (start <= text.size()) {
    size_t end = text.find(',', start);
    if (end == std::string_view::npos) end = text.size();
    std::string_view item = text.substr(start, end - start);
    while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
    while (!item.empty() && item.back() == ' ') item.remove_suffix(1);
    const size_t eq = item.find('=');
    if (eq == std::string_view::npos)
      invalid("'" + std::string(item) + "' is not of the form name=value");
    const std::string_view name = item.substr(0, eq);
    const std::string_view value = item.substr(eq + 1);
    const auto index = find(name);
    if (!index) invalid("unknown feature '" + std::string(name) + "' in schema " + id());
    if (*index >= count)
      invalid("'" + std::string(name) + "' is an action feature; give a state only");
    if (seen[*index]) invalid("feature '" + std::string(name) + "' is given twice");
    const auto digit = features_[*index].digit_of(value);
    if (!digit) {
      const Feature& f = features_[*index];
      const std::string domain = f.type == FeatureType::kInt
                                     ? std::to_string(f.min) + ".." + std::to_string(f.max)
                                     : "one of the feature's enum values";
      invalid("'" + std::string(value) + "' is not a value of '" + f.name + "' (" + domain + ")");
    }
    digits[*index] = *digit;
    seen[*index] = true;
    start = end + 1;
  }
  for (size_t i = 0; i < count; ++i)
    if (!seen[i]) invalid("feature '" + features_[i].name + "' is missing");
  return digits;
}

std::string Schema::format_pair(uint64_t pair) const {
  std::vector<uint64_t> digits(features_.size());
  decode_pair(pair, digits);
  std::string out;
  for (size_t i = 0; i < features_.size(); ++i) {
    if (i) out += ',';
    out += features_[i].name + "=" + features_[i].value_text(digits[i]);
  }
  return out;
}

std::string Schema::format_state(uint64_t state) const {
  std::vector<uint64_t> digits(state_feature_count_);
  decode_state(state, digits);
  std::string out;
  for (size_t i = 0; i < state_feature_count_; ++i) {
    if (i) out += ',';
    out += features_[i].name + "=" + features_[i].value_text(digits[i]);
  }
  return out;
}

bool Schema::operator==(const Schema& other) const { return to_json() == other.to_json(); }

}  // namespace qmigrate
