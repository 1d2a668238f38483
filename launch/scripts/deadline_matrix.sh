#!/usr/bin/env bash
# The pipeline's deadline under load: every combination of sample rate (1 and 4 kHz),
# placement (the flight processes on one core or split over two), a CPU hog on the filter's
# core (none, or the `hog` fault for the whole run) and scheduler (SCHED_FIFO as the
# scenario places it, or the normal scheduler), each a run of SECONDS (default 60) at real
# time. Prints one line per run: filter end-to-end percentiles and deadline misses.
# RATES, CORES, LOADS and SCHEDS narrow or widen the matrix, e.g. a rate sweep:
#
#   launch/scripts/deadline_matrix.sh [SECONDS] [OUT_DIR]
#   RATES="1000 1500 2000 3000" CORES=2 LOADS=none SCHEDS=fifo launch/scripts/deadline_matrix.sh 60
set -euo pipefail
seconds="${1:-60}"
out="${2:-runs/deadline-matrix-$(date +%s)}"
mkdir -p "$out"
cargo build --release --bin dimu >/dev/null
dimu=target/release/dimu
normal=(--set pipeline.sim.fifo_priority=0 --set pipeline.acquisition.fifo_priority=0
        --set pipeline.motor.fifo_priority=0 --set pipeline.filter.fifo_priority=0
        --set pipeline.attitude.fifo_priority=0)
# "2": the default split, filter and attitude on core 1, the rest on core 0; "1": every
# flight process on core 0 and the recorder on core 1.
one_core=(--set pipeline.filter.core=0 --set pipeline.attitude.core=0 --set pipeline.recorder.core=1)
hog=(--set 'fault=[{process="filter",kind="hog",start_s=0.0,duration_s=1000000.0}]')
printf '%-6s %-6s %-4s %-6s %9s %9s %9s %9s %9s %8s\n' rate cores hog sched p50_us p99_us p99.9_us p99.99_us max_us misses
for rate in ${RATES:-1000 4000}; do
  for cores in ${CORES:-2 1}; do
    for load in ${LOADS:-none hog}; do
      for sched in ${SCHEDS:-fifo normal}; do
        args=(--set run.duration_s="$seconds" --set run.sample_rate_hz="$rate")
        [[ $cores == 1 ]] && args+=("${one_core[@]}")
        [[ $load == hog ]] && args+=("${hog[@]}")
        [[ $sched == normal ]] && args+=("${normal[@]}")
        dir="$out/${rate}hz-${cores}core-${load}-${sched}"
        "$dimu" run "${args[@]}" --out "$dir" --json >"$dir.json" 2>"$dir.stderr" || true
        python3 - "$dir/summary.json" "$rate" "$cores" "$load" "$sched" <<'PY'
import json, sys
path, rate, cores, load, sched = sys.argv[1:]
try:
    s = json.load(open(path))
    e = s["stages"]["filter_estimate"]["end_to_end"]
    us = lambda k: e[k] / 1e3
    print(f"{rate:<6} {cores:<6} {load:<4} {sched:<6} {us('p50_ns'):9.1f} {us('p99_ns'):9.1f} "
          f"{us('p999_ns'):9.1f} {us('p9999_ns'):9.1f} {us('max_ns'):9.1f} "
          f"{s['filter_deadline_misses']:>8}  {s['ending']}")
except Exception as err:
    print(f"{rate:<6} {cores:<6} {load:<4} {sched:<6} no summary: {err}")
PY
      done
    done
  done
done
