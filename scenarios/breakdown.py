"""Where a goal sweep's time goes: the arrival ratio split at the handover to balance control.

    python -m scenarios.breakdown SWEEP_DIR [--json]

For every successful goal run of a sweep (its folder's ``summary.json``, ``scenario.toml`` and
``trajectory.npz``), the handover is the first row of the balance phase (t = 0 for a
two-wheel start). The run is grouped by its initiation (``none``, ``sharp-turn``, ``ramp``) and
by the side the goal lies on from the truck's pose at the handover (bearing minus heading > 0:
``left``). Per group: runs, the median arrival ratio, the median handover time [s], and the
median after-handover ratio = (arrival - handover) / (distance to the goal at the handover /
cruise speed): how the two-wheel part compares with a straight drive from where it began.
The initiation's share is what the whole ratio has beyond the after-handover one.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
from pathlib import Path
from typing import Any

from scenarios import results
from scenarios.folder_tool import fmt, folder_tool_main, print_table
from scenarios.spec import load_scenario


def run_breakdown(run_dir: Path) -> tuple[str, str, float, float, float] | None:
    """(initiation, goal side, arrival ratio, handover time [s], after-handover ratio) of one
    successful goal run, None for any other run."""
    summary = json.loads((run_dir / results.SUMMARY).read_text("utf-8"))
    if not summary.get("success") or summary.get("arrival_ratio") is None:
        return None
    spec = load_scenario(run_dir / results.SCENARIO)
    if spec.goal is None:
        return None
    tr = results.read_trajectory(run_dir / results.TRAJECTORY_NPZ)
    balance = tr["phase_balance"].astype(bool)
    i = int(balance.argmax()) if balance.any() else 0
    t0 = float(tr["t"][i]) if balance.any() else 0.0
    dx, dy = spec.goal.x - float(tr["x"][i]), spec.goal.y - float(tr["y"][i])
    off = math.remainder(math.atan2(dy, dx) - float(tr["yaw"][i]), math.tau)
    rest_straight = math.hypot(dx, dy) / spec.vehicle.speed_mps
    after = (float(summary["arrival_s"]) - t0) / rest_straight if rest_straight > 0 else math.nan
    return spec.initiation.kind, "left" if off > 0 else "right", float(summary["arrival_ratio"]), t0, after


def breakdown(sweep_dir: Path) -> list[dict[str, Any]]:
    """One row per (initiation, goal side) over the runs under ``sweep_dir`` (module docstring)."""
    groups: dict[tuple[str, str], list[tuple[float, float, float]]] = {}
    for summary in sorted(sweep_dir.rglob(results.SUMMARY)):
        got = run_breakdown(summary.parent)
        if got is not None:
            groups.setdefault(got[:2], []).append(got[2:])
    return [
        {
            "initiation": kind,
            "goal_side": side,
            "runs": len(rows),
            "arrival_ratio_median": statistics.median(r[0] for r in rows),
            "handover_s_median": statistics.median(r[1] for r in rows),
            "after_handover_ratio_median": statistics.median(r[2] for r in rows),
        }
        for (kind, side), rows in sorted(groups.items())
    ]


def print_breakdown(rows: list[dict[str, Any]]) -> None:
    header = ("initiation", "goal at handover", "runs", "arrival ratio median", "handover [s] median",
              "after-handover ratio median")  # fmt: skip
    keys = ("arrival_ratio_median", "handover_s_median", "after_handover_ratio_median")
    cells = [(r["initiation"], r["goal_side"], str(r["runs"]), *(fmt(r[k]) for k in keys)) for r in rows]
    print_table(header, cells, text_columns=2)


def main(argv: list[str] | None = None) -> int:
    return folder_tool_main("breakdown", __doc__ or "", argv, breakdown, print_breakdown)


if __name__ == "__main__":
    sys.exit(main())
