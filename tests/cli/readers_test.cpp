// The readers of a multi-chunk migrated table through the real binary: export streams the
// table into the same bytes as the library's whole-table path (Store::read, then write_npy or
// write_csv), onto a file that a failed export leaves as it was; explain reads only the chunks
// of the pairs it shows and says what the whole-table explain says.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "cli_test_util.h"
#include "qmigrate/io.h"
#include "qmigrate/relation.h"
#include "qmigrate/store.h"
#include "qmigrate/transfer.h"
#include "store/store_test_util.h"

namespace qmigrate::cli_test {
namespace {

using nlohmann::json;

constexpr int kB = 2048;  // values of feature b: 2^21 pairs on both sides

std::string int_feature(const std::string& name, int size) {
  return R"({"name": ")" + name + R"(", "type": "int", "min": 0, "max": )" +
         std::to_string(size - 1) + "}";
}

// A directory for the whole suite (TempDir is per test).
class SuiteDir {
 public:
  SuiteDir()
      : path_(fs::temp_directory_path() /
              ("qmigrate_cli_" + std::to_string(::getpid()) + "_Readers")) {
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~SuiteDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  fs::path operator/(const std::string& name) const { return path_ / name; }
  std::string str(const std::string& name) const { return (path_ / name).string(); }

 private:
  fs::path path_;
};

// The refine-any shape of bench/scale_case.py at 2^21 pairs: old (a: 64, b, d: 4 | c: 4), new
// (a2: 128, b, x: 2 | c: 4); old.a == new.a2 / 2, b and c the same, d any, x read by no rule.
// Every image holds four old pairs, in q chunk a / 16 of the old table.
class Readers : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new SuiteDir;
    const SuiteDir& dir = *dir_;
    const std::string b = int_feature("b", kB), c = int_feature("c", 4);
    write_bytes(dir / "old.json", R"({"name": "r_old", "version": 1, "state": [)" +
                                      int_feature("a", 64) + ", " + b + ", " + int_feature("d", 4) +
                                      R"(], "action": [)" + c + "]}");
    write_bytes(dir / "new.json", R"({"name": "r_new", "version": 1, "state": [)" +
                                      int_feature("a2", 128) + ", " + b + ", " +
                                      int_feature("x", 2) + R"(], "action": [)" + c + "]}");
    write_bytes(dir / "relation.json", R"({"from": "r_old@1", "to": "r_new@1", "rules": [
      {"old": "a", "where": "old.a == new.a2 / 2"}, {"old": "b", "same": "b"},
      {"old": "c", "same": "c"}, {"old": "d", "any": true}]})");
    old_q_ = new std::vector<double>(awkward_doubles(size_t{64} * kB * 16, 11));
    write_bytes(dir / "old.npy",
                npy_bytes("<f8", "(" + std::to_string(64 * kB * 4) + ", 4)", f8_bytes(*old_q_)));
    auto r = run({"import", dir.str("old.db"), "--schema", dir.str("old.json"), "--npy",
                  dir.str("old.npy")});
    ASSERT_EQ(r.code, 0) << r;
    r = run({dir.str("old.db"), dir.str("new.json"), "--relation", dir.str("relation.json"), "-o",
             dir.str("new.db")});
    ASSERT_EQ(r.code, 0) << r;
  }
  static void TearDownTestSuite() {
    delete dir_;
    delete old_q_;
  }

  const SuiteDir& dir() const { return *dir_; }
  static SuiteDir* dir_;
  static std::vector<double>* old_q_;
};

SuiteDir* Readers::dir_ = nullptr;
std::vector<double>* Readers::old_q_ = nullptr;

// Damages one payload chunk of `db` in place (its checksum no longer matches).
void damage_chunk(const fs::path& db, const std::string& field, int chunk) {
  store_test::RawDb raw(db);
  const int64_t rowid = raw.query_int("SELECT rowid FROM chunks WHERE field = '" + field +
                                      "' AND chunk = " + std::to_string(chunk));
  ASSERT_GT(rowid, 0);
  raw.flip_blob_byte("chunks", "data", rowid, 4321);
}

std::vector<std::string> files_in(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& entry : fs::directory_iterator(dir)) names.push_back(entry.path().filename());
  std::sort(names.begin(), names.end());
  return names;
}

