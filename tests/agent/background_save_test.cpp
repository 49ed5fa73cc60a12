// Saving from another thread: snapshots, a save racing with learning, kill -9 mid-save.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <thread>

#include <sys/wait.h>
#include <unistd.h>

#include "common/expect_error.h"
#include "qmigrate/agent.h"
#include "qmigrate/error.h"
#include "qmigrate/store.h"
#include "toy.h"

namespace qmigrate {
namespace {

using testing::Chain;
using testing::run_episode;
using testing::TempDir;
using testing_common::kind_of;

using testing::same_bits;

TEST(AgentSnapshot, IsTheAgentAtTheTimeItWasTaken) {
  Chain env(7, 60);
  Agent agent = Agent::create(env.zero_table(), {});
  for (int e = 0; e < 5; ++e) run_episode(agent, env);
  AgentSnapshot snapshot;
  EXPECT_TRUE(snapshot.empty());
  snapshot.take(agent);
  const std::vector<double> at_snapshot = agent.table().q;
  const double* storage = snapshot.agent().table().q.data();
  for (int e = 0; e < 5; ++e) run_episode(agent, env);
  EXPECT_TRUE(same_bits(snapshot.agent().table().q, at_snapshot));
  snapshot.take(agent);  // again: the same storage
  EXPECT_EQ(snapshot.agent().table().q.data(), storage);
  EXPECT_TRUE(same_bits(snapshot.agent().table().q, agent.table().q));
}

TEST(BackgroundSaver, SavesWhileTheAgentLearns) {
  TempDir dir;
  const auto path = dir.path() / "agent.db";
  Chain env(7, 60);
  AgentOptions o;
  o.seed = 11;
  Agent agent = Agent::create(env.zero_table(), o, "chain@1");
  for (int e = 0; e < 10; ++e) run_episode(agent, env);
  const Agent at_save = agent;
  BackgroundSaver saver(path);
  ASSERT_TRUE(saver.start(agent, "trained", "learner"));
  int episodes_during_save = 0;
  do {  // the loop goes on while the save runs
    run_episode(agent, env);
    ++episodes_during_save;
  } while (saver.busy() && episodes_during_save < 100000);
  saver.wait();
  Store store = Store::open(path, Store::Access::kReadOnly);
  Agent back = Agent::restore(store, "trained", "learner");
  EXPECT_TRUE(same_bits(back.table().q, at_save.table().q));
  EXPECT_EQ(back.episodes(), at_save.episodes());
  EXPECT_EQ(back.steps(), at_save.steps());
  // It continues exactly like the agent at the time of the snapshot.
  Agent twin = at_save;
  for (int e = 0; e < 3; ++e) {
    run_episode(back, env);
    run_episode(twin, env);
  }
  EXPECT_TRUE(same_bits(back.table().q, twin.table().q));
}

TEST(BackgroundSaver, ErrorsReachTheCaller) {
  TempDir dir;
  Chain env(7, 60);
  Agent agent = Agent::create(env.zero_table(), {});
  BackgroundSaver saver(dir.path() / "agent.db");
  ASSERT_TRUE(saver.start(agent, "trained", "learner"));
  saver.wait();
  ASSERT_TRUE(saver.start(agent, "trained", "learner"));  // exists: fails in the thread
  EXPECT_EQ(kind_of([&] { saver.wait(); }), Error::Kind::kExists);
  EXPECT_NO_THROW(saver.wait());  // reported once
  ASSERT_TRUE(saver.start(agent, "trained", "learner"));
  while (saver.busy()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  // Not collected by wait(): the next start() reports it and starts nothing.
  EXPECT_EQ(kind_of([&] { saver.start(agent, "trained", "learner", {.replace = true}); }),
            Error::Kind::kExists);
  EXPECT_TRUE(saver.start(agent, "trained", "learner", {.replace = true}));
  saver.wait();
}

TEST(BackgroundSaver, AHeldWriteLockFailsTheSaveAfterTheBusyTimeout) {
  TempDir dir;
  const auto path = dir.path() / "agent.db";
  Chain env(7, 60);
  Agent agent = Agent::create(env.zero_table(), {});
  Store holder = Store::open(path, Store::Access::kReadWrite);
  Store::Transaction lock(holder);  // another writer, in the middle of its transaction
  holder.put_record("busy", {"test", 1, {}});
  Store mine =
      Store::open(path, Store::Access::kReadWrite, {.busy_timeout = std::chrono::milliseconds(50)});
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(kind_of([&] { agent.save(mine, "trained", "learner"); }), Error::Kind::kBusy);
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5));  // not 10 s
  BackgroundSaver saver(path, {.busy_timeout = std::chrono::milliseconds(50)});
  ASSERT_TRUE(saver.start(agent, "trained", "learner"));
  EXPECT_EQ(kind_of([&] { saver.wait(); }), Error::Kind::kBusy);
  lock.commit();  // the other writer is done: the next save goes through
  ASSERT_TRUE(saver.start(agent, "trained", "learner"));
  EXPECT_NO_THROW(saver.wait());
}

TEST(TrySave, ReturnsAtOnceWhileAnotherConnectionHoldsTheWriteLock) {
  TempDir dir;
  const auto path = dir.path() / "agent.db";
  Chain env(7, 60);
  Agent agent = Agent::create(env.zero_table(), {}, "chain@1");
  for (int e = 0; e < 5; ++e) run_episode(agent, env);
  // A long busy timeout: try_save must not wait for it.
  Store mine =
      Store::open(path, Store::Access::kReadWrite, {.busy_timeout = std::chrono::seconds(20)});
  {
    Store holder = Store::open(path, Store::Access::kReadWrite);
    Store::Transaction lock(holder);
    holder.put_record("busy", {"test", 1, {}});
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_FALSE(agent.try_save(mine, "trained", "learner"));
    EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(2));
    EXPECT_FALSE(mine.find("trained"));  // nothing written
    // The connection works on after the refusal, with its own timeout restored: a save waits
    // for the holder (which commits from another thread after 300 ms) instead of failing.
    std::thread release([&] {
      std::this_thread::sleep_for(std::chrono::milliseconds(300));
      lock.commit();
    });
    EXPECT_NO_THROW(agent.save(mine, "trained", "learner"));
    release.join();
  }
  run_episode(agent, env);
  const std::optional<SaveReport> saved =
      agent.try_save(mine, "trained", "learner", {.replace = true, .only_changed_chunks = true});
  ASSERT_TRUE(saved);
  EXPECT_EQ(Agent::restore(mine, "trained", "learner").steps(), agent.steps());
}

