#!/usr/bin/env bash
# The main job from a fresh machine: installs missing Debian packages, builds qmigrate and
# qlab, and runs the sensor-upgrade story on the bundled crossroad example: train the old
# (distance-sensor) controller on the simulator, store it, `qmigrate` it to the camera schema,
# learn with and without the migrated start, print the gain and write the plot.
# Extra arguments go to `qlab demo` (see `build/app/qlab demo --help`).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
bash "$root/scripts/install-deps.sh"
build="${QMIGRATE_BUILD_DIR:-$root/build}"
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$build" --parallel "$(nproc)" --target qmigrate qlab
out="${QMIGRATE_EXAMPLE_OUT:-$root/out/example}"
mkdir -p "$out"
cd "$root"
"$build/app/qlab" demo --out "$out" --data-dir "$root" "$@"
echo "Plots and data are in $out; the stored tables are in the .db file there (try: $build/app/qmigrate inspect $out/*.db)."
