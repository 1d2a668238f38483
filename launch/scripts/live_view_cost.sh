#!/usr/bin/env bash
# What the live view costs the flight side: PAIRS (default 3) interleaved pairs of default
# runs of SECONDS (default 20), one without the live view, one with it and a Foxglove client
# (tests/examples/live_view_client.rs) subscribed to every channel. Prints one line per run:
# filter end-to-end p50/p99 and deadline misses, the attitude's end-to-end p50/p99, and what
# the client received; then the medians of each side.
#
#   launch/scripts/live_view_cost.sh [SECONDS] [PAIRS] [OUT_DIR]
set -euo pipefail
seconds="${1:-20}"
pairs="${2:-3}"
out="${3:-runs/live-view-cost-$(date +%s)}"
mkdir -p "$out"
cargo build --release --bin dimu --bin dimu-live-view >/dev/null
cargo build --release -p dimu-integration-tests --example live_view_client >/dev/null
dimu=target/release/dimu
client=target/release/examples/live_view_client
port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
for pair in $(seq 1 "$pairs"); do
  for view in off on; do
    dir="$out/pair$pair-$view"
    args=(--set run.duration_s="$seconds")
    client_pid=
    if [[ $view == on ]]; then
      p=$(port)
      args+=(--set pipeline.live_view_port="$p")
      "$client" "$p" >"$dir.client.json" 2>"$dir.client.stderr" &
      client_pid=$!
    fi
    "$dimu" run "${args[@]}" --out "$dir" --json >"$dir.json" 2>"$dir.stderr" || true
    [[ -n $client_pid ]] && wait "$client_pid" || true
  done
done
python3 - "$out" "$pairs" <<'PY'
import json, os, statistics, sys
out, pairs = sys.argv[1], int(sys.argv[2])
rows = {"off": [], "on": []}
print(f"{'run':<10} {'filter p50':>10} {'p99':>8} {'misses':>7} {'attitude p50':>12} {'p99':>8}  client")
for pair in range(1, pairs + 1):
    for view in ("off", "on"):
        base = os.path.join(out, f"pair{pair}-{view}")
        s = json.load(open(os.path.join(base, "summary.json")))
        f = s["stages"]["filter_estimate"]["end_to_end"]
        a = s["stages"]["attitude_attitude"]["end_to_end"]
        r = (f["p50_ns"] / 1e3, f["p99_ns"] / 1e3, s["filter_deadline_misses"], a["p50_ns"] / 1e3, a["p99_ns"] / 1e3)
        rows[view].append(r)
        client = ""
        if view == "on":
            try:
                client = open(base + ".client.json").read().strip()
            except OSError:
                client = "(no client output)"
            client += f" live_view={s.get('live_view')}"
        print(f"{view + str(pair):<10} {r[0]:>10.1f} {r[1]:>8.1f} {r[2]:>7} {r[3]:>12.1f} {r[4]:>8.1f}  {client}")
for view in ("off", "on"):
    m = [statistics.median(c) for c in zip(*rows[view])]
    print(f"median {view:<3} {m[0]:>10.1f} {m[1]:>8.1f} {m[2]:>7} {m[3]:>12.1f} {m[4]:>8.1f}")
PY