TEST(TrySave, ReturnsAtOnceWhileAnotherProcessHoldsTheWriteLock) {
  TempDir dir;
  const auto path = dir.path() / "agent.db";
  { Store::open(path, Store::Access::kReadWrite); }
  int ready[2];
  ASSERT_EQ(pipe(ready), 0);
  const pid_t holder = fork();
  ASSERT_GE(holder, 0);
  if (holder == 0) {  // the other writer: takes the lock, says so, and keeps it until killed
    close(ready[0]);
    try {
      Store store = Store::open(path, Store::Access::kReadWrite);
      Store::Transaction lock(store);
      store.put_record("busy", {"test", 1, {}});
      if (write(ready[1], "L", 1) != 1) _exit(1);
      for (;;) pause();
    } catch (...) {
      _exit(1);
    }
  }
  close(ready[1]);
  char byte = 0;
  ASSERT_EQ(read(ready[0], &byte, 1), 1);
  close(ready[0]);
  Chain env(7, 60);
  Agent agent = Agent::create(env.zero_table(), {}, "chain@1");
  run_episode(agent, env);
  Store mine =
      Store::open(path, Store::Access::kReadWrite, {.busy_timeout = std::chrono::seconds(20)});
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(agent.try_save(mine, "trained", "learner"));
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(2));
  kill(holder, SIGKILL);  // its transaction is rolled back by the next writer
  int status = 0;
  waitpid(holder, &status, 0);
  EXPECT_TRUE(agent.try_save(mine, "trained", "learner"));
  EXPECT_FALSE(mine.get_record("busy"));
  EXPECT_EQ(Agent::restore(mine, "trained", "learner").steps(), agent.steps());
}

