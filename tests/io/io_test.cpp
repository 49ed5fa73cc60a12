// Tests of the exchange formats: bit-exact round trips and every error path of read_csv and
// read_npy (docs/reference.md, "import" and "export").
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "qmigrate/error.h"
#include "qmigrate/io.h"
#include "qmigrate/schema.h"

namespace qmigrate {
namespace {

namespace fs = std::filesystem;

const char* kSchemaJson = R"({
  "name": "toy", "version": 1,
  "state": [
    {"name": "x", "type": "int", "min": -2, "max": 3},
    {"name": "mode", "type": "enum", "values": ["off", "on"]}
  ],
  "action": [
    {"name": "act", "type": "enum", "values": ["L", "R", "S"]}
  ]
})";

class IoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("qmigrate_io_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path file(const std::string& name) const { return dir_ / name; }
  fs::path write_text(const std::string& name, const std::string& text) const {
    std::ofstream(file(name), std::ios::binary) << text;
    return file(name);
  }
  std::string read_text(const fs::path& p) const {
    std::ifstream in(p, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }
  // The error message of read_csv / read_npy, or "" when it succeeds.
  std::string csv_error(const std::string& text) const {
    const auto p = write_text("t.csv", text);
    try {
      read_csv(p, schema_);
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), Error::Kind::kInvalid) << e.what();
      return e.what();
    }
    return "";
  }
  // A CSV of the toy schema with q = index, rows in index order.
  std::vector<std::string> good_rows() const {
    std::vector<std::string> rows;
    for (uint64_t p = 0; p < schema_.pair_count(); ++p) {
      std::vector<uint64_t> d(3);
      schema_.decode_pair(p, d);
      rows.push_back(schema_.features()[0].value_text(d[0]) + "," +
                     schema_.features()[1].value_text(d[1]) + "," +
                     schema_.features()[2].value_text(d[2]) + "," + std::to_string(p));
    }
    return rows;
  }
  static std::string join(const std::vector<std::string>& rows,
                          const std::string& header = "x,mode,act,q") {
    std::string s = header + "\n";
    for (const auto& r : rows) s += r + "\n";
    return s;
  }

  Schema schema_ = Schema::from_json(kSchemaJson, "toy.json");
  fs::path dir_;
};

std::vector<double> special_doubles(size_t n, uint32_t seed) {
  std::vector<double> v = {0.0,
                           -0.0,
                           1e308,
                           -1e308,
                           std::numeric_limits<double>::max(),
                           std::numeric_limits<double>::lowest(),
                           std::numeric_limits<double>::min(),
                           std::numeric_limits<double>::denorm_min(),
                           -std::numeric_limits<double>::denorm_min(),
                           2.2250738585072009e-308,  // largest subnormal
                           0.1,
                           1.0 / 3.0,
                           123456789012345678.0};
  std::mt19937_64 rng(seed);
  while (v.size() < n) {
    const double d = std::bit_cast<double>(rng());
    if (std::isfinite(d)) v.push_back(d);
  }
  v.resize(n);
  return v;
}

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (std::bit_cast<uint64_t>(a[i]) != std::bit_cast<uint64_t>(b[i])) return false;
  }
  return true;
}

TEST_F(IoTest, CsvRoundTripIsBitExact) {
  const Schema big = Schema::from_json(R"({"name": "big", "version": 3,
    "state": [{"name": "a", "type": "int", "min": -500, "max": 499}, {"name": "b", "type": "int", "min": 0, "max": 99}],
    "action": [{"name": "c", "type": "enum", "values": ["u", "v"]}]})",
                                       "big.json");
  QTable table{big, special_doubles(big.pair_count(), 7), {}, {}, {}};
  write_csv(file("big.csv"), table);
  EXPECT_TRUE(same_bits(read_csv(file("big.csv"), big), table.q));
}

TEST_F(IoTest, CsvWritesHeaderEnumsByNameAndIndexOrder) {
  QTable table{schema_, std::vector<double>(schema_.pair_count()), {}, {}, {}};
  for (size_t i = 0; i < table.q.size(); ++i) table.q[i] = static_cast<double>(i) / 4;
  write_csv(file("t.csv"), table);
  const std::string text = read_text(file("t.csv"));
  EXPECT_EQ(text.substr(0, text.find('\n')), "x,mode,act,q");
  EXPECT_NE(text.find("\n-2,off,L,0\n-2,off,R,0.25\n-2,off,S,0.5\n-2,on,L,0.75\n"),
            std::string::npos)
      << text;
  EXPECT_NE(text.find("\n3,on,S,8.75\n"), std::string::npos);
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 37);
}

