"""The guidance planner (control.planner) and the turn set it plans in (control.turns):
plans stay inside the turn set and out of the obstacles, reach their target, slow down for
a turn the band cannot make at speed, and are the same for the same inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.config import ControllerConfig, PlannerConfig, SafetyConfig
from control.params import TruckParams
from control.planner import Disc, LatticePlanner, PlanStart, PlanTarget, turn_then_straight_lengths
from control.turns import four_wheel_turns, two_wheel_turns, usable_roll_band
from control.types import RollBand

P = TruckParams.paper_nominal()
CFG = ControllerConfig()
BAND = RollBand(math.radians(-10.0), math.radians(10.0))
TWIN_BAND = RollBand(math.radians(-12.0), math.radians(3.5))


def _turns(band: RollBand = BAND):  # type: ignore[no-untyped-def]
    m = CFG.planner.roll_margin
    return two_wheel_turns(P, RollBand(band.lo + m, band.hi - m), CFG.turns, CFG.steering)


def _plan(start: PlanStart, target: PlanTarget, discs=(), band: RollBand = BAND, v_max: float = 3.3):  # type: ignore[no-untyped-def]
    pl = LatticePlanner(_turns(band), CFG.planner, v_max)
    return pl, pl.plan(0.0, start, target, tuple(discs))


CASES = [
    (PlanStart(0, 0, 0, 3.3), PlanTarget(20, 0, 0.5), ()),
    (PlanStart(0, 0, 0, 3.3), PlanTarget(20, 0, 0.5), (Disc(10, 0.3, 3.0),)),
    (PlanStart(0, 0, math.pi, 3.3), PlanTarget(-14, -1.8, 0.5), (Disc(-7.8, -2.1, 2.7),)),
    (PlanStart(0, 0, 0, 3.3), PlanTarget(20, 0, 0.5), (Disc(8, 0.5, 2.5), Disc(14, -1, 2.5))),
    (PlanStart(0, 0, 0, 3.0), PlanTarget(-5, 4, 0.5), ()),
]


@pytest.mark.parametrize("case", range(len(CASES)))
def test_plans_reach_the_target_outside_the_discs_within_the_turn_set(case: int) -> None:
    start, target, discs = CASES[case]
    pl, path = _plan(start, target, discs)
    a = path.arrays
    assert path.reached
    assert math.hypot(a["x"][-1] - target.x, a["y"][-1] - target.y) <= target.tolerance
    for d in discs:
        assert np.min(np.hypot(a["x"] - d.x, a["y"] - d.y)) >= d.r - 1e-6
    t = pl.turns
    kl = np.minimum(t.a_left / a["v"] ** 2, t.kappa_cap_left)
    kr = np.minimum(t.a_right / a["v"] ** 2, t.kappa_cap_right)
    # (resampled to equal time steps: kappa and v interpolate apart, 1e-3 at a corner)
    assert np.all(a["kappa"] <= kl * (1 + 1e-3)) and np.all(-a["kappa"] <= kr * (1 + 1e-3))
    assert np.all(a["v"] >= t.v_min - 1e-9)
    # the path's own geometry: consecutive samples are as far apart as its speed says
    step = np.hypot(np.diff(a["x"]), np.diff(a["y"]))
    assert np.allclose(step, 0.5 * (a["v"][1:] + a["v"][:-1]) * path.dt, rtol=0.05, atol=0.02)


def test_the_same_inputs_give_the_same_plan() -> None:
    start, target, discs = CASES[3]
    _, a = _plan(start, target, discs)
    _, b = _plan(start, target, discs)
    assert a.x == b.x and a.y == b.y and a.v == b.v and a.cost == b.cost


def test_a_goal_just_right_of_a_fast_truck_is_reached_by_slowing_down() -> None:
    """As in the issue's example: the goal 2 m right of the path, 4 m ahead: at 3.3 m/s the
    plan's right turn is a 9 m circle that holds the goal; braking shrinks it as 1 / v^2."""
    start = PlanStart(0.0, 0.0, 0.0, 3.3)
    _, path = _plan(start, PlanTarget(4.0, -2.0, 0.5))
    assert path.reached
    assert min(path.v) < 3.3 - 0.5
    assert path.duration < 12.0  # no loop round the other side


