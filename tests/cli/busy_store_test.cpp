// A store whose write lock another connection holds (a writer in the middle of a transaction):
// `migrate -o` into it and `rm` on it wait up to the store's busy timeout (10 s), then fail with
// exit 1 and one sentence naming the store, and leave it as it was.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <chrono>
#include <string>
#include <vector>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

using Clock = std::chrono::steady_clock;

// The CLI's busy timeout (StoreOptions::busy_timeout's default) and what a loaded machine may
// add to it (process start, the migration before the store phase).
constexpr auto kBusyTimeout = std::chrono::seconds(10);
constexpr auto kSlack = std::chrono::seconds(15);

class BusyStore : public ::testing::Test {
 protected:
  void SetUp() override {
    write_toy1_csv(dir / "q.csv", {0, 1, 2, 3, 4, 5, 6, 7});
    for (const auto& [store, name] : {std::pair{"src.db", "old"}, std::pair{"out.db", "kept"}}) {
      const auto r = run({"import", dir.str(store), "--schema", toy.schema1.string(), "--csv",
                          dir.str("q.csv"), "--name", name});
      ASSERT_EQ(r.code, 0) << r;
    }
    // Before the lock: closing any descriptor of the file in this process (as snapshot's read
    // does) drops this process's POSIX locks on it, the holder's too.
    before_ = snapshot(dir / "out.db");
    ASSERT_EQ(sqlite3_open(dir.str("out.db").c_str(), &holder_), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(holder_, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK)
        << sqlite3_errmsg(holder_);
  }
  void TearDown() override { release(); }

  // Ends the other connection's transaction (nothing written) and closes it.
  void release() {
    if (!holder_) return;
    sqlite3_exec(holder_, "ROLLBACK", nullptr, nullptr, nullptr);
    sqlite3_close(holder_);
    holder_ = nullptr;
  }

  // `args` against the held store: exit 1, one line naming out.db and saying it is busy,
  // within the busy timeout (and after waiting for it). The caller compares the file with
  // before_ once release() has run (reading it here would drop the lock).
  void expect_busy_failure(const std::vector<std::string>& args) {
    const auto start = Clock::now();
    const RunResult r = run(args);
    const auto waited = Clock::now() - start;
    EXPECT_ONE_LINE_ERROR(r, 1, dir.str("out.db"));
    EXPECT_NE(r.err.find("busy"), std::string::npos) << r;
    EXPECT_GE(waited, kBusyTimeout - std::chrono::seconds(1)) << r;
    EXPECT_LT(waited, kBusyTimeout + kSlack) << r;
  }

  TempDir dir;
  Toy toy = write_toy(dir.path());
  sqlite3* holder_ = nullptr;
  std::string before_;
};

TEST_F(BusyStore, MigrateIntoItFailsWithinTheTimeoutAndWritesNothing) {
  expect_busy_failure({"migrate", toy.schema2.string(), "--from", dir.str("src.db"), "--relation",
                       toy.half.string(), "-o", dir.str("out.db"), "--name", "new"});
  release();
  EXPECT_EQ(snapshot(dir / "out.db"), before_);
  EXPECT_EQ(table_names(dir / "out.db"), std::vector<std::string>{"kept"});
  // Once the lock is free the same command works.
  const auto r = run({"migrate", toy.schema2.string(), "--from", dir.str("src.db"), "--relation",
                      toy.half.string(), "-o", dir.str("out.db"), "--name", "new"});
  EXPECT_EQ(r.code, 0) << r;
}

TEST_F(BusyStore, RmFailsWithinTheTimeoutAndRemovesNothing) {
  expect_busy_failure({"rm", dir.str("out.db"), "kept"});
  release();
  EXPECT_EQ(snapshot(dir / "out.db"), before_);
  EXPECT_EQ(table_names(dir / "out.db"), std::vector<std::string>{"kept"});
}

}  // namespace
}  // namespace qmigrate::cli_test
