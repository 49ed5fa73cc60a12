#include "common/json_parse.h"

#include <string>
#include <vector>

#include "common/names.h"
#include "qmigrate/error.h"

namespace qmigrate::detail {
namespace {

using nlohmann::json;

// Builds the document from nlohmann's SAX events (its parser is iterative) and stops at the
// first problem: the depth check runs before a level is opened.
class Builder {
 public:
  explicit Builder(const JsonLimits& limits) : limits_(limits) {}

  bool null() { return put(json(nullptr)); }
  bool boolean(bool v) { return put(json(v)); }
  bool number_integer(json::number_integer_t v) { return put(json(v)); }
  bool number_unsigned(json::number_unsigned_t v) { return put(json(v)); }
  bool number_float(json::number_float_t v, const json::string_t&) { return put(json(v)); }
  bool string(json::string_t& v) { return put(json(std::move(v))); }
  bool binary(json::binary_t& v) { return put(json(json::binary_t(std::move(v)))); }

  bool start_object(size_t) { return open(json::object()); }
  bool start_array(size_t) { return open(json::array()); }
  bool end_object() { return close(); }
  bool end_array() { return close(); }

  bool key(json::string_t& k) {
    if (stack_.back().value->contains(k)) {
      error_ = json_path_key(path(), k) + ": the key \"" + quoted_name(k) +
               "\" appears twice in one object";
      return false;
    }
    pending_key_ = std::move(k);
    return true;
  }

  bool parse_error(size_t position, const std::string& token,
                   const nlohmann::detail::exception& e) {
    error_position_ = position;
    has_position_ = true;
    const std::string what = e.what();
    if (e.id == 406) {  // out_of_range.406: the number does not fit a float64
      error_ = "the number " + quoted_name(token) + " is out of the float64 range";
    } else if (const auto at = what.find(": ");
               e.id >= 101 && e.id <= 199 && at != std::string::npos) {
      error_ = what.substr(at + 2);  // "syntax error while parsing value - ..."
    } else {
      const auto end = what.find("] ");
      error_ = end == std::string::npos ? what : what.substr(end + 2);
    }
    return false;
  }

  json& root() { return root_; }
  const std::string& error() const { return error_; }
  bool has_position() const { return has_position_; }
  size_t error_position() const { return error_position_; }

 private:
  struct Level {
    json* value;
    std::string path;
  };

  std::string path() const { return stack_.empty() ? "$" : stack_.back().path; }

  // Where the next value goes, and its path. Pointers stay valid: only the innermost open
  // container grows, and its ancestors hold it by a stable address (map node or last element).
  json* slot(std::string* child_path) {
    if (stack_.empty()) {
      *child_path = "$";
      return &root_;
    }
    Level& top = stack_.back();
    if (top.value->is_array()) {
      *child_path = json_path_index(top.path, top.value->size());
      top.value->push_back(nullptr);
      return &top.value->back();
    }
    *child_path = json_path_key(top.path, pending_key_);
    return &(*top.value)[pending_key_];
  }

  bool put(json value) {
    std::string unused;
    *slot(&unused) = std::move(value);
    return true;
  }

  bool open(json container) {
    if (stack_.size() >= limits_.max_depth) {
      error_ = path() + ": nested deeper than " + std::to_string(limits_.max_depth) + " levels";
      return false;
    }
    std::string child_path;
    json* target = slot(&child_path);
    *target = std::move(container);
    stack_.push_back({target, std::move(child_path)});
    return true;
  }

  bool close() {
    stack_.pop_back();
    return true;
  }

  const JsonLimits& limits_;
  json root_;
  std::vector<Level> stack_;
  std::string pending_key_;
  std::string error_;
  bool has_position_ = false;
  size_t error_position_ = 0;
};

std::string line_column(std::string_view text, size_t position) {
  if (position > text.size()) position = text.size();
  size_t line = 1;
  size_t line_start = 0;
  for (size_t i = 0; i < position; ++i) {
    if (text[i] == '\n') {
      ++line;
      line_start = i + 1;
    }
  }
  return "line " + std::to_string(line) + ", column " + std::to_string(position - line_start);
}

}  // namespace

std::string json_path_key(const std::string& parent, std::string_view key) {
  if (is_identifier(key)) return parent + "." + std::string(key);
  return parent + "[" + json(std::string(key)).dump(-1, ' ', true, json::error_handler_t::replace) +
         "]";
}

std::string json_path_index(const std::string& parent, size_t index) {
  return parent + "[" + std::to_string(index) + "]";
}

nlohmann::json parse_json(std::string_view text, std::string_view origin,
                          const JsonLimits& limits) {
  Builder builder(limits);
  bool ok = false;
  try {
    ok = json::sax_parse(text.begin(), text.end(), &builder);
  } catch (const json::exception& e) {  // not expected from the SAX parser; kept a sentence
    throw Error(Error::Kind::kInvalid,
                std::string(origin) + ": not valid JSON (" + std::to_string(e.id) + ")");
  }
  if (!ok) {
    std::string where =
        builder.has_position() ? line_column(text, builder.error_position()) + ": " : std::string();
    throw Error(Error::Kind::kInvalid, std::string(origin) + ": " + where + builder.error());
  }
  return std::move(builder.root());
}

}  // namespace qmigrate::detail
