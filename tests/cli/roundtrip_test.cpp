// import -> export round trips through the real binary: CSV and npy, bit-exact.
#include <gtest/gtest.h>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

class RoundTrip : public ::testing::Test {
 protected:
  TempDir dir;
  Toy toy = write_toy(dir.path());
};

TEST_F(RoundTrip, CsvImportExportIsBitExact) {
  const auto q = awkward_doubles(8, 5);
  write_toy1_csv(dir / "in.csv", q);
  auto r = run(
      {"import", dir.str("t.db"), "--schema", toy.schema1.string(), "--csv", dir.str("in.csv")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("toy@1"), std::string::npos) << r;
  r = run({"export", dir.str("t.db"), "--csv", dir.str("out.csv")});
  ASSERT_EQ(r.code, 0) << r;
  const auto rows = parse_csv(read_bytes(dir / "out.csv"));
  ASSERT_EQ(rows.size(), 9u);
  EXPECT_EQ(rows[0], (std::vector<std::string>{"x", "act", "q"}));
  for (size_t i = 0; i < 8; ++i) {
    EXPECT_EQ(rows[i + 1][0], std::to_string(i / 2));
    EXPECT_EQ(rows[i + 1][1], i % 2 ? "b" : "a");
    const double back = std::strtod(rows[i + 1][2].c_str(), nullptr);
    EXPECT_EQ(std::bit_cast<uint64_t>(back), std::bit_cast<uint64_t>(q[i])) << rows[i + 1][2];
  }
  // And the exported file imports again to the same content.
  r = run(
      {"import", dir.str("t2.db"), "--schema", toy.schema1.string(), "--csv", dir.str("out.csv")});
  ASSERT_EQ(r.code, 0) << r;
  r = run({"export", dir.str("t2.db"), "toy@1", "--csv", dir.str("out2.csv")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(read_bytes(dir / "out.csv"), read_bytes(dir / "out2.csv"));
}

TEST_F(RoundTrip, NpyImportExportIsByteIdentical) {
  const auto q = awkward_doubles(8, 9);
  const std::string npy = npy_bytes("<f8", "(4, 2)", f8_bytes(q));
  write_bytes(dir / "in.npy", npy);
  auto r = run({"import", dir.str("t.db"), "--schema", toy.schema1.string(), "--npy",
                dir.str("in.npy"), "--name", "trained"});
  ASSERT_EQ(r.code, 0) << r;
  r = run({"export", dir.str("t.db"), "trained", "--npy", dir.str("out.npy")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(read_bytes(dir / "out.npy"), npy);
  // npy -> CSV -> npy keeps every bit too.
  r = run({"export", dir.str("t.db"), "--csv", dir.str("mid.csv")});
  ASSERT_EQ(r.code, 0) << r;
  r = run(
      {"import", dir.str("t2.db"), "--schema", toy.schema1.string(), "--csv", dir.str("mid.csv")});
  ASSERT_EQ(r.code, 0) << r;
  r = run({"export", dir.str("t2.db"), "--npy", dir.str("out2.npy")});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(read_bytes(dir / "out2.npy"), npy);
}

TEST_F(RoundTrip, Float32NpyImportsExactly) {
  std::vector<float> f = {0.5f, -0.0f, 1e-40f, 3.4e38f, -1.25f, 7.0f, 0.1f, 2.0f};
  std::string data(f.size() * 4, '\0');
  std::memcpy(data.data(), f.data(), data.size());
  write_bytes(dir / "in.npy", npy_bytes("<f4", "(4, 2)", data));
  auto r = run(
      {"import", dir.str("t.db"), "--schema", toy.schema1.string(), "--npy", dir.str("in.npy")});
  ASSERT_EQ(r.code, 0) << r;
  r = run({"export", dir.str("t.db"), "--npy", dir.str("out.npy")});
  ASSERT_EQ(r.code, 0) << r;
  const auto back = read_npy_f8(dir / "out.npy");
  ASSERT_EQ(back.size(), 8u);
  for (size_t i = 0; i < 8; ++i)
    EXPECT_EQ(std::bit_cast<uint64_t>(back[i]), std::bit_cast<uint64_t>(double(f[i])));
}

TEST_F(RoundTrip, ReplaceOverwritesAnImportedTable) {
  write_toy1_csv(dir / "a.csv", std::vector<double>(8, 1.0));
  write_toy1_csv(dir / "b.csv", std::vector<double>(8, 2.0));
  ASSERT_EQ(
      run({"import", dir.str("t.db"), "--schema", toy.schema1.string(), "--csv", dir.str("a.csv")})
          .code,
      0);
  const std::string before = snapshot(dir / "t.db");
  const auto r =
      run({"import", dir.str("t.db"), "--schema", toy.schema1.string(), "--csv", dir.str("b.csv")});
  EXPECT_ONE_LINE_ERROR(r, 1, "t.db");
  EXPECT_NE(r.err.find("--replace"), std::string::npos);
  EXPECT_EQ(snapshot(dir / "t.db"), before);
  ASSERT_EQ(run({"import", dir.str("t.db"), "--schema", toy.schema1.string(), "--csv",
                 dir.str("b.csv"), "--replace"})
                .code,
            0);
  ASSERT_EQ(run({"export", dir.str("t.db"), "--npy", dir.str("out.npy")}).code, 0);
  EXPECT_EQ(read_npy_f8(dir / "out.npy"), std::vector<double>(8, 2.0));
}

}  // namespace
}  // namespace qmigrate::cli_test
