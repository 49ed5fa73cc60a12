// The relation fit as first written, kept as the test oracle of the counting fit.
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include "qmigrate/relation_check.h"

namespace qmigrate::reference {

RelationFitResult reference_fit_relation(const Schema& from, const Schema& to,
                                         const std::filesystem::path& log,
                                         const std::optional<std::string>& base_json,
                                         const std::string& base_origin,
                                         const RelationFitOptions& options);

}  // namespace qmigrate::reference
