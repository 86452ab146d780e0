"""Arrival time, straight-line time and the failure reason of summary.json, on synthetic
trajectories (the fakes' straight drives, cut and changed by hand)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenarios.metrics import FAILURE_REASONS, summarize
from scenarios.spec import load_scenario, with_overrides

try:
    import test_scenarios_fakes as fakes
except ImportError:  # pragma: no cover
    from tests import test_scenarios_fakes as fakes

DT = 0.02


def summary(spec, tr, events=(), **kw):
    args = {"plant": "analytic", "seed": 0, "cbf": True, "gp": False, "wall_s": 1.0}
    args.update(kw)
    return summarize(spec, tr, events, **args)


def line_to(spec, x1, y1, n=201, **extra):
    """A drive from the start to (x1, y1) in n rows of DT, on two wheels."""
    t = np.arange(n) * DT
    tr = {
        "t": t,
        "x": np.linspace(spec.start.x, x1, n),
        "y": np.linspace(spec.start.y, y1, n),
        "two_wheel": np.ones(n, bool),
        "collided": np.zeros(n, bool),
        "rolled_over": np.zeros(n, bool),
    }
    tr.update(extra)
    return tr


def goal_scene():
    """A goal 10 m along x at 2.5 m/s, no obstacle: straight-line time 4 s."""
    spec = load_scenario("paper-a")
    return with_overrides(
        spec,
        ["obstacles=[]", "goal.x=10", "goal.y=0", "goal.tolerance_m=0.5",
         "vehicle.speed_mps=2.5", "start.yaw_deg=0"],
    )  # fmt: skip


def test_arrival_is_the_first_row_inside_the_tolerance() -> None:
    spec = goal_scene()
    tr = line_to(spec, 10.0, 0.0)  # 10 m in 4 s
    s = summary(spec, tr)
    assert s["straight_line_s"] == pytest.approx(10.0 / 2.5)
    # first row with x >= 9.5: x = 10 t / 4 -> t = 3.8 s, on the sample grid
    first = tr["t"][np.argmax(np.hypot(tr["x"] - 10.0, tr["y"]) <= 0.5)]
    assert s["arrival_s"] == pytest.approx(first)
    assert s["arrival_s"] == pytest.approx(3.8, abs=DT)
    assert s["arrival_ratio"] == pytest.approx(s["arrival_s"] / s["straight_line_s"])
    assert s["success"] is True and s["failure_reason"] is None


def test_arrival_counts_the_first_visit_not_the_end() -> None:
    spec = goal_scene()
    tr = line_to(spec, 10.0, 0.0)
    # drive through the goal and on: the arrival stays where it first got there
    tr["x"] = np.r_[tr["x"], 10.0 + np.linspace(0, 5, 100)]
    tr["y"] = np.r_[tr["y"], np.zeros(100)]
    n = len(tr["x"])
    tr.update(t=np.arange(n) * DT, two_wheel=np.ones(n, bool), collided=np.zeros(n, bool),
              rolled_over=np.zeros(n, bool))  # fmt: skip
    assert summary(spec, tr)["arrival_s"] == pytest.approx(3.8, abs=DT)


def test_not_reached_gives_null_arrival_and_the_reason() -> None:
    spec = goal_scene()
    s = summary(spec, line_to(spec, 5.0, 0.0))
    assert s["arrival_s"] is None and s["arrival_ratio"] is None
    assert s["straight_line_s"] == pytest.approx(4.0)
    assert s["failure_reason"] == "goal-not-reached"


def test_line_reference_has_no_arrival() -> None:
    spec = load_scenario("paper-d")
    tr = fakes.fake_trajectory(spec)
    s = summary(spec, tr)
    assert s["arrival_s"] is None and s["straight_line_s"] is None
    assert s["arrival_ratio"] is None
    far = {**tr, "x": tr["x"] + 5.0}  # 5 m off the line at the end
    assert summary(spec, far)["failure_reason"] == "tracking-error"


def test_failure_reason_order() -> None:
    spec = goal_scene()
    base = line_to(spec, 10.0, 0.0)
    n = len(base["t"])
    hit = {**base, "collided": np.r_[np.zeros(n - 1, bool), True]}
    over = {**base, "rolled_over": np.r_[np.zeros(n - 1, bool), True]}
    both = {**hit, "rolled_over": over["rolled_over"]}
    short = line_to(spec, 5.0, 0.0)
    assert summary(spec, hit)["failure_reason"] == "collision"
    assert summary(spec, over)["failure_reason"] == "rollover"
    assert summary(spec, both)["failure_reason"] == "collision"  # safety first, collision first
    diverged = summary(spec, short, interrupted=True, error="simulation diverged: NaN in qpos")
    assert diverged["failure_reason"] == "diverged"
    ctrl_c = summary(spec, short, interrupted=True, error="interrupted by the user (Ctrl-C)")
    assert ctrl_c["failure_reason"] == "interrupted"
    assert summary(spec, short, error="RuntimeError: x")["failure_reason"] == "error"
    # reached, but too short on two wheels
    lift = with_overrides(spec, ["success.min_two_wheel_s=10"])
    s = summary(lift, base)
    assert s["reached_goal"] is True and s["failure_reason"] == "not-on-two-wheels"
    assert {r["failure_reason"] for r in (diverged, ctrl_c, s)} <= set(FAILURE_REASONS)


def test_free_reference_with_no_rows() -> None:
    spec = load_scenario("twin-sharp-turn")
    s = summary(spec, {"t": np.zeros(0), "x": np.zeros(0), "y": np.zeros(0)})
    assert s["success"] is False and s["failure_reason"] in FAILURE_REASONS
    assert s["arrival_s"] is None and not math.isnan(s["two_wheel_s"])
