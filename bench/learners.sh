#!/usr/bin/env bash
# The learning rules after the upgrade (docs/results.md, "The learning rules after the
# upgrade"): every rule of qmigrate/learners.h on the migrated start, with a keep-best monitor
# per run, against Q-learning from the same start, no transfer, the old controller and the best
# hand-written camera policy ("gap 2" at arrival 0.3):
#   crossroad at arrival 0.3 (qlab crossroad) and 0.1, 0.2, 0.4, 0.5 (its --sweep-rates),
#   farm (qlab farm): robot 3 from robot 1, robot 2 and both fused, regret against the optimum.
# Usage: [RULES=a,b] bench/learners.sh [BUILD_DIR] [OUT_DIR] [RUNS] [EPISODES] [FARM_RUNS]
#   Default: the paper's scale, 50 runs x 40 000 episodes per rate and 50 farm runs x 500
#   episodes: about 2.5 CPU hours for the crossroad (7 variants x 5 rates, 4.9 CPU s per variant,
#   run and rate on an idle machine, docs/results.md) and 20 CPU minutes for the farm.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$here/build}"
out="${2:-$here/qlab-learners}"
runs="${3:-50}"
episodes="${4:-40000}"
farm_runs="${5:-50}"
qlab="$build/app/qlab"
[ -x "$qlab" ] || { echo "learners: no $qlab; build it: cmake --build $build --target qlab" >&2; exit 1; }
rules="${RULES:-prior-tiles,guarded,prior-residual,guarded-tiles,proven-tiles}"
mkdir -p "$out"
cd "$here"  # qlab finds schemas/ and migrations/ here
nice -n 10 /usr/bin/time -v "$qlab" crossroad --arrival 0.3 --runs "$runs" --episodes "$episodes" \
  --sweep-rates 0.1,0.2,0.4,0.5 --sweep-runs "$runs" --sweep-episodes "$episodes" \
  --source-episodes 5000 --rules "$rules" --keep-best-block 500 -o "$out/crossroad" \
  --no-progress >"$out/crossroad.txt" 2>"$out/crossroad-time.txt"
# The farm runs 500 episodes, not 40 000: its keep-best blocks and proven-tiles' trials are
# shorter in proportion.
nice -n 10 /usr/bin/time -v "$qlab" farm --runs "$farm_runs" --rules "$rules" --keep-best-block 25 \
  --trial-episodes 10 --trial-gap 10 \
  -o "$out/farm" --no-progress >"$out/farm.txt" 2>"$out/farm-time.txt"
grep -hE "Elapsed|Maximum resident" "$out/crossroad-time.txt" "$out/farm-time.txt"
echo "results: $out/crossroad.txt, $out/crossroad/crossroad-summary.json (rate 0.3),"
echo "  $out/crossroad/sweep/sweep.csv (the other rates), $out/farm/farm-summary.json"