// The midrange estimate makes q the midrange of lo and hi: q's chunks are computed from theirs
// on reading, not stored, and the table `qmigrate migrate` streamed into the store is the one
// transfer() computes in memory, bit for bit.
TEST_F(Readers, MigratedQIsStoredAsTheMidrangeOfItsBounds) {
  store_test::RawDb raw(dir() / "new.db");
  EXPECT_EQ(raw.query_text("SELECT group_concat(codec, ' ') FROM (SELECT codec FROM chunks WHERE "
                           "field = 'q' ORDER BY chunk)"),
            "3 3 3 3");
  // Format 4: a migration is written block by block, with the chunked content hash.
  EXPECT_EQ(raw.query_int("PRAGMA user_version"), 4);
  EXPECT_EQ(raw.query_text("SELECT substr(content_hash, 1, 7) FROM tables"), "chunks:");
  const Schema old_schema = Schema::load_file(dir() / "old.json");
  const Schema target = Schema::load_file(dir() / "new.json");
  const Relation relation = Relation::load_file(dir() / "relation.json", old_schema, target);
  const QTable old_table = Store::open(dir() / "old.db", Store::Access::kReadOnly).read("r_old@1");
  const TransferSource sources[] = {{&old_table, &relation}};
  const QTable in_memory = transfer(target, sources, TransferOptions{}).table;
  const Store store = Store::open(dir() / "new.db", Store::Access::kReadOnly);
  EXPECT_TRUE(store_test::same_table(store.read("r_new@1"), in_memory));
  EXPECT_TRUE(store_test::same_bits(
      store
          .read("r_new@1",
                ReadOptions{.q = true, .lo = false, .hi = false, .sources = false, .pairs = {}})
          .q,
      in_memory.q));
}

TEST_F(Readers, ExportWritesTheBytesOfTheWholeTablePath) {
  const QTable table = Store::open(dir() / "new.db", Store::Access::kReadOnly).read("r_new@1");
  ASSERT_TRUE(table.migrated());
  ASSERT_EQ(table.q.size(), size_t{1} << 21);
  const std::pair<const char*, Field> fields[] = {
      {"q", Field::kQ}, {"lo", Field::kLo}, {"hi", Field::kHi}, {"sources", Field::kSources}};
  for (const auto& [name, field] : fields) {
    const fs::path streamed = dir() / (std::string(name) + ".npy");
    const fs::path whole = dir() / (std::string(name) + "-whole.npy");
    const auto r =
        run({"export", dir().str("new.db"), "--npy", streamed.string(), "--field", name});
    ASSERT_EQ(r.code, 0) << r;
    write_npy(whole, table, field);
    const std::string bytes = read_bytes(streamed);
    EXPECT_TRUE(bytes == read_bytes(whole)) << name;
    // And the data is the field itself, little-endian float64.
    std::vector<double> expected;
    if (field == Field::kSources) {
      expected.assign(table.sources.begin(), table.sources.end());
    } else {
      expected = field == Field::kQ ? table.q : field == Field::kLo ? table.lo : table.hi;
    }
    EXPECT_EQ(bytes.substr(0, 8), std::string("\x93NUMPY\x01\x00", 8));
    EXPECT_TRUE(bytes.substr(bytes.size() - expected.size() * 8) == f8_bytes(expected)) << name;
    fs::remove(streamed);
    fs::remove(whole);
  }
  const auto r = run({"export", dir().str("new.db"), "--csv", dir().str("all.csv")});
  ASSERT_EQ(r.code, 0) << r;
  write_csv(dir() / "all-whole.csv", table);
  EXPECT_TRUE(read_bytes(dir() / "all.csv") == read_bytes(dir() / "all-whole.csv"));
  fs::remove(dir() / "all.csv");
  fs::remove(dir() / "all-whole.csv");
}

TEST_F(Readers, FailedExportLeavesTheExistingFileAndNoTemporaryFile) {
  TempDir work;
  fs::copy_file(dir() / "new.db", work / "new.db");
  damage_chunk(work / "new.db", "lo", 3);  // the last of 4: read after the first 3 are written
  write_bytes(work / "lo.npy", "keep me");
  write_bytes(work / "all.csv", "keep me too");
  auto r = run({"export", work.str("new.db"), "--npy", work.str("lo.npy"), "--field", "lo"});
  EXPECT_ONE_LINE_ERROR(r, 1, work.str("new.db"));
  EXPECT_NE(r.err.find("field lo, chunk 3: checksum mismatch"), std::string::npos) << r;
  r = run({"export", work.str("new.db"), "--csv", work.str("all.csv")});
  EXPECT_ONE_LINE_ERROR(r, 1, "field lo, chunk 3: checksum mismatch");
  EXPECT_EQ(read_bytes(work / "lo.npy"), "keep me");
  EXPECT_EQ(read_bytes(work / "all.csv"), "keep me too");
  EXPECT_EQ(files_in(work.path()), (std::vector<std::string>{"all.csv", "lo.npy", "new.db"}));
  // The fields that are intact still export.
  r = run({"export", work.str("new.db"), "--npy", work.str("hi.npy"), "--field", "hi"});
  EXPECT_EQ(r.code, 0) << r;
}

