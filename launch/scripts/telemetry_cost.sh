#!/usr/bin/env bash
# What the ground link costs the flight side: PAIRS (default 3) interleaved triples of
# default runs of SECONDS (default 20): telemetry off; on with no ground station (it connects
# to a port nobody listens on: retried, and every message dropped); on with `dimu-ground`
# listening and subscribed to everything. Prints one line per run: filter end-to-end p50/p99
# and deadline misses, the attitude's end-to-end p50/p99, the telemetry's own counts and what
# the ground received; then the medians of each side.
#
#   launch/scripts/telemetry_cost.sh [SECONDS] [PAIRS] [OUT_DIR]
set -euo pipefail
seconds="${1:-20}"
pairs="${2:-3}"
out="${3:-runs/telemetry-cost-$(date +%s)}"
target="${CARGO_TARGET_DIR:-target}"
mkdir -p "$out"
cargo build --release --bin dimu -p dimu-telemetry --bins >/dev/null
dimu="$target/release/dimu"
ground="$target/release/dimu-ground"
port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
for pair in $(seq 1 "$pairs"); do
  for side in off absent ground; do
    dir="$out/pair$pair-$side"
    args=(--set run.duration_s="$seconds")
    ground_pid=
    if [[ $side != off ]]; then
      p=$(port)
      args+=(--set telemetry.enabled=true --set "telemetry.connect=[\"tcp/127.0.0.1:$p\"]" --set 'telemetry.listen=[]')
    fi
    if [[ $side == ground ]]; then
      "$ground" --listen "tcp/127.0.0.1:$p" --csv "$dir.ground.csv" --until-end \
        --duration $((seconds + 30)) --no-table 2>"$dir.ground.stderr" &
      ground_pid=$!
      sleep 0.5
    fi
    "$dimu" run "${args[@]}" --out "$dir" --json >"$dir.json" 2>"$dir.stderr" || true
    [[ -n $ground_pid ]] && wait "$ground_pid" || true
  done
done
python3 - "$out" "$pairs" <<'PY'
import json, os, statistics, sys
out, pairs = sys.argv[1], int(sys.argv[2])
sides = ("off", "absent", "ground")
rows = {s: [] for s in sides}
print(f"{'run':<10} {'filter p50':>10} {'p99':>8} {'misses':>7} {'attitude p50':>12} {'p99':>8} {'lost':>5}  telemetry / ground")
for pair in range(1, pairs + 1):
    for side in sides:
        base = os.path.join(out, f"pair{pair}-{side}")
        s = json.load(open(os.path.join(base, "summary.json")))
        f = s["stages"]["filter_estimate"]["end_to_end"]
        a = s["stages"]["attitude_attitude"]["end_to_end"]
        lost = s["flight_samples_lost"]
        r = (f["p50_ns"] / 1e3, f["p99_ns"] / 1e3, s["filter_deadline_misses"], a["p50_ns"] / 1e3, a["p99_ns"] / 1e3)
        rows[side].append(r)
        note = ""
        if side != "off":
            try:
                note = open(os.path.join(base, "logs", "telemetry.log")).read().strip().splitlines()[-1]
            except (OSError, IndexError):
                note = "(no telemetry log)"
        if side == "ground":
            try:
                note += " | " + open(base + ".ground.stderr").read().strip().splitlines()[-1]
            except (OSError, IndexError):
                note += " | (no ground output)"
        print(f"{side + str(pair):<10} {r[0]:>10.1f} {r[1]:>8.1f} {r[2]:>7} {r[3]:>12.1f} {r[4]:>8.1f} {lost!s:>5}  {note}")
for side in sides:
    m = [statistics.median(c) for c in zip(*rows[side])]
    print(f"median {side:<6} {m[0]:>7.1f} {m[1]:>8.1f} {m[2]:>7} {m[3]:>12.1f} {m[4]:>8.1f}")
PY
