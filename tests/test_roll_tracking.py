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


def closed_loop_run(disturbance, gp_mean, target_deg, kp: float = 35.0, kd: float = 12.0, n: int = 1500,
                    gain_change: float = 0.0):  # fmt: skip
    """A run of the roll law (eq 21, no target feed-forward) on the nominal twin model plus a
    disturbance [rad/s^2] (n,), the GP's mean beside it, the target [deg] (n,), stepped with
    the law's command held over each period (semi-implicit Euler at DT); ``gain_change`` dg
    [rad/s^2 per rad/s] is an input gain the plant has beyond the nominal g_roll, and the
    law knows it (as the GP's steer-rate term makes it)."""
    from scenarios.runner import nominal_params

    p = nominal_params("twin")
    speed = 2.0
    target = np.radians(target_deg)
    roll, rate = np.zeros(n), np.zeros(n)
    u_law = np.zeros(n)
    for i in range(n - 1):
        f = p.mass * p.gravity * p.l_g * np.sin(roll[i]) / p.roll_inertia
        g = p.mass * speed * p.l_g * np.cos(roll[i]) / p.roll_inertia
        u_law[i] = (-f - gp_mean[i] - kp * (roll[i] - target[i]) - kd * rate[i]) / (g + gain_change)
        roll_dd = f + (g + gain_change) * u_law[i] + disturbance[i]
        rate[i + 1] = rate[i] + DT * roll_dd
        roll[i + 1] = roll[i] + DT * rate[i + 1]
    return {
        "t": np.arange(n) * DT, "roll_observed": roll, "roll_rate_observed": rate, "roll_target": target,
        "speed": np.full(n, speed), "yaw_rate": u_law, "u_yaw_roll_law": u_law, "gp_mean_roll": gp_mean,
        "two_wheel": np.ones(n, bool), "phase_balance": np.ones(n, bool),
    }, p  # fmt: skip


def test_cause_split_puts_a_model_error_and_a_moving_target_where_they_belong() -> None:
    from scenarios.roll_tracking import cause_split

    n = 1500
    t = np.arange(n) * DT
    bias = 0.6 * np.sin(0.7 * t) + 0.3  # [rad/s^2] the model's error
    zero = np.zeros(n)
    model_run, p = closed_loop_run(bias, zero, zero)
    got = cause_split(model_run, p, 35.0, 12.0)
    assert got is not None and got["rms"] > 0.3
    assert got["model_rms"] == pytest.approx(got["rms"], rel=0.05)
    assert got["target_rms"] < 1e-9 and got["steer_rms"] < 1e-9
    assert got["unexplained_rms"] < 0.05 * got["rms"] and got["without_model_rms"] < 0.05 * got["rms"]
    # a GP that knows the error leaves nothing for the model part
    learnt, _ = closed_loop_run(bias, bias, zero)
    got = cause_split(learnt, p, 35.0, 12.0)
    assert got is not None and got["model_rms"] < 0.02 and got["rms"] < 0.02
    # a moving target with an exact model: the error is the target's motion
    moving, _ = closed_loop_run(zero, zero, 3.0 * np.sin(1.5 * t))
    got = cause_split(moving, p, 35.0, 12.0)
    assert got is not None and got["rms"] > 0.3
    assert got["target_rms"] == pytest.approx(got["rms"], rel=0.05) and got["model_rms"] < 0.05 * got["rms"]


def test_cause_split_takes_the_laws_own_input_gain_where_it_is_recorded() -> None:
    """A law that knows the plant's extra input gain dg (and its disturbance) tracks exactly;
    with the law's model recorded the split finds no model error, and without it (an older
    record: the nominal gain) the unmodelled dg u shows as one."""
    from scenarios.roll_tracking import cause_split

    n = 1500
    t = np.arange(n) * DT
    bias = 0.6 * np.sin(0.7 * t) + 0.3
    run, p = closed_loop_run(bias, bias, 3.0 * np.sin(1.5 * t), gain_change=2.0)
    old = cause_split(run, p, 35.0, 12.0)
    run |= {"roll_mu_law": bias, "roll_gain_change": np.full(n, 2.0), "u_yaw_applied": run["u_yaw_roll_law"]}
    got = cause_split(run, p, 35.0, 12.0)
    assert got is not None and old is not None
    assert got["model_rms"] < 0.02 * got["rms"] and got["steer_rms"] < 1e-9
    assert got["target_rms"] == pytest.approx(got["rms"], rel=0.05)
    assert old["model_rms"] > 0.2 * old["rms"]


def test_truck_split_finds_a_steady_model_error_that_follows_the_truck() -> None:
    """Trucks whose steady roll-acceleration error is set by their CoM offset: each run's
    steady model error is its own, and across the runs it follows com_dz."""
    from scenarios.roll_tracking import truck_rows, truck_split

    n = 600
    coms = [-0.008, -0.002, 0.003, 0.009]
    runs = []
    for com in coms:
        bias = np.full(n, 40.0 * com)  # [rad/s^2]
        run, p = closed_loop_run(bias, np.zeros(n), np.zeros(n), n=n)
        got = truck_split(run, p, 12.0, {"com_dz": com, "mass_scale": 1.0})
        assert got is not None
        assert got["bias"] == pytest.approx(40.0 * com, rel=0.02) and got["sd"] < 0.02 * abs(got["bias"])
        runs.append(got)
    (row,) = truck_rows({"case": runs})
    assert row["runs"] == 4 and row["corr_com_dz"] > 0.999
    assert row["bias_between_sd"] == pytest.approx(40.0 * np.std(coms), rel=1e-2)
    # without the draw recorded there is no correlation to give
    bare = truck_split(run, p, 12.0, None)
    assert bare is not None and truck_rows({"case": [bare, bare, bare]})[0]["corr_com_dz"] is None