def test_heuristic_never_exceeds_the_time_of_a_found_plan() -> None:
    for start, target, discs in CASES:
        pl, path = _plan(start, target, discs)
        h = pl.estimate_time(np.array([start.x]), np.array([start.y]), np.array([start.yaw]),
                             np.array([start.speed]), target, tuple(discs))[0]  # fmt: skip
        assert h <= path.cost * 1.1


def test_asymmetric_band_makes_the_strong_side_cheaper() -> None:
    """Next to a training wheel, right turns are weak: a goal behind the truck is reached
    by the left loop."""
    _, path = _plan(PlanStart(0, 0, 0, 2.5), PlanTarget(-3.0, -2.0, 0.5), band=TWIN_BAND)
    heading = np.unwrap(np.array(path.yaw))
    assert heading.max() > math.pi / 2  # it turned left, round the back


def test_turn_set_is_the_bem_of_the_band_and_the_gp_only_narrows_it() -> None:
    t = two_wheel_turns(P, TWIN_BAND, CFG.turns, CFG.steering)
    assert t.a_left == pytest.approx(P.gravity * math.tan(math.radians(12.0)))
    assert t.a_right == pytest.approx(P.gravity * math.tan(math.radians(3.5)))
    # radius v^2 / a: braking from 3.3 to 1.5 m/s shrinks the right turn ~5x
    assert t.turn_radius(3.3, left=False) / t.turn_radius(1.5, left=False) == pytest.approx((3.3 / 1.5) ** 2)
    # a learned residual that says the truck turns more is not believed; one that says less is
    k2 = P.mass * P.l_g / P.roll_inertia
    more = two_wheel_turns(P, TWIN_BAND, CFG.turns, CFG.steering, (-1.0, 1.0))
    assert more.a_left == pytest.approx(t.a_left) and more.a_right == pytest.approx(t.a_right)
    less = two_wheel_turns(P, TWIN_BAND, CFG.turns, CFG.steering, (0.5, -0.5))
    assert less.a_left == pytest.approx(t.a_left - 0.5 / (k2 * math.cos(TWIN_BAND.lo)))
    assert less.a_right < t.a_right
    four = four_wheel_turns(P, CFG.turns, CFG.steering)
    assert four.a_left == pytest.approx(CFG.turns.four_wheel_lateral_fraction * P.gravity * math.tan(P.phi_g))


def test_learnt_drift_narrows_the_turn_set_on_the_side_it_pushes_out_of() -> None:
    """The path turns with v u + a_n: a drift out of a turn (a_n < 0 in a left one, > 0 in a
    right one) takes its size off that side's limit; a drift into a turn is not believed
    past the nominal set, and no drift leaves less than a tenth of a side."""
    t = two_wheel_turns(P, BAND, CFG.turns, CFG.steering)
    out = two_wheel_turns(P, BAND, CFG.turns, CFG.steering, (0.0, 0.0), (-0.3, 0.2))
    assert out.a_left == pytest.approx(t.a_left - 0.3) and out.a_right == pytest.approx(t.a_right - 0.2)
    into = two_wheel_turns(P, BAND, CFG.turns, CFG.steering, (0.0, 0.0), (0.3, -0.2))
    assert into.a_left == pytest.approx(t.a_left) and into.a_right == pytest.approx(t.a_right)
    huge = two_wheel_turns(P, BAND, CFG.turns, CFG.steering, (0.0, 0.0), (-50.0, 50.0))
    assert huge.a_left == pytest.approx(0.1 * t.a_left) and huge.a_right == pytest.approx(0.1 * t.a_right)
    # with the roll residual the two add: a truck that leans less and drifts out turns least
    k2 = P.mass * P.l_g / P.roll_inertia
    both = two_wheel_turns(P, BAND, CFG.turns, CFG.steering, (0.5, 0.0), (-0.3, 0.0))
    assert both.a_left == pytest.approx(t.a_left - 0.5 / (k2 * math.cos(BAND.lo)) - 0.3)


