#include "qmigrate/install_dirs.h"

#include <system_error>

// The install layout's path from bin/ to share/qmigrate, set by the build (lib/CMakeLists.txt).
#ifndef QMIGRATE_BIN_TO_SHARE_DIR
#define QMIGRATE_BIN_TO_SHARE_DIR "../share/qmigrate"
#endif

namespace qmigrate {

std::filesystem::path executable_dir() {
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec || exe.empty()) return {};
  return exe.parent_path();
}

std::filesystem::path installed_share_dir() {
  const std::filesystem::path dir = executable_dir();
  if (dir.empty()) return {};
  return (dir / QMIGRATE_BIN_TO_SHARE_DIR).lexically_normal();
}

}  // namespace qmigrate
