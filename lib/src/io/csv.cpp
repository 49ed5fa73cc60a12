// CSV import/export (docs/reference.md, "import" and "export"). The reader makes one pass over the
// file read in one piece: every field is a string_view, ints are parsed with std::from_chars, enum
// names are looked up per column, q with std::from_chars (exact, locale-free). Quoted fields are
// not supported (no feature name or value needs them) and are reported as such.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "io/file_util.h"
#include "qmigrate/error.h"
#include "qmigrate/io.h"

namespace qmigrate {

namespace {

using io_detail::display;

[[noreturn]] void fail(const std::string& where, const std::string& what) {
  throw Error(Error::Kind::kInvalid, where + ": " + what);
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

// Maps a column's value text to the feature's digit.
class DigitLookup {
 public:
  explicit DigitLookup(const Feature& f) : feature_(&f) {
    if (f.type == FeatureType::kEnum && f.values.size() > 8) {
      for (size_t i = 0; i < f.values.size(); ++i) map_.emplace(f.values[i], i);
    }
  }

  std::optional<uint64_t> operator()(std::string_view text) const {
    const Feature& f = *feature_;
    if (f.type == FeatureType::kInt) {
      int64_t v = 0;
      const char* first = text.data();
      const char* last = first + text.size();
      if (first != last && *first == '+') ++first;
      const auto r = std::from_chars(first, last, v);
      if (r.ec != std::errc() || r.ptr != last || v < f.min || v > f.max) return std::nullopt;
      return static_cast<uint64_t>(v - f.min);
    }
    if (!map_.empty()) {
      const auto it = map_.find(text);
      if (it == map_.end()) return std::nullopt;
      return it->second;
    }
    for (size_t i = 0; i < f.values.size(); ++i) {
      if (f.values[i] == text) return i;
    }
    return std::nullopt;
  }

  std::string domain() const {
    const Feature& f = *feature_;
    if (f.type == FeatureType::kInt)
      return "the domain " + std::to_string(f.min) + ".." + std::to_string(f.max);
    std::string s = "one of ";
    for (size_t i = 0; i < f.values.size() && i < 20; ++i) s += (i ? ", " : "") + f.values[i];
    if (f.values.size() > 20) s += ", ...";
    return s;
  }

 private:
  const Feature* feature_;
  std::unordered_map<std::string_view, uint64_t> map_;
};

constexpr size_t kIgnored = SIZE_MAX;
constexpr size_t kQColumn = SIZE_MAX - 1;

// Formats a double so that std::from_chars reads it back bit-exact; NaN as "nan".
char* format_double(char* out, char* end, double v) {
  if (std::isnan(v)) {
    std::memcpy(out, "nan", 3);
    return out + 3;
  }
  return std::to_chars(out, end, v).ptr;
}

}  // namespace

std::vector<double> read_csv(const std::filesystem::path& path, const Schema& schema) {
  const std::string file = display(path);
  const std::string text = io_detail::read_file(path);
  const char* p = text.data();
  const char* const end = p + text.size();
  if (text.size() >= 3 && std::memcmp(p, "\xEF\xBB\xBF", 3) == 0) p += 3;  // UTF-8 BOM

  auto next_line = [&](const char*& cursor) {
    const char* nl =
        static_cast<const char*>(std::memchr(cursor, '\n', static_cast<size_t>(end - cursor)));
    const char* line_end = nl ? nl : end;
    std::string_view line(cursor, static_cast<size_t>(line_end - cursor));
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    cursor = nl ? nl + 1 : end;
    return line;
  };

  if (p == end)
    fail(file, "the file is empty (expected a header line with the feature names and q)");

  // Header: feature names and q in any order.
  const auto& features = schema.features();
  std::vector<size_t> column_role;  // feature index, kQColumn or kIgnored
  std::vector<std::string> column_name;
  {
    std::string_view header = next_line(p);
    std::vector<int> seen(features.size(), 0);
    bool has_q = false;
    size_t start = 0;
    while (true) {
      const size_t comma = header.find(',', start);
      const std::string_view name = trim(header.substr(
          start, comma == std::string_view::npos ? std::string_view::npos : comma - start));
      const std::string where = file + ":1";
      if (!name.empty() && name.front() == '"')
        fail(where, "quoted fields are not supported (column " +
                        std::to_string(column_role.size() + 1) + ")");
      for (const auto& other : column_name) {
        if (other == name) fail(where, "column '" + std::string(name) + "' appears twice");
      }
      if (name == "q") {
        column_role.push_back(kQColumn);
        has_q = true;
      } else if (name == "lo" || name == "hi" || name == "sources") {
        column_role.push_back(kIgnored);
      } else if (const auto f = schema.find(name)) {
        column_role.push_back(*f);
        seen[*f] = 1;
      } else {
        fail(where, "unknown column '" + std::string(name) + "' (expected the features of " +
                        schema.id() + " and q; lo, hi and sources are ignored)");
      }
      column_name.emplace_back(name);
      if (comma == std::string_view::npos) break;
      start = comma + 1;
    }
    for (size_t f = 0; f < features.size(); ++f) {
      if (!seen[f])
        fail(file + ":1", "missing column '" + features[f].name +
                              "' (the header must name every feature of " + schema.id() +
                              " and q)");
    }
    if (!has_q) fail(file + ":1", "missing column 'q'");
  }

  std::vector<DigitLookup> lookups;
  std::vector<uint64_t> strides;
  lookups.reserve(features.size());
  for (size_t f = 0; f < features.size(); ++f) {
    lookups.emplace_back(features[f]);
    strides.push_back(schema.pair_stride(f));
  }

  const uint64_t pairs = schema.pair_count();
  std::vector<double> q(pairs, 0.0);
  std::vector<uint32_t> line_of_pair(pairs, 0);  // 0: not seen yet
  const size_t columns = column_role.size();

  uint64_t line_number = 1;
  while (p < end) {
    ++line_number;
    const std::string_view line = next_line(p);
    if (line.empty()) {
      // Tolerate empty lines at the end of the file only.
      const bool rest_blank = std::all_of(p, end, [](char c) { return c == '\n' || c == '\r'; });
      if (rest_blank) break;
      fail(file + ":" + std::to_string(line_number), "empty line");
    }
    uint64_t pair = 0;
    double value = 0;
    size_t start = 0;
    for (size_t c = 0; c < columns; ++c) {
      size_t stop = line.size();
      if (c + 1 < columns) {
        const size_t comma = line.find(',', start);
        if (comma == std::string_view::npos) {
          fail(file + ":" + std::to_string(line_number), "expected " + std::to_string(columns) +
                                                             " fields as in the header, found " +
                                                             std::to_string(c + 1));
        }
        stop = comma;
      } else if (line.find(',', start) != std::string_view::npos) {
        const auto extra = static_cast<size_t>(
            std::count(line.begin() + static_cast<std::ptrdiff_t>(start), line.end(), ','));
        fail(file + ":" + std::to_string(line_number), "expected " + std::to_string(columns) +
                                                           " fields as in the header, found " +
                                                           std::to_string(columns + extra));
      }
      std::string_view field = line.substr(start, stop - start);
      start = stop + 1;
      if (!field.empty() && (field.front() == ' ' || field.back() == ' ' || field.front() == '\t' ||
                             field.back() == '\t'))
        field = trim(field);
      const size_t role = column_role[c];
      if (role == kIgnored) continue;
      auto where = [&] { return file + ":" + std::to_string(line_number); };
      auto column = [&] {
        return "column " + std::to_string(c + 1) + " (" + column_name[c] + "): ";
      };
      if (!field.empty() && field.front() == '"')
        fail(where(), column() + "quoted fields are not supported");
      if (role == kQColumn) {
        const char* first = field.data();
        const char* last = first + field.size();
        if (first != last && *first == '+') ++first;
        const auto r = std::from_chars(first, last, value);
        if (r.ptr != last || first == last ||
            (r.ec != std::errc() && r.ec != std::errc::result_out_of_range)) {
          fail(where(), column() + "'" + std::string(field) + "' is not a number");
        }
        if (r.ec == std::errc::result_out_of_range || !std::isfinite(value)) {
          fail(where(), column() + "'" + std::string(field) + "' is not a finite float64");
        }
      } else {
        const auto digit = lookups[role](field);
        if (!digit)
          fail(where(),
               column() + "'" + std::string(field) + "' is not in " + lookups[role].domain());
        pair += *digit * strides[role];
      }
    }
    if (line_of_pair[pair] != 0) {
      fail(file + ":" + std::to_string(line_number), "repeated pair " + schema.format_pair(pair) +
                                                         " (first at line " +
                                                         std::to_string(line_of_pair[pair]) + ")");
    }
    // Lines beyond 2^32 would mean more rows than pairs, reported above as repeated first.
    line_of_pair[pair] = static_cast<uint32_t>(std::min<uint64_t>(line_number, UINT32_MAX));
    q[pair] = value;
  }

  const auto missing_it = std::find(line_of_pair.begin(), line_of_pair.end(), 0u);
  if (missing_it != line_of_pair.end()) {
    const auto missing = static_cast<uint64_t>(std::count(missing_it, line_of_pair.end(), 0u));
    const auto first = static_cast<uint64_t>(missing_it - line_of_pair.begin());
    std::string what = "no row for pair " + schema.format_pair(first);
    if (missing > 1)
      what +=
          " (" + std::to_string(missing) + " of " + std::to_string(pairs) + " pairs are missing)";
    fail(file, what);
  }
  return q;
}

void write_csv(const std::filesystem::path& path, const QTable& table) {
  const Schema& schema = table.schema;
  const auto& features = schema.features();
  const bool migrated = table.migrated();
  io_detail::BufferedWriter out(path);

  std::string header;
  for (const auto& f : features) header += f.name + ",";
  header += migrated ? "q,lo,hi,sources\n" : "q\n";
  out.write(header);

  const uint64_t pairs = schema.pair_count();
  std::vector<uint64_t> digits(features.size(), 0);
  // A row is at most: per feature 20 digits or the longest enum name, 4 doubles of <= 24
  // characters, a uint32 and separators.
  size_t row_max = 4 * 26 + 12;
  for (const auto& f : features) {
    size_t width = 21;
    for (const auto& v : f.values) width = std::max(width, v.size());
    row_max += width + 1;
  }
  for (uint64_t pair = 0; pair < pairs; ++pair) {
    char* const row = out.reserve(row_max);
    char* w = row;
    char* const row_end = row + row_max;
    for (size_t f = 0; f < features.size(); ++f) {
      const Feature& feature = features[f];
      if (feature.type == FeatureType::kInt) {
        w = std::to_chars(w, row_end, feature.min + static_cast<int64_t>(digits[f])).ptr;
      } else {
        const std::string& name = feature.values[digits[f]];
        std::memcpy(w, name.data(), name.size());
        w += name.size();
      }
      *w++ = ',';
    }
    w = format_double(w, row_end, table.q[pair]);
    if (migrated) {
      *w++ = ',';
      w = format_double(w, row_end, table.lo[pair]);
      *w++ = ',';
      w = format_double(w, row_end, table.hi[pair]);
      *w++ = ',';
      w = std::to_chars(w, row_end, table.sources[pair]).ptr;
    }
    *w++ = '\n';
    out.commit(static_cast<size_t>(w - row));
    // Next pair in index order: the odometer over all features, the last fastest.
    for (size_t f = features.size(); f-- > 0;) {
      if (++digits[f] < features[f].size()) break;
      digits[f] = 0;
    }
  }
  out.close();
}

}  // namespace qmigrate
