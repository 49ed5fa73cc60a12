// Helpers of the end-to-end tests: run the real qmigrate binary with captured stdout, stderr
// and exit status, temporary directories, file snapshots, and small data generators.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include <fcntl.h>
#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

namespace qmigrate::cli_test {

namespace fs = std::filesystem;

inline const fs::path kBinary = QMIGRATE_BINARY;
inline const fs::path kSourceDir = QMIGRATE_SOURCE_DIR;

struct RunResult {
  int code = -1;  // exit status, or 128 + signal
  std::string out;
  std::string err;

  // stderr as lines.
  std::vector<std::string> err_lines() const {
    std::vector<std::string> lines;
    std::stringstream ss(err);
    for (std::string l; std::getline(ss, l);) lines.push_back(l);
    return lines;
  }
};

inline std::ostream& operator<<(std::ostream& os, const RunResult& r) {
  return os << "exit " << r.code << "\n--- stdout:\n" << r.out << "--- stderr:\n" << r.err;
}

struct RunOptions {
  fs::path cwd;                                          // default: the current directory
  std::vector<std::pair<std::string, std::string>> env;  // set in the child
};

namespace detail {

inline pid_t spawn(const std::vector<std::string>& args, const RunOptions& opt, int out_fd,
                   int err_fd) {
  std::vector<std::string> argv_store{kBinary.string()};
  argv_store.insert(argv_store.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : argv_store) argv.push_back(a.data());
  argv.push_back(nullptr);
  const pid_t pid = ::fork();
  if (pid == 0) {
    if (!opt.cwd.empty() && ::chdir(opt.cwd.c_str()) != 0) ::_exit(126);
    for (const auto& [k, v] : opt.env) ::setenv(k.c_str(), v.c_str(), 1);
    const int devnull = ::open("/dev/null", O_RDONLY);
    ::dup2(devnull, 0);
    ::dup2(out_fd, 1);
    ::dup2(err_fd, 2);
    ::execv(argv[0], argv.data());
    ::_exit(127);
  }
  return pid;
}

inline int exit_code(int status) {
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return -1;
}

}  // namespace detail

// Runs qmigrate with `args` and waits for it.
inline RunResult run(const std::vector<std::string>& args, const RunOptions& opt = {}) {
  int out_pipe[2], err_pipe[2];
  if (::pipe(out_pipe) != 0 || ::pipe(err_pipe) != 0) throw std::runtime_error("pipe failed");
  const pid_t pid = detail::spawn(args, opt, out_pipe[1], err_pipe[1]);
  ::close(out_pipe[1]);
  ::close(err_pipe[1]);
  RunResult r;
  pollfd fds[2] = {{out_pipe[0], POLLIN, 0}, {err_pipe[0], POLLIN, 0}};
  std::string* sinks[2] = {&r.out, &r.err};
  int open_fds = 2;
  char buf[65536];
  while (open_fds > 0) {
    if (::poll(fds, 2, -1) < 0) {
      if (errno == EINTR) continue;
      break;
    }
    for (int i = 0; i < 2; ++i) {
      if (fds[i].fd < 0 || !(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
      const ssize_t n = ::read(fds[i].fd, buf, sizeof buf);
      if (n > 0) {
        sinks[i]->append(buf, static_cast<size_t>(n));
      } else {
        ::close(fds[i].fd);
        fds[i].fd = -1;
        --open_fds;
      }
    }
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  r.code = detail::exit_code(status);
  return r;
}

// Starts qmigrate without waiting; its output goes to /dev/null.
inline pid_t start(const std::vector<std::string>& args, const RunOptions& opt = {}) {
  const int devnull = ::open("/dev/null", O_WRONLY);
  const pid_t pid = detail::spawn(args, opt, devnull, devnull);
  ::close(devnull);
  return pid;
}

inline std::string read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

inline void write_bytes(const fs::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary) << bytes;
}

// A digest of a DB file's bytes and of its -wal (when not empty), to show that a failed
// command changed nothing.
inline std::string snapshot(const fs::path& db) {
  auto digest = [](const std::string& bytes) {
    uint64_t h = 1469598103934665603ull;  // FNV-1a
    for (unsigned char c : bytes) h = (h ^ c) * 1099511628211ull;
    return std::to_string(bytes.size()) + ":" + std::to_string(h);
  };
  std::string s = digest(read_bytes(db));
  fs::path wal = db;
  wal += "-wal";
  std::error_code ec;
  if (fs::exists(wal) && fs::file_size(wal, ec) > 0) s += " wal " + digest(read_bytes(wal));
  return s;
}

// The names of the tables in the store `db`, in the order of `qmigrate inspect`.
inline std::vector<std::string> table_names(const fs::path& db) {
  const RunResult r = run({"inspect", db.string(), "--json"});
  EXPECT_EQ(r.code, 0) << r;
  std::vector<std::string> names;
  if (r.code != 0) return names;
  const nlohmann::json report = nlohmann::json::parse(r.out);
  for (const auto& t : report["tables"]) names.push_back(t["name"]);
  return names;
}

class TempDir {
 public:
  TempDir() {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    path_ = fs::temp_directory_path() / ("qmigrate_cli_" + std::to_string(::getpid()) + "_" +
                                         info->test_suite_name() + "_" + info->name());
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }
  fs::path operator/(const std::string& name) const { return path_ / name; }
  std::string str(const std::string& name) const { return (path_ / name).string(); }

 private:
  fs::path path_;
};

// Asserts the shape of an error: the exit status, one line on stderr starting with
// "qmigrate: " and naming `needle` (usually the file).
#define EXPECT_ONE_LINE_ERROR(result, expected_code, needle) \
  do {                                                       \
    const auto& r_ = (result);                               \
    EXPECT_EQ(r_.code, (expected_code)) << r_;               \
    const auto lines_ = r_.err_lines();                      \
    ASSERT_FALSE(lines_.empty()) << r_;                      \
    EXPECT_EQ(lines_[0].rfind("qmigrate: ", 0), 0u) << r_;   \
    EXPECT_NE(lines_[0].find(needle), std::string::npos)     \
        << "expected '" << (needle) << "' in " << r_;        \
    if ((expected_code) == 1) {                              \
      EXPECT_EQ(lines_.size(), 1u) << r_;                    \
    }                                                        \
    EXPECT_TRUE(r_.out.empty()) << r_;                       \
  } while (0)

// Doubles with awkward bit patterns (-0.0, subnormals, extremes) and random finite ones.
inline std::vector<double> awkward_doubles(size_t n, uint64_t seed) {
  std::vector<double> v = {0.0,
                           -0.0,
                           1e308,
                           -1e308,
                           5e-324,
                           -5e-324,
                           2.2250738585072009e-308,
                           2.2250738585072014e-308,
                           0.1,
                           1.0 / 3.0,
                           1.7976931348623157e308};
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-1, 1);
  while (v.size() < n) {
    const uint64_t bits = rng();
    const double d = (v.size() % 2) ? std::bit_cast<double>(bits) : uniform(rng);
    if (std::isfinite(d)) v.push_back(d);
  }
  v.resize(n);
  return v;
}

// %.17g, which reads back bit-exact.
inline std::string g17(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

// The crossroad@1 example: dist_v, dist_h in 0..5, green in {V, H}, cmd in {GV, GH, N}.
inline constexpr const char* kCmd1[] = {"GV", "GH", "N"};
inline constexpr const char* kGreen[] = {"V", "H"};
inline uint64_t crossroad1_index(int dv, int dh, int g, int c) {
  return ((uint64_t(dv) * 6 + dh) * 2 + g) * 3 + c;
}

// A crossroad@1 CSV with seeded random q in [-1, 1], rows in a shuffled order. Returns q by index.
inline std::vector<double> write_crossroad1_csv(const fs::path& file, uint64_t seed) {
  std::vector<double> q(216);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> uniform(-1, 1);
  for (auto& v : q) v = uniform(rng);
  std::vector<std::string> rows;
  for (int dv = 0; dv < 6; ++dv)
    for (int dh = 0; dh < 6; ++dh)
      for (int g = 0; g < 2; ++g)
        for (int c = 0; c < 3; ++c) {
          rows.push_back(std::string(kCmd1[c]) + "," + std::to_string(dv) + "," + kGreen[g] + "," +
                         std::to_string(dh) + "," + g17(q[crossroad1_index(dv, dh, g, c)]));
        }
  std::shuffle(rows.begin(), rows.end(), rng);
  std::string text = "cmd,dist_v,green,dist_h,q\n";
  for (const auto& r : rows) text += r + "\n";
  write_bytes(file, text);
  return q;
}

// Reads a float64 '<f8' npy written by qmigrate (header checked loosely).
inline std::vector<double> read_npy_f8(const fs::path& file) {
  const std::string bytes = read_bytes(file);
  if (bytes.size() < 10) return {};
  const size_t header =
      static_cast<unsigned char>(bytes[8]) | (static_cast<unsigned char>(bytes[9]) << 8);
  const size_t offset = 10 + header;
  std::vector<double> v((bytes.size() - offset) / 8);
  std::memcpy(v.data(), bytes.data() + offset, v.size() * 8);
  return v;
}

// A v1.0 npy as numpy writes it.
inline std::string npy_bytes(const std::string& descr, const std::string& shape,
                             const std::string& data) {
  std::string dict = "{'descr': '" + descr + "', 'fortran_order': False, 'shape': " + shape + ", }";
  while ((10 + dict.size() + 1) % 64 != 0) dict += ' ';
  dict += '\n';
  std::string s = "\x93NUMPY\x01";
  s += '\0';
  s += static_cast<char>(dict.size() & 0xff);
  s += static_cast<char>(dict.size() >> 8);
  return s + dict + data;
}

inline std::string f8_bytes(const std::vector<double>& v) {
  std::string s(v.size() * 8, '\0');
  std::memcpy(s.data(), v.data(), s.size());
  return s;
}

// A small pair of schemas and relations written into a test directory:
// toy@1: x in 0..3, act in {a, b} (8 pairs); toy@2: x in 0..7, act in {a, b} (16 pairs).
// half.json relates new x to old x / 2 (covers every pair); upper.json relates new x >= 4 to
// old x - 4 (covers half of them).
struct Toy {
  fs::path schema1, schema2, half, upper;
};

inline Toy write_toy(const fs::path& dir) {
  Toy t{dir / "toy-1.json", dir / "toy-2.json", dir / "half.json", dir / "upper.json"};
  write_bytes(t.schema1, R"({"name": "toy", "version": 1,
    "state": [{"name": "x", "type": "int", "min": 0, "max": 3}],
    "action": [{"name": "act", "type": "enum", "values": ["a", "b"]}]})");
  write_bytes(t.schema2, R"({"name": "toy", "version": 2,
    "state": [{"name": "x", "type": "int", "min": 0, "max": 7}],
    "action": [{"name": "act", "type": "enum", "values": ["a", "b"]}]})");
  write_bytes(t.half, R"({"from": "toy@1", "to": "toy@2", "rules": [
    {"old": "x", "where": "old.x == new.x / 2"}, {"old": "act", "same": "act"}]})");
  write_bytes(t.upper, R"({"from": "toy@1", "to": "toy@2", "rules": [
    {"old": "x", "where": "old.x == new.x - 4"}, {"old": "act", "same": "act"}]})");
  return t;
}

// A toy@1 CSV with the given q (by index: x * 2 + act).
inline void write_toy1_csv(const fs::path& file, const std::vector<double>& q) {
  std::string text = "x,act,q\n";
  for (int x = 0; x < 4; ++x)
    for (int a = 0; a < 2; ++a)
      text += std::to_string(x) + "," + (a ? "b" : "a") + "," + g17(q[x * 2 + a]) + "\n";
  write_bytes(file, text);
}

// Parses a CSV written by export into rows of fields (header included).
inline std::vector<std::vector<std::string>> parse_csv(const std::string& text) {
  std::vector<std::vector<std::string>> rows;
  std::stringstream ss(text);
  for (std::string line; std::getline(ss, line);) {
    std::vector<std::string> fields;
    std::stringstream ls(line);
    for (std::string f; std::getline(ls, f, ',');) fields.push_back(f);
    rows.push_back(fields);
  }
  return rows;
}

}  // namespace qmigrate::cli_test