TEST_F(IoTest, CsvOfMigratedTableHasIntervalsAndNan) {
  const uint64_t n = schema_.pair_count();
  QTable table{schema_, special_doubles(n, 3), std::vector<double>(n, 1.5),
               std::vector<double>(n, 2.5), std::vector<uint32_t>(n, 2)};
  table.lo[1] = table.hi[1] = std::numeric_limits<double>::quiet_NaN();
  table.sources[1] = 0;
  write_csv(file("m.csv"), table);
  const std::string text = read_text(file("m.csv"));
  EXPECT_EQ(text.substr(0, text.find('\n')), "x,mode,act,q,lo,hi,sources");
  EXPECT_NE(text.find(",nan,nan,0\n"), std::string::npos);
  EXPECT_NE(text.find(",1.5,2.5,2\n"), std::string::npos);
  // The exported lo, hi and sources columns are ignored on import.
  EXPECT_TRUE(same_bits(read_csv(file("m.csv"), schema_), table.q));
}

TEST_F(IoTest, CsvColumnsAndRowsInAnyOrderCrlfAndBom) {
  auto rows = good_rows();
  std::vector<std::string> reordered;
  for (const auto& r : rows) {  // "x,mode,act,q" -> "q,act,lo,x,mode"
    std::vector<std::string> f;
    std::stringstream ss(r);
    for (std::string t; std::getline(ss, t, ',');) f.push_back(t);
    reordered.push_back(f[3] + "," + f[2] + ",7," + f[0] + "," + f[1]);
  }
  std::mt19937 rng(1);
  std::shuffle(reordered.begin(), reordered.end(), rng);
  std::string text = "\xEF\xBB\xBFq,act,lo,x,mode\r\n";
  for (const auto& r : reordered) text += r + "\r\n";
  const auto p = write_text("t.csv", text);
  const auto q = read_csv(p, schema_);
  for (size_t i = 0; i < q.size(); ++i) EXPECT_EQ(q[i], static_cast<double>(i));
  // No trailing newline, several trailing newlines, spaces around fields.
  std::string no_nl = join(rows);
  no_nl.pop_back();
  EXPECT_EQ(csv_error(no_nl), "");
  EXPECT_EQ(csv_error(join(rows) + "\n\n"), "");
  rows[0] = " -2 , off ,L, 0 ";
  EXPECT_EQ(csv_error(join(rows, "x, mode ,act,q")), "");
}

TEST_F(IoTest, CsvMissingRowNamesThePair) {
  auto rows = good_rows();
  rows.erase(rows.begin() + 4);
  rows.erase(rows.begin() + 9);
  const std::string e = csv_error(join(rows));
  EXPECT_NE(e.find("t.csv"), std::string::npos) << e;
  EXPECT_NE(e.find("no row for pair x=-2,mode=on,act=R"), std::string::npos) << e;
  EXPECT_NE(e.find("2 of 36 pairs are missing"), std::string::npos) << e;
}

TEST_F(IoTest, CsvRepeatedRowGivesBothLines) {
  auto rows = good_rows();
  rows[10] = rows[2];
  const std::string e = csv_error(join(rows));
  EXPECT_NE(e.find("t.csv:12: repeated pair x=-2,mode=off,act=S (first at line 4)"),
            std::string::npos)
      << e;
}

TEST_F(IoTest, CsvOutOfDomainGivesLineAndColumn) {
  auto rows = good_rows();
  rows[5] = "4,on,S,1";
  std::string e = csv_error(join(rows));
  EXPECT_NE(e.find("t.csv:7: column 1 (x): '4' is not in the domain -2..3"), std::string::npos)
      << e;
  rows[5] = "-1,of,S,1";
  e = csv_error(join(rows));
  EXPECT_NE(e.find("t.csv:7: column 2 (mode): 'of' is not in one of off, on"), std::string::npos)
      << e;
  rows[5] = "1.5,on,S,1";
  EXPECT_NE(csv_error(join(rows)).find("t.csv:7: column 1 (x)"), std::string::npos);
  rows[5] = ",on,S,1";
  EXPECT_NE(csv_error(join(rows)).find("t.csv:7: column 1 (x)"), std::string::npos);
}

