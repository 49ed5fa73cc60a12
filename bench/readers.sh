#!/usr/bin/env bash
# The readers of a large migrated table: peak RSS and wall time of `export --npy` (q and lo),
# `export --csv` (to /dev/null), `inspect TABLE`, `inspect --state` and `explain`, next to the
# table's payload bytes (q, lo, hi float64 and sources uint32: 28 bytes per pair). The table is
# the refine-any case of bench/scale_case.py at 2^LOG2_PAIRS target pairs, migrated by qmigrate.
#   bash bench/readers.sh BUILD_DIR LOG2_PAIRS
#   e.g. bash bench/readers.sh build 26
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
. "$root/bench/common.sh"
build=$1 k=$2
qm="$build/app/qmigrate"
require_binary readers "$qm" "$build" qmigrate
py=/usr/bin/python3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

pairs=$((1 << k))
$py "$root/bench/scale_case.py" refine-any "$pairs" "$work"
"$qm" import "$work/old.db" --schema "$work/old.json" --npy "$work/old.npy" >/dev/null
rm "$work/old.npy"
"$qm" "$work/old.db" "$work/new.json" --relation "$work/relation.json" -o "$work/new.db" >/dev/null
payload_mib=$((pairs * 28 / 1048576))
b=$((pairs / 1024))
pair="a2=77,b=$((b / 2 + 3)),x=1,c=2"
state="a2=77,b=$((b / 2 + 3)),x=1"
echo "refine-any 2^$k: $pairs pairs, payload $payload_mib MiB, store $(($(stat -c %s "$work/new.db") / 1048576)) MiB"
printf "%-40s %8s %8s %8s\n" reader wall_s peak_MiB "RSS/payload"
run() {
  local name=$1
  shift
  /usr/bin/time -v -o "$work/time.txt" "$@" >/dev/null
  local rss
  rss=$(time_peak_mib "$work/time.txt" | awk '{printf "%d", $1}')
  printf "%-40s %8s %8s %8.3f\n" "$name" "$(time_wall_s "$work/time.txt")" "$rss" \
    "$(echo "$rss / $payload_mib" | bc -l)"
}
run "export --npy --field q" "$qm" export "$work/new.db" --npy "$work/q.npy" --field q
rm -f "$work/q.npy"
run "export --npy --field lo" "$qm" export "$work/new.db" --npy "$work/lo.npy" --field lo
rm -f "$work/lo.npy"
run "export --csv - (to /dev/null)" "$qm" export "$work/new.db" --csv -
run "inspect TABLE" "$qm" inspect "$work/new.db" scale_new@1
run "inspect --state" "$qm" inspect "$work/new.db" scale_new@1 --state "$state"
run "explain --pair (source read)" "$qm" explain "$work/new.json" --from "$work/old.db" \
  --relation "$work/relation.json" --pair "$pair"
