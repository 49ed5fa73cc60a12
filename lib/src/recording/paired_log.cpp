// The streaming paired-log reader: a fixed buffer refilled with fread, lines split in place,
// fields as string_views, ints by std::from_chars and enum names through a hash map per column.
#include "qmigrate/paired_log.h"

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <cstring>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>

#include "common/input_file.h"
#include "qmigrate/error.h"

namespace qmigrate {
namespace {

constexpr size_t kReadChunk = size_t{1} << 20;
constexpr size_t kShownChars = 40;

std::string shown(std::string_view text) {
  if (text.size() <= kShownChars) return std::string(text);
  return std::string(text.substr(0, kShownChars)) + "...";
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r'))
    s.remove_suffix(1);
  return s;
}

// What a column of the log holds.
struct Column {
  bool is_old = false;
  bool used = false;  // an old./new. column (others are ignored)
  size_t feature = 0;
  const Feature* def = nullptr;
  std::unordered_map<std::string_view, uint64_t> enum_digits;

  std::optional<uint64_t> digit(std::string_view text) const {
    if (def->type == FeatureType::kInt) {
      int64_t v = 0;
      const char* first = text.data();
      const char* last = first + text.size();
      if (first != last && *first == '+') ++first;
      const auto r = std::from_chars(first, last, v);
      if (r.ec != std::errc() || r.ptr != last || v < def->min || v > def->max) return std::nullopt;
      return uint64_t(v) - uint64_t(def->min);
    }
    auto it = enum_digits.find(text);
    if (it == enum_digits.end()) return std::nullopt;
    return it->second;
  }
};

std::string domain_text(const Feature& f) {
  if (f.type == FeatureType::kInt) return std::to_string(f.min) + ".." + std::to_string(f.max);
  std::string out;
  for (size_t i = 0; i < f.values.size() && i < 8; ++i) out += (i ? ", " : "") + f.values[i];
  if (f.values.size() > 8) out += ", ...";
  return out;
}

}  // namespace

struct PairedLogReader::Impl {
  std::filesystem::path path;
  std::string name;  // path as shown in messages
  PairedLogOptions options;
  std::FILE* file = nullptr;
  std::vector<char> buffer;
  size_t begin = 0, end = 0;  // unread bytes: buffer[begin, end)
  bool eof = false;
  uint64_t line = 0;
  std::vector<Column> columns;
  std::vector<uint8_t> old_logged, new_logged;
  size_t old_count = 0, new_count = 0;

  [[noreturn]] void fail(uint64_t at_line, std::string message) const {
    throw Error(Error::Kind::kInvalid, name + ": line " + std::to_string(at_line) + ", " + message);
  }

  [[noreturn]] void too_long() const {
    fail(line + 1, "the line is longer than " + std::to_string(options.max_line_bytes) + " bytes");
  }

  // The next line without its newline, or nullopt at the end of the file. The view is valid
  // until the next call.
  std::optional<std::string_view> next_line() {
    size_t scan = begin;
    while (true) {
      const char* nl =
          static_cast<const char*>(std::memchr(buffer.data() + scan, '\n', end - scan));
      if (nl) {
        const size_t at = size_t(nl - buffer.data());
        if (at - begin > options.max_line_bytes) too_long();
        std::string_view out(buffer.data() + begin, at - begin);
        begin = at + 1;
        ++line;
        return out;
      }
      if (eof) {
        if (begin == end) return std::nullopt;
        if (end - begin > options.max_line_bytes) too_long();
        std::string_view out(buffer.data() + begin, end - begin);
        begin = end;
        ++line;
        return out;
      }
      if (end - begin > options.max_line_bytes) too_long();
      // Move the partial line to the front and read more.
      scan = end - begin;
      std::memmove(buffer.data(), buffer.data() + begin, end - begin);
      end -= begin;
      begin = 0;
      if (buffer.size() - end < kReadChunk) buffer.resize(end + kReadChunk);
      const size_t got = std::fread(buffer.data() + end, 1, buffer.size() - end, file);
      if (got == 0) {
        if (std::ferror(file)) throw Error(Error::Kind::kIo, name + ": cannot read the log");
        eof = true;
      }
      end += got;
    }
  }

