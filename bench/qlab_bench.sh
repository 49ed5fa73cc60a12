#!/usr/bin/env bash
# Wall time of each full qlab experiment at the paper's settings (docs/results.md).
# Usage: bench/qlab_bench.sh [BUILD_DIR] [OUT_DIR] [demo|farm|crossroad|sweep]...
#   default: build-qlab, qlab-bench, all four. Each experiment's stdout, stderr, summary JSON,
#   CSV and plots go to OUT_DIR/<experiment>/; OUT_DIR/times.tsv gets one line per experiment:
#   experiment, wall seconds, user seconds, system seconds, load average at the start, nproc.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
. "$here/bench/common.sh"
build="${1:-$here/build-qlab}"
out="${2:-$here/qlab-bench}"
shift $(( $# > 2 ? 2 : $# )) || true
experiments=("$@")
[ ${#experiments[@]} -eq 0 ] && experiments=(demo farm crossroad sweep)
qlab="$build/app/qlab"
require_binary qlab_bench "$qlab" "$build" qlab
mkdir -p "$out"
for e in "${experiments[@]}"; do
  case "$e" in
    demo)      args=(demo) ;;                                            # < 2 min
    farm)      args=(farm --runs 50 --episodes 500 --source-episodes 1000 --size 50) ;;
    crossroad) args=(crossroad --runs "${QLAB_CROSSROAD_RUNS:-50}" --episodes 40000 --arrival 0.3) ;;  # QLAB_CROSSROAD_RUNS: fewer runs
    sweep)     args=(crossroad --runs 10 --episodes 4000 --arrival 0.3
                     --sweep-rates 0.1,0.2,0.3,0.4,0.5 --sweep-runs 10 --sweep-episodes 4000) ;;
    *) echo "qlab_bench: unknown experiment $e" >&2; exit 2 ;;
  esac
  times=$(run_qlab "$qlab" "$here" "$out/$e" "${args[@]}")
  printf '%s\t%s\t%s\n' "$e" "$times" "$(nproc)" | tee -a "$out/times.tsv"
done
