#!/usr/bin/env bash
# Wall time of each full qlab experiment at the paper's settings (docs/results.md).
# Usage: bench/qlab_bench.sh [BUILD_DIR] [OUT_DIR] [demo|farm|crossroad|sweep]...
#   default: build-qlab, qlab-bench, all four. Each experiment's stdout, stderr, summary JSON,
#   CSV and plots go to OUT_DIR/<experiment>/; OUT_DIR/times.tsv gets one line per experiment:
#   experiment, wall seconds, user seconds, system seconds, load average at the start, nproc.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:-$here/build-qlab}"
out="${2:-$here/qlab-bench}"
shift $(( $# > 2 ? 2 : $# )) || true
experiments=("$@")
[ ${#experiments[@]} -eq 0 ] && experiments=(demo farm crossroad sweep)
qlab="$build/app/qlab"
[ -x "$qlab" ] || { echo "qlab_bench: no $qlab; build it: ninja -C $build qlab" >&2; exit 1; }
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
  mkdir -p "$out/$e"
  load="$(cut -d' ' -f1 /proc/loadavg)"
  start=$(date +%s.%N)
  /usr/bin/time -f "%U %S" -o "$out/$e/time.txt" \
    "$qlab" "${args[@]}" --data-dir "$here" -o "$out/$e" --no-progress \
    >"$out/$e/stdout.txt" 2>"$out/$e/stderr.txt"
  end=$(date +%s.%N)
  wall=$(echo "$end - $start" | bc)
  read -r user sys <"$out/$e/time.txt"
  printf '%s\t%.1f\t%s\t%s\t%s\t%s\n' "$e" "$wall" "$user" "$sys" "$load" "$(nproc)" | tee -a "$out/times.tsv"
done