TEST_F(IoTest, CsvBadQValues) {
  const std::pair<std::string, std::string> cases[] = {
      {"abc", "is not a number"},        {"nan", "is not a finite number"},
      {"inf", "is not a finite number"}, {"-inf", "is not a finite number"},
      {"1e400", "overflows float64"},    {"-1e999999999", "overflows float64"},
      {"1e-400", "underflows float64"},  {"-0.1e-9999", "underflows float64"},
      {"", "is not a number"},           {"1.0x", "is not a number"},
      {"0x10", "is not a number"}};
  for (const auto& [bad, what] : cases) {
    auto rows = good_rows();
    rows[0] = "-2,off,L," + bad;
    const std::string e = csv_error(join(rows));
    EXPECT_NE(e.find("t.csv:2: column 4 (q): '" + bad + "' " + what), std::string::npos)
        << bad << ": " << e;
  }
  auto rows = good_rows();
  rows[0] = "-2,off,L,1e-320";  // a subnormal is a fine value
  EXPECT_EQ(csv_error(join(rows)), "");
}

TEST_F(IoTest, CsvHeaderErrors) {
  const auto rows = good_rows();
  EXPECT_NE(csv_error(join(rows, "x,mode,act,q,extra")).find("t.csv:1: unknown column 'extra'"),
            std::string::npos);
  EXPECT_NE(csv_error(join(rows, "x,mode,q")).find("t.csv:1: missing column 'act'"),
            std::string::npos);
  EXPECT_NE(csv_error(join(rows, "x,mode,act")).find("t.csv:1: missing column 'q'"),
            std::string::npos);
  EXPECT_NE(csv_error(join(rows, "x,mode,act,x,q")).find("t.csv:1: column 'x' appears twice"),
            std::string::npos);
  EXPECT_NE(csv_error(join(rows, "\"x\",mode,act,q")).find("quoted fields are not supported"),
            std::string::npos);
  EXPECT_NE(csv_error("").find("t.csv: the file is empty"), std::string::npos);
}

TEST_F(IoTest, CsvRowShapeErrors) {
  auto rows = good_rows();
  rows[3] = "-2,on,L";
  EXPECT_NE(csv_error(join(rows)).find("t.csv:5: expected 4 fields as in the header, found 3"),
            std::string::npos);
  rows[3] = "-2,on,L,1,2";
  EXPECT_NE(csv_error(join(rows)).find("t.csv:5: expected 4 fields as in the header, found 5"),
            std::string::npos);
  rows[3] = "-2,\"on\",L,1";
  EXPECT_NE(csv_error(join(rows)).find("t.csv:5: column 2 (mode): quoted fields are not supported"),
            std::string::npos);
  rows[3] = "";
  EXPECT_NE(csv_error(join(rows)).find("t.csv:5: empty line"), std::string::npos);
}

TEST_F(IoTest, WriteIntoAMissingDirectoryNamesTheFile) {
  QTable table{schema_, std::vector<double>(schema_.pair_count()), {}, {}, {}};
  for (const auto& p : {file("no/such/dir/t.csv"), file("no/such/dir/t.npy")}) {
    try {
      if (p.extension() == ".csv") {
        write_csv(p, table);
      } else {
        write_npy(p, table, Field::kQ);
      }
      FAIL() << p;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(p.string()), std::string::npos) << e.what();
    }
  }
}

TEST_F(IoTest, CsvMissingFile) {
  try {
    read_csv(file("nope.csv"), schema_);
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kNotFound);
    EXPECT_NE(std::string(e.what()).find("nope.csv"), std::string::npos);
  }
}

// --- npy -------------------------------------------------------------------------------------

