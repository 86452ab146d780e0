"""Turning where the roll band is the limit: the four-wheel prediction model, slowing for
a turn the band cannot make at speed, and aiming a sharp-turn initiation (session 5)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.config import ControllerConfig
from control.controller import InitiationPlan, Reference, SkiStuntController
from control.mpc import closed_loop_rollout, kinematic_turn_model
from control.params import TruckParams
from control.qp import SOLUTION_STATUSES
from twin.interface import TruckState

G = 9.81


def _state(
    x: float = 0.0, y: float = 0.0, yaw: float = 0.0, speed: float = 3.0, roll: float = 0.0
) -> TruckState:
    return TruckState(
        t=10.0,
        x=x,
        y=y,
        yaw=yaw,
        roll=roll,
        roll_rate=0.0,
        speed=speed,
        steer=0.0,
        yaw_rate=0.0,
        x_dot=speed * math.cos(yaw),
        y_dot=speed * math.sin(yaw),
    )


def _rollout(u_yaw: float, speed: float, roll0: float, steps: int = 150, dt: float = 0.02):
    s0 = np.array([0.0, 0.0, speed, 0.0, roll0, 0.0])
    u = np.tile([0.0, u_yaw], (steps, 1))
    return closed_loop_rollout(s0, u, np.zeros((steps, 2)), kinematic_turn_model(G), dt)


@pytest.mark.parametrize("u_yaw", [-1.2, -0.3, 0.4, 1.5])
def test_four_wheel_prediction_turns_at_the_planned_yaw_rate(u_yaw: float) -> None:
    """Started settled (roll = roll_e of the plan), the prediction is the kinematic turn:
    lateral acceleration v u_yaw, so the velocity turns at u_yaw and the speed is kept."""
    v, dt = 3.0, 0.02
    ro = _rollout(u_yaw, v, math.atan(-v * u_yaw / G), steps=15)  # the longest horizon
    heading = np.unwrap(np.arctan2(ro.s[:, 3], ro.s[:, 2]))
    rate = np.diff(heading) / dt
    assert np.allclose(rate, u_yaw, rtol=3e-3, atol=1e-4)
    # the explicit velocity step grows |v| by sqrt(1 + (u dt)^2) a step: < 1 % over H = 15
    assert np.allclose(np.hypot(ro.s[:, 2], ro.s[:, 3]), v, rtol=1e-2)


def _lateral(ro) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Acceleration normal to the velocity (left > 0) at each step [m/s^2]."""
    vel = ro.s[:-1, 2:4]
    c, s = (vel / np.hypot(vel[:, 0], vel[:, 1])[:, None]).T
    return -s * ro.accel[:, 0] + c * ro.accel[:, 1]


def test_four_wheel_prediction_of_a_step_in_the_plan_settles_fast_without_a_dip() -> None:
    """From straight driving (roll = 0) to u_yaw = 1: the lateral acceleration settles to
    v u_yaw within 0.3 s, and the non-minimum-phase dip of a truck on two wheels (which four
    wheels do not have) stays below a millimetre of sideways motion the wrong way."""
    v, u_yaw, dt = 3.0, 1.0, 0.02
    ro = _rollout(u_yaw, v, 0.0, steps=50)
    lat = _lateral(ro)
    settled = np.arange(len(lat)) * dt >= 0.3
    assert np.allclose(lat[settled], v * u_yaw, rtol=0.03)
    assert ro.s[:, 1].min() > -1e-3


def _balancing(cfg: ControllerConfig | None = None) -> SkiStuntController:
    ctl = SkiStuntController(TruckParams(), cfg or ControllerConfig(use_gp=False))
    ctl.reset(_state())
    assert ctl.phase == "balance"
    return ctl


def _line(speed: float, x0: float = 0.0) -> Reference:
    """The line y = 0 driven toward +x at ``speed``; its point at t = 10 s is x0 + 10 speed."""
    return Reference(kind="line", speed=speed, origin=(x0, 0.0), velocity=(speed, 0.0))


