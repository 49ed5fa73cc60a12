// CSV import/export (docs/reference.md, "import" and "export"). The reader makes one pass over the
// file read in one piece: every field is a string_view, ints are parsed with std::from_chars, enum
// names are looked up per column, q with std::from_chars (exact, locale-free). Quoted fields are
// not supported (no feature name or value needs them) and are reported as such.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "common/input_file.h"
#include "common/names.h"
#include "io/file_util.h"
#include "qmigrate/error.h"
#include "qmigrate/io.h"

namespace qmigrate {

namespace {

using detail::display;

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

// The lines of the file's text (LF or CRLF), numbered from 1.
class Lines {
 public:
  explicit Lines(std::string_view text) : p_(text.data()), end_(text.data() + text.size()) {
    if (text.size() >= 3 && std::memcmp(p_, "\xEF\xBB\xBF", 3) == 0) p_ += 3;  // UTF-8 BOM
  }
  bool done() const { return p_ == end_; }
  uint64_t number() const { return number_; }
  // True when only line breaks are left: empty lines are tolerated at the end only.
  bool rest_is_blank() const {
    return std::all_of(p_, end_, [](char c) { return c == '\n' || c == '\r'; });
  }
  std::string_view next() {
    const char* nl = static_cast<const char*>(std::memchr(p_, '\n', size_t(end_ - p_)));
    const char* line_end = nl ? nl : end_;
    std::string_view line(p_, size_t(line_end - p_));
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    p_ = nl ? nl + 1 : end_;
    ++number_;
    return line;
  }

