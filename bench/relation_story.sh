#!/usr/bin/env bash
# The "Relations from recorded data" experiments of docs/results.md: qlab relation-crossroad
# and qlab relation-farm, with wall and CPU time, and their plots copied to docs/img/.
# Usage: bench/relation_story.sh BUILD_DIR OUT_DIR [crossroad|farm|crossroad-full|farm-full]...
#   crossroad, farm (default: both): the scale of docs/results.md (a few minutes each on a
#   loaded 2-core machine); crossroad-full, farm-full: the paper's 50 runs.
# Each experiment's stdout, summary JSON, CSV and plots go to OUT_DIR/<experiment>/;
# OUT_DIR/times.tsv gets: experiment, wall seconds, user seconds, system seconds, load average.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
build="${1:?usage: bench/relation_story.sh BUILD_DIR OUT_DIR [experiment]...}"
out="${2:?usage: bench/relation_story.sh BUILD_DIR OUT_DIR [experiment]...}"
shift 2
experiments=("$@")
[ ${#experiments[@]} -eq 0 ] && experiments=(crossroad farm)
qlab="$build/app/qlab"
[ -x "$qlab" ] || { echo "relation_story: no $qlab; build it: cmake --build $build --target qlab" >&2; exit 1; }
mkdir -p "$out"
for e in "${experiments[@]}"; do
  case "$e" in
    crossroad)      args=(relation-crossroad --runs 10 --episodes 40000 --log-rows 200000) ;;
    crossroad-full) args=(relation-crossroad --runs 50 --episodes 40000 --log-rows 200000) ;;
    farm)           args=(relation-farm --runs 20 --episodes 500 --source-episodes 1000 --log-rows 200000) ;;
    farm-full)      args=(relation-farm --runs 50 --episodes 500 --source-episodes 1000 --log-rows 200000) ;;
    *) echo "relation_story: unknown experiment $e" >&2; exit 2 ;;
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
  printf '%s\t%.1f\t%s\t%s\t%s\n' "$e" "$wall" "$user" "$sys" "$load" | tee -a "$out/times.tsv"
  case "$e" in
    crossroad*) stem=crossroad ;;
    farm*)      stem=farm ;;
  esac
  for kind in reward regret; do
    [ -f "$out/$e/$stem-$kind.png" ] && cp "$out/$e/$stem-$kind.png" "$here/docs/img/relation-$stem-$kind.png"
  done
done