def test_speed_is_capped_where_the_arc_to_the_line_needs_more_than_the_band() -> None:
    """Truck 4 m left of the line, heading along it: the pursuit point lies L = lookahead_s
    x the line's speed ahead on the line, at bearing alpha = -atan(4 / L); the arc through it,
    kappa = 2 sin|alpha| / sqrt(L^2 + 16), needs v^2 kappa of lateral acceleration, and the
    right side of the band gives g tan(roll_max). The cap is sqrt(a / kappa)."""
    cfg = ControllerConfig(use_gp=False, roll_max=math.radians(3.5), roll_min=math.radians(-12))
    ctl = _balancing(cfg)
    ref = _line(3.9)
    big_l = cfg.lookahead_s * ref.speed
    kappa = 2.0 * math.sin(math.atan2(4.0, big_l)) / math.hypot(big_l, 4.0)
    expected = math.sqrt(G * math.tan(cfg.roll_max) / kappa)
    assert expected < ref.speed
    assert ctl._turn_speed_cap(_state(y=4.0, speed=3.9), ref) == pytest.approx(expected, rel=1e-9)
    # mirrored, the arc is a left one, within the wider left side: a higher cap
    assert ctl._turn_speed_cap(_state(y=-4.0, speed=3.9), ref) == pytest.approx(
        math.sqrt(G * math.tan(-cfg.roll_min) / kappa), rel=1e-9
    )
    # never below turn_speed_min (a slow line: L = 2 m, 1 m off it)
    assert ctl._turn_speed_cap(_state(y=1.0, speed=1.0), _line(1.0)) == cfg.turn_speed_min
    # no cap for the point behind (a U-turn), for a goal, or with it off
    assert ctl._turn_speed_cap(_state(y=4.0, yaw=math.pi, speed=3.9), ref) == math.inf
    goal = Reference(kind="goal", speed=3.9, goal=(3.0, -5.0))
    assert ctl._turn_speed_cap(_state(speed=3.9), goal) == math.inf
    off = _balancing(ControllerConfig(use_gp=False, slow_for_turns=False))
    assert off._turn_speed_cap(_state(y=4.0, speed=3.9), ref) == math.inf


def test_the_speed_command_brakes_toward_the_cap_within_its_rate_limit() -> None:
    cfg = ControllerConfig(use_gp=False, roll_max=math.radians(3.5), roll_min=math.radians(-12))
    ctl = _balancing(cfg)
    ref = _line(3.9, x0=-39.0)  # the line's point is abreast of the truck at t = 10 s
    state = _state(y=4.0, speed=3.9)
    cap = ctl._turn_speed_cap(state, ref)
    assert cap < 3.9
    cmds = [ctl._speed_command(state, ref) for _ in range(200)]
    steps = np.diff([3.9, *cmds])
    assert np.all(steps <= 1e-12) and np.all(steps >= -cfg.speed_cmd_rate_max * cfg.dt - 1e-12)
    assert cmds[-1] == pytest.approx(cap)
    # on the line and along it no turn is needed: the line's speed
    assert _balancing(cfg)._speed_command(_state(speed=3.9), ref) == pytest.approx(3.9)


def test_a_line_cap_uses_the_lines_own_look_ahead() -> None:
    """The pursuit point for the cap lies lookahead_s x the line loop's speed ahead (here,
    before any speed command, the line's), so it does not move as the truck slows (the cap
    would otherwise chase itself down)."""
    ctl = _balancing(ControllerConfig(use_gp=False, roll_max=math.radians(3.5)))
    line = _line(2.8, x0=0.0)
    caps = [ctl._turn_speed_cap(_state(y=3.0, yaw=math.radians(40.0), speed=v), line)
            for v in (4.0, 3.0, 2.0)]  # fmt: skip
    assert caps[0] == caps[1] == caps[2] < 2.8


def test_a_slowed_truck_keeps_the_lines_look_ahead_distance() -> None:
    """Slowed for a turn, the pursuit law still looks lookahead_s x the line loop's own
    speed ahead: the point does not fall behind a truck that is turning back to the line
    (at 1.5 m/s a 3 m look-ahead did, and it looped round at the catch-up speed)."""
    ctl = _balancing()
    line = _line(2.5, x0=-25.0)
    pos, yaw, v = np.array([0.0, 1.1]), math.radians(71.0), 1.5
    state = _state(y=1.1, yaw=yaw, speed=v)
    assert ctl._speed_command(state, line) < 2.5  # capped: the loop asked for more
    k_left, k_right = (
        G * math.tan(math.radians(12.0)) / v**2,
        G * math.tan(math.radians(3.5)) / v**2,
    )
    slow = ctl._nominal_yaw_rate(pos, yaw, v, 10.0, line, k_left, k_right)
    assert slow < 0  # still a right turn toward the point ahead, not a left loop