  void read_header(const Schema& old_schema, const Schema& new_schema) {
    auto header = next_line();
    if (!header) throw Error(Error::Kind::kInvalid, name + ": the log is empty (no header line)");
    std::string_view rest = *header;
    if (rest.substr(0, 3) == "\xEF\xBB\xBF") rest.remove_prefix(3);  // UTF-8 byte order mark
    old_logged.assign(old_schema.features().size(), 0);
    new_logged.assign(new_schema.features().size(), 0);
    old_count = old_schema.features().size();
    new_count = new_schema.features().size();
    bool any_used = false;
    for (size_t column = 1;; ++column) {
      const size_t comma = rest.find(',');
      const std::string_view cell = trim(rest.substr(0, comma));
      Column c;
      const bool is_old = cell.substr(0, 4) == "old.";
      const bool is_new = cell.substr(0, 4) == "new.";
      if (is_old || is_new) {
        const Schema& schema = is_old ? old_schema : new_schema;
        const std::string feature_name(cell.substr(4));
        auto f = schema.find(feature_name);
        if (!f) {
          fail(1, "column " + std::to_string(column) + ": '" + shown(cell) +
                      "' is not a feature of " + schema.id());
        }
        auto& logged = is_old ? old_logged : new_logged;
        if (logged[*f]) {
          fail(1, "column " + std::to_string(column) + ": '" + std::string(cell) +
                      "' appears twice in the header");
        }
        logged[*f] = 1;
        c.is_old = is_old;
        c.used = true;
        c.feature = *f;
        c.def = &schema.features()[*f];
        if (c.def->type == FeatureType::kEnum) {
          for (size_t i = 0; i < c.def->values.size(); ++i)
            c.enum_digits.emplace(c.def->values[i], i);
        }
        any_used = true;
      }
      columns.push_back(std::move(c));
      if (comma == std::string_view::npos) break;
      rest.remove_prefix(comma + 1);
    }
    if (!any_used) {
      fail(1, "column 1: the header names no old.X or new.X column (features of " +
                  old_schema.id() + " and " + new_schema.id() + ")");
    }
  }
};

PairedLogReader::PairedLogReader(const std::filesystem::path& path, const Schema& old_schema,
                                 const Schema& new_schema, const PairedLogOptions& options)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.path = path;
  m.name = path.string();
  m.options = options;
  detail::require_regular_file(path, "log");  // a FIFO or a device would block or never end
  m.file = std::fopen(path.c_str(), "rb");
  if (!m.file) throw Error(Error::Kind::kIo, m.name + ": cannot open the log");
  m.buffer.resize(kReadChunk);
  m.read_header(old_schema, new_schema);
}

PairedLogReader::~PairedLogReader() {
  if (impl_ && impl_->file) std::fclose(impl_->file);
}

const std::vector<uint8_t>& PairedLogReader::old_logged() const { return impl_->old_logged; }
const std::vector<uint8_t>& PairedLogReader::new_logged() const { return impl_->new_logged; }
const std::filesystem::path& PairedLogReader::path() const { return impl_->path; }

bool PairedLogReader::next(PairedLogRow& row) {
  Impl& m = *impl_;
  std::optional<std::string_view> text;
  do {
    text = m.next_line();
    if (!text) return false;
  } while (trim(*text).empty());
  row.line = m.line;
  row.old_digits.assign(m.old_count, 0);
  row.new_digits.assign(m.new_count, 0);
  row.old_observed.assign(m.old_count, 0);
  row.new_observed.assign(m.new_count, 0);
  std::string_view rest = *text;
  size_t column = 0;
  while (true) {
    const size_t comma = rest.find(',');
    if (column >= m.columns.size()) {
      size_t fields = m.columns.size() + 1;
      for (char c : rest) fields += c == ',';
      m.fail(m.line, "column " + std::to_string(column + 1) + ": the row has " +
                         std::to_string(fields) + " fields, the header " +
                         std::to_string(m.columns.size()));
    }
    const Column& c = m.columns[column];
    if (c.used) {
      const std::string_view cell = trim(rest.substr(0, comma));
      if (!cell.empty()) {
        auto d = c.digit(cell);
        if (!d) {
          m.fail(m.line, "column " + std::to_string(column + 1) + " (" +
                             (c.is_old ? "old." : "new.") + c.def->name + "): '" + shown(cell) +
                             "' is outside its domain " + domain_text(*c.def));
        }
        (c.is_old ? row.old_digits : row.new_digits)[c.feature] = *d;
        (c.is_old ? row.old_observed : row.new_observed)[c.feature] = 1;
      }
    }
    ++column;
    if (comma == std::string_view::npos) break;
    rest.remove_prefix(comma + 1);
  }
  if (column != m.columns.size()) {
    m.fail(m.line, "column " + std::to_string(column) + ": the row has " + std::to_string(column) +
                       " fields, the header " + std::to_string(m.columns.size()));
  }
  return true;
}

