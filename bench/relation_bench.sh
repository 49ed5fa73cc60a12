#!/usr/bin/env bash
# Throughput of `qmigrate relation test` and `relation fit` on a long paired log of the
# crossroad upgrade (rows that agree with the bundled relation), with peak RSS.
#   bench/relation_bench.sh BUILD_DIR [ROWS]      (default 10 000 000 rows)
# Prints wall and CPU seconds, rows/s by each, and the peak RSS of each command; run it twice
# with different ROWS to see that the peak RSS does not grow with the log's length. (On a shared
# machine the CPU rate is the steadier figure.)
set -euo pipefail
build=${1:?usage: bench/relation_bench.sh BUILD_DIR [ROWS]}
rows=${2:-10000000}
repo=$(cd "$(dirname "$0")/.." && pwd)
. "$repo/bench/common.sh"
qmigrate="$build/app/qmigrate"
require_binary relation_bench "$qmigrate" "$build" qmigrate
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

awk -v n="$rows" 'function lowest(x,  i) { if (x == 0) return 0; for (i = 1; x % 2 == 0; i++) x = int(x / 2); return i }
BEGIN {
  srand(1);
  print "t,old.dist_v,old.dist_h,old.green,old.cmd,new.occ_v,new.occ_h,new.green,new.act";
  for (i = 0; i < n; i++) {
    v = int(rand() * 1024); h = int(rand() * 1024); g = rand() < 0.5; c = rand() < 0.5;
    printf "%d,%d,%d,%s,%s,%d,%d,%s,%s\n", i, lowest(v % 32), lowest(h % 32), g ? "V" : "H",
           c ? (g ? "GH" : "GV") : "N", v, h, g ? "V" : "H", c ? "C" : "N";
  }
}' > "$work/log.csv"
echo "log: $rows rows, $(du -h "$work/log.csv" | cut -f1)"

measure() {  # name, command...
  local name=$1; shift
  /usr/bin/time -v "$@" > /dev/null 2> "$work/time.txt" || true
  local secs cpu rss
  secs=$(time_wall_s "$work/time.txt")
  cpu=$(time_cpu_s "$work/time.txt")
  rss=$(time_peak_mib "$work/time.txt")
  awk -v name="$name" -v rows="$rows" -v s="$secs" -v cpu="$cpu" -v rss="$rss" \
    'BEGIN { printf "%-28s %8.2f s wall %10.0f rows/s  %8.2f s CPU %10.0f rows/s  peak RSS %6.1f MiB\n", name, s, rows / s, cpu, rows / cpu, rss }'
}

export QMIGRATE_SCHEMAS="$repo/schemas"
measure "relation test (bundled)" "$qmigrate" relation test "$repo/migrations/crossroad-1-to-2.json" --log "$work/log.csv"
measure "relation fit --fit x3" "$qmigrate" relation fit "$repo/schemas/crossroad-1.json" "$repo/schemas/crossroad-2.json" \
  --log "$work/log.csv" --fit dist_v:occ_v --fit dist_h:occ_h --fit cmd:green,act -o "$work/fitted.json"
measure "relation fit (automatic)" "$qmigrate" relation fit "$repo/schemas/crossroad-1.json" "$repo/schemas/crossroad-2.json" \
  --log "$work/log.csv" --holdout 0.1 -o "$work/auto.json"
