#include "output.h"

#include "qmigrate/error.h"
#include "qmigrate/version.h"

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <iostream>

namespace qmigrate::cli {

std::string tool_name() { return "qmigrate " + std::string(version()); }

std::string human(double v) {
  if (std::isnan(v)) return "nan";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

std::string percent(uint64_t part, uint64_t whole) {
  if (whole == 0) return "-";
  char buf[32];
  double p = 100.0 * static_cast<double>(part) / static_cast<double>(whole);
  // Never round a partial coverage up to 100.0% or down to 0.0%.
  if (part != whole && p > 99.9) p = 99.9;
  if (part != 0 && p < 0.1) p = 0.1;
  std::snprintf(buf, sizeof buf, "%.1f%%", p);
  return buf;
}

nlohmann::json json_number(double v) {
  if (!std::isfinite(v)) return nullptr;
  return v;
}

namespace {

[[noreturn]] void throw_stdout_failed(int err) {
  throw Error(Error::Kind::kIo, std::string("cannot write the output to standard output") +
                                    (err ? std::string(": ") + std::strerror(err)
                                         : std::string(" (a write failed)")));
}

}  // namespace

void print_json(const nlohmann::json& doc) {
  errno = 0;
  std::cout << doc.dump(2) << '\n';
  std::cout.flush();
  if (!std::cout.good()) throw_stdout_failed(errno);
}

void finish_stdout() {
  errno = 0;  // the first failing write or flush leaves its reason here
  std::cout.flush();
  const bool flushed = std::fflush(stdout) == 0;
  const int err = errno;
  if (!flushed || std::ferror(stdout) || !std::cout.good()) throw_stdout_failed(err);
}

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace qmigrate::cli