std::string npy_bytes(const std::string& dict, const std::string& data, int major = 1) {
  std::string header = dict;
  const size_t prefix = major == 1 ? 10 : 12;
  while ((prefix + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::string s = "\x93NUMPY";
  s += static_cast<char>(major);
  s += '\0';
  const auto len = static_cast<uint32_t>(header.size());
  s += static_cast<char>(len & 0xff);
  s += static_cast<char>((len >> 8) & 0xff);
  if (major != 1) {
    s += static_cast<char>((len >> 16) & 0xff);
    s += static_cast<char>(len >> 24);
  }
  return s + header + data;
}

template <class T>
std::string raw(const std::vector<double>& v, bool big_endian) {
  std::string s;
  for (double d : v) {
    const T t = static_cast<T>(d);
    char b[sizeof(T)];
    std::memcpy(b, &t, sizeof(T));
    if (big_endian) std::reverse(b, b + sizeof(T));
    s.append(b, sizeof(T));
  }
  return s;
}

class NpyTest : public IoTest {
 protected:
  std::string npy_error(const std::string& bytes) const {
    const auto p = write_text("t.npy", bytes);
    try {
      read_npy(p, schema_);
    } catch (const Error& e) {
      return e.what();
    }
    return "";
  }
  std::string dict(const std::string& descr, const std::string& shape = "(12, 3)",
                   const std::string& fortran = "False") const {
    return "{'descr': '" + descr + "', 'fortran_order': " + fortran + ", 'shape': " + shape + ", }";
  }
  std::vector<double> values() const {
    std::vector<double> v(schema_.pair_count());
    for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<double>(i) * 0.5 - 3;
    return v;
  }
};

TEST_F(NpyTest, RoundTripIsBitExact) {
  const uint64_t n = schema_.pair_count();
  QTable table{schema_, special_doubles(n, 11), {}, {}, {}};
  write_npy(file("q.npy"), table, Field::kQ);
  EXPECT_TRUE(same_bits(read_npy(file("q.npy"), schema_), table.q));
  const std::string bytes = read_text(file("q.npy"));
  EXPECT_EQ(bytes.size(), 128 + n * 8);
  EXPECT_EQ(bytes.substr(0, 8), std::string("\x93NUMPY\x01\x00", 8));
  EXPECT_EQ(bytes.substr(10, 60), "{'descr': '<f8', 'fortran_order': False, 'shape': (12, 3), }");
  EXPECT_EQ(bytes[127], '\n');
}

TEST_F(NpyTest, WritesEveryFieldOfAMigratedTable) {
  const uint64_t n = schema_.pair_count();
  QTable table{schema_, values(), std::vector<double>(n, -1), std::vector<double>(n, 4),
               std::vector<uint32_t>(n, 3)};
  table.lo[0] = std::numeric_limits<double>::quiet_NaN();
  table.sources[0] = 0;
  write_npy(file("s.npy"), table, Field::kSources);
  const std::string bytes = read_text(file("s.npy"));
  double first, second;
  std::memcpy(&first, bytes.data() + 128, 8);
  std::memcpy(&second, bytes.data() + 136, 8);
  EXPECT_EQ(first, 0.0);
  EXPECT_EQ(second, 3.0);
  write_npy(file("hi.npy"), table, Field::kHi);
  EXPECT_EQ(read_npy(file("hi.npy"), schema_), table.hi);
  write_npy(file("lo.npy"), table, Field::kLo);  // NaN is written; reading it back as q is refused
  EXPECT_NE(npy_error(read_text(file("lo.npy"))).find("is not finite"), std::string::npos);
  QTable plain{schema_, values(), {}, {}, {}};
  EXPECT_THROW(write_npy(file("x.npy"), plain, Field::kLo), Error);
}

TEST_F(NpyTest, ReadsFloat32AndBigEndianAndVersion2) {
  const auto v = values();
  for (const auto& [descr, data] :
       std::vector<std::pair<std::string, std::string>>{{"<f8", raw<double>(v, false)},
                                                        {">f8", raw<double>(v, true)},
                                                        {"<f4", raw<float>(v, false)},
                                                        {">f4", raw<float>(v, true)}}) {
    for (int major : {1, 2, 3}) {
      const auto p = write_text("t.npy", npy_bytes(dict(descr), data, major));
      EXPECT_EQ(read_npy(p, schema_), v) << descr << " v" << major;
    }
  }
  // numpy's own spelling variants: double quotes, no trailing comma, key order.
  const auto p = write_text(
      "t.npy", npy_bytes("{\"shape\": (12,3), \"fortran_order\": False, \"descr\": \"<f8\"}",
                         raw<double>(v, false)));
  EXPECT_EQ(read_npy(p, schema_), v);
}

TEST_F(NpyTest, WrongShapeNamesFoundAndExpected) {
  const auto v = values();
  EXPECT_NE(npy_error(npy_bytes(dict("<f8", "(3, 12)"), raw<double>(v, false)))
                .find("t.npy: shape (3, 12) does not match toy@1, which needs (12, 3)"),
            std::string::npos);
  EXPECT_NE(npy_error(npy_bytes(dict("<f8", "(36,)"), raw<double>(v, false)))
                .find("shape (36,) does not match"),
            std::string::npos);
  EXPECT_NE(npy_error(npy_bytes(dict("<f8", "(12, 3, 1)"), raw<double>(v, false)))
                .find("shape (12, 3, 1)"),
            std::string::npos);
  EXPECT_NE(npy_error(npy_bytes(dict("<f8", "()"), raw<double>(v, false))).find("shape ()"),
            std::string::npos);
}

TEST_F(NpyTest, WrongDtypeOrOrder) {
  const auto v = values();
  for (const std::string descr : {"<i8", "<f2", "|u1", "=f8", "<c16", "O"}) {
    EXPECT_NE(npy_error(npy_bytes(dict(descr), raw<double>(v, false)))
                  .find("t.npy: dtype '" + descr + "' is not supported"),
              std::string::npos)
        << descr;
  }
  EXPECT_NE(npy_error(npy_bytes(dict("<f8", "(12, 3)", "True"), raw<double>(v, false)))
                .find("fortran_order True"),
            std::string::npos);
}

TEST_F(NpyTest, SizeIsCheckedAgainstTheShape) {
  auto data = raw<double>(values(), false);
  EXPECT_NE(npy_error(npy_bytes(dict("<f8"), data.substr(0, data.size() - 1))).find("(truncated)"),
            std::string::npos);
  EXPECT_NE(npy_error(npy_bytes(dict("<f8"), data + "x")).find("holds 289 data bytes"),
            std::string::npos);
  // A huge shape is refused from the file size, before allocating.
  const Schema big = Schema::from_json(R"({"name": "big", "version": 1,
    "state": [{"name": "a", "type": "int", "min": 0, "max": 16777215}],
    "action": [{"name": "c", "type": "int", "min": 0, "max": 15}]})",
                                       "big.json");
  const auto p = write_text("big.npy", npy_bytes(dict("<f8", "(16777216, 16)"), data));
  EXPECT_THROW(read_npy(p, big), Error);
}

