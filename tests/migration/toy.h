// A toy migration for the tests of the migration module: toy@1 (x 0..3, act a|b) to toy@2
// (x 0..7), the relation "old.x == new.x / 2", and stores in a temporary directory.
#pragma once

#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "qmigrate/schema.h"
#include "qmigrate/store.h"
#include "qmigrate/table.h"

namespace qmigrate::migration_test {

namespace fs = std::filesystem;

inline void write_text(const fs::path& file, const std::string& text) {
  std::ofstream out(file, std::ios::binary);
  out << text;
}

inline const char* kToy1 = R"({"name": "toy", "version": 1,
  "state": [{"name": "x", "type": "int", "min": 0, "max": 3}],
  "action": [{"name": "act", "type": "enum", "values": ["a", "b"]}]})";
inline const char* kToy2 = R"({"name": "toy", "version": 2,
  "state": [{"name": "x", "type": "int", "min": 0, "max": 7}],
  "action": [{"name": "act", "type": "enum", "values": ["a", "b"]}]})";
inline const char* kHalf = R"({"from": "toy@1", "to": "toy@2", "rules": [
  {"old": "x", "where": "old.x == new.x / 2"}, {"old": "act", "same": "act"}]})";

class ToyDir : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = fs::temp_directory_path() /
          ("qmigrate_migration_test_" + std::to_string(::getpid()) + "_" +
           ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir);
    fs::create_directories(dir);
    write_text(dir / "half.json", kHalf);
  }
  void TearDown() override { fs::remove_all(dir); }

  // Stores a toy@1 table with q = index + offset as `name` in `db`.
  void store_toy1(const fs::path& db, const std::string& name, double offset = 0) {
    QTable t{toy1, {}, {}, {}, {}};
    for (uint64_t i = 0; i < toy1.pair_count(); ++i) t.q.push_back(double(i) + offset);
    Store store = Store::open(db, Store::Access::kReadWrite);
    store.write(name, t, "{}", {});
  }

  fs::path dir;
  Schema toy1 = Schema::from_json(kToy1, "toy-1.json");
  Schema toy2 = Schema::from_json(kToy2, "toy-2.json");
};

}  // namespace qmigrate::migration_test
