"""Metrics on small synthetic trajectories: edge clearance, two-wheel-only roll max,
curvature, phase durations, success logic, tolerance of missing columns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenarios.metrics import summarize
from scenarios.results import dumps_json
from scenarios.spec import load_scenario, with_overrides

DT = 0.02


def side_obstacle():
    """paper-a with the obstacle moved beside the straight path (0, 0) -> (10, 10)."""
    return with_overrides(load_scenario("paper-a"), ["obstacles[0].x=8", "obstacles[0].y=2"])


def run_summary(spec, tr, events=(), **kw):
    args = {"plant": "analytic", "seed": 0, "cbf": True, "gp": False, "wall_s": 1.0}
    args.update(kw)
    return summarize(spec, tr, events, **args)


def straight(spec, x1, y1, n=101, **extra):
    t = np.arange(n) * DT
    x = np.linspace(spec.start.x, x1, n)
    y = np.linspace(spec.start.y, y1, n)
    tr = {
        "t": t,
        "x": x,
        "y": y,
        "roll": np.zeros(n),
        "roll_rate": np.zeros(n),
        "speed": np.full(n, 2.5),
        "yaw_rate": np.zeros(n),
        "two_wheel": np.ones(n, bool),
        "training_wheel": np.zeros(n, bool),
        "collided": np.zeros(n, bool),
        "rolled_over": np.zeros(n, bool),
    }
    tr.update(extra)
    return tr


def test_clearance_is_to_the_edge_not_the_buffer() -> None:
    spec = load_scenario("paper-a")  # obstacle (5, 5), R = 2.5, buffer 0.5
    # Pass the obstacle on the line y = 0: nearest point (5, 0), distance 5 to the centre.
    tr = straight(spec, 10.0, 0.0, n=201)
    s = run_summary(spec, tr)
    assert s["min_clearance_m"] == pytest.approx(5.0 - 2.5, abs=1e-9)
    assert s["min_h_geometric"] == pytest.approx(25.0 - 9.0, abs=1e-9)
    assert s["min_h"] == s["min_h_geometric"]  # no h_obs_min column: the geometric one
    tr["h_obs_min"] = np.linspace(1.0, -0.5, 201)
    assert run_summary(spec, tr)["min_h"] == pytest.approx(-0.5)
    assert s["reached_goal"] is False and s["success"] is False


def test_roll_max_over_two_wheel_phase_only_and_durations() -> None:
    spec = side_obstacle()
    n = 100
    roll = np.full(n, math.radians(-40.8))  # four wheels
    roll[50:] = math.radians(3.0)
    roll[70] = math.radians(-7.0)
    two = np.zeros(n, bool)
    two[50:] = True
    tw = np.zeros(n, bool)
    tw[60:65] = True
    yaw_rate = np.zeros(n)
    yaw_rate[10] = 5.0  # large, but on four wheels: not counted
    yaw_rate[80] = 0.5  # at 2.5 m/s: curvature 0.2
    tr = straight(
        spec, 9.9, 9.9, n=n, roll=roll, two_wheel=two, training_wheel=tw, yaw_rate=yaw_rate
    )
    s = run_summary(spec, tr)
    assert s["max_abs_roll_deg"] == pytest.approx(7.0)
    assert s["max_roll_deg"] == pytest.approx(3.0)
    assert s["max_abs_curvature"] == pytest.approx(0.2)
    assert s["two_wheel_s"] == pytest.approx(50 * DT)
    assert s["training_wheel_s"] == pytest.approx(5 * DT)
    assert s["sim_s"] == pytest.approx(n * DT)
    assert s["first_two_wheel_s"] == pytest.approx(50 * DT)
    assert s["reached_goal"] is True and s["success"] is True


@pytest.mark.parametrize(
    ("change", "success"),
    [
        ({}, True),
        ({"collided": True}, False),
        ({"rolled_over": True}, False),
        ({"interrupted": True}, False),
        ({"error": "PlantDivergedError: nan"}, False),
        ({"far": True}, False),
    ],
)
def test_success_logic(change: dict, success: bool) -> None:
    spec = side_obstacle()
    end = (0.0, 20.0) if change.get("far") else (9.8, 9.8)
    tr = straight(spec, *end, n=50)
    if change.get("collided"):
        tr["collided"][30] = True
    if change.get("rolled_over"):
        tr["rolled_over"][-1] = True
    s = run_summary(
        spec, tr, interrupted=change.get("interrupted", False), error=change.get("error")
    )
    assert s["success"] is success
    assert s["collided"] is bool(change.get("collided"))
    assert s["rolled_over"] is bool(change.get("rolled_over"))


def test_c2_inside_obstacle_is_a_collision() -> None:
    spec = load_scenario("paper-a")
    s = run_summary(spec, straight(spec, 9.8, 9.8))  # straight through the obstacle
    assert s["collided"] is True and s["success"] is False
    assert s["min_clearance_m"] == pytest.approx(-2.5, abs=0.05)
    s = run_summary(side_obstacle(), straight(spec, 9.8, 9.8))
    assert s["min_clearance_m"] == pytest.approx(6 / 2**0.5 - 2.5, abs=1e-3)


def test_events_count_too() -> None:
    spec = side_obstacle()
    s = run_summary(spec, straight(spec, 9.8, 9.8), events=[{"t": 0.1, "kind": "rollover"}])
    assert s["rolled_over"] is True and s["success"] is False


def test_line_reference_tracking() -> None:
    spec = load_scenario("paper-d")
    n = 200
    t = np.arange(n) * DT
    tr = straight(spec, 0, 0, n=n)
    tr["t"] = t
    tr["x"] = 1.6 * t + 0.3
    tr["y"] = 1.6 * t
    s = run_summary(spec, tr)
    assert s["tracking_rms_m"] == pytest.approx(0.3)
    assert s["final_tracking_error_m"] == pytest.approx(0.3)
    assert s["tracked_reference"] is True and s["reached_goal"] is None
    assert s["success"] is True
    tr["x"] = tr["x"] + 5.0
    assert run_summary(spec, tr)["success"] is False


def test_missing_columns_and_no_obstacles_give_null() -> None:
    spec = load_scenario("paper-c")
    tr = {"t": np.arange(10) * DT, "x": np.zeros(10), "y": np.zeros(10)}
    s = run_summary(spec, tr)
    assert s["min_clearance_m"] is None and s["min_h"] is None
    assert s["max_abs_roll_deg"] is None and s["cycle_ms_median"] is None
    assert s["two_wheel_s"] == 0.0  # four-wheel start, no two_wheel column
    json_text = dumps_json(s)
    assert "NaN" not in json_text and "Infinity" not in json_text
    empty = run_summary(spec, {"t": np.zeros(0), "x": np.zeros(0), "y": np.zeros(0)})
    assert empty["success"] is False and empty["n_cycles"] == 0


def test_required_keys_and_settings() -> None:
    spec = with_overrides(load_scenario("paper-a"), ["controller.horizon=10"])
    tr = straight(
        spec, 9.8, 9.8, cycle_ms=np.linspace(1, 10, 101), slack_sum=np.r_[np.zeros(100), 0.5]
    )
    s = run_summary(spec, tr, seed=3, cbf=False, gp=True, wall_s=2.0)
    required = {
        "scenario",
        "plant",
        "seed",
        "horizon",
        "speed_mps",
        "success",
        "reached_goal",
        "collided",
        "rolled_over",
        "min_clearance_m",
        "min_h",
        "max_abs_roll_deg",
        "max_abs_curvature",
        "two_wheel_s",
        "training_wheel_s",
        "cycle_ms_median",
        "cycle_ms_p95",
        "sim_s",
        "wall_s",
        "cbf",
        "gp",
        "interrupted",
        "error",
        "slack_cycles",
        "max_slack",
        "tracking_rms_m",
        "final_distance_to_goal_m",
        "max_roll_rate_deg_s",
        "roll_max_deg",
        "cbf_gains",
    }
    assert required <= set(s)
    assert (s["horizon"], s["seed"], s["cbf"], s["gp"]) == (10, 3, False, True)
    assert s["cycle_ms_median"] == pytest.approx(5.5)
    assert s["slack_cycles"] == 1 and s["max_slack"] == 0.5


def test_roll_tracking_counts_the_balanced_rows_after_the_settling_time() -> None:
    from scenarios.metrics import ROLL_TRACKING_SETTLE_S, roll_tracking_rms_deg

    t = np.arange(0.0, 10.0, 0.02)
    up = t >= 1.0  # balanced on two wheels from 1 s
    target = 0.05 * np.sin(t)
    roll = target + np.where(t < 1.0 + ROLL_TRACKING_SETTLE_S, 0.3, np.radians(2.0))
    assert roll_tracking_rms_deg(t, roll, target, up) == pytest.approx(2.0)
    assert roll_tracking_rms_deg(t, roll, target, np.zeros_like(up)) is None
    assert roll_tracking_rms_deg(t, roll, None, up) is None


def test_roll_tracking_is_measured_in_the_frame_of_the_target() -> None:
    """An observation offset from the true roll (a phi_G calibration error) is no tracking
    error: the target is computed from the observed roll."""
    spec = side_obstacle()
    n = 401
    t = np.arange(n) * DT
    target = 0.03 * np.sin(t)
    offset = np.radians(2.0)
    tr = straight(spec, 10.0, 0.0, n=n, phase_balance=np.ones(n, bool), roll_target=target)
    tr["roll"] = target + offset  # true roll = observed + the calibration error
    tr["roll_observed"] = target.copy()
    assert run_summary(spec, tr)["roll_tracking_rms_deg"] == pytest.approx(0.0, abs=1e-9)
    tr["roll_observed"] = target + np.radians(0.5)
    assert run_summary(spec, tr)["roll_tracking_rms_deg"] == pytest.approx(0.5)
    del tr["roll_observed"]  # an older trajectory: the true roll
    assert run_summary(spec, tr)["roll_tracking_rms_deg"] == pytest.approx(2.0)


def test_balance_roll_rate_leaves_out_the_launch_before_the_handover() -> None:
    """A launch (110 deg/s before the handover, still 80 on the first balanced row) counts in
    the whole run's max roll rate, not in the balance phase's, which starts at its first row
    inside the bound; a touch-down later in balance counts."""
    spec = load_scenario("paper-a")  # roll_rate_max 50 deg/s
    n = 101
    rate = np.zeros(n)
    rate[5], rate[10], rate[60] = (math.radians(v) for v in (110.0, 80.0, 20.0))
    balance = np.arange(n) >= 10
    s = run_summary(spec, straight(spec, 9.8, 9.8, roll_rate=rate, phase_balance=balance))
    assert s["max_roll_rate_deg_s"] == pytest.approx(110.0)
    assert s["max_roll_rate_balance_deg_s"] == pytest.approx(20.0)
    rate[80] = math.radians(150.0)  # a touch-down while balancing
    s = run_summary(spec, straight(spec, 9.8, 9.8, roll_rate=rate, phase_balance=balance))
    assert s["max_roll_rate_balance_deg_s"] == pytest.approx(150.0)
    assert run_summary(spec, straight(spec, 9.8, 9.8))["max_roll_rate_balance_deg_s"] is None
