// Reading a store where the file is readable but its directory is not writable (a read-only
// medium, a firmware image, another user's directory): every read-only command works and
// needs no side file. As root, the commands run as user "nobody" (setpriv), because root
// writes anywhere; without setpriv the test is skipped.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cstdlib>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

// Runs qmigrate as an unprivileged user (or as ourselves when we are one); stdout and stderr
// into files beside.
int run_unprivileged(const std::vector<std::string>& args, const fs::path& out,
                     const fs::path& err) {
  std::string command;
  if (::geteuid() == 0) command = "setpriv --reuid=65534 --regid=65534 --clear-groups ";
  command += '\'';  // appended: GCC 12 warns (-Wrestrict) falsely on "'" + std::string
  command += kBinary.string();
  command += '\'';
  for (const auto& a : args) command += " '" + a + "'";
  command += " > '" + out.string() + "' 2> '" + err.string() + "'";
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST(StoreReadOnly, ReadOnlyCommandsWorkInAnUnwritableDirectory) {
  if (::geteuid() == 0 && std::system("setpriv --version > /dev/null 2>&1") != 0)
    GTEST_SKIP() << "needs setpriv to drop root's privileges";
  TempDir dir;
  const fs::path media = dir / "media";
  fs::create_directories(media);
  const fs::path logs = dir / "logs";
  fs::create_directories(logs);
  Toy toy = write_toy(dir.path());
  std::vector<double> q;
  for (int i = 0; i < 8; ++i) q.push_back(i - 3.5);
  write_toy1_csv(dir / "a.csv", q);
  const fs::path db = media / "plant.db";
  ASSERT_EQ(
      run({"import", db.string(), "--schema", toy.schema1.string(), "--csv", dir.str("a.csv")})
          .code,
      0);
  // At rest a store is one file.
  for (const char* side : {"-wal", "-shm", "-journal"})
    EXPECT_FALSE(fs::exists(db.string() + side)) << side;
  // The store's directory and file become read-only; the logs stay writable for everyone.
  fs::permissions(media, fs::perms::owner_read | fs::perms::owner_exec | fs::perms::group_read |
                             fs::perms::group_exec | fs::perms::others_read |
                             fs::perms::others_exec);
  fs::permissions(db, fs::perms::owner_read | fs::perms::group_read | fs::perms::others_read);
  fs::permissions(logs, fs::perms::all);
  fs::permissions(dir.path(), fs::perms::all);
  const fs::path out = logs / "out";
  const fs::path err = logs / "err";
  const std::vector<std::vector<std::string>> commands = {
      {"inspect", db.string()},
      {"inspect", db.string(), "toy@1", "--json"},
      {"verify", db.string()},
      {"export", db.string(), "--csv", (logs / "a.csv").string()},
  };
  for (const auto& args : commands) {
    EXPECT_EQ(run_unprivileged(args, out, err), 0) << args[0] << ": " << read_bytes(err);
  }
  for (const char* side : {"-wal", "-shm", "-journal"})
    EXPECT_FALSE(fs::exists(db.string() + side)) << side;
  fs::permissions(media, fs::perms::all);
}

}  // namespace
}  // namespace qmigrate::cli_test
