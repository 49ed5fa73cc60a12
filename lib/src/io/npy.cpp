// NumPy .npy import/export (docs/reference.md, "import" and "export"). The header, a Python dict
// literal, is parsed by a small bounded parser that accepts only what numpy writes (string keys;
// string, bool and integer-tuple values). The file size is checked against the shape before any
// allocation.
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "common/input_file.h"
#include "io/file_util.h"
#include "qmigrate/error.h"
#include "qmigrate/io.h"

namespace qmigrate {

namespace {

using detail::display;

constexpr char kMagic[] = "\x93NUMPY";
constexpr size_t kMagicSize = 6;
// numpy itself refuses headers above 10000 bytes by default; be a little more generous.
constexpr uint32_t kMaxHeaderSize = 1u << 16;

[[noreturn]] void fail(const std::string& file, const std::string& what) {
  throw Error(Error::Kind::kInvalid, file + ": " + what);
}

struct NpyHeader {
  std::string descr;
  bool fortran_order = false;
  std::vector<uint64_t> shape;
  bool has_descr = false, has_fortran = false, has_shape = false;
};

// Parser of the header dict: {'descr': '<f8', 'fortran_order': False, 'shape': (3, 4), }
class HeaderParser {
 public:
  HeaderParser(std::string_view text, const std::string& file) : s_(text), file_(file) {}

  NpyHeader parse() {
    NpyHeader h;
    expect('{');
    while (true) {
      skip_space();
      if (peek() == '}') {
        ++i_;
        break;
      }
      const std::string key = string_literal();
      expect(':');
      skip_space();
      if (key == "descr") {
        h.descr = string_literal();
        h.has_descr = true;
      } else if (key == "fortran_order") {
        h.fortran_order = boolean();
        h.has_fortran = true;
      } else if (key == "shape") {
        h.shape = tuple();
        h.has_shape = true;
      } else {
        fail(file_, "npy header has an unknown key '" + key + "'");
      }
      skip_space();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      expect('}');
      break;
    }
    skip_space();
    if (i_ != s_.size()) bad("unexpected text after the header dict");
    if (!h.has_descr || !h.has_fortran || !h.has_shape)
      bad("the header dict needs 'descr', 'fortran_order' and 'shape'");
    return h;
  }

 private:
  [[noreturn]] void bad(const std::string& what) { fail(file_, "malformed npy header: " + what); }
  char peek() const { return i_ < s_.size() ? s_[i_] : '\0'; }
  void skip_space() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r'))
      ++i_;
  }
  void expect(char c) {
    skip_space();
    if (peek() != c) bad(std::string("expected '") + c + "' at offset " + std::to_string(i_));
    ++i_;
  }
  std::string string_literal() {
    skip_space();
    const char quote = peek();
    if (quote != '\'' && quote != '"') bad("expected a string at offset " + std::to_string(i_));
    ++i_;
    const size_t start = i_;
    while (i_ < s_.size() && s_[i_] != quote) {
      if (s_[i_] == '\\') bad("escapes in strings are not supported");
      ++i_;
    }
    if (i_ >= s_.size()) bad("unterminated string");
    return std::string(s_.substr(start, i_++ - start));
  }
  bool boolean() {
    if (s_.substr(i_, 4) == "True") {
      i_ += 4;
      return true;
    }
    if (s_.substr(i_, 5) == "False") {
      i_ += 5;
      return false;
    }
    bad("expected True or False at offset " + std::to_string(i_));
  }
  std::vector<uint64_t> tuple() {
    expect('(');
    std::vector<uint64_t> dims;
    while (true) {
      skip_space();
      if (peek() == ')') {
        ++i_;
        return dims;
      }
      if (dims.size() >= 32) bad("too many dimensions");
      if (peek() < '0' || peek() > '9') bad("expected a dimension at offset " + std::to_string(i_));
      uint64_t v = 0;
      while (peek() >= '0' && peek() <= '9') {
        if (v > (std::numeric_limits<uint64_t>::max() - 9) / 10) bad("a dimension is too large");
        v = v * 10 + static_cast<uint64_t>(peek() - '0');
        ++i_;
      }
      if (peek() == 'L') ++i_;  // Python 2 longs
      dims.push_back(v);
      skip_space();
      if (peek() == ',') {
        ++i_;
      } else if (peek() != ')') {
        bad("expected ',' or ')' at offset " + std::to_string(i_));
      }
    }
  }

