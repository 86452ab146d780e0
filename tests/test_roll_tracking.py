"""Where a sweep's roll-tracking error comes from (scenarios.roll_tracking)."""

from __future__ import annotations

import numpy as np
import pytest

from scenarios import results
from scenarios.metrics import ROLL_TRACKING_SETTLE_S
from scenarios.roll_tracking import main, run_split, split_by_case

DT = 0.02


def trajectory(target_deg: np.ndarray, error_deg: np.ndarray) -> dict[str, np.ndarray]:
    n = target_deg.size
    target = np.radians(target_deg)
    return {
        "t": np.arange(n) * DT,
        "roll_target": target,
        "roll_observed": target + np.radians(error_deg),
        "roll": target + np.radians(error_deg) + np.radians(2.0),  # an offset truth: not counted
        "two_wheel": np.ones(n, bool),
        "phase_balance": np.ones(n, bool),
    }


def test_a_steady_offset_is_all_slow_and_a_fast_oscillation_all_fast() -> None:
    n = 1000
    steady = run_split(trajectory(np.zeros(n), np.full(n, 0.5)))
    assert steady is not None
    assert steady["rms"] == pytest.approx(0.5) and steady["slow_rms"] == pytest.approx(0.5)
    assert steady["fast_rms"] == pytest.approx(0.0, abs=1e-12) and steady["moving_share"] == 0.0
    t = np.arange(n) * DT
    fast = run_split(trajectory(np.zeros(n), 0.5 * np.sign(np.sin(2 * np.pi * 5.0 * t + 0.1))))  # 5 Hz square
    assert fast is not None
    assert fast["rms"] == pytest.approx(0.5) and fast["slow_rms"] < 0.05 and fast["fast_rms"] > 0.45


def test_moving_target_rows_are_told_apart() -> None:
    """A target that ramps at 10 deg/s for 4 of the 17 s after settling, the error 1 deg
    while it ramps and 0 otherwise."""
    n = 1000
    t = np.arange(n) * DT
    ramp = (t >= 10.0) & (t < 14.0)
    target = np.where(t < 10.0, 0.0, np.where(ramp, 10.0 * (t - 10.0), 40.0))
    got = run_split(trajectory(target, np.where(ramp, 1.0, 0.0)))
    assert got is not None
    tracked = n - round(ROLL_TRACKING_SETTLE_S / DT)
    assert got["moving_share"] == pytest.approx(ramp.sum() / tracked, abs=2.0 / tracked)
    assert got["moving_rms"] == pytest.approx(1.0, abs=0.05) and got["steady_rms"] < 0.1


def test_cases_are_grouped_over_seeds(tmp_path) -> None:
    n = 400
    for seed, err in ((1, 0.2), (2, 0.4)):
        d = tmp_path / f"H5-v2.5-s{seed}"
        d.mkdir()
        results.write_trajectory_npz(d / results.TRAJECTORY_NPZ, trajectory(np.zeros(n), np.full(n, err)))
    (row,) = split_by_case(tmp_path)
    assert row["case"] == "H5-v2.5" and row["runs"] == 2 and row["rms"] == pytest.approx(0.3)


def test_bad_folders_are_one_line(tmp_path, capsys) -> None:
    assert main([str(tmp_path / "missing")]) == 2
    assert main([str(tmp_path)]) == 2  # no runs in it
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("roll_tracking: error" in line for line in err)
