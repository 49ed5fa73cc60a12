#!/usr/bin/env bash
# Checks that bench/numpy_scale.py computes what qmigrate computes, so that bench/scale.sh
# compares like with like: for each shape of bench/scale_case.py at 2^LOG2_PAIRS target pairs,
# migrates with qmigrate, exports its q, lo and hi as npy, runs the numpy script on the same
# source and compares the three arrays bit for bit (NaN included). Prints one line per shape and
# exits 1 when any differs.
#   bash bench/scale_check.sh BUILD_DIR SHAPE[,SHAPE...]|all [LOG2_PAIRS]   (default 16)
#   e.g. bash bench/scale_check.sh build refine,refine-any,identity,any-action
set -euo pipefail
. "$(dirname "$0")/common.sh"
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=$1 shapes=$2 log2=${3:-16}
qm="$build/app/qmigrate"
require_binary scale_check "$qm" "$build" qmigrate
py=/usr/bin/python3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

[ "$shapes" = all ] && shapes=$("$py" "$root/bench/scale_case.py" --shapes | paste -sd,)
failed=0
for shape in ${shapes//,/ }; do
  dir="$work/$shape"
  "$py" "$root/bench/scale_case.py" "$shape" $((1 << log2)) "$dir"
  "$qm" import "$dir/old.db" --schema "$dir/old.json" --npy "$dir/old.npy" >/dev/null
  "$qm" "$dir/old.db" "$dir/new.json" --relation "$dir/relation.json" -o "$dir/new.db" >/dev/null
  for field in q lo hi; do
    "$qm" export "$dir/new.db" --npy "$dir/qm-$field.npy" --field "$field" >/dev/null
  done
  "$py" "$root/bench/numpy_scale.py" "$shape" "$dir/old.npy" "$dir/np" >/dev/null
  if "$py" - "$dir" "$shape" <<'PY'; then :; else failed=1; fi
import sys
import numpy as np
d, shape = sys.argv[1], sys.argv[2]
differ = []
for field in ("q", "lo", "hi"):
    ours = np.load(f"{d}/qm-{field}.npy")
    theirs = np.load(f"{d}/np/{field}.npy").reshape(ours.shape)
    if not np.array_equal(ours.view(np.uint64), theirs.view(np.uint64)):
        differ.append(f"{field} ({np.count_nonzero(ours.view(np.uint64) != theirs.view(np.uint64))} pairs)")
print(f"{shape:<17} {ours.size} pairs: " + ("differs in " + ", ".join(differ) if differ else "q, lo and hi bit-identical"))
sys.exit(1 if differ else 0)
PY
  rm -rf "$dir"
done
exit "$failed"
