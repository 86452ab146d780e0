"""The asymmetric goal approach: path lengths against geometry, side choice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.pursuit import goal_is_inside_turn, shorter_turn_side, turn_then_straight_length


def _simulate_length(px, py, yaw, gx, gy, radius, side, ds=1e-3):
    """Drive the described path numerically: straight while the goal is inside the circle,
    turn until the goal is dead ahead, then straight; return the distance driven."""
    length = 0.0
    while goal_is_inside_turn(px, py, yaw, gx, gy, radius, side):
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
    for side in (1.0, -1.0):
        exact = turn_then_straight_length(px, py, yaw, gx, gy, radius, side)
        driven = _simulate_length(px, py, yaw, gx, gy, radius, side)
        assert exact == pytest.approx(driven, abs=0.05), (side, exact, driven)


def test_goal_straight_ahead_costs_its_distance() -> None:
    assert turn_then_straight_length(0, 0, 0, 7, 0, 2.0, 1.0) == pytest.approx(7.0)
    assert turn_then_straight_length(0, 0, 0, 7, 0, 2.0, -1.0) == pytest.approx(7.0)


def test_tight_left_loop_beats_a_wide_right_turn_that_holds_the_goal() -> None:
    """Goal 5 m to the right: inside a 9 m right circle, outside a 2.4 m left one."""
    assert goal_is_inside_turn(0, 0, 0, 0, -5, 9.0, -1.0)
    assert shorter_turn_side(0, 0, 0, 0, -5, radius_left=2.4, radius_right=9.0) == 1.0
    # symmetric radii: the goal's own side
    assert shorter_turn_side(0, 0, 0, 3, -5, radius_left=2.0, radius_right=2.0) == -1.0


def test_dead_behind_ties_go_left() -> None:
    assert shorter_turn_side(0, 0, 0, -6, 0, 2.0, 2.0, prefer_left_by=0.5) == 1.0


def test_turn_miss_distance_is_how_close_the_limit_turn_passes() -> None:
    from control.pursuit import turn_miss_distance

    # right turn (side -1) of radius 10 from the origin heading +x: centre (0, -10)
    r = 10.0
    # a goal on the circle is hit exactly; one 0.3 m inside or outside is missed by 0.3
    ang = 0.4
    on = (r * math.sin(ang), -r + r * math.cos(ang))
    assert turn_miss_distance(0, 0, 0, *on, r, -1.0) == pytest.approx(0.0, abs=1e-12)
    inside = (on[0] * (r - 0.3) / r, -r + (on[1] + r) * (r - 0.3) / r)
    assert turn_miss_distance(0, 0, 0, *inside, r, -1.0) == pytest.approx(0.3, abs=1e-9)
    # a sampled check: the closest point of the circle is that far from the goal
    gx, gy = 3.0, -0.7
    th = np.linspace(0, 2 * math.pi, 20001)
    circle = np.column_stack([r * np.sin(th), -r + r * np.cos(th)])
    best = np.min(np.hypot(circle[:, 0] - gx, circle[:, 1] - gy))
    assert turn_miss_distance(0, 0, 0, gx, gy, r, -1.0) == pytest.approx(best, abs=2e-5)


def _controller_with(obstacles, use_cbf: bool = True):  # type: ignore[no-untyped-def]
    from control.config import ControllerConfig
    from control.controller import SkiStuntController
    from control.params import TruckParams
    from twin.interface import Obstacle

    obs = tuple(Obstacle(x=x, y=y, radius=r, buffer=b) for x, y, r, b in obstacles)
    return SkiStuntController(TruckParams(), ControllerConfig(use_cbf=use_cbf), obs)


def test_line_pursuit_point_is_moved_past_an_obstacle_on_the_line() -> None:
    """A pursuit point inside an obstacle's chord of the line goes to the chord's far end
    (the chord of radius rho at perpendicular offset d: +-sqrt(rho^2 - d^2) about the foot)."""
    ctl = _controller_with([(10.0, 0.0, 2.0, 0.5), (10.0, 5.0, 1.0, 0.0)])
    assert ctl._past_obstacles(0.0, 0.0, 1.0, 0.0, 9.0) == pytest.approx(12.5)
    assert ctl._past_obstacles(0.0, 0.0, 1.0, 0.0, 5.0) == 5.0  # before the chord
    assert ctl._past_obstacles(0.0, 0.0, 1.0, 0.0, 13.0) == 13.0  # past it
    # an obstacle 2.4 m off the line with rho = 2.5 cuts a chord of half length 0.7
    off = _controller_with([(10.0, 2.4, 2.0, 0.5)])
    assert off._past_obstacles(0.0, 0.0, 1.0, 0.0, 10.5) == pytest.approx(10.7)
    # overlapping chords are passed in turn, along a diagonal line too
    pair = _controller_with([(10.0, 10.0, 2.0, 0.0), (12.5, 12.5, 2.0, 0.0)])
    u = 1.0 / math.sqrt(2.0)
    far = pair._past_obstacles(0.0, 0.0, u, u, 14.5)
    assert far == pytest.approx(math.hypot(12.5, 12.5) + 2.0)
    # without barriers the nominal law knows no obstacles
    bare = _controller_with([(10.0, 0.0, 2.0, 0.5)], use_cbf=False)
    assert bare._past_obstacles(0.0, 0.0, 1.0, 0.0, 9.0) == 9.0
