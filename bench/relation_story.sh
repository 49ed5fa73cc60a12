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
. "$here/bench/common.sh"
build="${1:?usage: bench/relation_story.sh BUILD_DIR OUT_DIR [experiment]...}"
out="${2:?usage: bench/relation_story.sh BUILD_DIR OUT_DIR [experiment]...}"
shift 2
experiments=("$@")
[ ${#experiments[@]} -eq 0 ] && experiments=(crossroad farm)
qlab="$build/app/qlab"
require_binary relation_story "$qlab" "$build" qlab
mkdir -p "$out"
for e in "${experiments[@]}"; do
  case "$e" in
    crossroad)      args=(relation-crossroad --runs 10 --episodes 40000 --log-rows 200000) ;;
    crossroad-full) args=(relation-crossroad --runs 50 --episodes 40000 --log-rows 200000) ;;
    farm)           args=(relation-farm --runs 20 --episodes 500 --source-episodes 1000 --log-rows 200000) ;;
    farm-full)      args=(relation-farm --runs 50 --episodes 500 --source-episodes 1000 --log-rows 200000) ;;
    *) echo "relation_story: unknown experiment $e" >&2; exit 2 ;;
  esac
  times=$(run_qlab "$qlab" "$here" "$out/$e" "${args[@]}")
  printf '%s\t%s\n' "$e" "$times" | tee -a "$out/times.tsv"
  case "$e" in
    crossroad*) stem=crossroad ;;
    farm*)      stem=farm ;;
  esac
  for kind in reward regret; do
    [ -f "$out/$e/$stem-$kind.png" ] && cp "$out/$e/$stem-$kind.png" "$here/docs/img/relation-$stem-$kind.png"
  done
done
