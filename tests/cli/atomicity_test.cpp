// A migration killed with SIGKILL while it stores its result leaves the DB with the old table
// intact and no partial new table (SPEC section 4: "committed whole or not at all").
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include <nlohmann/json.hpp>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

using nlohmann::json;

TEST(Atomicity, SigkillDuringTheStorePhaseLeavesNoPartialTable) {
  const TempDir dir;
  write_crossroad1_csv(dir / "q1.csv", 7);
  auto r = run({"import", dir.str("old.db"), "--schema", (kSourceDir / "schemas/crossroad-1.json").string(), "--csv",
                dir.str("q1.csv")});
  ASSERT_EQ(r.code, 0) << r;
  r = run({"inspect", dir.str("old.db"), "crossroad@1", "--json"});
  ASSERT_EQ(r.code, 0) << r;
  const std::string hash = json::parse(r.out)["content_hash"];

  // The crossroad@2 result is 4.2M pairs, about 117 MB of payload: the store phase takes long
  // enough to be caught writing. The WAL grows only once the transaction writes pages.
  const fs::path wal = dir.path() / "old.db-wal";
  const pid_t pid = start({dir.str("old.db"), "schemas/crossroad-2.json"}, {kSourceDir, {}});
  ASSERT_GT(pid, 0);
  bool killed = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (std::chrono::steady_clock::now() < deadline) {
    std::error_code ec;
    const auto size = fs::file_size(wal, ec);
    if (!ec && size > (uint64_t{16} << 20)) {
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
  EXPECT_EQ(tables[0]["name"], "crossroad@1");
  EXPECT_EQ(tables[0]["content_hash"], hash);

  // And the migration can simply be run again.
  r = run({dir.str("old.db"), "schemas/crossroad-2.json", "--json"}, {kSourceDir, {}});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_EQ(json::parse(r.out)["stats"]["covered"], 4194304);
}

}  // namespace
}  // namespace qmigrate::cli_test
