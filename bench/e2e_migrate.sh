#!/usr/bin/env bash
# End-to-end benchmark of the crossroad@1 -> crossroad@2 migration (4,194,304 target pairs):
# `qmigrate OLD.db NEW-SCHEMA.json` (SQLite in and out, with validation, checksums, lineage)
# against the user's alternative, bench/numpy_migrate.py (npy in and out, relation hand-coded).
# Prints per run the wall time, the phase timings and the peak RSS (GNU time), then the best.
#   bash bench/e2e_migrate.sh [BUILD_DIR] [RUNS]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${1:-$root/build}
runs=${2:-5}
qm="$build/app/qmigrate"
[ -x "$qm" ] || { echo "e2e_migrate: build qmigrate first ($qm not found)" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$root"

/usr/bin/python3 scripts/make-example-table.py "$work/old.npy"
"$qm" import "$work/old.db" --schema schemas/crossroad-1.json --npy "$work/old.npy" >/dev/null

peak_kib() { sed -n 's/.*Maximum resident set size (kbytes): //p' "$1"; }
best_q=1e9 best_n=1e9
echo "run  tool      wall_s  load_s  compute_s  store_s  peak_rss_MiB"
for i in $(seq 1 "$runs"); do
  rm -f "$work"/new.db*
  /usr/bin/time -v -o "$work/time.txt" "$qm" "$work/old.db" schemas/crossroad-2.json \
    -o "$work/new.db" --json >"$work/out.json"
  read -r total load compute store < <(/usr/bin/python3 -c '
import json,sys; t=json.load(open(sys.argv[1]))["timings"]
print(t["total"], t["load"], t["compute"], t["store"])' "$work/out.json")
  wall=$(sed -n 's/.*Elapsed (wall clock) time (h:mm:ss or m:ss): //p' "$work/time.txt" | awk -F: '{print $(NF-1)*60+$NF}')
  printf "%-4s %-9s %-7s %-7s %-10s %-8s %s\n" "$i" qmigrate "$wall" "$load" "$compute" "$store" $(( $(peak_kib "$work/time.txt") / 1024 ))
  best_q=$(/usr/bin/python3 -c "print(min($best_q, $wall))")

  rm -rf "$work/np" && mkdir -p "$work/np"
  /usr/bin/time -v -o "$work/time.txt" /usr/bin/python3 bench/numpy_migrate.py "$work/old.npy" "$work/np" >"$work/np.txt"
  wall=$(sed -n 's/.*Elapsed (wall clock) time (h:mm:ss or m:ss): //p' "$work/time.txt" | awk -F: '{print $(NF-1)*60+$NF}')
  printf "%-4s %-9s %-7s %-38s %s\n" "$i" numpy "$wall" "$(tr '\n' ' ' <"$work/np.txt" | cut -c1-38)" $(( $(peak_kib "$work/time.txt") / 1024 ))
  best_n=$(/usr/bin/python3 -c "print(min($best_n, $wall))")
done
payload=$(( (72*3*8 + 4194304*(8*3+4)) / 1048576 ))
echo "best wall: qmigrate $best_q s, numpy $best_n s; payload read+written ${payload} MiB"
