#!/usr/bin/env bash
# The transfer engine at scale: `qmigrate OLD.db NEW.json --relation R.json` (SQLite in and out)
# against the same relation hand-coded in numpy (bench/numpy_scale.py, npy in and out), side by
# side, for the shapes of bench/scale_case.py at the given target pair counts, RUNS times each.
# Prints one row per run and writes the medians as a table (OUT.tsv) for bench/plot_scale.gp.
#   bash bench/scale.sh BUILD_DIR OUT.tsv RUNS SHAPE[,SHAPE...] LOG2_PAIRS[,LOG2_PAIRS...]
#   e.g. bash bench/scale.sh build /tmp/scale.tsv 3 refine,refine-any,identity 22,24,26
# NUMPY_FSYNC=1 makes the numpy script fsync its files (durable, as qmigrate's commit is).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=$1 out=$2 runs=$3 shapes=$4 sizes=$5
qm="$build/app/qmigrate"
[ -x "$qm" ] || { echo "scale: build qmigrate first ($qm not found)" >&2; exit 1; }
py=/usr/bin/python3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

wall_s() { sed -n 's/.*Elapsed (wall clock) time (h:mm:ss or m:ss): //p' "$1" | awk -F: '{print $(NF-1)*60+$NF}'; }
peak_mib() { sed -n 's/.*Maximum resident set size (kbytes): //p' "$1" | awk '{printf "%d", $1/1024}'; }
median() { tr ' ' '\n' | sort -g | awk '{v[NR]=$1} END {print (NR%2) ? v[(NR+1)/2] : (v[NR/2]+v[NR/2+1])/2}'; }

[ -s "$out" ] || echo -e "shape\tlog2_pairs\tpairs\tqm_wall_s\tqm_compute_s\tqm_store_s\tqm_rss_mib\tnp_wall_s\tnp_compute_s\tnp_rss_mib" >"$out"
echo "shape       pairs  run  qm_wall  load   compute  store  qm_MiB  np_wall  np_compute  np_MiB"
for shape in ${shapes//,/ }; do
  for k in ${sizes//,/ }; do
    pairs=$((1 << k))
    case_dir="$work/$shape-$k"
    $py "$root/bench/scale_case.py" "$shape" "$pairs" "$case_dir"
    "$qm" import "$case_dir/old.db" --schema "$case_dir/old.json" --npy "$case_dir/old.npy" >/dev/null
    qw=() qc=() qs=() qr=() nw=() nc=() nr=()
    for i in $(seq 1 "$runs"); do
      # The order alternates (by run and by size), so that neither tool always meets the fresh
      # memory and the cold page cache the other one left.
      if (((i + k / 2) % 2)); then order="qm np"; else order="np qm"; fi
      for tool in $order; do
        # Each run starts with nothing left to write back: numpy's files are not fsync'd, and
        # an fsync (qmigrate's commit) would otherwise wait for the other tool's dirty pages.
        sync
        if [ "$tool" = qm ]; then
          rm -f "$case_dir"/new.db*
          /usr/bin/time -v -o "$work/time.txt" "$qm" "$case_dir/old.db" "$case_dir/new.json" \
            --relation "$case_dir/relation.json" -o "$case_dir/new.db" --json >"$work/out.json"
          read -r load compute store < <($py -c '
import json,sys; t=json.load(open(sys.argv[1]))["timings"]; print(t["load"], t["compute"], t["store"])' "$work/out.json")
          qw+=("$(wall_s "$work/time.txt")") qc+=("$compute") qs+=("$store") qr+=("$(peak_mib "$work/time.txt")")
          rm -f "$case_dir"/new.db*
        else
          rm -rf "$case_dir/np"
          /usr/bin/time -v -o "$work/time.txt" $py "$root/bench/numpy_scale.py" "$shape" "$case_dir/old.npy" "$case_dir/np" ${NUMPY_FSYNC:+--fsync} >"$work/np.txt"
          nw+=("$(wall_s "$work/time.txt")") nc+=("$(sed -n 's/.*compute \([0-9.]*\) s.*/\1/p' "$work/np.txt")") nr+=("$(peak_mib "$work/time.txt")")
          rm -rf "$case_dir/np"
        fi
      done
      printf "%-11s 2^%-4s %-4s %-8s %-6.3f %-8.3f %-6.3f %-7s %-8s %-11s %s\n" "$shape" "$k" "$i" "${qw[-1]}" "$load" "$compute" "$store" "${qr[-1]}" "${nw[-1]}" "${nc[-1]}" "${nr[-1]}"
    done
    echo -e "$shape\t$k\t$pairs\t$(echo "${qw[@]}" | median)\t$(echo "${qc[@]}" | median)\t$(echo "${qs[@]}" | median)\t$(echo "${qr[@]}" | median)\t$(echo "${nw[@]}" | median)\t$(echo "${nc[@]}" | median)\t$(echo "${nr[@]}" | median)" >>"$out"
    rm -rf "$case_dir"
  done
done
