// Hostile and damaged input through the real binary: outputs that would destroy a store, files
// that are not regular files, numbers beyond float64, huge names, duplicate keys, and an
// output stream that cannot be written. Every case ends within seconds with exit 1 and one
// sentence; no store changes.
#include <gtest/gtest.h>

#include <sys/stat.h>

#include "cli_test_util.h"

namespace qmigrate::cli_test {
namespace {

// Runs qmigrate with stdout sent to `out` (a file, /dev/full) under a 30 s limit, so that a
// command that would block on a FIFO fails the test (exit 137) instead of hanging it.
RunResult run_bounded(const std::vector<std::string>& args, const fs::path& out,
                      const fs::path& err) {
  std::vector<std::string> store{"/usr/bin/timeout", "-s", "KILL", "30", kBinary.string()};
  store.insert(store.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : store) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t pid = ::fork();
  if (pid == 0) {
    const int in = ::open("/dev/null", O_RDONLY);
    const int o = ::open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int e = ::open(err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (in < 0 || o < 0 || e < 0) ::_exit(126);
    ::dup2(in, 0);
    ::dup2(o, 1);
    ::dup2(e, 2);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  RunResult r;
  r.code = detail::exit_code(status);
  if (out != "/dev/full") r.out = read_bytes(out);
  r.err = read_bytes(err);
  return r;
}

class Hostile : public ::testing::Test {
 protected:
  void SetUp() override {
    std::vector<double> q;
    for (int i = 0; i < 8; ++i) q.push_back(i * 0.5);
    write_toy1_csv(dir / "good.csv", q);
    ASSERT_EQ(run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
                   dir.str("good.csv")})
                  .code,
              0);
    before = snapshot(dir / "a.db");
  }
  void TearDown() override { EXPECT_EQ(snapshot(dir / "a.db"), before) << "a.db changed"; }

  RunResult bounded(const std::vector<std::string>& args, const fs::path& out = {}) {
    return run_bounded(args, out.empty() ? dir / "stdout.txt" : out, dir / "stderr.txt");
  }
  fs::path fifo(const std::string& name) {
    const fs::path p = dir / name;
    EXPECT_EQ(::mkfifo(p.c_str(), 0600), 0);
    return p;
  }
  RunResult import_csv(const std::string& text) {
    write_bytes(dir / "in.csv", text);
    return run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
                dir.str("in.csv"), "--name", "new"});
  }

  TempDir dir;
  Toy toy = write_toy(dir.path());
  std::string before;
};

TEST_F(Hostile, ExportOntoTheStoreItselfIsRefused) {
  for (const char* format : {"--csv", "--npy"}) {
    const auto r = run({"export", dir.str("a.db"), "toy@1", format, dir.str("a.db")});
    EXPECT_ONE_LINE_ERROR(r, 1, "refusing to export into " + dir.str("a.db"));
    EXPECT_NE(r.err.find("the store " + dir.str("a.db") + " being exported"), std::string::npos);
  }
  // Through another name of the same file, and even with --force.
  fs::create_hard_link(dir / "a.db", dir / "link.db");
  fs::create_symlink(dir / "a.db", dir / "sym.csv");
  for (const char* other : {"link.db", "sym.csv"}) {
    const auto r = run({"export", dir.str("a.db"), "--csv", dir.str(other), "--force"});
    EXPECT_ONE_LINE_ERROR(r, 1, "refusing to export into");
  }
}

TEST_F(Hostile, ExportOntoAnotherSqliteFileNeedsForce) {
  ASSERT_EQ(run({"import", dir.str("b.db"), "--schema", toy.schema1.string(), "--csv",
                 dir.str("good.csv")})
                .code,
            0);
  const std::string b_before = snapshot(dir / "b.db");
  for (const char* format : {"--csv", "--npy"}) {
    const auto r = run({"export", dir.str("a.db"), format, dir.str("b.db")});
    EXPECT_ONE_LINE_ERROR(r, 1, dir.str("b.db") + " is an SQLite database; refusing to overwrite");
    EXPECT_EQ(snapshot(dir / "b.db"), b_before);
  }
  const auto r = run({"export", dir.str("a.db"), "--csv", dir.str("b.db"), "--force"});
  EXPECT_EQ(r.code, 0) << r;
  EXPECT_EQ(read_bytes(dir / "b.db").rfind("x,act,q\n", 0), 0u);
  // A file that only looks like a CSV or is empty is overwritten as before.
  write_bytes(dir / "old.csv", "SQLite format 3 is not this");
  EXPECT_EQ(run({"export", dir.str("a.db"), "--csv", dir.str("old.csv")}).code, 0);
}

TEST_F(Hostile, ImportFromTheStoreItselfIsRefused) {
  const auto r = run({"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv",
                      dir.str("a.db"), "--name", "x"});
  EXPECT_ONE_LINE_ERROR(r, 1, "is the store " + dir.str("a.db") + " itself");
}

