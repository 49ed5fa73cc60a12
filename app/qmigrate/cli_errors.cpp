#include "cli_errors.h"

#include <cstdio>

namespace qmigrate::cli {

void print_error(std::string_view message) {
  std::string line = "qmigrate: ";
  for (char c : message) line += (c == '\n' || c == '\r') ? ' ' : c;
  while (!line.empty() && (line.back() == ' ' || line.back() == '.')) line.pop_back();
  line += '\n';
  std::fputs(line.c_str(), stderr);
}

}  // namespace qmigrate::cli
