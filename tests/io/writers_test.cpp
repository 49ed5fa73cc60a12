// CsvWriter and NpyWriter: write_csv and write_npy in pieces, with the same bytes; how many
// values they take; the temporary file that replaces a regular file only when complete.
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <span>
#include <sstream>
#include <string>
#include <vector>

#include "qmigrate/error.h"
#include "qmigrate/io.h"
#include "qmigrate/schema.h"

namespace qmigrate {
namespace {

namespace fs = std::filesystem;

// 6 x 2 states, 3 actions: 36 pairs.
const char* kSchemaJson = R"({"name": "w", "version": 1,
  "state": [{"name": "x", "type": "int", "min": -2, "max": 3},
            {"name": "mode", "type": "enum", "values": ["off", "on"]}],
  "action": [{"name": "act", "type": "enum", "values": ["L", "R", "S"]}]})";

class Writers : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("qmigrate_writers_test_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    table_.q.resize(36);
    table_.lo.resize(36);
    table_.hi.resize(36);
    table_.sources.resize(36);
    for (size_t i = 0; i < 36; ++i) {
      table_.q[i] = 0.25 * static_cast<double>(i) - 3;
      table_.lo[i] = i % 5 == 0 ? std::nan("") : table_.q[i] - 1;
      table_.hi[i] = i % 5 == 0 ? std::nan("") : table_.q[i] + 1.0 / 3;
      table_.sources[i] = i % 5 == 0 ? 0 : 2;
    }
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path file(const std::string& name) const { return dir_ / name; }
  static std::string read_text(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }
  std::vector<std::string> files() const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir_)) names.push_back(e.path().filename());
    std::sort(names.begin(), names.end());
    return names;
  }

  fs::path dir_;
  Schema schema_ = Schema::from_json(kSchemaJson, "test");
  QTable table_{schema_, {}, {}, {}, {}};
};

template <class T>
std::span<const T> part(const std::vector<T>& v, size_t first, size_t count) {
  return std::span<const T>(v).subspan(first, count);
}

TEST_F(Writers, PiecesGiveTheBytesOfTheWholeTable) {
  write_csv(file("whole.csv"), table_);
  write_npy(file("whole.npy"), table_, Field::kHi);
  write_npy(file("whole-sources.npy"), table_, Field::kSources);
  CsvWriter csv(file("parts.csv"), schema_, true);
  NpyWriter npy(file("parts.npy"), schema_);
  NpyWriter sources(file("parts-sources.npy"), schema_);
  for (const auto& [first, count] : {std::pair<size_t, size_t>{0, 7}, {7, 0}, {7, 29}}) {
    csv.append(part(table_.q, first, count), part(table_.lo, first, count),
               part(table_.hi, first, count), part(table_.sources, first, count));
    npy.append(part(table_.hi, first, count));
    sources.append(part(table_.sources, first, count));
  }
  csv.close();
  npy.close();
  sources.close();
  EXPECT_EQ(read_text(file("parts.csv")), read_text(file("whole.csv")));
  EXPECT_EQ(read_text(file("parts.npy")), read_text(file("whole.npy")));
  EXPECT_EQ(read_text(file("parts-sources.npy")), read_text(file("whole-sources.npy")));
  // No temporary file is left.
  EXPECT_EQ(files().size(), 6u);
}

TEST_F(Writers, CompactTableIsWrittenAsItsFullForm) {
  QTable exact{schema_, table_.q, {}, {}, {}, 3};
  QTable full{schema_, table_.q, table_.q, table_.q, std::vector<uint32_t>(36, 3)};
  write_csv(file("exact.csv"), exact);
  write_csv(file("full.csv"), full);
  EXPECT_EQ(read_text(file("exact.csv")), read_text(file("full.csv")));
  for (const Field field : {Field::kLo, Field::kSources}) {
    write_npy(file("exact.npy"), exact, field);
    write_npy(file("full.npy"), full, field);
    EXPECT_EQ(read_text(file("exact.npy")), read_text(file("full.npy")));
  }
}

TEST_F(Writers, WrongCountsAreRefused) {
  {
    NpyWriter npy(file("a.npy"), schema_);
    npy.append(part(table_.q, 0, 30));
    EXPECT_THROW(npy.append(part(table_.q, 0, 7)), Error);  // 37 of 36
    try {
      npy.close();  // 30 of 36
      ADD_FAILURE() << "no error";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), Error::Kind::kInvalid);
      EXPECT_EQ(std::string(e.what()),
                "cannot write " + file("a.npy").string() + ": 30 of its 36 values were given");
    }
  }
  {
    CsvWriter csv(file("a.csv"), schema_, true);
    EXPECT_THROW(csv.append(part(table_.q, 0, 3)), Error);  // no lo, hi, sources
    EXPECT_THROW(csv.append(part(table_.q, 0, 3), part(table_.lo, 0, 3), part(table_.hi, 0, 2),
                            part(table_.sources, 0, 3)),
                 Error);
    CsvWriter plain(file("b.csv"), schema_, false);
    EXPECT_THROW(plain.append(part(table_.q, 0, 3), part(table_.lo, 0, 3)), Error);
    EXPECT_THROW(csv.close(), Error);
  }
  // Writers that did not close leave no file.
  EXPECT_TRUE(files().empty());
}

TEST_F(Writers, AnUnfinishedWriteLeavesTheExistingFile) {
  {
    std::ofstream(file("t.npy")) << "old bytes";
    ASSERT_EQ(::chmod(file("t.npy").c_str(), 0640), 0);
    NpyWriter npy(file("t.npy"), schema_);
    npy.append(part(table_.q, 0, 10));
    EXPECT_EQ(read_text(file("t.npy")), "old bytes");  // the new bytes go elsewhere
    EXPECT_EQ(files().size(), 2u);                     // t.npy and the temporary file
  }
  EXPECT_EQ(read_text(file("t.npy")), "old bytes");
  EXPECT_EQ(files(), std::vector<std::string>{"t.npy"});
  // Completed, it replaces the file and keeps its permissions.
  write_npy(file("t.npy"), table_, Field::kQ);
  EXPECT_EQ(read_text(file("t.npy")).substr(0, 6), "\x93NUMPY");
  struct stat st {};
  ASSERT_EQ(::stat(file("t.npy").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0640u);
  EXPECT_EQ(files(), std::vector<std::string>{"t.npy"});
}

TEST_F(Writers, AnSqliteDatabaseIsRefusedBeforeAnythingIsWritten) {
  std::ofstream(file("s.db"), std::ios::binary) << std::string("SQLite format 3\0rest", 20);
  try {
    NpyWriter npy(file("s.db"), schema_);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), Error::Kind::kExists);
  }
  EXPECT_EQ(files(), std::vector<std::string>{"s.db"});
  EXPECT_EQ(read_text(file("s.db")).size(), 20u);
}

}  // namespace
}  // namespace qmigrate
