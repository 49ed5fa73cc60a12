// The transfer options shared by migrate, check and explain: --fuse, --on-conflict,
// --estimate, --default (docs/reference.md, "Transfer semantics"). Names are the library's
// (parse_fusion, ...), and so are the defaults (TransferOptions{}); an invalid value is a usage
// error (exit 2).
#pragma once

#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "qmigrate/transfer.h"

namespace qmigrate::cli {

struct TransferFlags {
  std::string fuse{to_string(TransferOptions{}.fuse)};
  std::string on_conflict{to_string(TransferOptions{}.on_conflict)};
  std::string estimate{to_string(TransferOptions{}.estimate)};
  std::string default_value = "0";

  // REQUIRES: the values were validated by the options added by add_transfer_flags.
  TransferOptions options() const;
};

void add_transfer_flags(CLI::App& sub, TransferFlags& flags);

// {"fuse": ..., "on_conflict": ..., "estimate": ..., "default": ...} for --json.
nlohmann::json options_json(const TransferOptions& options);

// The statistics of a migration (docs/reference.md, "Transfer semantics") as JSON: pairs, covered,
// conflicts, uncertainty_mean, uncertainty_max, covered_by_source.
nlohmann::json stats_json(const TransferStats& stats);
// "4194304 pairs, 100.0% covered, 0 conflicts, uncertainty mean 1.23 max 4.5".
std::string stats_text(const TransferStats& stats);

}  // namespace qmigrate::cli
