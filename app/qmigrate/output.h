// Shared pieces of the command output: the tool's name and version, timestamps, number
// formatting for people, and the --json document.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

namespace qmigrate::cli {

// "qmigrate X.Y.Z".
std::string tool_name();

// A double for people: up to 6 significant digits ("1.23457", "nan").
std::string human(double v);
// "100.0%" of part / whole ("-" when whole is 0).
std::string percent(uint64_t part, uint64_t whole);
// A double for JSON: NaN and infinities become null.
nlohmann::json json_number(double v);

// Prints the document on stdout, indented, with a final newline; throws Error(kIo) when that
// fails.
void print_json(const nlohmann::json& doc);

// Flushes standard output; throws Error(kIo) when any write to it failed (a full disk,
// /dev/full, a closed pipe), so that a command whose report was lost does not exit 0.
void finish_stdout();

// Seconds elapsed since `start`.
double seconds_since(std::chrono::steady_clock::time_point start);

}  // namespace qmigrate::cli
