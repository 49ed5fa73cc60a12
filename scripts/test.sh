#!/usr/bin/env bash
# The whole test suite from a fresh machine: installs missing Debian packages, builds
# everything (library, tools, tests, benchmarks), runs CTest and then the fuzz targets.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/install-deps.sh"
bash "$root/scripts/check-format.sh"
build="${QMIGRATE_BUILD_DIR:-$root/build}"
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DQMIGRATE_WERROR=OFF
cmake --build "$build" --parallel "$(nproc)"
ctest --test-dir "$build" --output-on-failure --parallel "$(nproc)"
# The fuzz targets, bounded: 30 s each keeps the whole run within CI's time (docs/fuzzing.md).
FUZZ_SECONDS="${FUZZ_SECONDS:-30}" bash "$root/scripts/fuzz.sh"
