#!/usr/bin/env bash
# Instructions per spike of `spindle bench scn`'s simulation loop (callgrind counts only the
# loop, `sample_readout`): the engine's cost measure on a shared machine, where wall time is
# noise. Prints one line per size; needs valgrind.
#
#   bench/engine_counts.sh                      # N = 1600 (1 s), 10 000 (0.2 s), 100 000 (0.03 s)
#   SPINDLE=/path/to/other/spindle bench/engine_counts.sh   # the same runs with another build
#   RUNS="1600:0.2" bench/engine_counts.sh                  # N:T pairs
set -u
cd "$(dirname "$0")/.."
SPINDLE=${SPINDLE:-target/release/spindle}
[ -x "$SPINDLE" ] || cargo build --release --quiet || exit 1
TMP=$(mktemp -d)
for run in ${RUNS:-1600:1 10000:0.2 100000:0.03}; do
  set -- ${run/:/ }
  valgrind --tool=callgrind --callgrind-out-file="$TMP/cg.out" --toggle-collect='*sample_readout*' \
    "$SPINDLE" bench scn --neurons "$1" --duration-s "$2" > "$TMP/r.json" 2> /dev/null || exit 1
  ir=$(callgrind_annotate "$TMP/cg.out" | awk '/PROGRAM TOTALS/ {gsub(",", "", $1); print $1}')
  python3 - "$ir" "$TMP/r.json" <<'PY'
import json, sys
ir, r = int(sys.argv[1]), json.load(open(sys.argv[2]))
print(f"N={r['neurons']} T={r['duration_s']} spikes={r['spikes']} substeps={r['substeps']} "
      f"root_iters={r['root_iters']} instructions/spike={ir // r['spikes']}")
PY
done
rm -rf "$TMP"