TEST_F(Hostile, FifosAndDevicesAsInputsAreRefusedAtOnce) {
  const fs::path pipe = fifo("pipe");
  struct Case {
    std::vector<std::string> args;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {{"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv", pipe.string(),
        "--name", "n"},
       pipe.string() + ": cannot read the CSV file: it is a named pipe (FIFO), not a regular file"},
      {{"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--npy", pipe.string(),
        "--name", "n"},
       "named pipe (FIFO)"},
      {{"import", dir.str("a.db"), "--schema", pipe.string(), "--csv", dir.str("good.csv")},
       pipe.string() + ": cannot read the schema file: it is a named pipe (FIFO)"},
      {{"import", dir.str("a.db"), "--schema", "/dev/zero", "--csv", dir.str("good.csv")},
       "/dev/zero: cannot read the schema file: it is a character device"},
      {{"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv", "/dev/zero", "--name",
        "n"},
       "/dev/zero: cannot read the CSV file: it is a character device"},
      {{"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--npy", "/dev/zero", "--name",
        "n"},
       "/dev/zero: cannot read the npy file: it is a character device"},
      {{"import", dir.str("a.db"), "--schema", toy.schema1.string(), "--csv", dir.str(""), "--name",
        "n"},
       "it is a directory"},
      {{"check", pipe.string(), "--old-schema", toy.schema1.string()}, "named pipe (FIFO)"},
  };
  for (const auto& c : cases) {
    const auto r = bounded(c.args);
    EXPECT_ONE_LINE_ERROR(r, 1, c.needle);
  }
}

TEST_F(Hostile, ExportToAFifoWithoutReaderFailsAtOnce) {
  const fs::path pipe = fifo("out.csv");
  const auto r = bounded({"export", dir.str("a.db"), "--csv", pipe.string()});
  EXPECT_ONE_LINE_ERROR(r, 1, pipe.string() + ": it is a named pipe (FIFO) with no reader");
}

TEST_F(Hostile, TinyAndHugeNumbersInACsvSayWhatIsWrong) {
  auto r = import_csv("x,act,q\n0,a,1e-400\n");
  EXPECT_ONE_LINE_ERROR(r, 1, "in.csv:2: column 3 (q): '1e-400' underflows float64");
  r = import_csv("x,act,q\n0,a,-1e400\n");
  EXPECT_ONE_LINE_ERROR(r, 1, "in.csv:2: column 3 (q): '-1e400' overflows float64");
  r = import_csv("x,act,q\n0,a,inf\n");
  EXPECT_ONE_LINE_ERROR(r, 1, "'inf' is not a finite number");
  // A subnormal float64 is representable and kept bit-exact.
  std::string text = "x,act,q\n";
  for (int x = 0; x < 4; ++x)
    text += std::to_string(x) + ",a,4.9e-324\n" + std::to_string(x) + ",b,-2.5e-310\n";
  r = import_csv(text);
  ASSERT_EQ(r.code, 0) << r;
  r = run({"export", dir.str("a.db"), "new", "--csv", "-"});
  ASSERT_EQ(r.code, 0) << r;
  EXPECT_NE(r.out.find("0,a,5e-324\n0,b,-2.5e-310\n"), std::string::npos) << r.out;
  before = snapshot(dir / "a.db");
}

TEST_F(Hostile, SchemaFilesWithHostileContent) {
  const std::string tail = R"(, "type": "int", "min": 0, "max": 1}],
      "action": [{"name": "a", "type": "enum", "values": ["A"]}]})";
  write_bytes(dir / "dup.json", R"({"name": "s", "version": 1, "version": 2,
      "state": [{"name": "x")" + tail);
  write_bytes(dir / "long.json", R"({"name": "s", "version": 1, "state": [{"name": ")" +
                                     std::string(40'000, 'n') + "\"" + tail);
  write_bytes(dir / "huge.json",
              R"({"name": "s", "version": 1e400, "state": [{"name": "x")" + tail);
  write_bytes(dir / "deep.json", std::string(100'000, '[') + std::string(100'000, ']'));
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"dup.json", "dup.json: $.version: the key \"version\" appears twice in one object"},
      {"long.json", "(40000 characters)' is not an identifier"},
      {"huge.json", "huge.json: line 1, column 30: the number 1e400 is out of the float64 range"},
      {"deep.json", "deep.json: $"},
  };
  for (const auto& [file, needle] : cases) {
    const auto r = bounded({"check", dir.str(file), "--old-schema", toy.schema1.string()});
    EXPECT_ONE_LINE_ERROR(r, 1, needle);
    EXPECT_EQ(r.err.find("json.exception"), std::string::npos) << r;
  }
}

TEST_F(Hostile, AnOutputThatCannotBeWrittenIsAFailure) {
  const std::vector<std::vector<std::string>> commands = {
      {"inspect", dir.str("a.db"), "--json"},
      {"inspect", dir.str("a.db")},
      {"verify", dir.str("a.db")},
      {"check", toy.schema2.string(), "--from", dir.str("a.db"), "--relation", toy.half.string()},
      {"migrate", toy.schema2.string(), "--from", dir.str("a.db"), "--relation", toy.half.string(),
       "-o", dir.str("out.db"), "--json"},
  };
  for (const auto& args : commands) {
    const auto r = bounded(args, "/dev/full");
    EXPECT_EQ(r.code, 1) << args[0] << "\n" << r;
    EXPECT_NE(r.err.find("cannot write the output to standard output: No space left on device"),
              std::string::npos)
        << r;
    std::error_code ec;
    fs::remove(dir / "out.db", ec);  // the migration itself was written; only its report failed
    const auto ok = bounded(args);   // the same command into a file succeeds
    EXPECT_EQ(ok.code, 0) << ok;
    fs::remove(dir / "out.db", ec);
  }
}

}  // namespace
}  // namespace qmigrate::cli_test
