#!/usr/bin/env python3
"""Compares two `dimu simulate` estimates.csv files value by value, for aarch64.sh check.

    compare_estimates.py NATIVE.csv OTHER.csv

Prints how many values differ and, for every column that does, the largest difference in
ulps (units in the last place of the doubles as written: Rust prints the shortest text
that reads back to the same double, so each value is the exact double of its run) and
where it is. Exits 0 when every value is within the tolerance below, 1 otherwise.

Tolerance (what "the same estimates" means when the bits differ, e.g. when the C
library's sin or cos rounds differently on another architecture, an ulp at a time):
  * an estimate column (`<state>` with a `<state>_sigma` beside it): |difference| at most
    SIGMA_FRACTION of that row's sigma: a difference no analysis could see;
  * any other column (time, sigma, truth, attitude errors, NIS): a relative difference at
    most RELATIVE (or both NaN).
"""

import csv
import math
import struct
import sys

SIGMA_FRACTION = 1e-6
RELATIVE = 1e-9


def ordered(x: float) -> int:
    """The double's bits as an integer that counts ulps across zero."""
    (bits,) = struct.unpack("<q", struct.pack("<d", x))
    return bits if bits >= 0 else -(bits & 0x7FFF_FFFF_FFFF_FFFF)


def ulps(a: float, b: float) -> int:
    if math.isnan(a) or math.isnan(b):
        return 0 if math.isnan(a) and math.isnan(b) else -1
    return abs(ordered(a) - ordered(b))


def read(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        sys.exit(f"compare_estimates: {path} is empty")
    return rows[0], [[float(v) for v in row] for row in rows[1:]]


def main() -> int:
    if len(sys.argv) != 3:
        sys.exit(__doc__.splitlines()[2].strip())
    (head_a, rows_a), (head_b, rows_b) = read(sys.argv[1]), read(sys.argv[2])
    if head_a != head_b:
        print(f"the two files have different columns:\n  {head_a}\n  {head_b}")
        return 1
    if len(rows_a) != len(rows_b):
        print(f"the two files have {len(rows_a)} and {len(rows_b)} rows")
        return 1
    column = {name: i for i, name in enumerate(head_a)}
    sigma_of = {i: column.get(f"{name}_sigma") for i, name in enumerate(head_a)}
    differing = 0
    # Per column: (largest ulps, its row, largest |difference| / tolerance, its row).
    worst = {}
    for r, (ra, rb) in enumerate(zip(rows_a, rows_b)):
        for i, (a, b) in enumerate(zip(ra, rb)):
            if a == b or (math.isnan(a) and math.isnan(b)):
                continue
            differing += 1
            u = ulps(a, b)
            s = sigma_of[i]
            if s is not None:
                allowed = SIGMA_FRACTION * max(ra[s], rb[s])
            else:
                allowed = RELATIVE * max(abs(a), abs(b))
            ratio = math.inf if u < 0 else abs(a - b) / allowed if allowed > 0 else math.inf
            w = worst.setdefault(i, [0, 0, 0.0, 0])
            if u < 0 or u > w[0]:
                w[0], w[1] = (u if u >= 0 else math.inf), r
            if ratio > w[2]:
                w[2], w[3] = ratio, r
    total = len(rows_a) * len(head_a)
    print(f"{differing} of {total} values differ ({len(rows_a)} rows, {len(head_a)} columns).")
    if not worst:
        return 0
    print(
        f"{'column':<32} {'max ulps':>12} {'at time_s':>10} {'max |diff| / tolerance':>24} {'at time_s':>10}"
    )
    time_col = column.get("time_s", 0)
    for i, (u, ur, ratio, rr) in sorted(worst.items()):
        print(
            f"{head_a[i]:<32} {u:>12} {rows_a[ur][time_col]:>10} {ratio:>24.3g} {rows_a[rr][time_col]:>10}"
        )
    beyond = [head_a[i] for i, w in worst.items() if w[2] > 1.0]
    print(
        "tolerance: estimates within "
        f"{SIGMA_FRACTION:g} of their sigma, other columns within {RELATIVE:g} relative"
    )
    if beyond:
        print(f"BEYOND the tolerance: {', '.join(beyond)}")
        return 1
    print("every difference is within the tolerance")
    return 0


if __name__ == "__main__":
    sys.exit(main())
