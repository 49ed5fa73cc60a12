#!/usr/bin/env bash
# The cost of one `where` rule in a whole migration: old and new schemas (a: A, b: B | c: 4),
# rules a and c `same` and b `where` WHERE, a seeded random old table; prints the median wall
# seconds, the compute phase and the peak RSS of RUNS runs of `qmigrate migrate`, and the
# payload (the source's and the output's bytes) to compare the RSS with.
#   bash bench/where_bench.sh BUILD_DIR 'WHERE' A B [RUNS]     (default 3 runs)
#   e.g. bash bench/where_bench.sh build 'old.b >= new.b - new.a && old.b <= new.b + new.a' 64 4096
set -euo pipefail
. "$(dirname "$0")/common.sh"
build=$1 where=$2 a=$3 b=$4 runs=${5:-3}
qm="$build/app/qmigrate"
require_binary where_bench "$qm" "$build" qmigrate
py=/usr/bin/python3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

"$py" - "$work" "$where" "$a" "$b" <<'PY'
import json, sys
import numpy as np
work, where, a, b = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
feature = lambda name, size: {"name": name, "type": "int", "min": 0, "max": size - 1}
state, action = [feature("a", a), feature("b", b)], [feature("c", 4)]
for name in ("old", "new"):
    json.dump({"name": name, "version": 1, "state": state, "action": action},
              open(f"{work}/{name}.json", "w"))
rules = [{"old": "a", "same": "a"}, {"old": "b", "where": where}, {"old": "c", "same": "c"}]
json.dump({"from": "old@1", "to": "new@1", "rules": rules}, open(f"{work}/relation.json", "w"))
np.save(f"{work}/old.npy", np.random.default_rng(20261224).uniform(-10, 10, (a * b, 4)))
PY
"$qm" import "$work/old.db" --schema "$work/old.json" --npy "$work/old.npy" >/dev/null
walls=() computes=() peaks=()
for _ in $(seq 1 "$runs"); do
  rm -f "$work/new.db"
  /usr/bin/time -v -o "$work/time.txt" "$qm" "$work/old.db" "$work/new.json" \
    --relation "$work/relation.json" -o "$work/new.db" --json >"$work/out.json"
  walls+=("$(time_wall_s "$work/time.txt")") peaks+=("$(time_peak_mib "$work/time.txt")")
  computes+=("$("$py" -c 'import json,sys; print(json.load(open(sys.argv[1]))["timings"]["compute"])' "$work/out.json")")
done
pairs=$((a * b * 4))
printf "%s over (a: %d, b: %d | c: 4), %d pairs: wall %.2f s, compute %.2f s, peak %.0f MiB (payload %.0f MiB)\n" \
  "$where" "$a" "$b" "$pairs" "$(echo "${walls[@]}" | median)" "$(echo "${computes[@]}" | median)" \
  "$(echo "${peaks[@]}" | median)" "$(echo "$pairs * 36 / 1048576" | bc -l)"