 private:
  const char* p_;
  const char* end_;
  uint64_t number_ = 0;
};

// What each column of the header is: a feature index, kQColumn or kIgnored.
struct Columns {
  std::vector<size_t> role;
  std::vector<std::string> name;
};

Columns parse_header(std::string_view header, const Schema& schema, const std::string& file) {
  const auto& features = schema.features();
  const std::string where = file + ":1";
  Columns columns;
  std::vector<int> seen(features.size(), 0);
  bool has_q = false;
  size_t start = 0;
  while (true) {
    const size_t comma = header.find(',', start);
    const std::string_view name = trim(header.substr(
        start, comma == std::string_view::npos ? std::string_view::npos : comma - start));
    if (!name.empty() && name.front() == '"')
      fail(where, "quoted fields are not supported (column " +
                      std::to_string(columns.role.size() + 1) + ")");
    for (const auto& other : columns.name) {
      if (other == name) fail(where, "column '" + detail::quoted_name(name) + "' appears twice");
    }
    if (name == "q") {
      columns.role.push_back(kQColumn);
      has_q = true;
    } else if (name == "lo" || name == "hi" || name == "sources") {
      columns.role.push_back(kIgnored);
    } else if (const auto f = schema.find(name)) {
      columns.role.push_back(*f);
      seen[*f] = 1;
    } else {
      fail(where, "unknown column '" + detail::quoted_name(name) + "' (expected the features of " +
                      schema.id() + " and q; lo, hi and sources are ignored)");
    }
    columns.name.emplace_back(name);
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  for (size_t f = 0; f < features.size(); ++f) {
    if (!seen[f])
      fail(where, "missing column '" + features[f].name +
                      "' (the header must name every feature of " + schema.id() + " and q)");
  }
  if (!has_q) fail(where, "missing column 'q'");
  return columns;
}

// A q field as std::from_chars reads it: a finite float64 (inf and nan are refused), within the
// range (1e400 overflows) and not rounded to zero from a nonzero value (1e-400 underflows).
double parse_q(std::string_view field, const std::function<std::string()>& where) {
  const char* first = field.data();
  const char* last = first + field.size();
  if (first != last && *first == '+') ++first;
  double value = 0;
  const auto r = std::from_chars(first, last, value);
  std::string quoted = "'";  // appended: GCC 12 warns (-Wrestrict) falsely on "'" + std::string
  quoted += detail::quoted_name(field);
  quoted += '\'';
  if (r.ptr != last || first == last ||
      (r.ec != std::errc() && r.ec != std::errc::result_out_of_range))
    fail(where(), quoted + " is not a number");
  if (r.ec == std::errc::result_out_of_range) {
    // from_chars leaves the value alone; strtod tells overflow (HUGE_VAL) from underflow.
    const double approx = std::strtod(std::string(first, last).c_str(), nullptr);
    if (std::isinf(approx))
      fail(where(), quoted + " overflows float64 (its magnitude exceeds 1.8e308)");
    if (approx != 0) return approx;  // a subnormal float64: representable, if not exactly
    fail(where(), quoted +
                      " underflows float64 (its magnitude is below 4.9e-324, the smallest "
                      "nonzero float64); write 0 if that is meant");
  }
  if (!std::isfinite(value)) fail(where(), quoted + " is not a finite number");
  return value;
}

// One data line: its pair index and q.
struct Row {
  uint64_t pair = 0;
  double q = 0;
};

class RowParser {
 public:
  RowParser(const Schema& schema, const Columns& columns, const std::string& file)
      : columns_(columns), file_(file) {
    const auto& features = schema.features();
    lookups_.reserve(features.size());
    for (size_t f = 0; f < features.size(); ++f) {
      lookups_.emplace_back(features[f]);
      strides_.push_back(schema.pair_stride(f));
    }
  }

  Row parse(std::string_view line, uint64_t line_number) const {
    const size_t count = columns_.role.size();
    auto where = [&] { return file_ + ":" + std::to_string(line_number); };
    Row row;
    size_t start = 0;
    for (size_t c = 0; c < count; ++c) {
      size_t stop = line.size();
      if (c + 1 < count) {
        const size_t comma = line.find(',', start);
        if (comma == std::string_view::npos) fail(where(), field_count_text(c + 1));
        stop = comma;
      } else if (line.find(',', start) != std::string_view::npos) {
        const auto extra = static_cast<size_t>(
            std::count(line.begin() + static_cast<std::ptrdiff_t>(start), line.end(), ','));
        fail(where(), field_count_text(count + extra));
      }
      std::string_view field = trim(line.substr(start, stop - start));
      start = stop + 1;
      const size_t role = columns_.role[c];
      if (role == kIgnored) continue;
      auto where_column = [&] {
        return where() + ": column " + std::to_string(c + 1) + " (" + columns_.name[c] + ")";
      };
      if (!field.empty() && field.front() == '"')
        fail(where_column(), "quoted fields are not supported");
      if (role == kQColumn) {
        row.q = parse_q(field, where_column);
        continue;
      }
      const auto digit = lookups_[role](field);
      if (!digit) {
        std::string message = "'";  // appended, as above
        message += detail::quoted_name(field);
        message += "' is not in ";
        message += lookups_[role].domain();
        fail(where_column(), message);
      }
      row.pair += *digit * strides_[role];
    }
    return row;
  }

 private:
  std::string field_count_text(size_t found) const {
    return "expected " + std::to_string(columns_.role.size()) + " fields as in the header, found " +
           std::to_string(found);
  }

  const Columns& columns_;
  const std::string& file_;
  std::vector<DigitLookup> lookups_;
  std::vector<uint64_t> strides_;
};

// Every pair must have had a row (line_of_pair[pair] != 0).
void check_every_pair_given(const std::vector<uint32_t>& line_of_pair, const Schema& schema,
                            const std::string& file) {
  const auto missing_it = std::find(line_of_pair.begin(), line_of_pair.end(), 0u);
  if (missing_it == line_of_pair.end()) return;
  const auto missing = static_cast<uint64_t>(std::count(missing_it, line_of_pair.end(), 0u));
  const auto first = static_cast<uint64_t>(missing_it - line_of_pair.begin());
  std::string what = "no row for pair " + schema.format_pair(first);
  if (missing > 1)
    what += " (" + std::to_string(missing) + " of " + std::to_string(line_of_pair.size()) +
            " pairs are missing)";
  fail(file, what);
}

}  // namespace

std::vector<double> read_csv(const std::filesystem::path& path, const Schema& schema) {
  const std::string file = display(path);
  // No size cap: a CSV holds one row per pair, and rows beyond that are reported as repeated.
  const std::string text =
      detail::read_regular_file(path, "CSV file", std::numeric_limits<uint64_t>::max());
  Lines lines(text);
  if (lines.done())
    fail(file, "the file is empty (expected a header line with the feature names and q)");
  const Columns columns = parse_header(lines.next(), schema, file);
  const RowParser parser(schema, columns, file);

  const uint64_t pairs = schema.pair_count();
  std::vector<double> q(pairs, 0.0);
  std::vector<uint32_t> line_of_pair(pairs, 0);  // 0: not seen yet
  while (!lines.done()) {
    const std::string_view line = lines.next();
    const uint64_t number = lines.number();
    if (line.empty()) {
      if (lines.rest_is_blank()) break;
      fail(file + ":" + std::to_string(number), "empty line");
    }
    const Row row = parser.parse(line, number);
    if (line_of_pair[row.pair] != 0) {
      fail(file + ":" + std::to_string(number), "repeated pair " + schema.format_pair(row.pair) +
                                                    " (first at line " +
                                                    std::to_string(line_of_pair[row.pair]) + ")");
    }
    // Lines beyond 2^32 would mean more rows than pairs, reported above as repeated first.
    line_of_pair[row.pair] = static_cast<uint32_t>(std::min<uint64_t>(number, UINT32_MAX));
    q[row.pair] = row.q;
  }
  check_every_pair_given(line_of_pair, schema, file);
  return q;
}

struct CsvWriter::Impl {
  detail::BufferedWriter out;
  std::string file;
  Schema schema;
  bool migrated = false;
  uint64_t count = 0;
  uint64_t written = 0;
  std::vector<uint64_t> digits;  // the features' digits of the next pair
  size_t row_max = 0;            // the longest a row can be

