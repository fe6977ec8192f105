#!/usr/bin/env bash
# Issue 14 sweep: Brian2 cpp_standalone, every scheme × spike order × dt, N = 1600, T = 10 s.
# Appends one JSON line per run to bench/results/peers_schemes.jsonl. PY: the peers' python.
set -u
cd "$(dirname "$0")/peers"
PY=${PY:-python3}
N=${N:-1600}
T=${T:-10}
OUT=../results/peers_schemes.jsonl
for dt in ${DTS:-1e-4 1e-5 2e-5}; do
  for scheme in euler exponential_euler exact; do
    for at in end start; do
      timeout 900 "$PY" scn_brian2_schemes.py --neurons "$N" --duration-s "$T" --dt-s "$dt" \
        --scheme "$scheme" --spike-at "$at" 2>/dev/null | tail -1 >> "$OUT"
    done
  done
done
