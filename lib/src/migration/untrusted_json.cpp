#include "migration/untrusted_json.h"

#include "qmigrate/error.h"

namespace qmigrate::migration {

size_t depth_exceeded_at(std::string_view text, size_t max_depth) {
  size_t depth = 0;
  bool in_string = false;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (in_string) {
      if (c == '\\') {
        ++i;  // the escaped character cannot end the string
      } else if (c == '"') {
        in_string = false;
      }
    } else if (c == '"') {
      in_string = true;
    } else if (c == '[' || c == '{') {
      if (++depth > max_depth) return i;
    } else if ((c == ']' || c == '}') && depth > 0) {
      --depth;
    }
  }
  return std::string_view::npos;
}

nlohmann::json parse_untrusted_json(std::string_view text, const std::string& what) {
  if (text.size() > kMaxJsonBytes) {
    throw Error(Error::Kind::kCorruption, what + " is " + std::to_string(text.size()) +
                                              " bytes, more than the " +
                                              std::to_string(kMaxJsonBytes) + " allowed");
  }
  if (const size_t at = depth_exceeded_at(text, kMaxJsonDepth); at != std::string_view::npos) {
    throw Error(Error::Kind::kCorruption, what + " nests arrays and objects deeper than " +
                                              std::to_string(kMaxJsonDepth) + " levels (at byte " +
                                              std::to_string(at) + ")");
  }
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw Error(Error::Kind::kCorruption,
                what + " is not valid JSON (at byte " + std::to_string(e.byte) + ")");
  } catch (const nlohmann::json::exception&) {  // a number out of range
    throw Error(Error::Kind::kCorruption, what + " holds a number out of range");
  }
}

}  // namespace qmigrate::migration
