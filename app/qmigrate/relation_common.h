// Pieces shared by `qmigrate relation init|test|fit`: finding the schemas a relation names, and
// writing a relation to -o (refusing an existing file unless --replace) or to stdout.
#pragma once

#include <optional>
#include <string>

#include <CLI/CLI.hpp>

#include "qmigrate/schema.h"

namespace qmigrate::cli {

// The schema in `explicit_path` if given, else the one whose identity is `id`, found in
// ./schemas, $QMIGRATE_SCHEMAS, then the share directory's schemas/.
Schema schema_by_identity(const std::string& id, const std::optional<std::string>& explicit_path);

// Writes `text` to `output` (atomically: a temporary file renamed over it), or to stdout when
// there is none. An existing `output` is an error (kExists) unless `replace`.
void write_relation(const std::string& text, const std::optional<std::string>& output,
                    bool replace);

void setup_relation_init(CLI::App& relation);
void setup_relation_test(CLI::App& relation);
void setup_relation_fit(CLI::App& relation);

}  // namespace qmigrate::cli
