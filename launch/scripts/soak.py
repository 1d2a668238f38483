#!/usr/bin/env python3
"""A soak of the pipeline: a run until stopped, sampled every minute, stopped by SIGTERM once
it has made the asked sample time, and its end of run (report, summary.json) timed.

Every minute of wall time (--every-s) it writes one row of soak.csv:
  wall_s, samples (the filter's, from its streamed latency log), each process's RSS (kB, from
  /proc), the run's /dev/shm bytes, the run folder's bytes, and over that minute the filter's
  end-to-end p50 / p99 / max (us) and its deadline misses (end to end beyond one sample
  period divided by time_scale).
At the end it prints each process's RSS at the end against its RSS after the first minute,
the folder's bytes per hour of sample time, the end of run's wall time, and the report's
verdict; soak.json has the same.

    launch/scripts/soak.py --sample-s 7200 --time-scale 5 --lockstep --out runs/soak-lockstep
    launch/scripts/soak.py --sample-s 1800 --time-scale 1 --out runs/soak-realtime

Standard library only. The latency logs are the HdrHistogram interval logs each flight
process streams (`latency/<process>_<stage>_end_to_end.hlog`), decoded here (V2 encoding).
"""
import argparse
import base64
import csv
import json
import math
import os
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


# --- HdrHistogram V2, as the interval logs carry it -------------------------------------
class Layout:
    def __init__(self, lowest, digits):
        self.unit = int(math.floor(math.log2(lowest)))
        largest_single_unit = 2 * 10**digits
        self.sub_mag = int(math.ceil(math.log2(largest_single_unit)))
        self.half_mag = self.sub_mag - 1
        self.half = 1 << self.half_mag

    def value(self, index):
        """The lowest value of counts index `index`, and the width of its range."""
        bucket = (index >> self.half_mag) - 1
        sub = (index & (self.half - 1)) + self.half
        if bucket < 0:
            sub -= self.half
            bucket = 0
        return sub << (bucket + self.unit), 1 << (bucket + self.unit)


def decode(text):
    """(layout, {index: count}) of one `HISTF...` histogram."""
    raw = base64.b64decode(text)
    cookie, length = struct.unpack(">ii", raw[:8])
    # The cookies carry a word-size nibble (0x10 here): compare without it.
    if cookie & ~0xF0 != 0x1C849304:
        raise ValueError(f"not a compressed V2 histogram (cookie {cookie:#x})")
    payload = zlib.decompress(raw[8 : 8 + length])
    (cookie, counts_len, offset, digits, lowest, _highest, _ratio) = struct.unpack(
        ">iiiiqqd", payload[:40]
    )
    if cookie & ~0xF0 != 0x1C849303:
        raise ValueError(f"not a V2 histogram (cookie {cookie:#x})")
    counts, i, at, end = {}, 0, 40, 40 + counts_len
    while at < end:
        value, shift = 0, 0
        for n in range(9):
            b = payload[at]
            at += 1
            if n == 8:
                value |= b << 56
                break
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                break
        value = (value >> 1) ^ -(value & 1)  # zigzag
        if value < 0:
            i += -value
        else:
            if value:
                counts[i + offset] = counts.get(i + offset, 0) + value
            i += 1
    return Layout(lowest, digits), counts


def read_intervals(path):
    """Every interval of an interval log: (start_s, layout, counts)."""
    out = []
    try:
        lines = path.read_text().splitlines()
    except OSError:
        return out
    for line in lines:
        if not line or line[0] in '#"':
            continue
        parts = line.split(",")
        if len(parts) < 4:
            continue
        try:
            layout, counts = decode(parts[3])
        except (ValueError, zlib.error, struct.error):
            continue  # the line being written
        out.append((float(parts[0]), layout, counts))
    return out


def stats(intervals, deadline_ns):
    """Samples, p50, p99, max (us) and misses over `intervals`."""
    if not intervals:
        return 0, math.nan, math.nan, math.nan, 0
    layout = intervals[0][1]
    merged = {}
    for _, _, counts in intervals:
        for k, c in counts.items():
            merged[k] = merged.get(k, 0) + c
    total = sum(merged.values())
    values = sorted((layout.value(k), c) for k, c in merged.items())

    def quantile(q):
        seen, want = 0, max(1, math.ceil(q * total))
        for (low, width), c in values:
            seen += c
            if seen >= want:
                return (low + width - 1) / 1e3
        return math.nan

    (low, width), _ = values[-1]
    misses = sum(c for (low_k, _), c in values if low_k > deadline_ns)
    return total, quantile(0.5), quantile(0.99), (low + width - 1) / 1e3, misses


# --- the run --------------------------------------------------------------------------
def rss_kb(pid):
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def dir_bytes(path):
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(root, f)).st_size
            except OSError:
                pass
    return total