def test_usable_band_is_the_scenarios_inside_the_plants_stops() -> None:
    safety = SafetyConfig()
    stop = RollBand(-P.phi_g, math.radians(5.0))
    band = usable_roll_band(safety, stop)
    assert band.hi == pytest.approx(math.radians(5.0) - safety.stop_clearance)
    assert band.lo == pytest.approx(safety.roll_min)
    assert usable_roll_band(safety, None) == RollBand(safety.roll_min, safety.roll_max)
    with pytest.raises(ValueError, match="nothing of safety"):
        usable_roll_band(safety, RollBand(-P.phi_g, math.radians(-11.0)))


def test_turn_then_straight_is_vectorised_over_nodes_and_sides() -> None:
    rng = np.random.default_rng(0)
    x, y, yaw = rng.uniform(-5, 5, 8), rng.uniform(-5, 5, 8), rng.uniform(-3, 3, 8)
    r = rng.uniform(1, 5, 8)
    side = np.where(rng.uniform(size=8) > 0.5, 1.0, -1.0)
    batch = turn_then_straight_lengths(x, y, yaw, 3.0, 4.0, r, side)[0]
    one = [turn_then_straight_lengths(x[i:i + 1], y[i:i + 1], yaw[i:i + 1], 3.0, 4.0, r[i:i + 1], float(side[i]))[0][0]
           for i in range(8)]  # fmt: skip
    assert np.allclose(batch, one)


def test_a_start_inside_a_disc_still_plans_out_of_it() -> None:
    """Tracking error or a grown margin can put the truck inside a plan's keep-out disc: the
    plan still leads out (the disc only stops it going deeper)."""
    _, path = _plan(PlanStart(8.0, 2.5, 0.0, 2.5), PlanTarget(25, 0, 0.5), (Disc(10, 0, 3.0),))
    assert path.n > 2 and path.reached


def test_planner_config_budget_is_respected() -> None:
    cfg = PlannerConfig(max_expansions=12)
    pl = LatticePlanner(_turns(), cfg, 3.3)
    start, target, discs = CASES[3]
    path = pl.plan(0.0, start, target, discs)
    assert path.expansions <= 12 + 12  # one batch past the budget at most


def test_speed_up_time_matches_driving_it() -> None:
    """``speed_up_time`` against integrating v' = a (up to v_top) over the distance."""
    from control.planner import speed_up_time

    for length, v0, top in ((2.0, 1.5, 3.3), (30.0, 1.5, 3.3), (10.0, 3.3, 3.3), (5.0, 4.0, 3.3)):
        dt, s, v, t = 1e-4, 0.0, v0, 0.0
        while s < length:
            v = min(v + 1.5 * dt, max(top, v0))
            s += v * dt
            t += dt
        got = float(speed_up_time(np.array([length]), np.array([v0]), top, 1.5)[0])
        assert got == pytest.approx(t, abs=2e-3)


def test_plan_speeds_change_within_the_braking_and_acceleration_limits() -> None:
    for start, target, discs in CASES:
        _, path = _plan(start, target, discs, band=TWIN_BAND)
        dv = np.diff(np.array(path.v)) / path.dt
        assert dv.max() <= CFG.turns.accel_max * 1.05 + 1e-6
        assert dv.min() >= -CFG.turns.brake_max * 1.05 - 1e-6


def test_a_fast_truck_brakes_into_a_turn_on_its_weak_side() -> None:
    """A goal 34 deg to the right of a truck at 3.3 m/s next to a training wheel: the right
    circle at that speed (v^2 / a_right, ~21 m) holds the goal, the left way is a 320 deg
    loop. The plan brakes, turns right, and is faster than the best path at constant speed."""
    start, target = PlanStart(0.0, 0.0, 0.0, 3.3), PlanTarget(12.0, -8.0, 0.5)
    pl, path = _plan(start, target, band=TWIN_BAND)
    assert path.reached
    assert min(path.v) < 2.0
    heading = np.unwrap(np.array(path.yaw))
    assert heading.max() < 0.2  # no left loop
    t = pl.turns
    a = lambda z: np.array([z])  # noqa: E731
    constant = min(
        float(turn_then_straight_lengths(a(0.0), a(0.0), a(0.0), target.x, target.y,
                                         a(max(3.3**2 / acc, 1.0 / cap)), side)[0][0]) / 3.3
        for side, acc, cap in ((1.0, t.a_left, t.kappa_cap_left), (-1.0, t.a_right, t.kappa_cap_right))
    )  # fmt: skip
    assert path.duration < constant
