"""The sharp-turn approach allows for the lift's spread: an entry whose exit, turned one
spread more or less, has no way to the target is passed over for one whose exits all have,
and entries are ranked by their time averaged over the spread."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from control.initiation import LiftModel, _refined

LIFT = LiftModel(entry_speed=3.0, turn=2.9, forward=-1.0, left=3.4, duration=1.8, exit_speed=3.0)


def _refine_blocked_left_of(bad_yaw: float):  # type: ignore[no-untyped-def]
    """A planner for which every exit heading more than 0.2 rad past ``bad_yaw`` (toward
    larger yaw) heads into an obstacle: no plan. Times grow with |heading|."""

    def refine(x: float, y: float, yaw: float, v: float) -> float:
        return math.inf if yaw > bad_yaw + 0.2 else 5.0 + abs(yaw)

    return refine


def test_spread_passes_over_an_exit_that_turned_more_has_no_way() -> None:
    estimate = np.array([1.0, 2.0, 3.0, math.inf])  # candidate 0 looks best
    base = np.zeros(4)
    exit_yaw = np.array([0.1, -0.5, -0.6, 0.0])
    z = np.zeros(4)
    refine = _refine_blocked_left_of(0.0)
    # without a spread, candidate 0's median exit has a plan, and it is the fastest of the three
    no_spread = _refined(estimate, base, z, z, exit_yaw, LIFT, refine, 2)
    assert int(np.argmin(no_spread)) == 0
    # a lift that turns 0.3 rad more from candidate 0 heads into the obstacle: it is passed over
    spread = _refined(estimate, base, z, z, exit_yaw, replace(LIFT, turn_spread=0.3), refine, 2)
    assert not math.isfinite(spread[0]) and int(np.argmin(spread)) == 1
    assert math.isfinite(spread[1]) and math.isfinite(spread[2])
    assert not math.isfinite(spread[3])  # never a candidate (blocked approach)


def test_spread_ranks_by_the_mean_over_the_lifts_turn() -> None:
    """Candidate 0 is fastest if the lift turns as the median does and slow if it turns one
    spread more (its exit then needs a long turn on the weak side); candidate 1 is a little
    slower at the median and the same either way. With the spread known, 1 is taken."""
    estimate = np.array([1.0, 2.0])
    z = np.zeros(2)
    exit_yaw = np.array([0.0, 2.0])

    def refine(x: float, y: float, yaw: float, v: float) -> float:
        if yaw < 1.0:  # candidate 0's exits
            return 12.0 if yaw > 0.1 else 5.0
        return 6.0

    assert int(np.argmin(_refined(estimate, z, z, z, exit_yaw, LIFT, refine, 2))) == 0
    spread = _refined(estimate, z, z, z, exit_yaw, replace(LIFT, turn_spread=0.3), refine, 2)
    assert int(np.argmin(spread)) == 1
    assert spread[0] == (5.0 + 5.0 + 12.0) / 3.0 and spread[1] == 6.0


def test_spread_falls_back_to_the_median_exits_when_none_passes() -> None:
    estimate = np.array([1.0, 2.0])
    refine = _refine_blocked_left_of(-10.0)  # nothing has a plan ...
    z = np.zeros(2)
    got = _refined(estimate, z, z, z, np.zeros(2), replace(LIFT, turn_spread=0.3), refine, 2)
    np.testing.assert_array_equal(got, estimate)  # ... so the estimates stand

    def only_median(x: float, y: float, yaw: float, v: float) -> float:
        return 4.0 if abs(yaw) < 1e-9 else math.inf  # the median exits have a plan, no spread one

    got = _refined(estimate, z, z, z, np.zeros(2), replace(LIFT, turn_spread=0.3), only_median, 2)
    np.testing.assert_array_equal(got, [4.0, 4.0])


def test_when_every_approach_enters_a_disc_the_least_intruding_is_taken() -> None:
    """An obstacle just ahead that every entry's approach or lift clips: the approach is the
    one that clips it least, not the straight one (which drives into it)."""
    from control.config import ControllerConfig
    from control.initiation import plan_sharp_turn_approach
    from control.params import TruckParams
    from control.planner import Disc
    from control.turns import four_wheel_turns

    p, cfg = TruckParams.paper_nominal(), ControllerConfig()
    four = four_wheel_turns(p, cfg.turns, cfg.steering)
    lift = replace(LIFT, path_forward=(0.0, 1.0, 1.5, 1.0, -1.0), path_left=(0.0, 0.5, 1.5, 2.8, 3.4))
    disc = (Disc(4.0, 0.5, 6.0),)  # 6 m keep-out 4 m ahead: nothing stays out of it

    def to_target(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.hypot(30.0 - x, y) / 3.0

    appr = plan_sharp_turn_approach(0.0, 0.0, 0.0, 0.0, 2.0, 1.0, four, lift, disc, to_target)
    straight = plan_sharp_turn_approach(0.0, 0.0, 0.0, 0.0, 2.0, 1.0, four, lift, disc, None)
    assert math.isfinite(appr.estimate_s) and abs(appr.entry_yaw) > math.radians(5.0)

    def closest(path) -> float:  # type: ignore[no-untyped-def]
        return float(np.min(np.hypot(np.asarray(path.x) - 4.0, np.asarray(path.y) - 0.5)))

    assert closest(appr.path) > closest(straight.path)  # it keeps further from the obstacle