def shm_bytes(launcher_pid):
    total, tag = 0, f"p{launcher_pid}_"
    for entry in os.scandir("/dev/shm"):
        if tag in entry.name:
            try:
                total += entry.stat().st_size
            except OSError:
                pass
    return total


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario", nargs="?", help="scenario file (the embedded default if omitted)")
    ap.add_argument("--sample-s", type=float, default=7200.0, help="sample time to run, s")
    ap.add_argument("--time-scale", type=float, default=5.0)
    ap.add_argument("--lockstep", action="store_true")
    ap.add_argument("--every-s", type=float, default=60.0, help="wall time between rows, s")
    ap.add_argument("--max-disk-mb", type=float, default=1000.0,
                    help="recording.max_disk_mb: today's recording takes 14 MB a second")
    ap.add_argument("--set", action="append", default=[], help="more scenario overrides")
    ap.add_argument("--out", type=Path, default=Path(f"runs/soak-{int(time.time())}"))
    ap.add_argument("--dimu", type=Path, default=ROOT / "target/release/dimu")
    a = ap.parse_args()
    if not a.dimu.exists():
        subprocess.run(
            ["cargo", "build", "--release", "--workspace", "--bins"], cwd=ROOT, check=True
        )
    a.out.mkdir(parents=True, exist_ok=True)
    run_dir = a.out / "run"
    overrides = [
        "run.duration_s=until_stopped",
        f"pipeline.time_scale={a.time_scale}",
        f"pipeline.lockstep={'true' if a.lockstep else 'false'}",
        f"recording.max_disk_mb={a.max_disk_mb}",
        *a.set,
    ]
    cmd = [str(a.dimu), "run", *([a.scenario] if a.scenario else []), "--json", "--out", str(run_dir)]
    for o in overrides:
        cmd += ["--set", o]
    report = open(a.out / "report.json", "w")
    log = open(a.out / "launcher.log", "w")
    launcher = subprocess.Popen(cmd, stdout=report, stderr=log)
    try:
        return soak(a, launcher, run_dir)
    finally:
        # However the soak ends (an error, Ctrl-C), the run is stopped, not left running.
        if launcher.poll() is None:
            launcher.send_signal(signal.SIGTERM)
            launcher.wait()


def soak(a, launcher, run_dir):
    started = time.monotonic()
    while not (run_dir / "processes.json").exists():
        if launcher.poll() is not None or time.monotonic() - started > 60:
            sys.exit(f"the run did not start: see {a.out / 'launcher.log'}")
        time.sleep(0.2)
    time.sleep(0.5)
    pids = json.loads((run_dir / "processes.json").read_text())
    pids["launcher"] = launcher.pid
    ipc = json.loads((run_dir / "ipc.json").read_text())
    scenario = (run_dir / "scenario.toml").read_text()
    rate_hz = 1000.0
    for line in scenario.splitlines():
        if line.strip().startswith("sample_rate_hz"):
            rate_hz = float(line.split("=")[1])
            break
    deadline_ns = 1e9 / rate_hz / a.time_scale
    hlog = run_dir / "latency/filter_estimate_end_to_end.hlog"
    names = sorted(pids)
    rows, seen = [], 0
    header = ["wall_s", "samples", *[f"rss_kb_{n}" for n in names], "shm_bytes", "dir_bytes",
              "filter_p50_us", "filter_p99_us", "filter_max_us", "filter_misses"]
    with open(a.out / "soak.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        target = a.sample_s * rate_hz
        next_row = started + a.every_s
        samples = 0
        while launcher.poll() is None and samples < target:
            time.sleep(max(0.0, next_row - time.monotonic()))
            intervals = read_intervals(hlog)
            new = intervals[seen:]
            seen = len(intervals)
            samples = sum(sum(c.values()) for _, _, c in intervals)
            n, p50, p99, mx, misses = stats(new, deadline_ns)
            row = [round(time.monotonic() - started, 1), samples,
                   *[rss_kb(pids[k]) for k in names], shm_bytes(ipc["launcher_pid"]),
                   dir_bytes(run_dir), p50, p99, mx, misses]
            w.writerow(row)
            f.flush()
            rows.append(dict(zip(header, row)))
            print(" ".join(f"{k}={v}" for k, v in zip(header, row)), flush=True)
            next_row += a.every_s
    stop_sent = time.monotonic()
    launcher.send_signal(signal.SIGTERM)
    launcher.wait()
    end_of_run_s = time.monotonic() - stop_sent
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    first, last = (rows[0], rows[-1]) if rows else ({}, {})
    rss = {}
    for n in names:
        key = f"rss_kb_{n}"
        if first.get(key) and last.get(key):
            rss[n] = {"first_minute_kb": first[key], "end_kb": last[key],
                      "change_percent": round(100.0 * (last[key] - first[key]) / first[key], 2)}
    sample_h = (last.get("samples", 0) or 0) / rate_hz / 3600.0
    out = {
        "sample_s": (last.get("samples", 0) or 0) / rate_hz,
        "wall_s": round(stop_sent - started, 1),
        "time_scale": a.time_scale,
        "lockstep": a.lockstep,
        "rss": rss,
        "dir_bytes": dir_bytes(run_dir),
        "dir_bytes_per_sample_hour": dir_bytes(run_dir) / sample_h if sample_h else None,
        "shm_bytes_max": max((r["shm_bytes"] for r in rows), default=0),
        "filter_misses": sum(r["filter_misses"] for r in rows),
        "end_of_run_s": round(end_of_run_s, 1),
        "exit_status": launcher.returncode,
        "ending": summary.get("ending"),
        "success": summary.get("success"),
        "recording_stopped": summary.get("recording_stopped"),
        "probe_late": (summary.get("probe") or {}).get("late_by_more_than_one_period"),
    }
    (a.out / "soak.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))
    return 0 if launcher.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
