#include "progress_line.h"

#include <cstdio>

#include <unistd.h>

namespace qmigrate::cli {

ProgressLine::ProgressLine(bool wanted) : enabled_(wanted && ::isatty(STDERR_FILENO) == 1) {}

ProgressLine::~ProgressLine() { clear(); }

ProgressFn ProgressLine::fn() {
  if (!enabled_) return {};
  return [this](std::string_view phase, double fraction) { update(phase, fraction); };
}

void ProgressLine::update(std::string_view phase, double fraction) {
  const auto now = std::chrono::steady_clock::now();
  const bool new_phase = phase != phase_;
  if (!new_phase && now - last_ < std::chrono::milliseconds(100)) return;
  last_ = now;
  phase_ = std::string(phase);
  if (fraction < 0) fraction = 0;
  if (fraction > 1) fraction = 1;
  std::fprintf(stderr, "\r\033[K%s%s%s %3d%%", label_.c_str(), label_.empty() ? "" : ": ",
               phase_.c_str(), static_cast<int>(fraction * 100));
  std::fflush(stderr);
  shown_ = true;
}

void ProgressLine::clear() {
  if (!shown_) return;
  std::fputs("\r\033[K", stderr);
  std::fflush(stderr);
  shown_ = false;
  phase_.clear();
}

}  // namespace qmigrate::cli
