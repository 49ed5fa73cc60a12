#!/usr/bin/env bash
# Migrations from several sources (the fusion of their intervals): the refine case of
# bench/scale_case.py at 2^LOG2_PAIRS target pairs, from its source alone and from it plus up to
# MAX_SOURCES - 1 copies with every value moved up by 0.005-0.015 (so that every pair conflicts
# under intersect), with --fuse intersect (narrowest on conflict) and hull, and --estimate
# midrange and mean. Prints, per combination, the medians of RUNS runs of the whole process
# (wall seconds, peak MiB) and of the compute phase that --json reports.
#   bash bench/fusion.sh BUILD_DIR LOG2_PAIRS RUNS [MAX_SOURCES]   e.g. bash bench/fusion.sh build 24 5 3
set -euo pipefail
. "$(dirname "$0")/common.sh"
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=$1 log2=$2 runs=$3 max_sources=${4:-3}
qm="$build/app/qmigrate"
require_binary fusion "$qm" "$build" qmigrate
py=/usr/bin/python3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

"$py" "$root/bench/scale_case.py" refine $((1 << log2)) "$work"
"$qm" import "$work/src1.db" --schema "$work/old.json" --npy "$work/old.npy" >/dev/null
for k in $(seq 2 "$max_sources"); do
  "$py" -c '
import sys, numpy as np
q = np.load(sys.argv[1])
np.save(sys.argv[2], q + np.random.default_rng(int(sys.argv[3])).uniform(0.005, 0.015, q.shape))
' "$work/old.npy" "$work/old$k.npy" "$k"
  "$qm" import "$work/src$k.db" --schema "$work/old.json" --npy "$work/old$k.npy" >/dev/null
  rm -f "$work/old$k.npy"
done

printf "%-8s %-10s %-9s %9s %10s %8s\n" sources fuse estimate wall_s compute_s peak_MiB
for k in $(seq 1 "$max_sources"); do
  from=()
  for j in $(seq 1 "$k"); do from+=(--from "$work/src$j.db" --relation "$work/relation.json"); done
  for fuse in intersect hull; do
    for estimate in midrange mean; do
      ((k > 1)) || [ "$fuse" = intersect ] || continue  # one source: the fusion is its interval
      walls=() computes=() peaks=()
      for _ in $(seq 1 "$runs"); do
        rm -f "$work"/new.db*
        sync
        /usr/bin/time -v -o "$work/time.txt" "$qm" migrate "$work/new.json" "${from[@]}" \
          -o "$work/new.db" --fuse "$fuse" --estimate "$estimate" --json >"$work/out.json"
        walls+=("$(time_wall_s "$work/time.txt")")
        peaks+=("$(time_peak_mib "$work/time.txt")")
        computes+=("$("$py" -c 'import json, sys; print(json.load(open(sys.argv[1]))["timings"]["compute"])' "$work/out.json")")
      done
      printf "%-8s %-10s %-9s %9.3f %10.3f %8.0f\n" "$k" "$fuse" "$estimate" \
        "$(echo "${walls[@]}" | median)" "$(echo "${computes[@]}" | median)" \
        "$(echo "${peaks[@]}" | median)"
    done
  done
done