  Impl(const std::filesystem::path& path, const Schema& table_schema, bool with_intervals,
       const OutputOptions& options)
      : out(path, options),
        file(display(path)),
        schema(table_schema),
        migrated(with_intervals),
        count(table_schema.pair_count()),
        digits(table_schema.features().size(), 0) {
    // A row is at most: per feature 20 digits or the longest enum name, 4 doubles of <= 24
    // characters, a uint32 and separators.
    row_max = 4 * 26 + 12;
    for (const auto& f : schema.features()) {
      size_t width = 21;
      for (const auto& v : f.values) width = std::max(width, v.size());
      row_max += width + 1;
    }
  }

  void row(double q, double lo, double hi, uint32_t sources) {
    const auto& features = schema.features();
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
    w = format_double(w, row_end, q);
    if (migrated) {
      *w++ = ',';
      w = format_double(w, row_end, lo);
      *w++ = ',';
      w = format_double(w, row_end, hi);
      *w++ = ',';
      w = std::to_chars(w, row_end, sources).ptr;
    }
    *w++ = '\n';
    out.commit(static_cast<size_t>(w - row));
    // Next pair in index order: the odometer over all features, the last fastest.
    for (size_t f = features.size(); f-- > 0;) {
      if (++digits[f] < features[f].size()) break;
      digits[f] = 0;
    }
  }
};

CsvWriter::CsvWriter(const std::filesystem::path& path, const Schema& schema, bool migrated,
                     const OutputOptions& options)
    : impl_(std::make_unique<Impl>(path, schema, migrated, options)) {
  std::string header;
  for (const auto& f : schema.features()) header += f.name + ",";
  header += migrated ? "q,lo,hi,sources\n" : "q\n";
  impl_->out.write(header);
}

CsvWriter::~CsvWriter() = default;

void CsvWriter::append(std::span<const double> q, std::span<const double> lo,
                       std::span<const double> hi, std::span<const uint32_t> sources) {
  Impl& s = *impl_;
  const size_t n = q.size();
  const size_t others = s.migrated ? n : 0;
  if (lo.size() != others || hi.size() != others || sources.size() != others)
    throw Error(Error::Kind::kInvalid,
                "cannot write " + s.file + ": " +
                    (s.migrated ? "lo, hi and sources must be as long as q"
                                : "a table that is not migrated has no lo, hi and sources"));
  if (n > s.count - s.written)
    throw Error(Error::Kind::kInvalid,
                "cannot write " + s.file + ": more than its " + std::to_string(s.count) + " rows");
  for (size_t i = 0; i < n; ++i) {
    if (s.migrated) {
      s.row(q[i], lo[i], hi[i], sources[i]);
    } else {
      s.row(q[i], 0, 0, 0);
    }
  }
  s.written += n;
}

void CsvWriter::close() {
  if (impl_->written != impl_->count)
    throw Error(Error::Kind::kInvalid, "cannot write " + impl_->file + ": " +
                                           std::to_string(impl_->written) + " of its " +
                                           std::to_string(impl_->count) + " rows were given");
  impl_->out.close();
}

void write_csv(const std::filesystem::path& path, const QTable& table,
               const OutputOptions& options) {
  const bool migrated = table.migrated();
  CsvWriter out(path, table.schema, migrated, options);
  if (!migrated) {
    out.append(table.q);
  } else if (table.compact()) {
    const std::vector<uint32_t> sources(table.q.size(), table.exact_sources);
    out.append(table.q, table.q, table.q, sources);
  } else {
    out.append(table.q, table.lo, table.hi, table.sources);
  }
  out.close();
}

}  // namespace qmigrate
