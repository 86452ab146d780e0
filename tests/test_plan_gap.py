"""``python -m scenarios.plan_gap``: a goal run's time against the plan at its handover."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scenarios import results
from scenarios.plan_gap import main, plan_gaps
from scenarios.spec import controller_config, load_scenario


def _run(folder: Path, arrival_s: float, success: bool = True) -> float:
    """An offset-pair run on the analytic plant (two wheels from t = 0 at (0, 0), heading at
    the goal (22, 0) at 3 m/s past two offset obstacles), without the GP; returns its
    straight-line time."""
    spec = load_scenario("offset-pair")
    t = np.arange(0.0, 2.0, 0.02)
    z = np.zeros(t.size)
    tr = {
        "t": t, "x": 3.0 * t, "y": z, "yaw": z, "speed": z + 3.0,
        "roll_observed": z, "roll_rate_observed": z, "steer": z, "yaw_rate": z, "phase_balance": np.ones(t.size, bool),
    }  # fmt: skip
    straight = 22.0 / 3.0
    summary = {
        "success": success, "arrival_s": arrival_s, "arrival_ratio": arrival_s / straight, "straight_line_s": straight,
        "plant": "analytic", "gp": False, "cbf": True, "seed": 0,
    }  # fmt: skip
    results.write_run(folder, summary, tr, [], spec)
    return straight


def test_the_plan_at_the_handover_is_no_faster_than_the_truck_can_go(tmp_path: Path) -> None:
    straight = _run(tmp_path / "scene-a" / "run", 20.0)
    _run(tmp_path / "scene-b" / "run", 20.0, success=False)  # failures are left out
    (row,) = plan_gaps(tmp_path)
    assert row["scene"] == "scene-a" and row["arrival_ratio"] == pytest.approx(20.0 / straight)
    planned = row["planned_ratio"]
    assert planned is not None
    spec = load_scenario("offset-pair")
    v_max = controller_config(spec, use_cbf=True, use_gp=False).turns.max_speed
    # the plan ends within the goal's tolerance, at most at the planner's top speed
    shortest = (22.0 - spec.goal.tolerance_m) / v_max
    assert planned * straight >= shortest
    # a 20 s run of a 7.3 s straight line: far longer than any plan round two obstacles
    assert planned < 20.0 / straight


def test_bad_folders_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "none")]) == 2
    assert main([str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 2
