// Where an installed qmigrate keeps its data: the share directory with the bundled schemas/
// and migrations/ (docs/reference.md, "Finding relations"). It is found relative to the
// running executable, <prefix>/bin/qmigrate -> <prefix>/share/qmigrate, so an installation
// that is moved or unpacked under another prefix keeps finding it.
#pragma once

#include <filesystem>

namespace qmigrate {

// The directory of the running executable (Linux: /proc/self/exe), or empty when the
// system does not say.
std::filesystem::path executable_dir();

// The share directory of the installation the running executable belongs to: the install
// layout's path from the binary directory to the data directory, applied to executable_dir()
// (normally executable_dir()/../share/qmigrate). Empty when executable_dir() is. Whether it
// exists is not checked: outside an installation (a build tree) it usually does not.
std::filesystem::path installed_share_dir();

}  // namespace qmigrate
