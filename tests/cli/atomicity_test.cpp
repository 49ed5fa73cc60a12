// A migration killed with SIGKILL while it stores its result leaves the DB with the old table
// intact and no partial new table (docs/reference.md, "migrate": "committed whole or not at all").
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include <nlohmann/json.hpp>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

using nlohmann::json;

// "(S, A)", appended: GCC 12 warns (-Wrestrict) falsely on "(" + std::string.
std::string shape_text(uint64_t states, uint64_t actions) {
  std::string text = "(";
  text += std::to_string(states);
  text += ", ";
  text += std::to_string(actions);
  text += ')';
  return text;
}

TEST(Atomicity, SigkillDuringTheStorePhaseLeavesNoPartialTable) {
  // An identity migration of 4M random Q-values: q, lo and hi of the result are random, so the
  // store cannot compress them and its phase writes ~100 MB, long enough to be caught writing.
  const TempDir dir;
  const uint64_t states = uint64_t{1} << 20, actions = 4;
  auto schema = [&](int version) {
    return R"({"name":"big","version":)" + std::to_string(version) +
           R"(,"state":[{"name":"x","type":"int","min":0,"max":)" + std::to_string(states - 1) +
           R"(}],"action":[{"name":"a","type":"int","min":0,"max":)" + std::to_string(actions - 1) +
           "}]}";
  };
  write_bytes(dir / "big1.json", schema(1));
  write_bytes(dir / "big2.json", schema(2));
  write_bytes(
      dir / "id.json",
      R"({"from":"big@1","to":"big@2","rules":[{"old":"x","same":"x"},{"old":"a","same":"a"}]})");
  std::mt19937_64 rng(11);
  std::vector<double> q(states * actions);
  for (double& v : q) v = std::ldexp(double(rng() >> 11), -53) * 200.0 - 100.0;
  write_bytes(dir / "q.npy", npy_bytes("<f8", shape_text(states, actions), f8_bytes(q)));
  auto r = run(
      {"import", dir.str("old.db"), "--schema", dir.str("big1.json"), "--npy", dir.str("q.npy")});
  ASSERT_EQ(r.code, 0) << r;
  r = run({"inspect", dir.str("old.db"), "big@1", "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const std::string hash = json::parse(r.out)["content_hash"];

  // The database file grows only once the transaction spills its pages (rollback journal):
  // kill then; a hot journal is left behind, and the next reader rolls it back.
  const fs::path db = dir.path() / "old.db";
  const uint64_t size_before = fs::file_size(db);
  const std::vector<std::string> migrate = {dir.str("old.db"), dir.str("big2.json"), "--relation",
                                            dir.str("id.json")};
  const pid_t pid = start(migrate, {});
  ASSERT_GT(pid, 0);
  bool killed = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (std::chrono::steady_clock::now() < deadline) {
    std::error_code ec;
    const auto size = fs::file_size(db, ec);
    if (!ec && size > size_before + (uint64_t{16} << 20)) {
      ::kill(pid, SIGKILL);
      killed = true;
      break;
    }
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) == pid) break;  // finished before we caught it
    std::this_thread::sleep_for(std::chrono::microseconds(500));
  }
  int status = 0;
  if (killed) ::waitpid(pid, &status, 0);
  ASSERT_TRUE(killed) << "the migration ended before its store phase could be interrupted";
  ASSERT_TRUE(WIFSIGNALED(status));

  r = run({"verify", dir.str("old.db")});
  EXPECT_EQ(r.code, 0) << r;
  r = run({"inspect", dir.str("old.db"), "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const json tables = json::parse(r.out)["tables"];
  ASSERT_EQ(tables.size(), 1u) << r.out;
  EXPECT_EQ(tables[0]["name"], "big@1");
  EXPECT_EQ(tables[0]["content_hash"], hash);

  // And the migration can simply be run again.
  std::vector<std::string> again = migrate;
  again.push_back("--json");
  r = run(again);
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(json::parse(r.out)["stats"]["covered"], states * actions);
}

}  // namespace
}  // namespace qmigrate::cli_test
