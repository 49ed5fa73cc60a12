# Shared pieces of the bench/ scripts. Source it: . "$(dirname "$0")/common.sh"

# require_binary SCRIPT PATH BUILD_DIR TARGET: stops the script (exit 1) with one sentence on
# stderr unless PATH (the built TARGET) is there.
require_binary() {
  [ -x "$2" ] || { echo "$1: no $2; build it: cmake --build $3 --target $4" >&2; exit 1; }
}

# The median of the numbers on stdin (one per line, or separated by blanks).
median() {
  tr ' ' '\n' | sed '/^$/d' | sort -g |
    awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'
}

# From a `/usr/bin/time -v` report: the wall seconds, the CPU seconds (user + system) and the
# peak RSS in MiB.
time_wall_s() {
  awk -F': ' '/Elapsed \(wall clock\)/ { n = split($2, p, ":"); s = 0; for (i = 1; i <= n; i++) s = s * 60 + p[i]; print s }' "$1"
}
time_cpu_s() { awk -F': ' '/User time|System time/ { s += $2 } END { print s }' "$1"; }
time_peak_mib() { awk -F': ' '/Maximum resident set size/ { print $2 / 1024 }' "$1"; }

# run_qlab QLAB DATA_DIR DIR ARGS...: one qlab experiment (qlab ARGS...) with its outputs in DIR
# (what qlab writes, and stdout.txt, stderr.txt, time.txt), without progress. Prints its wall,
# user and system seconds and the load average at its start, tab-separated; fails when qlab does.
run_qlab() {
  local qlab=$1 data=$2 dir=$3
  shift 3
  mkdir -p "$dir"
  local load start end user sys
  load="$(cut -d' ' -f1 /proc/loadavg)"
  start=$(date +%s.%N)
  /usr/bin/time -f "%U %S" -o "$dir/time.txt" \
    "$qlab" "$@" --data-dir "$data" -o "$dir" --no-progress \
    >"$dir/stdout.txt" 2>"$dir/stderr.txt" || return 1
  end=$(date +%s.%N)
  read -r user sys <"$dir/time.txt"
  printf '%.1f\t%s\t%s\t%s' "$(echo "$end - $start" | bc)" "$user" "$sys" "$load"
}
