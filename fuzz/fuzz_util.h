// Shared pieces of the fuzz targets: the fixed schemas and a private file for the bytes of one
// run (the readers under test take paths).
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "qmigrate/schema.h"

namespace qmigrate::fuzz {

inline Schema repo_schema(const char* file) {
  return Schema::load_file(std::filesystem::path(QMIGRATE_SOURCE_DIR) / "schemas" / file);
}

// 4 x 2 states, 2 actions: small enough that every generated file is fast to read.
inline const Schema& small_schema() {
  static const Schema schema = Schema::from_json(R"({"name": "fuzz", "version": 1,
    "state": [{"name": "x", "type": "int", "min": -1, "max": 2},
              {"name": "g", "type": "enum", "values": ["A", "B"]}],
    "action": [{"name": "a", "type": "enum", "values": ["L", "R"]}]})",
                                                 "fuzz schema");
  return schema;
}

// A directory of this process's own, removed at exit; `file` inside it holds the run's bytes.
class ScratchFile {
 public:
  explicit ScratchFile(const char* name) {
    char pattern[] = "/tmp/qmigrate-fuzz-XXXXXX";
    if (!::mkdtemp(pattern)) std::abort();
    dir_ = pattern;
    path_ = dir_ / name;
  }
  ~ScratchFile() {
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  const std::filesystem::path& write(const uint8_t* data, size_t size) {
    // Leftovers of a previous run (an SQLite -wal or -journal) must not change this one.
    for (const auto& entry : std::filesystem::directory_iterator(dir_))
      std::filesystem::remove(entry.path());
    std::ofstream out(path_, std::ios::binary);
    out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    out.close();
    if (!out) std::abort();
    return path_;
  }

 private:
  std::filesystem::path dir_;
  std::filesystem::path path_;
};

}  // namespace qmigrate::fuzz
