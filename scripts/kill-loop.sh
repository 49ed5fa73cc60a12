#!/usr/bin/env bash
# Crash consistency: SIGKILLs `qmigrate import`, `qmigrate migrate` and an agent save (the
# agent benchmark's save loop) at seeded random points, then checks with `qmigrate verify` and
# the table listing that the store holds only whole transactions: it verifies intact, and its
# tables are those committed before the write plus, at most, the one being written, whole.
#   kill-loop.sh [TRIALS] [SEED]     defaults: 100 trials, seed 1
#   QMIGRATE_BUILD_DIR               the build with app/qmigrate and bench/agent_bench
#                                    (default: build at the repository's root)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
trials="${1:-100}"
seed="${2:-1}"
build="${QMIGRATE_BUILD_DIR:-$root/build}"
qm="$build/app/qmigrate"
bench="$build/bench/agent_bench"
work=$(mktemp -d /tmp/qmigrate-kill-loop-XXXXXX)
trap 'rm -rf "$work"' EXIT
RANDOM=$seed

# The source table (crossroad@1) and a larger one to import (1 048 576 pairs, 8 MiB of npy).
cat > "$work/big.json" << 'JSON'
{"name": "big", "version": 1,
 "state": [{"name": "x", "type": "int", "min": 0, "max": 1023},
           {"name": "y", "type": "int", "min": 0, "max": 511}],
 "action": [{"name": "a", "type": "enum", "values": ["L", "R"]}]}
JSON
python3 - "$work" << 'PY'
import array, sys
work = sys.argv[1]
header = "{'descr': '<f8', 'fortran_order': False, 'shape': (524288, 2), }"
header += " " * (118 - len(header)) + "\n"  # magic, version and length make it 128 bytes
with open(work + "/big.npy", "wb") as f:
    f.write(b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode())
    f.write(array.array("d", (i / 7 for i in range(1024 * 512 * 2))).tobytes())
with open(work + "/old.csv", "w") as f:
    f.write("dist_v,dist_h,green,cmd,q\n")
    for dv in range(6):
        for dh in range(6):
            for g in ("V", "H"):
                for c in ("GV", "GH", "N"):
                    f.write(f"{dv},{dh},{g},{c},{-(dv + dh) / 3}\n")
PY
"$qm" import "$work/base.db" --schema "$root/schemas/crossroad-1.json" --csv "$work/old.csv" > /dev/null

# How long each write takes unkilled, so that the kill points spread over the whole write.
duration_ms() {
  local start end
  start=$(date +%s%N)
  "$@" > /dev/null 2>&1 || true
  end=$(date +%s%N)
  echo $(((end - start) / 1000000))
}
import_cmd=("$qm" import "$work/t.db" --schema "$work/big.json" --npy "$work/big.npy" --name imported)
migrate_cmd=("$qm" migrate "$root/schemas/crossroad-2.json" --from "$work/t.db"
  --relation "$root/migrations/crossroad-1-to-2.json")
agent_cmd=("$bench" --benchmark_filter=BM_SaveRestore)
cp "$work/base.db" "$work/t.db"
import_ms=$(duration_ms "${import_cmd[@]}")
cp "$work/base.db" "$work/t.db"
migrate_ms=$(duration_ms "${migrate_cmd[@]}")
agent_ms=0
if [[ -x "$bench" ]]; then
  agent_ms=$(TMPDIR="$work" duration_ms "${agent_cmd[@]}")
else
  echo "kill-loop: no $bench (QMIGRATE_BUILD_BENCH=OFF?): the agent-save trials are skipped"
fi
rm -rf "$work"/qmigrate-agent-bench-*
echo "kill-loop: unkilled import ${import_ms} ms, migrate ${migrate_ms} ms, agent save loop ${agent_ms} ms"

# Checks that $1 verifies and that its tables are $2 plus, optionally, $3.
check_store() {
  local db=$1 must=$2 may=$3 tables
  if ! "$qm" verify "$db" > "$work/verify.txt" 2>&1; then
    echo "kill-loop: trial $trial ($kind, killed after ${delay_ms} ms): verify failed:"
    cat "$work/verify.txt"
    return 1
  fi
  tables=$("$qm" inspect "$db" --json | python3 -c 'import json,sys
print(" ".join(sorted(t["name"] for t in json.load(sys.stdin)["tables"])))')
  if [[ "$tables" != "$must" && "$tables" != "$(echo "$must $may" | xargs -n1 | sort | xargs)" ]]; then
    echo "kill-loop: trial $trial ($kind, killed after ${delay_ms} ms): tables '$tables', expected '$must' (+ '$may')"
    return 1
  fi
  if [[ "$tables" != "$must" ]]; then committed=$((committed + 1)); fi
}

failures=0
checked=0
committed=0  # stores where the killed write had committed its table
for ((trial = 1; trial <= trials; ++trial)); do
  case $((trial % 3)) in
    0) kind=import cmd=("${import_cmd[@]}") total=$import_ms must="crossroad@1" may="imported" ;;
    1) kind=migrate cmd=("${migrate_cmd[@]}") total=$migrate_ms must="crossroad@1" may="crossroad@2" ;;
    2) kind=agent cmd=("${agent_cmd[@]}") total=$agent_ms must="" may="trained" ;;
  esac
  delay_ms=$((RANDOM % (total + 1)))
  if [[ $kind == agent && ! -x "$bench" ]]; then continue; fi
  rm -rf "$work/t.db" "$work/t.db-wal" "$work/t.db-shm" "$work"/qmigrate-agent-bench-*
  cp "$work/base.db" "$work/t.db"
  TMPDIR="$work" "${cmd[@]}" > /dev/null 2>&1 &
  pid=$!
  sleep "$(printf '%d.%03d' $((delay_ms / 1000)) $((delay_ms % 1000)))"
  kill -KILL "$pid" 2> /dev/null || true
  wait "$pid" 2> /dev/null || true
  db="$work/t.db"
  if [[ $kind == agent ]]; then
    db=$(ls -d "$work"/qmigrate-agent-bench-*/bench.db 2> /dev/null | head -1 || true)
    [[ -n "$db" && -s "$db" ]] || continue  # killed before the store existed
    # Killed while the store was being created: SQLite rolls the creation back, leaving a
    # database with no tables, which is "nothing committed yet", not damage.
    if "$qm" verify "$db" 2>&1 | grep -q "an empty database: no tables yet"; then continue; fi
  fi
  check_store "$db" "$must" "$may" || failures=$((failures + 1))
  checked=$((checked + 1))
done
echo "kill-loop: $trials trials (seed $seed), $checked stores checked ($committed with the new table whole, the others without it), $failures failures"
[[ $failures -eq 0 ]]
