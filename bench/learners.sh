#!/usr/bin/env bash
# The learning rules after the upgrade (docs/results.md, "Learning after the upgrade"):
# `qlab learners` at the paper's scale, 50 runs x 40 000 episodes per arrival rate 0.1-0.5 on
# the crossroad (4 variants: no transfer, transfer with Q-learning, prior-residual, guarded,
# each with its keep-best monitor) and 50 runs x 500 episodes on the farm (12 variants).
# Expect about 7 minutes of CPU per 2 crossroad variants and rate on an idle 2-core machine,
# i.e. roughly 70 CPU minutes for the crossroad and 20 for the farm.
# Usage: bench/learners.sh [BUILD_DIR] [OUT_DIR] [reduced]
#   reduced: the scale of the figures in docs/results.md (10 runs x 8000 episodes, farm 10 runs).
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$here/build}"
out="${2:-$here/qlab-learners}"
qlab="$build/app/qlab"
[ -x "$qlab" ] || { echo "learners: no $qlab; build it: cmake --build $build --target qlab" >&2; exit 1; }
if [ "${3:-full}" = reduced ]; then
  scale=(--runs 10 --episodes 8000 --farm-runs 10 --farm-episodes 500)
else
  scale=(--runs 50 --episodes 40000 --farm-runs 50 --farm-episodes 500 --keep-best-block 500)
fi
mkdir -p "$out"
cd "$here"  # qlab finds schemas/ and migrations/ here
nice -n 10 /usr/bin/time -v "$qlab" learners "${scale[@]}" --rates 0.1,0.2,0.3,0.4,0.5 \
  --source-episodes 5000 -o "$out" --no-progress >"$out/stdout.txt" 2>"$out/time.txt"
grep -E "Elapsed|User time|Maximum resident" "$out/time.txt"
echo "results: $out/stdout.txt, $out/learners-crossroad.csv, $out/farm/farm-summary.json"
