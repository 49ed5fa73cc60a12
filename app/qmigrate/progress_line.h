// Progress of long work on stderr: one line per phase ("load 42%"), rewritten in place at most
// every 100 ms, and only when stderr is a terminal and the output is not --json.
#pragma once

#include <chrono>
#include <string>

#include "qmigrate/progress.h"

namespace qmigrate::cli {

class ProgressLine {
 public:
  // Enabled only when `wanted` and stderr is a terminal.
  explicit ProgressLine(bool wanted);
  ~ProgressLine();
  ProgressLine(const ProgressLine&) = delete;
  ProgressLine& operator=(const ProgressLine&) = delete;

  // A callback for the library; it refers to this object, which must outlive its use.
  ProgressFn fn();
  // Sets a label shown before the phase ("a.db:crossroad@1").
  void set_label(std::string label) { label_ = std::move(label); }
  // Erases the line.
  void clear();

 private:
  void update(std::string_view phase, double fraction);

  bool enabled_ = false;
  bool shown_ = false;
  std::string label_;
  std::string phase_;
  std::chrono::steady_clock::time_point last_{};
};

}  // namespace qmigrate::cli
