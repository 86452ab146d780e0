"""The sigma margin's horizon (``control.barriers.margin_horizon``): the displacement an
acceleration error makes is counted only while the truck still moves, so the margin cannot
grow as the barrier brakes a truck off the GP's data and brake it to a standstill."""

from __future__ import annotations

import numpy as np
import pytest

from control.barriers import margin_horizon, sigma_margin


def test_the_horizon_is_the_margin_time_at_speed_and_the_stopping_time_below() -> None:
    brake, t = 1.5, 1.0
    assert margin_horizon(t, 3.5, brake) == t
    assert margin_horizon(t, 0.9, brake) == pytest.approx(0.9 / brake)
    assert margin_horizon(t, 0.0, brake) == 0.0 and margin_horizon(t, -0.1, brake) == 0.0
    speeds = np.linspace(0.0, 4.0, 41)
    h = [margin_horizon(t, v, brake) for v in speeds]
    assert np.all(np.diff(h) >= 0.0)  # a faster truck never gets a smaller margin


def test_a_stopping_truck_is_displaced_no_further_than_its_margin() -> None:
    """Braking at ``brake`` from v with an acceleration error sigma acting until it stops,
    the error's displacement is sigma t_s^2 / 2 with t_s = v / brake: the margin at z = 1
    (two-sided probability 0.6827) is it whether or not the stop comes within margin_time."""
    brake, sigma = 1.5, 0.8
    for v in (0.3, 1.0, 1.5, 3.0):
        t_stop = v / brake
        displaced = 0.5 * sigma * min(t_stop, 1.0) ** 2
        assert sigma_margin(sigma, 0.6826895, margin_horizon(1.0, v, brake)) == pytest.approx(displaced, rel=1e-4)


@pytest.mark.slow
def test_a_sharp_turn_handed_over_towards_an_obstacle_is_not_braked_to_a_stop(run_builtin, tmp_path) -> None:
    """Random twin scene 51 of generator seed 10221: the sharp turn hands over at 3.5 m/s
    heading at the obstacle. With the margin over the full second the GP's sigma rose from
    0.3 to 1.4 m as the barrier braked, and the truck stopped on two wheels 3 m from the
    keep-out and fell onto four; it must keep moving and stay off the training wheel."""
    from scenarios.gp_adapter import default_gp_path
    from scenarios.scenes import write_random_scenes

    path = write_random_scenes(tmp_path / "scenes", "twin", 52, 10221)[51]
    _, rec = run_builtin(str(path), plant="twin", seed=1, gp=default_gp_path("twin"))
    tr = rec.trajectory
    up = tr["two_wheel"].astype(bool) & tr["phase_balance"].astype(bool)
    assert rec.summary["success"]
    first = int(np.argmax(up))
    assert up[first:].all()  # never back onto four wheels
    assert tr["speed"][first:].min() > 0.5
    assert rec.summary["training_wheel_s"] == 0.0
