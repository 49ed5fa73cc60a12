#!/usr/bin/env bash
# Builds the libFuzzer targets (fuzz/, clang-14, AddressSanitizer + UBSan) in their own build
# directory, seeds a corpus from the repository's inputs and runs every target for a bounded
# time. Fails on the first finding (a crash, a sanitizer report, a leak, a timeout of one
# input, an out-of-memory); the input that caused it is saved under $build/artifacts/.
#   FUZZ_SECONDS   seconds per target (default 60; a release runs 3600, see docs/fuzzing.md)
#   FUZZ_TARGETS   the targets to run (default: all)
#   FUZZ_BUILD_DIR the build directory (default: build-fuzz at the repository's root)
#   QMIGRATE_BIN   a qmigrate binary to make the seed stores with (default: build/app/qmigrate;
#                  without one, the npy and store targets start from an empty corpus)
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
seconds="${FUZZ_SECONDS:-60}"
targets="${FUZZ_TARGETS:-relation schema csv npy store paired_log}"
build="${FUZZ_BUILD_DIR:-$root/build-fuzz}"

launcher=()
if command -v ccache > /dev/null; then launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache); fi
mkdir -p "$build"
CC=clang-14 CXX=clang++-14 cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DQMIGRATE_FUZZ=ON -DBUILD_TESTING=OFF -DQMIGRATE_BUILD_BENCH=OFF -DQMIGRATE_WERROR=OFF \
  "${launcher[@]}" > "$build/configure.log" 2>&1 || { cat "$build/configure.log"; exit 1; }
fuzz_bins=()
for t in $targets; do fuzz_bins+=("fuzz_$t"); done
cmake --build "$build" --parallel "$(nproc)" --target "${fuzz_bins[@]}"

# Seeds: the bundled schemas and relations, and small CSV, npy and store files made with the
# regular qmigrate (the fuzz targets' small schema: x in -1..2, g in A|B; a in L|R).
seeds="$build/seeds"
rm -rf "$seeds"
mkdir -p "$seeds"/{relation,schema,csv,npy,store,paired_log}
cp "$root"/schemas/*.json "$seeds/schema/"
cp "$root"/migrations/*.json "$seeds/relation/"
cat > "$seeds/small-schema.json" << 'JSON'
{"name": "fuzz", "version": 1,
 "state": [{"name": "x", "type": "int", "min": -1, "max": 2},
           {"name": "g", "type": "enum", "values": ["A", "B"]}],
 "action": [{"name": "a", "type": "enum", "values": ["L", "R"]}]}
JSON
cp "$seeds/small-schema.json" "$seeds/schema/"
{
  echo "x,g,a,q"
  i=0
  for x in -1 0 1 2; do for g in A B; do for a in L R; do
    echo "$x,$g,$a,$i.25e-3"
    i=$((i + 1))
  done; done; done
} > "$seeds/csv/plain.csv"
{
  echo "q , a,x,g,lo"
  for x in 2 1 0 -1; do for g in B A; do for a in R L; do echo "-1e300, $a,$x,$g,nan"; done; done; done
} > "$seeds/csv/reordered.csv"
{
  echo "time,old.x,old.g,new.x,new.g,new.a,note"
  echo "0.01,-1,A,-1,A,L,first"
  echo "0.02,2,,2,B,,partly observed"
  echo "0.03,,B,0,,R,"
} > "$seeds/paired_log/log.csv"
qm="${QMIGRATE_BIN:-$root/build/app/qmigrate}"
if [[ -x "$qm" ]]; then
  "$qm" import "$seeds/store/one.db" --schema "$seeds/small-schema.json" --csv "$seeds/csv/plain.csv" > /dev/null
  "$qm" import "$seeds/store/one.db" --schema "$seeds/small-schema.json" --csv "$seeds/csv/reordered.csv" --name second > /dev/null
  "$qm" export "$seeds/store/one.db" fuzz@1 --npy "$seeds/npy/q.npy" > /dev/null
  "$qm" export "$seeds/store/one.db" second --npy "$seeds/npy/second.npy" > /dev/null
  # A migrated table whose q is the midrange of its bounds (g any): q's chunk is not stored.
  echo '{"name": "fuzz_any", "version": 1, "state": [{"name": "x", "type": "int", "min": -1, "max": 2}],
 "action": [{"name": "a", "type": "enum", "values": ["L", "R"]}]}' > "$seeds/any-schema.json"
  echo '{"from": "fuzz@1", "to": "fuzz_any@1", "rules": [{"old": "x", "same": "x"},
 {"old": "g", "any": true}, {"old": "a", "same": "a"}]}' > "$seeds/any-relation.json"
  "$qm" migrate "$seeds/any-schema.json" --from "$seeds/store/one.db:fuzz@1" \
    --relation "$seeds/any-relation.json" -o "$seeds/store/midrange.db" > /dev/null
  # A wider x (values 3 to 20 uncovered): lo and hi are stored as their XOR with q.
  echo '{"name": "fuzz_wide", "version": 1, "state": [{"name": "x", "type": "int", "min": -1, "max": 20},
 {"name": "g", "type": "enum", "values": ["A", "B"]}], "action": [{"name": "a", "type": "enum", "values": ["L", "R"]}]}' \
    > "$seeds/wide-schema.json"
  echo '{"from": "fuzz@1", "to": "fuzz_wide@1", "rules": [{"old": "x", "same": "x"},
 {"old": "g", "same": "g"}, {"old": "a", "same": "a"}]}' > "$seeds/wide-relation.json"
  "$qm" migrate "$seeds/wide-schema.json" --from "$seeds/store/one.db:fuzz@1" \
    --relation "$seeds/wide-relation.json" -o "$seeds/store/xor.db" > /dev/null
  # 512-byte pages instead of the store's 64 KiB: a 7 KiB seed instead of 576 KiB, so each
  # run mutates and opens a small file (SQLite reads any page size).
  for db in "$seeds"/store/*.db; do
    sqlite3 "$db" "PRAGMA journal_mode=DELETE; PRAGMA page_size=512; VACUUM;" > /dev/null
  done
  rm -f "$seeds"/store/*-wal "$seeds"/store/*-shm
else
  echo "fuzz: no qmigrate at $qm; the npy and store targets start without seeds"
fi

status=0
report="$build/fuzz-report.txt"
: > "$report"
mkdir -p "$build/artifacts"
for t in $targets; do
  corpus="$build/corpus/$t"
  mkdir -p "$corpus"
  log="$build/fuzz_$t.log"
  echo "fuzz_$t: ${seconds}s"
  if ! nice -n 10 "$build/fuzz/fuzz_$t" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 \
      -print_final_stats=1 -artifact_prefix="$build/artifacts/$t-" "$corpus" "$seeds/$t" > "$log" 2>&1; then
    echo "fuzz_$t: FINDING (log: $log)"
    grep -E "ERROR|SUMMARY|Test unit written" "$log" | head -20 || true
    status=1
  fi
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
  time_s=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log")
  files=$(find "$corpus" -type f | wc -l)
  bytes=$(du -sb "$corpus" | cut -f1)
  printf 'fuzz_%-9s %8s runs  %6s exec/s  corpus %5s files %8s bytes\n' \
    "$t" "${execs:-?}" "${time_s:-?}" "$files" "$bytes" | tee -a "$report"
done
exit "$status"
