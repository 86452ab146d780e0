"""``python -m scenarios.breakdown``: a goal sweep's time split at the handover."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from scenarios import results
from scenarios.breakdown import breakdown, main
from scenarios.spec import load_scenario


def _run(folder: Path, yaw_deg: float, balance_from: int, arrival_s: float, success: bool = True) -> None:
    """A paper-a run (start (0, 0), goal (10, 10), 2.5 m/s) that drives along ``yaw_deg`` and
    hands over to balance control at row ``balance_from``."""
    spec = load_scenario("paper-a")
    t = np.arange(0.0, 8.0, 0.02)
    yaw = np.radians(yaw_deg)
    tr = {
        "t": t, "x": 2.5 * t * math.cos(yaw), "y": 2.5 * t * math.sin(yaw), "yaw": np.full(t.size, yaw),
        "phase_balance": np.arange(t.size) >= balance_from,
    }  # fmt: skip
    straight = math.hypot(10.0, 10.0) / 2.5
    summary = {"success": success, "arrival_s": arrival_s, "arrival_ratio": arrival_s / straight}
    results.write_run(folder, summary, tr, [], spec)


def test_groups_by_side_and_measures_after_the_handover(tmp_path: Path) -> None:
    _run(tmp_path / "a", 40.0, 0, 6.0)  # the goal (bearing 45 deg) lies to the left
    _run(tmp_path / "b", 50.0, 100, 7.0)  # to the right, handover at 2 s
    _run(tmp_path / "c", 50.0, 0, 9.0, success=False)  # failures are left out
    rows = {r["goal_side"]: r for r in breakdown(tmp_path)}
    assert set(rows) == {"left", "right"} and rows["left"]["runs"] == 1 and rows["right"]["runs"] == 1
    assert rows["left"]["after_handover_ratio_median"] == pytest.approx(6.0 / (math.hypot(10, 10) / 2.5))
    # from the handover pose, 2 s (5 m) along 50 deg
    x, y = 5.0 * math.cos(math.radians(50)), 5.0 * math.sin(math.radians(50))
    rest = math.hypot(10 - x, 10 - y) / 2.5
    assert rows["right"]["handover_s_median"] == pytest.approx(2.0)
    assert rows["right"]["after_handover_ratio_median"] == pytest.approx((7.0 - 2.0) / rest)


def test_bad_folder_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "none")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
