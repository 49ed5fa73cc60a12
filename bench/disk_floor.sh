#!/usr/bin/env bash
# What the disk allows: the wall time of writing MIB MiB of random bytes into DIR (the directory
# a benchmark's output store lives in) as a tool that does not sync (a numpy np.save), as a
# durable commit must (write, then fdatasync) and with O_DIRECT (no page cache) plus fdatasync;
# the medians of RUNS runs, each after a sync. docs/performance.md compares qmigrate's store
# phase with these floors.
#   bash bench/disk_floor.sh DIR MIB RUNS      e.g. bash bench/disk_floor.sh /tmp 512 5
set -euo pipefail
. "$(dirname "$0")/common.sh"
dir=$1 mib=$2 runs=$3
src=$(mktemp "$dir/floor-src.XXXXXX")
dst="$src.out"
trap 'rm -f "$src" "$dst"' EXIT
dd if=/dev/urandom of="$src" bs=1M count="$mib" status=none
cat "$src" >/dev/null  # the source in the page cache: only the writes are timed
timed() {  # the wall seconds of one dd into $dst with the given flags
  rm -f "$dst"
  sync
  local start end
  start=$(date +%s.%N)
  dd if="$src" of="$dst" bs=4M status=none "$@"
  end=$(date +%s.%N)
  echo "$end - $start" | bc
}
printf "%-28s %10s %10s\n" "write of $mib MiB" "median s" "MB/s"
for mode in buffered fdatasync direct; do
  case $mode in
    buffered) flags=() ;;
    fdatasync) flags=(conv=fdatasync) ;;
    direct) flags=(oflag=direct conv=fdatasync) ;;
  esac
  times=()
  for _ in $(seq 1 "$runs"); do times+=("$(timed "${flags[@]}")"); done
  m=$(echo "${times[@]}" | median)
  printf "%-28s %10.3f %10.0f\n" "$mode" "$m" "$(echo "$mib * 1.048576 / $m" | bc -l)"
done