// A controller saving into a WAL-mode store, with a reader between saves: the log is
// checkpointed after every save, so it stays at about one save's pages instead of growing with
// the number of saves, and it is removed when the writer closes the store.
TEST(AgentSaveWal, TheLogIsCheckpointedAfterEverySaveAndStaysBounded) {
  TempDir dir;
  const auto path = dir.path() / "agent.db";
  const std::string wal = path.string() + "-wal";
  const Chain big(uint64_t{1} << 18, 10);  // 2^19 pairs: 4 MiB of q
  QTable start = big.zero_table();
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> value(-10.0, 0.0);
  for (double& q : start.q) q = value(rng);  // incompressible: every save writes 4 MiB
  Agent agent = Agent::create(std::move(start), {}, "big");
  uintmax_t first = 0, largest = 0;
  {
    Store store =
        Store::open(path, Store::Access::kReadWrite, {.journal = StoreOptions::Journal::kWal});
    Store reader = Store::open(path, Store::Access::kReadOnly);
    for (int i = 0; i < 12; ++i) {
      for (uint64_t s = uint64_t(i); s < big.length; s += 4096) agent.learn(s, 1, -1.0, s, false);
      agent.save(store, "t", "r", {.replace = true});
      ASSERT_TRUE(reader.find("t"));  // a reader between the saves
      const uintmax_t size = std::filesystem::file_size(wal);
      if (i == 0) first = size;
      largest = std::max(largest, size);
    }
    EXPECT_GT(first, uintmax_t{4} << 20);
    EXPECT_LE(largest, 2 * first);  // 12 saves of 4 MiB each did not pile up
    EXPECT_EQ(Agent::restore(reader, "t", "r").steps(), agent.steps());
  }
  EXPECT_FALSE(std::filesystem::exists(wal));  // truncated when the writer closed
}

// Runs `argv` with stdout into a pipe; returns the pid and the read end.
pid_t spawn(const std::vector<std::string>& args, int* out) {
  int fds[2];
  if (pipe(fds) != 0) return -1;
  const pid_t pid = fork();
  if (pid == 0) {
    dup2(fds[1], 1);
    close(fds[0]);
    close(fds[1]);
    std::vector<char*> argv;
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(argv[0], argv.data());
    _exit(127);
  }
  close(fds[1]);
  *out = fds[0];
  return pid;
}

int run_verify(const std::filesystem::path& db) {
  const std::string command =
      std::string(QMIGRATE_BINARY) + " verify " + db.string() + " > /dev/null";
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST(BackgroundSaver, KillNineDuringASaveKeepsThePreviousOne) {
  std::mt19937 rng(std::random_device{}());
  for (int round = 0; round < 3; ++round) {
    TempDir dir;
    const auto db = dir.path() / "agent.db";
    int out = -1;
    const pid_t pid = spawn({AGENT_SAVE_DRIVER, db.string()}, &out);
    ASSERT_GT(pid, 0);
    FILE* lines = fdopen(out, "r");
    char line[128];
    uint64_t last_reported = 0;
    // Wait for the first finished save, then kill at a random point of the following ones.
    ASSERT_NE(std::fgets(line, sizeof line, lines), nullptr) << "the driver printed nothing";
    ASSERT_EQ(
        std::sscanf(line, "saved %llu", reinterpret_cast<unsigned long long*>(&last_reported)), 1);
    std::this_thread::sleep_for(std::chrono::milliseconds(rng() % 400));
    kill(pid, SIGKILL);
    int status = 0;
    waitpid(pid, &status, 0);
    ASSERT_TRUE(WIFSIGNALED(status));
    while (std::fgets(line, sizeof line, lines)) {
      unsigned long long steps = 0;
      if (std::sscanf(line, "saved %llu", &steps) == 1) last_reported = steps;
    }
    std::fclose(lines);

    EXPECT_EQ(run_verify(db), 0) << "qmigrate verify after kill -9, round " << round;
    Store store = Store::open(db, Store::Access::kReadOnly);
    const Agent back = Agent::restore(store, "trained", "learner");
    // The last save that finished, or one that committed just before the kill.
    EXPECT_GE(back.steps(), last_reported);
    EXPECT_EQ(back.steps() % 1000, 0u);
  }
}

}  // namespace
}  // namespace qmigrate