def _four_wheel(pre_turn_deg: float, steer_deg: float = 30.0) -> SkiStuntController:
    ini = InitiationPlan(
        kind="sharp-turn",
        start_s=3.0,
        steer=math.radians(steer_deg),
        pre_turn=math.radians(pre_turn_deg),
    )
    ctl = SkiStuntController(TruckParams(), ControllerConfig(use_gp=False), initiation=ini)
    ctl.reset(_state(roll=-TruckParams().phi_g))
    assert ctl.phase == "four-wheel"
    return ctl


@pytest.mark.parametrize("steer_deg", [30.0, -30.0])
def test_the_pre_turn_turns_away_from_the_steer_side_before_the_initiation(steer_deg) -> None:
    """On the line and along it, the nominal law drives straight until the pre-turn window
    opens (start_s - pre_turn_window_s), then turns away from the initiation's steer side;
    with pre_turn = 0 it keeps straight."""
    line = Reference(kind="line", speed=2.8, origin=(0.0, 0.0), velocity=(2.8, 0.0))
    pos, yaw, v, big = np.zeros(2), 0.0, 2.8, 2.0
    ctl = _four_wheel(130.0, steer_deg)
    assert ctl._nominal_yaw_rate(pos, yaw, v, 0.5, line, big, big) == pytest.approx(0.0)
    u = ctl._nominal_yaw_rate(pos, yaw, v, 1.5, line, big, big)
    assert math.copysign(1.0, u) == -math.copysign(1.0, steer_deg) and abs(u) > 0.5
    # it settles on the line heading minus the pre-turn: no yaw rate there
    aim = -math.copysign(math.radians(130.0), steer_deg)
    assert ctl._nominal_yaw_rate(pos, aim, v, 2.5, line, big, big) == pytest.approx(0.0)
    plain = _four_wheel(0.0, steer_deg)
    assert plain._nominal_yaw_rate(pos, yaw, v, 2.5, line, big, big) == pytest.approx(0.0)


def test_a_plan_made_under_the_four_wheel_band_does_not_make_the_balance_qp_infeasible() -> None:
    """At the handover the last plan's yaw rate may lie far outside the balance band; the
    plan-rate limit is taken about it clipped into the band, so the QP stays solvable."""
    ctl = _balancing()
    ctl._plan[:, 1] = -1.5  # a hard right turn planned on four wheels
    ctl._have_plan = True
    ref = Reference(kind="line", speed=2.8, origin=(0.0, 0.0), velocity=(2.8, 0.0))
    _, diag = ctl.step(_state(speed=3.2), ref)
    assert diag.solver_status in SOLUTION_STATUSES


def test_a_line_point_that_was_ahead_stays_ahead_a_little_past_abeam() -> None:
    """LINE_AHEAD_HYSTERESIS: at 100 deg off the bearing the point counts as behind (a
    U-turn, here to the left) for a truck that had it behind, but a truck that was pursuing
    it keeps turning right toward it."""
    from control.controller import LINE_AHEAD_HYSTERESIS

    line = _line(2.0)
    v = 2.0
    k_left, k_right = (
        G * math.tan(math.radians(12.0)) / v**2,
        G * math.tan(math.radians(3.5)) / v**2,
    )
    ctl = _balancing()
    ctl._line_speed_uncapped = v
    # the truck on the line at x = 0, its point lookahead_s x v ahead: heading 100 deg off it
    yaw = math.radians(100.0)
    assert math.radians(90.0) < yaw < math.radians(90.0) + LINE_AHEAD_HYSTERESIS
    pos = np.array([0.0, 0.0])
    assert ctl._nominal_yaw_rate(pos, yaw, v, 10.0, line, k_left, k_right) > 0  # U-turn left
    ctl._line_point_ahead = True
    assert ctl._nominal_yaw_rate(pos, yaw, v, 10.0, line, k_left, k_right) < 0  # toward it
