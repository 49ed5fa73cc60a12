#!/usr/bin/env bash
# A chain migration of the crossroad size (a crossroad@1 table to crossroad@2, 4 194 304 pairs)
# against the direct relation: whole-process wall time and peak RSS (medians of REPS runs),
# and the library's own split into load (which includes composing the chain) and compute.
#   bench/chain_bench.sh BUILD_DIR [REPS]      (default 5 runs per case)
# Cases: the direct relation (migrations/crossroad-1-to-2.json); the bundled two-step chain
# (camera, then actuator: every rule of the first step reads its own rule of the second, the
# rule-by-rule path); and the same chain whose first step relates both lanes' distances in
# one joint rule, which reads the two camera features that two rules of the second step relate
# (the general path: one part over 2^20 target projections, composed by enumeration). All three
# give the same table; the script checks it.
set -euo pipefail
build=${1:?usage: bench/chain_bench.sh BUILD_DIR [REPS]}
reps=${2:-5}
repo=$(cd "$(dirname "$0")/.." && pwd)
. "$repo/bench/common.sh"
qmigrate="$build/app/qmigrate"
require_binary chain_bench "$qmigrate" "$build" qmigrate
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

awk 'BEGIN { srand(1); print "dist_v,dist_h,green,cmd,q";
  for (v = 0; v <= 5; v++) for (h = 0; h <= 5; h++) for (g = 0; g < 2; g++) for (c = 0; c < 3; c++)
    printf "%d,%d,%s,%s,%.17g\n", v, h, g ? "H" : "V", c == 0 ? "GV" : c == 1 ? "GH" : "N", rand() * 20 - 10 }' \
  > "$work/q.csv"
"$qmigrate" import "$work/old.db" --schema "$repo/schemas/crossroad-1.json" --csv "$work/q.csv" > /dev/null
sed -e 's/{"old": "dist_v", "where": "old.dist_v == lowest_bit(new.occ_v \& 31)"[^}]*},/{"old": ["dist_v", "dist_h"], "where": "old.dist_v == lowest_bit(new.occ_v \& 31) \&\& old.dist_h == lowest_bit(new.occ_h \& 31)"},/' \
    -e '/{"old": "dist_h", "where"/d' "$repo/migrations/crossroad-1-to-cam.json" > "$work/1-to-cam-joint.json"
grep -q '"old": \["dist_v", "dist_h"\]' "$work/1-to-cam-joint.json"

via=(--via "$repo/schemas/crossroad-cam-1.json")
direct=(--relation "$repo/migrations/crossroad-1-to-2.json")
chain=(--relation "$repo/migrations/crossroad-1-to-cam.json" --relation "$repo/migrations/crossroad-cam-to-2.json" "${via[@]}")
joint=(--relation "$work/1-to-cam-joint.json" --relation "$repo/migrations/crossroad-cam-to-2.json" "${via[@]}")

measure() {  # name, relation options...
  local name=$1; shift
  : > "$work/wall" ; : > "$work/rss" ; : > "$work/load" ; : > "$work/compute"
  for ((i = 0; i < reps; i++)); do
    rm -f "$work/out.db"
    /usr/bin/time -v "$qmigrate" migrate "$repo/schemas/crossroad-2.json" --from "$work/old.db" "$@" \
      -o "$work/out.db" --json > "$work/report.json" 2> "$work/time.txt"
    time_wall_s "$work/time.txt" >> "$work/wall"
    time_peak_mib "$work/time.txt" >> "$work/rss"
    python3 -c 'import json,sys; t = json.load(open(sys.argv[1]))["timings"]; print(t["load"]); print(t["compute"], file=sys.stderr)' \
      "$work/report.json" >> "$work/load" 2>> "$work/compute"
  done
  "$qmigrate" export "$work/out.db" crossroad@2 --csv "$work/$name.csv" > /dev/null
  printf "%-10s wall %6.3f s  load %6.3f s  compute %6.3f s  peak RSS %7.1f MiB\n" "$name" \
    "$(median < "$work/wall")" "$(median < "$work/load")" "$(median < "$work/compute")" "$(median < "$work/rss")"
}

echo "crossroad@1 (216 pairs) -> crossroad@2 (4194304 pairs), medians of $reps runs"
measure direct "${direct[@]}"
measure chain "${chain[@]}"
measure joint "${joint[@]}"
cmp "$work/direct.csv" "$work/chain.csv"
cmp "$work/direct.csv" "$work/joint.csv"
echo "the three tables are identical"
