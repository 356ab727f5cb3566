#!/usr/bin/env python3
"""Estimate-error figures of a campaign flown with `deckland campaign --series`, for
docs/results.md: per run, the position error at the first estimate, the largest position and
attitude errors over the flight, and the share of samples whose error is inside ±2σ.

    python3 docs/series_stats.py CAMPAIGN_DIR

Attitude error here is the norm of the wrapped Euler-angle differences (a small-angle stand-in
for the rotation angle `deckland report` uses). Standard library only.
"""
import csv
import math
import pathlib
import statistics
import sys

POS = ["x", "y", "z"]
ATT = ["phi", "theta", "psi"]


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def run_stats(path):
    first_pos = None
    max_pos = max_att = 0.0
    inside = {"pos": [0, 0], "att": [0, 0]}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row["est_x"] == "":
                continue
            ep = [float(row[f"est_{s}"]) - float(row[f"truth_{s}"]) for s in POS]
            ea = [wrap(float(row[f"est_{s}"]) - float(row[f"truth_{s}"])) for s in ATT]
            p = math.sqrt(sum(e * e for e in ep))
            a = math.sqrt(sum(e * e for e in ea))
            if first_pos is None:
                first_pos = p
            max_pos, max_att = max(max_pos, p), max(max_att, a)
            for key, names, errs in (("pos", POS, ep), ("att", ATT, ea)):
                for s, e in zip(names, errs):
                    inside[key][0] += abs(e) <= 2 * float(row[f"sigma_{s}"])
                    inside[key][1] += 1
    return first_pos, max_pos, max_att, inside


def main(d):
    d = pathlib.Path(d)
    files = sorted((d / "series").glob("run-*.csv"))
    if not files:
        sys.exit(f"{d}/series: no run-*.csv (fly the campaign with --series)")
    stats = [run_stats(f) for f in files]
    first = [s[0] * 100 for s in stats if s[0] is not None]
    mp = [s[1] * 100 for s in stats]
    ma = [math.degrees(s[2]) for s in stats]
    share = lambda k: 100 * sum(s[3][k][0] for s in stats) / max(1, sum(s[3][k][1] for s in stats))
    q = lambda v, p: sorted(v)[min(len(v) - 1, round(p * (len(v) - 1)))]
    print(f"{len(files)} runs of {d}\n")
    print("| over the runs | mean | median | p95 | max |\n|---|---|---|---|---|")
    for name, v in (
        ("position error at the first estimate, cm", first),
        ("largest position error in the flight, cm", mp),
        ("largest attitude error in the flight, deg", ma),
    ):
        print(f"| {name} | {statistics.mean(v):.2f} | {q(v, 0.5):.2f} | {q(v, 0.95):.2f} | {max(v):.2f} |")
    print(
        f"\nSamples with the error inside ±2σ: position (x, y, z) {share('pos'):.1f} %, "
        f"attitude (φ, θ, ψ) {share('att'):.1f} % (a consistent Gaussian estimate: 95.4 %)."
    )


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