// What `explain --json` says, checked against the library's explain() over the whole table.
void expect_explained_as_in_memory(const RunResult& r, const QTable& old_table,
                                   const Relation& relation, const Schema& target, uint64_t pair) {
  ASSERT_EQ(r.code, 0) << r;
  const json doc = json::parse(r.out);
  const TransferSource sources[] = {{&old_table, &relation}};
  const PairExplanation e = explain(target, sources, pair, TransferOptions{});
  EXPECT_EQ(doc["index"], pair);
  ASSERT_EQ(doc["sources"].size(), 1u);
  const json& image = doc["sources"][0]["image"];
  ASSERT_EQ(image.size(), e.sources[0].image.size());
  ASSERT_EQ(image.size(), 4u);  // d any: four old pairs
  for (size_t k = 0; k < image.size(); ++k) {
    EXPECT_EQ(image[k]["index"], e.sources[0].image[k]);
    EXPECT_EQ(std::bit_cast<uint64_t>(image[k]["q"].get<double>()),
              std::bit_cast<uint64_t>(e.sources[0].values[k]));
  }
  EXPECT_EQ(doc["lo"].get<double>(), e.lo);
  EXPECT_EQ(doc["hi"].get<double>(), e.hi);
  EXPECT_EQ(std::bit_cast<uint64_t>(doc["q"].get<double>()), std::bit_cast<uint64_t>(e.q));
}

TEST_F(Readers, ExplainReadsOnlyTheChunksOfTheImage) {
  const Schema old_schema = Schema::load_file(dir() / "old.json");
  const Schema target = Schema::load_file(dir() / "new.json");
  const Relation relation = Relation::load_file(dir() / "relation.json", old_schema, target);
  const QTable old_table = Store::open(dir() / "old.db", Store::Access::kReadOnly).read("r_old@1");
  TempDir work;
  fs::copy_file(dir() / "old.db", work / "old.db");
  const auto explain_cli = [&](const std::string& pair, bool as_json) {
    std::vector<std::string> args{
        "explain",    dir().str("new.json"),      "--from", work.str("old.db"),
        "--relation", dir().str("relation.json"), "--pair", pair};
    if (as_json) args.push_back("--json");
    return run(args);
  };
  const std::string first = "a2=1,b=100,x=1,c=2";    // old a = 0: q chunk 0
  const std::string last = "a2=127,b=2000,x=0,c=3";  // old a = 63: q chunk 3
  const uint64_t first_pair = target.encode_pair(target.parse_assignment(first, true, "--pair"));
  const uint64_t last_pair = target.encode_pair(target.parse_assignment(last, true, "--pair"));
  expect_explained_as_in_memory(explain_cli(first, true), old_table, relation, target, first_pair);
  expect_explained_as_in_memory(explain_cli(last, true), old_table, relation, target, last_pair);
  const RunResult text_before = explain_cli(first, false);
  ASSERT_EQ(text_before.code, 0) << text_before;
  EXPECT_NE(text_before.out.find("4 old pairs"), std::string::npos) << text_before;

  damage_chunk(work / "old.db", "q", 3);
  // A pair whose image lies in other chunks: the same output, word for word.
  const RunResult text_after = explain_cli(first, false);
  ASSERT_EQ(text_after.code, 0) << text_after;
  EXPECT_EQ(text_after.out, text_before.out);
  expect_explained_as_in_memory(explain_cli(first, true), old_table, relation, target, first_pair);
  // A pair whose image is in the damaged chunk: the store's error, naming the file.
  const RunResult failed = explain_cli(last, false);
  EXPECT_ONE_LINE_ERROR(failed, 1, work.str("old.db"));
  EXPECT_NE(failed.err.find("field q, chunk 3: checksum mismatch"), std::string::npos) << failed;
  EXPECT_EQ(failed.err.find("relation.json"), std::string::npos) << failed;
}

}  // namespace
}  // namespace qmigrate::cli_test