// ---- writer ----

struct PairedLogWriter::Impl {
  std::filesystem::path path;
  std::FILE* file = nullptr;
  const Schema* old_schema = nullptr;
  const Schema* new_schema = nullptr;
  std::vector<uint64_t> old_digits, new_digits;
  std::string line;
  uint64_t rows = 0;

  [[noreturn]] void io_error(const std::string& what) const {
    throw Error(Error::Kind::kIo, path.string() + ": " + what);
  }
  void put(const std::string& text) {
    if (std::fwrite(text.data(), 1, text.size(), file) != text.size()) {
      io_error("cannot write the log");
    }
  }
  void append_values(const Schema& schema, std::span<const uint64_t> digits, const char* side) {
    const auto& features = schema.features();
    if (digits.size() != features.size()) {
      throw Error(Error::Kind::kInvalid, path.string() + ": row " + std::to_string(rows + 1) +
                                             ": " + std::to_string(digits.size()) + " " + side +
                                             " digits for the " + std::to_string(features.size()) +
                                             " features of " + schema.id());
    }
    for (size_t f = 0; f < features.size(); ++f) {
      if (digits[f] >= features[f].size()) {
        throw Error(Error::Kind::kInvalid, path.string() + ": row " + std::to_string(rows + 1) +
                                               ": digit " + std::to_string(digits[f]) + " of " +
                                               side + "." + features[f].name +
                                               " is outside its domain");
      }
      if (!line.empty()) line += ',';
      line += features[f].value_text(digits[f]);
    }
  }
};

PairedLogWriter::PairedLogWriter(const std::filesystem::path& path, const Schema& old_schema,
                                 const Schema& new_schema)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.path = path;
  m.old_schema = &old_schema;
  m.new_schema = &new_schema;
  m.old_digits.resize(old_schema.features().size());
  m.new_digits.resize(new_schema.features().size());
  m.file = std::fopen(path.c_str(), "wb");
  if (!m.file) m.io_error("cannot create the log");
  std::string header;
  for (const Feature& f : old_schema.features())
    header += (header.empty() ? "old." : ",old.") + f.name;
  for (const Feature& f : new_schema.features()) header += ",new." + f.name;
  m.put(header + "\n");
}

PairedLogWriter::~PairedLogWriter() {
  if (impl_ && impl_->file) std::fclose(impl_->file);
}

void PairedLogWriter::write(std::span<const uint64_t> old_digits,
                            std::span<const uint64_t> new_digits) {
  Impl& m = *impl_;
  if (!m.file) m.io_error("the log is closed");
  m.line.clear();
  m.append_values(*m.old_schema, old_digits, "old");
  m.append_values(*m.new_schema, new_digits, "new");
  m.line += '\n';
  m.put(m.line);
  ++m.rows;
}

void PairedLogWriter::write_pairs(uint64_t old_pair, uint64_t new_pair) {
  Impl& m = *impl_;
  if (old_pair >= m.old_schema->pair_count() || new_pair >= m.new_schema->pair_count()) {
    throw Error(Error::Kind::kInvalid, m.path.string() + ": row " + std::to_string(m.rows + 1) +
                                           ": a pair index beyond the schemas' pairs");
  }
  m.old_schema->decode_pair(old_pair, m.old_digits);
  m.new_schema->decode_pair(new_pair, m.new_digits);
  write(m.old_digits, m.new_digits);
}

uint64_t PairedLogWriter::rows() const { return impl_->rows; }

void PairedLogWriter::close() {
  Impl& m = *impl_;
  if (!m.file) return;
  std::FILE* f = m.file;
  m.file = nullptr;
  const bool flushed = std::fflush(f) == 0 && !std::ferror(f);
  const bool closed = std::fclose(f) == 0;
  if (!flushed || !closed) m.io_error("cannot write the log");
}

}  // namespace qmigrate
