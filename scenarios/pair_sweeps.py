"""Two sweeps of the same scenes, run by run.

    python -m scenarios.pair_sweeps SWEEP_A SWEEP_B [--threshold R] [--json]

Closed loops on the twin are chaotic: a change to one term moves a tenth of the runs of a
100-scene sweep by up to 1-2 in the arrival ratio, and the sweep's median by about its standard
error. Comparing medians alone hides which runs changed. This pairs the rows of the two
``sweep.csv`` files by (scene, case, seed) and reports: the runs paired, those whose arrival
ratio moved by more than ``--threshold`` (default 0.05) and in which direction, successes
gained and lost, the median and mean paired difference (B - A) over the runs both finished,
and the largest moves.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any

SWEEP_CSV = "sweep.csv"  # the sweep's table (scenarios.sweep)
Key = tuple[str, str, str]


def _rows(sweep_dir: Path) -> dict[Key, tuple[bool, float | None]]:
    """(scene, case, seed) -> (success, arrival ratio or None)."""
    with (sweep_dir / SWEEP_CSV).open(newline="", encoding="utf-8") as f:
        out: dict[Key, tuple[bool, float | None]] = {}
        for r in csv.DictReader(f):
            try:
                ratio: float | None = float(r["arrival_ratio"])
            except (TypeError, ValueError):
                ratio = None
            ok = r["success"] == "True"
            finished = ok and ratio is not None and math.isfinite(ratio)
            out[(r.get("scene", ""), r["case"], r["seed"])] = (ok, ratio if finished else None)
    return out


def _label(key: Key) -> str:
    """The case's name (it names the scene and the seed in a folder sweep), else all three."""
    scene, case, seed = key
    return case if scene and case.startswith(scene) else f"{scene}/{case}/seed {seed}".lstrip("/")


def pair(a_dir: Path, b_dir: Path, threshold: float = 0.05) -> dict[str, Any]:
    """The module docstring's figures for sweeps ``a_dir`` and ``b_dir``."""
    a, b = _rows(a_dir), _rows(b_dir)
    keys = sorted(set(a) & set(b))
    both = [(k, a[k][1], b[k][1]) for k in keys if a[k][1] is not None and b[k][1] is not None]
    diffs = [(k, rb - ra, ra, rb) for k, ra, rb in both]  # type: ignore[operator]
    moved = [d for d in diffs if abs(d[1]) > threshold]
    largest = sorted(diffs, key=lambda d: -abs(d[1]))[:8]
    return {
        "paired": len(keys),
        "only_in_a": len(set(a) - set(b)),
        "only_in_b": len(set(b) - set(a)),
        "success_a": sum(a[k][0] for k in keys),
        "success_b": sum(b[k][0] for k in keys),
        "moved": len(moved),
        "better": sum(d[1] < 0 for d in moved),
        "worse": sum(d[1] > 0 for d in moved),
        "median_difference": statistics.median(d[1] for d in diffs) if diffs else None,
        "mean_difference": statistics.fmean(d[1] for d in diffs) if diffs else None,
        "largest": [{"run": _label(k), "a": ra, "b": rb} for k, _, ra, rb in largest],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scenarios.pair_sweeps", description=(__doc__ or "").split("\n")[0])
    ap.add_argument("sweep_a", type=Path)
    ap.add_argument("sweep_b", type=Path)
    ap.add_argument("--threshold", type=float, default=0.05, help="a move in the arrival ratio that counts")
    ap.add_argument("--json", action="store_true", help="last line: the figures as one JSON object")
    args = ap.parse_args(argv)
    if not (math.isfinite(args.threshold) and args.threshold >= 0):
        print(f"pair_sweeps: error: --threshold must be >= 0, got {args.threshold}", file=sys.stderr)
        return 2
    for d in (args.sweep_a, args.sweep_b):
        if not (d / SWEEP_CSV).is_file():
            print(f"pair_sweeps: error: {d}: no {SWEEP_CSV} (not a finished sweep)", file=sys.stderr)
            return 2
    try:
        got = pair(args.sweep_a, args.sweep_b, args.threshold)
    except (OSError, KeyError, ValueError) as exc:
        print(f"pair_sweeps: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    med, mean = got["median_difference"], got["mean_difference"]
    print(f"{got['paired']} runs paired ({got['only_in_a']} only in A, {got['only_in_b']} only in B); "
          f"success {got['success_a']} -> {got['success_b']}")  # fmt: skip
    print(f"arrival ratio moved by > {args.threshold:g} in {got['moved']}: {got['better']} faster, {got['worse']} slower; "
          f"paired difference B - A median {'-' if med is None else f'{med:+.3f}'}, mean {'-' if mean is None else f'{mean:+.3f}'}")  # fmt: skip
    print("largest: " + ", ".join(f"{r['run']} {r['a']:.2f} -> {r['b']:.2f}" for r in got["largest"]))
    if args.json:
        print(json.dumps(got))
    return 0


if __name__ == "__main__":
    sys.exit(main())
