// Feature schemas (docs/reference.md, "Feature schemas"): what every state and action index of a
// Q-table means. The encoding is the paper's L mapping: mixed radix over the features in declared
// order, the first most significant. A feature's *digit* is `value - min` for an int and the
// position of the value for an enum; the flat pair index of a Q-table entry is `state * |A| +
// action`.
//
// Thread safety: a Schema is immutable after loading; share it freely between threads.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace qmigrate {

// The largest |S| * |A| the tool supports: 2^28 pairs (2 GiB of float64 per field).
inline constexpr uint64_t kMaxPairs = uint64_t{1} << 28;

enum class FeatureType { kInt, kEnum };

struct Feature {
  std::string name;
  FeatureType type = FeatureType::kInt;
  int64_t min = 0;                  // kInt only
  int64_t max = 0;                  // kInt only
  std::vector<std::string> values;  // kEnum only
  std::string doc;
  bool is_state = true;

  // Number of values, >= 1.
  uint64_t size() const;
  // The value with this digit: an int's number or an enum's name. REQUIRES: digit < size().
  std::string value_text(uint64_t digit) const;
  // The digit of a value given as text ("3", "V"), or nullopt when it is not in the domain.
  std::optional<uint64_t> digit_of(std::string_view text) const;
  // An int's value for a digit (min + digit); for an enum, the digit itself.
  int64_t value_of(uint64_t digit) const {
    return type == FeatureType::kInt ? min + int64_t(digit) : int64_t(digit);
  }
};

class Schema {
 public:
  // Parses and validates a schema document. `origin` names the source in error messages
  // (usually the file path). Throws Error naming the origin and the JSON path ("$.state[2].max").
  static Schema from_json(std::string_view json_text, std::string_view origin);
  static Schema load_file(const std::filesystem::path& path);

  // Canonical JSON text (stable key order); from_json(to_json()) gives an equal schema.
  std::string to_json() const;

  const std::string& name() const { return name_; }
  int64_t version() const { return version_; }
  std::string id() const;  // "name@version"
  const std::string& description() const { return description_; }

  // All features: the state features in declared order, then the action features.
  const std::vector<Feature>& features() const { return features_; }
  size_t state_feature_count() const { return state_feature_count_; }
  size_t action_feature_count() const { return features_.size() - state_feature_count_; }
  std::optional<size_t> find(std::string_view feature_name) const;

  uint64_t state_count() const { return state_count_; }
  uint64_t action_count() const { return action_count_; }
  uint64_t pair_count() const { return state_count_ * action_count_; }

  // Weight of feature i's digit in the flat pair index (state * |A| + action).
  uint64_t pair_stride(size_t feature) const { return pair_strides_[feature]; }

  // Flat pair index <-> digits of all features (size features().size()).
  uint64_t encode_pair(std::span<const uint64_t> digits) const;
  void decode_pair(uint64_t pair, std::span<uint64_t> digits) const;
  // State index <-> digits of the state features; action index <-> digits of the action features.
  uint64_t encode_state(std::span<const uint64_t> digits) const;
  void decode_state(uint64_t state, std::span<uint64_t> digits) const;
  uint64_t encode_action(std::span<const uint64_t> digits) const;
  void decode_action(uint64_t action, std::span<uint64_t> digits) const;

  // Parses "occ_v=3,occ_h=0,green=V" into digits of every feature of the chosen kind
  // (state features only, or state and action features), each named exactly once.
  // Throws Error (kInvalid) naming `what` (e.g. "--pair") and the offending item.
  std::vector<uint64_t> parse_assignment(std::string_view text, bool with_actions,
                                         std::string_view what) const;
  // The inverse: "occ_v=3,occ_h=0,green=V,act=C" for a pair, "occ_v=3,..." for a state.
  std::string format_pair(uint64_t pair) const;
  std::string format_state(uint64_t state) const;

  bool operator==(const Schema& other) const;

 private:
  std::string name_;
  int64_t version_ = 1;
  std::string description_;
  std::vector<Feature> features_;
  size_t state_feature_count_ = 0;
  uint64_t state_count_ = 0;
  uint64_t action_count_ = 0;
  std::vector<uint64_t> pair_strides_;
};

}  // namespace qmigrate
