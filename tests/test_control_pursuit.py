"""The paper's nominal law (``control.pursuit``) and the planner's turn-then-straight
geometry (``control.planner.turn_then_straight_lengths``), against driving the paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.planner import turn_then_straight_lengths
from control.pursuit import line_point_ahead, pursuit_curvature


def _inside(px: float, py: float, yaw: float, gx: float, gy: float, radius: float, side: float) -> bool:
    cx, cy = px - side * radius * math.sin(yaw), py + side * radius * math.cos(yaw)
    return math.hypot(gx - cx, gy - cy) < radius


def _simulate_length(px, py, yaw, gx, gy, radius, side, ds=1e-3):  # type: ignore[no-untyped-def]
    """Drive the described path numerically: straight while the goal is inside the circle,
    turn until the goal is dead ahead, then straight; return the distance driven."""
    length = 0.0
    while _inside(px, py, yaw, gx, gy, radius, side):
        px, py, length = px + ds * math.cos(yaw), py + ds * math.sin(yaw), length + ds
    for _ in range(int(2 * math.pi * radius / ds) + 2):
        bearing = math.atan2(gy - py, gx - px)
        if abs(math.remainder(bearing - yaw, 2 * math.pi)) < 2e-3:
            break
        yaw += side * ds / radius
        px, py, length = px + ds * math.cos(yaw), py + ds * math.sin(yaw), length + ds
    return length + math.hypot(gx - px, gy - py)


@pytest.mark.parametrize("seed", range(6))
def test_turn_then_straight_length_matches_driving_the_path(seed: int) -> None:
    rng = np.random.default_rng(seed)
    px, py = rng.uniform(-3, 3, 2).tolist()
    yaw = float(rng.uniform(-math.pi, math.pi))
    gx, gy = rng.uniform(-8, 8, 2).tolist()
    radius = float(rng.uniform(1.0, 6.0))
    a = lambda v: np.array([v])  # noqa: E731
    for side in (1.0, -1.0):
        exact = float(turn_then_straight_lengths(a(px), a(py), a(yaw), gx, gy, a(radius), side)[0][0])
        driven = _simulate_length(px, py, yaw, gx, gy, radius, side)
        assert exact == pytest.approx(driven, abs=0.05), (side, exact, driven)


def test_goal_straight_ahead_costs_its_distance() -> None:
    z, r = np.zeros(1), np.full(1, 2.0)
    for side in (1.0, -1.0):
        assert float(turn_then_straight_lengths(z, z, z, 7.0, 0.0, r, side)[0][0]) == pytest.approx(7.0)


def test_pursuit_turns_toward_the_target_within_the_band() -> None:
    # target ahead-left: the arc through it, kappa = 2 sin(alpha) / L
    k = pursuit_curvature(0, 0, 0, 4, 3, 1.0, 1.0, 1.0)
    assert k == pytest.approx(2 * math.sin(math.atan2(3, 4)) / 5)
    # a point on a line beyond the band: clipped, on each side to that side's limit
    assert pursuit_curvature(0, 0, 0, 1, 1, 0.3, 0.1, 1.0, fixed_target=False) == pytest.approx(0.3)
    assert pursuit_curvature(0, 0, 0, 1, -1, 0.3, 0.1, 1.0, fixed_target=False) == pytest.approx(-0.1)
    # behind: the limit toward it; dead behind goes LEFT (the documented tie-break side)
    assert pursuit_curvature(0, 0, 0, -20, -1, 0.3, 0.2, 1.0) == pytest.approx(-0.2)
    assert pursuit_curvature(0, 0, 0, -20, 0, 0.3, 0.2, 1.0) == pytest.approx(0.3)


def test_pursuit_drives_straight_while_the_target_is_inside_the_turning_circle() -> None:
    # a target 1 m to the right, 1 m ahead: inside a 5 m right circle -> straight on
    assert pursuit_curvature(0, 0, 0, 1, -1, 1.0, 0.2, 1.0) == 0.0
    # ... but reachable with a 0.5 m circle: the arc through it
    assert pursuit_curvature(0, 0, 0, 1, -1, 2.0, 2.0, 1.0) == pytest.approx(-1.0)


def test_line_point_ahead_is_past_the_projection() -> None:
    u = (1 / math.sqrt(2), 1 / math.sqrt(2))
    x, y, s = line_point_ahead(3.0, 1.0, (0.0, 0.0), u, 2.0)
    assert s == pytest.approx(4.0 / math.sqrt(2))
    assert (x, y) == pytest.approx(((s + 2.0) * u[0], (s + 2.0) * u[1]))
