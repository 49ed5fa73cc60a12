// Helpers of the tests that run the built binaries (qlab, qmigrate) next to the test
// executable (build/app/), and read what they wrote.
#pragma once

#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace qlab_test {

// build/app/<name> when it exists next to this test's build/tests/, else an empty path.
inline std::filesystem::path built_tool(const std::string& name) {
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) return {};
  const std::filesystem::path p = exe.parent_path().parent_path() / "app" / name;
  return std::filesystem::exists(p, ec) ? p : std::filesystem::path{};
}

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

}  // namespace qlab_test
