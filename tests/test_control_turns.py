"""The four-wheel prediction model of the MPC, and a plan made under the four-wheel band
meeting the balance band at the handover."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from control.config import ControllerConfig
from control.controller import SkiStuntController
from control.mpc import closed_loop_rollout, kinematic_turn_model
from control.params import TruckParams
from control.qp import SOLUTION_STATUSES
from control.types import Reference, TruckState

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


def test_a_plan_made_under_the_four_wheel_band_does_not_make_the_balance_qp_infeasible() -> None:
    """At the handover the last plan's yaw rate may lie far outside the balance band; the
    plan-rate limit is taken about it clipped into the band, so the QP stays solvable."""
    ctl = SkiStuntController(TruckParams(), ControllerConfig().with_fields("learning", use_gp=False))
    st = ctl.reset(_state())
    assert ctl.phase == "balance"
    plan = np.zeros((ctl.cfg.horizon, 2))
    plan[:, 1] = -1.5  # a hard right turn planned on four wheels
    ctl.state = replace(st, safe_planner=replace(st.safe_planner, plan=plan, have_plan=True))
    ref = Reference(kind="line", speed=2.8, origin=(0.0, 0.0), velocity=(2.8, 0.0))
    _, diag = ctl.step(_state(speed=3.2), ref)
    assert diag.solver_status in SOLUTION_STATUSES
