"""How much of a goal run's time the plan at the handover already asked for.

    python -m scenarios.plan_gap SWEEP_DIR [--json]

For every successful goal run under ``SWEEP_DIR`` (its folder's ``summary.json``,
``scenario.toml`` and ``trajectory.npz``), the controller is built again for the run's plant
and seed, reset at the observation of the handover (the first row of the balance phase, t = 0
for a two-wheel start) and stepped once: its guidance plans from there as the run's did. The
planned arrival ratio is (handover time + the plan's duration) / the straight-line time at
the cruise speed, beside the run's own arrival ratio: a run far above its plan lost time
following it (the roll trailing its target, a plan given up and a longer one made), one near
it was as fast as its turns allow. Plans that do not reach the goal tolerance count as none.

Per scene: the run's arrival ratio, the planned one and their difference; the last rows, the
median and 90th percentile of both over the runs with a plan. The GP is the plant's default
when the run had one (``summary.json`` says whether), the twin the run's randomised one.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from control.types import TruckState
from scenarios import results
from scenarios.folder_tool import fmt, folder_tool_main, print_table
from scenarios.runner import RunOptions, build_controller, load_residual, make_plant
from scenarios.spec import controller_config, controller_reference, load_scenario, start_pose


def handover_state(trajectory: dict[str, Any]) -> TruckState | None:
    """The observation at the first balance row, None if the run never balanced."""
    balance = trajectory["phase_balance"].astype(bool)
    if not balance.any():
        return None
    i = int(balance.argmax())
    v, yaw = float(trajectory["speed"][i]), float(trajectory["yaw"][i])
    return TruckState(
        t=float(trajectory["t"][i]), x=float(trajectory["x"][i]), y=float(trajectory["y"][i]), yaw=yaw,
        roll=float(trajectory["roll_observed"][i]), roll_rate=float(trajectory["roll_rate_observed"][i]),
        speed=v, steer=float(trajectory["steer"][i]), yaw_rate=float(trajectory["yaw_rate"][i]),
        x_dot=v * math.cos(yaw), y_dot=v * math.sin(yaw),
    )  # fmt: skip


def run_gap(run_dir: Path) -> dict[str, Any] | None:
    """(scene, arrival ratio, planned ratio or None) of one successful goal run, else None."""
    summary = json.loads((run_dir / results.SUMMARY).read_text("utf-8"))
    if not summary.get("success") or summary.get("arrival_ratio") is None or not summary.get("straight_line_s"):
        return None
    spec = load_scenario(run_dir / results.SCENARIO)
    obs = handover_state(results.read_trajectory(run_dir / results.TRAJECTORY_NPZ))
    if spec.goal is None or obs is None:
        return None
    plant_name, use_gp = str(summary["plant"]), bool(summary.get("gp"))
    plant = make_plant(spec, plant_name)
    plant.reset(start_pose(spec), seed=int(summary.get("seed", 0)))
    cfg = controller_config(spec, use_cbf=bool(summary.get("cbf", True)), use_gp=use_gp)
    options = RunOptions(plant=plant_name, seed=int(summary.get("seed", 0)), out_dir=run_dir, use_gp=use_gp)
    ctl, _ = build_controller(spec, plant_name, plant, cfg, load_residual(plant_name, options))
    ref = controller_reference(spec)
    ctl.reset(obs, ref)
    _, diag = ctl.step(obs, ref)
    path = diag.path
    planned = (obs.t + path.duration) / float(summary["straight_line_s"]) if path is not None and path.reached else None
    return {"scene": run_dir.parent.name, "arrival_ratio": float(summary["arrival_ratio"]), "planned_ratio": planned}


def plan_gaps(sweep_dir: Path) -> list[dict[str, Any]]:
    """One row per successful goal run under ``sweep_dir`` (module docstring)."""
    rows = []
    for summary in sorted(sweep_dir.rglob(results.SUMMARY)):
        got = run_gap(summary.parent)
        if got is not None:
            rows.append(got)
    return rows


def print_gaps(rows: list[dict[str, Any]]) -> None:
    cells = []
    for r in rows:
        p = r["planned_ratio"]
        cells.append((r["scene"], fmt(r["arrival_ratio"]), fmt(p), fmt(None if p is None else r["arrival_ratio"] - p, "+.2f")))
    print_table(("scene", "arrival ratio", "planned at the handover", "difference"), cells)
    planned = [r for r in rows if r["planned_ratio"] is not None]
    if planned:
        arrival = [r["arrival_ratio"] for r in planned]
        plan = [r["planned_ratio"] for r in planned]
        print(f"\n{len(planned)} of {len(rows)} runs with a plan to the goal: arrival ratio median "
              f"{np.median(arrival):.2f}, p90 {np.percentile(arrival, 90):.2f}; planned at the handover median "
              f"{np.median(plan):.2f}, p90 {np.percentile(plan, 90):.2f}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    return folder_tool_main("plan_gap", __doc__ or "", argv, plan_gaps, print_gaps)


if __name__ == "__main__":
    sys.exit(main())