TEST_F(NpyTest, MalformedHeaders) {
  const auto data = raw<double>(values(), false);
  EXPECT_NE(npy_error("not an npy file at all").find("t.npy: not an npy file"), std::string::npos);
  EXPECT_NE(npy_error("\x93NUM").find("not an npy file"), std::string::npos);
  EXPECT_NE(npy_error(npy_bytes(dict("<f8"), data, 4)).find("version 4.0 is not supported"),
            std::string::npos);
  EXPECT_NE(
      npy_error(npy_bytes("{'descr': '<f8', 'shape': (12, 3)}", data)).find("malformed npy header"),
      std::string::npos);
  EXPECT_NE(
      npy_error(
          npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (12, 3), 'x': 1}", data))
          .find("unknown key 'x'"),
      std::string::npos);
  EXPECT_NE(npy_error(npy_bytes("{'descr': '<f8', 'fortran_order': Fals, 'shape': (12, 3)}", data))
                .find("malformed npy header"),
            std::string::npos);
  EXPECT_NE(
      npy_error(npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (12, -3)}", data))
          .find("malformed npy header"),
      std::string::npos);
  EXPECT_NE(
      npy_error(
          npy_bytes(
              "{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999999999999999, 3)}",
              data))
          .find("too large"),
      std::string::npos);
  // The header length points past the end of the file.
  std::string s = npy_bytes(dict("<f8"), "");
  s[8] = '\xff';
  s[9] = '\x7f';
  EXPECT_NE(npy_error(s).find("truncated npy header"), std::string::npos);
  // A v2 header length beyond the bound.
  s = npy_bytes(dict("<f8"), data, 2);
  s[10] = '\x10';
  EXPECT_NE(npy_error(s).find("too large"), std::string::npos);
}

TEST_F(NpyTest, NonFiniteValueGivesTheIndex) {
  auto v = values();
  v[3 * 3 + 2] = std::numeric_limits<double>::infinity();
  const std::string e = npy_error(npy_bytes(dict("<f8"), raw<double>(v, false)));
  EXPECT_NE(e.find("t.npy: value at [3, 2] (x=-1,mode=on,act=S) is not finite"), std::string::npos)
      << e;
}

}  // namespace
}  // namespace qmigrate
