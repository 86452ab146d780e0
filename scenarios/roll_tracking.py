"""Where a sweep's roll-tracking error comes from.

    python -m scenarios.roll_tracking SWEEP_DIR [--json]

For every run under ``SWEEP_DIR`` (a ``trajectory.npz`` with the columns ``t``,
``roll_observed``, ``roll_target``, ``two_wheel``, ``phase_balance``), the error e = observed
roll - BEM target [deg] on the rows of ``summary.json``'s ``roll_tracking_rms_deg``
(``scenarios.metrics.roll_tracking_rows``), split two ways:

* slow and fast: the slow part is e's centred moving average over ``SLOW_WINDOW_S`` (ends
  held), the fast
  part the rest. A model error the GP could remove shows as a slow error at a steady state;
  the roll law's own transients and limit cycles as a fast one;
* moving target or not: the rows where the target moves faster than ``MOVING_TARGET_DEG_S``
  (the roll law trails a moving target by about kd / kp whatever the model) and the others.

Per case (the run folder's name less its ``-sN`` seed): runs, and the means over them of the
rms of e, of its slow and fast parts, the share of moving-target rows, and the rms of e in
them and in the others.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import uniform_filter1d

from scenarios import results
from scenarios.folder_tool import fmt, folder_tool_main, print_table
from scenarios.metrics import roll_tracking_rows

SLOW_WINDOW_S = 1.0  # [s] the slow part's averaging window (the law's settling is ~0.5 s)
MOVING_TARGET_DEG_S = 5.0  # [deg/s] a target moving faster than this is "moving"


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def run_split(trajectory: dict[str, np.ndarray]) -> dict[str, float] | None:
    """The module docstring's figures for one run [deg, share], None without tracked rows."""
    t = trajectory["t"].astype(float)
    up = trajectory["two_wheel"].astype(bool) & trajectory["phase_balance"].astype(bool)
    sel = roll_tracking_rows(t, up)
    if sel.sum() < 2:
        return None
    target = np.degrees(trajectory["roll_target"].astype(float))
    e = (np.degrees(trajectory["roll_observed"].astype(float)) - target)[sel]
    dt = float(np.median(np.diff(t)))
    k = max(1, round(SLOW_WINDOW_S / dt))
    slow = uniform_filter1d(e, size=k, mode="nearest")
    moving = (np.abs(np.gradient(target, t)) > MOVING_TARGET_DEG_S)[sel]
    return {
        "rms": _rms(e), "slow_rms": _rms(slow), "fast_rms": _rms(e - slow),
        "moving_share": float(moving.mean()), "moving_rms": _rms(e[moving]), "steady_rms": _rms(e[~moving]),
    }  # fmt: skip


def split_by_case(sweep_dir: Path) -> list[dict[str, Any]]:
    """One row per case under ``sweep_dir`` (module docstring)."""
    groups: dict[str, list[dict[str, float]]] = {}
    for path in sorted(sweep_dir.rglob(results.TRAJECTORY_NPZ)):
        got = run_split(results.read_trajectory(path))
        if got is not None:
            groups.setdefault(re.sub(r"-s\d+$", "", path.parent.name), []).append(got)
    rows = []
    for case, runs in sorted(groups.items()):
        row: dict[str, Any] = {"case": case, "runs": len(runs)}
        for key in runs[0]:
            vals = [r[key] for r in runs if np.isfinite(r[key])]
            row[key] = float(np.mean(vals)) if vals else None
        rows.append(row)
    return rows


def print_split(rows: list[dict[str, Any]]) -> None:
    header = ("case", "runs", "rms [deg]", "slow", "fast", "moving-target share", "rms moving", "rms steady")
    keys = ("rms", "slow_rms", "fast_rms", "moving_share", "moving_rms", "steady_rms")
    print_table(header, [(r["case"], str(r["runs"]), *(fmt(r[k]) for k in keys)) for r in rows])


def main(argv: list[str] | None = None) -> int:
    return folder_tool_main("roll_tracking", __doc__ or "", argv, split_by_case, print_split)


if __name__ == "__main__":
    sys.exit(main())
