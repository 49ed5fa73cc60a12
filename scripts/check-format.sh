#!/usr/bin/env bash
# Fails when a C/C++ source in the repository differs from what .clang-format makes of it.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
mapfile -t files < <(git ls-files "*.cpp" "*.h" "*.c" "*.hpp")
clang-format --dry-run --Werror "${files[@]}"
echo "check-format: ${#files[@]} files formatted as .clang-format says"