  std::string_view s_;
  const std::string& file_;
  size_t i_ = 0;
};

std::string shape_text(const std::vector<uint64_t>& shape) {
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  if (shape.size() == 1) s += ",";
  return s + ")";
}

template <class U>
U byteswap_if(U v, bool swap) {
  if (!swap) return v;
  U r = 0;
  for (size_t i = 0; i < sizeof(U); ++i) {
    r = static_cast<U>((r << 8) | (v & 0xff));
    v = static_cast<U>(v >> 8);
  }
  return r;
}

}  // namespace

std::vector<double> read_npy(const std::filesystem::path& path, const Schema& schema) {
  const std::string file = display(path);
  const uint64_t size = detail::require_regular_file(path, "npy file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(Error::Kind::kIo, "cannot open " + file);

  unsigned char prefix[12] = {};
  const size_t prefix_len = size < sizeof prefix ? static_cast<size_t>(size) : sizeof prefix;
  in.read(reinterpret_cast<char*>(prefix), static_cast<std::streamsize>(prefix_len));
  if (prefix_len < 10 || std::memcmp(prefix, kMagic, kMagicSize) != 0)
    fail(file, "not an npy file (no \\x93NUMPY magic)");
  const unsigned major = prefix[6];
  const unsigned minor = prefix[7];
  if (major < 1 || major > 3 || minor != 0) {
    throw Error(Error::Kind::kUnsupported, file + ": npy format version " + std::to_string(major) +
                                               "." + std::to_string(minor) +
                                               " is not supported (1.0, 2.0 and 3.0 are)");
  }
  uint64_t header_len = 0;
  uint64_t data_offset = 0;
  if (major == 1) {
    header_len = prefix[8] | (uint32_t{prefix[9]} << 8);
    data_offset = 10 + header_len;
  } else {
    if (prefix_len < 12) fail(file, "truncated npy header");
    header_len = prefix[8] | (uint32_t{prefix[9]} << 8) | (uint32_t{prefix[10]} << 16) |
                 (uint32_t{prefix[11]} << 24);
    data_offset = 12 + header_len;
  }
  if (header_len > kMaxHeaderSize)
    fail(file, "npy header of " + std::to_string(header_len) + " bytes is too large");
  if (data_offset > size) fail(file, "truncated npy header");

  std::string header(static_cast<size_t>(header_len), '\0');
  in.seekg(static_cast<std::streamoff>(data_offset - header_len));
  in.read(header.data(), static_cast<std::streamsize>(header_len));
  if (!in) throw Error(Error::Kind::kIo, "cannot read " + file);
  for (char c : header) {
    if (static_cast<unsigned char>(c) < 0x20 && c != '\n' && c != '\t' && c != '\r')
      fail(file, "malformed npy header: a control character");
    if (static_cast<unsigned char>(c) >= 0x7f)
      fail(file, "malformed npy header: a non-ASCII character");
  }
  const NpyHeader h = HeaderParser(header, file).parse();

  size_t item = 0;
  bool big_endian = false;
  if (h.descr == "<f8" || h.descr == ">f8") {
    item = 8;
  } else if (h.descr == "<f4" || h.descr == ">f4") {
    item = 4;
  } else {
    fail(file,
         "dtype '" + h.descr +
             "' is not supported (expected float64 or float32: '<f8', '>f8', '<f4' or '>f4')");
  }
  big_endian = h.descr[0] == '>';
  if (h.fortran_order)
    fail(file,
         "fortran_order True is not supported (save a C-order array, e.g. np.ascontiguousarray)");
  const std::vector<uint64_t> expected{schema.state_count(), schema.action_count()};
  if (h.shape != expected) {
    fail(file, "shape " + shape_text(h.shape) + " does not match " + schema.id() +
                   ", which needs " + shape_text(expected) + " (|S|, |A|)");
  }
  const uint64_t count = schema.pair_count();
  const uint64_t data_size = count * item;
  if (size - data_offset != data_size) {
    fail(file, "holds " + std::to_string(size - data_offset) + " data bytes, but shape " +
                   shape_text(h.shape) + " of " + h.descr + " needs " + std::to_string(data_size) +
                   (size - data_offset < data_size ? " (truncated)" : ""));
  }

  std::vector<double> q(count);
  const bool swap = big_endian != (std::endian::native == std::endian::big);
  const uint64_t chunk = uint64_t{1} << 20;  // values per read
  std::vector<char> buffer(static_cast<size_t>(std::min(count, chunk) * item));
  for (uint64_t done = 0; done < count;) {
    const uint64_t n = std::min(chunk, count - done);
    in.read(buffer.data(), static_cast<std::streamsize>(n * item));
    if (!in)
      throw Error(Error::Kind::kIo, "cannot read " + file + " (the file changed while reading?)");
    for (uint64_t i = 0; i < n; ++i) {
      double v;
      if (item == 8) {
        uint64_t bits;
        std::memcpy(&bits, buffer.data() + i * 8, 8);
        v = std::bit_cast<double>(byteswap_if(bits, swap));
      } else {
        uint32_t bits;
        std::memcpy(&bits, buffer.data() + i * 4, 4);
        v = static_cast<double>(std::bit_cast<float>(byteswap_if(bits, swap)));
      }
      if (!std::isfinite(v)) {
        const uint64_t index = done + i;
        fail(file, "value at [" + std::to_string(index / schema.action_count()) + ", " +
                       std::to_string(index % schema.action_count()) + "] (" +
                       schema.format_pair(index) + ") is not finite");
      }
      q[done + i] = v;
    }
    done += n;
  }
  return q;
}

struct NpyWriter::Impl {
  detail::BufferedWriter out;
  std::string file;
  uint64_t count = 0;
  uint64_t written = 0;

  Impl(const std::filesystem::path& path, const OutputOptions& options)
      : out(path, options), file(display(path)) {}

  // Room for `n` more values, else Error(kInvalid).
  void expect(uint64_t n) const {
    if (n > count - written)
      throw Error(Error::Kind::kInvalid,
                  "cannot write " + file + ": more than its " + std::to_string(count) + " values");
  }

  void put(double v) {
    const bool swap = std::endian::native == std::endian::big;
    const uint64_t bits = byteswap_if(std::bit_cast<uint64_t>(v), swap);
    char* w = out.reserve(8);
    std::memcpy(w, &bits, 8);
    out.commit(8);
  }
};

NpyWriter::NpyWriter(const std::filesystem::path& path, const Schema& schema,
                     const OutputOptions& options)
    : impl_(std::make_unique<Impl>(path, options)) {
  impl_->count = schema.pair_count();
  std::string dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (" +
                     std::to_string(schema.state_count()) + ", " +
                     std::to_string(schema.action_count()) + "), }";
  // Pad with spaces so that the data starts at a multiple of 64 bytes; the header ends in '\n'.
  const size_t total = (10 + dict.size() + 1 + 63) / 64 * 64;
  dict.append(total - 10 - dict.size() - 1, ' ');
  dict.push_back('\n');
  const auto len = static_cast<uint16_t>(dict.size());
  detail::BufferedWriter& out = impl_->out;
  out.write({kMagic, kMagicSize});
  out.put('\x01');
  out.put('\x00');
  out.put(static_cast<char>(len & 0xff));
  out.put(static_cast<char>(len >> 8));
  out.write(dict);
}

NpyWriter::~NpyWriter() = default;

void NpyWriter::append(std::span<const double> values) {
  impl_->expect(values.size());
  for (double v : values) impl_->put(v);
  impl_->written += values.size();
}

void NpyWriter::append(std::span<const uint32_t> values) {
  impl_->expect(values.size());
  for (uint32_t v : values) impl_->put(static_cast<double>(v));
  impl_->written += values.size();
}

void NpyWriter::close() {
  if (impl_->written != impl_->count)
    throw Error(Error::Kind::kInvalid, "cannot write " + impl_->file + ": " +
                                           std::to_string(impl_->written) + " of its " +
                                           std::to_string(impl_->count) + " values were given");
  impl_->out.close();
}

void write_npy(const std::filesystem::path& path, const QTable& table, Field field,
               const OutputOptions& options) {
  if (field != Field::kQ && !table.migrated()) {
    throw Error(Error::Kind::kInvalid,
                "cannot write " + display(path) +
                    ": only a migrated table has the fields lo, hi and sources");
  }
  NpyWriter out(path, table.schema, options);
  switch (field) {
    case Field::kQ:
      out.append(std::span<const double>(table.q));
      break;
    case Field::kLo:
      out.append(std::span<const double>(table.compact() ? table.q : table.lo));
      break;
    case Field::kHi:
      out.append(std::span<const double>(table.compact() ? table.q : table.hi));
      break;
    case Field::kSources:
      if (table.compact()) {
        out.append(
            std::span<const uint32_t>(std::vector<uint32_t>(table.q.size(), table.exact_sources)));
      } else {
        out.append(std::span<const uint32_t>(table.sources));
      }
      break;
  }
  out.close();
}

}  // namespace qmigrate
