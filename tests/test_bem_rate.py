"""Eq 21's target rate (``balance.bem_rate_time_constant``): with the BEM target's rate in
e_dot = roll_rate - roll_e_dot the roll law follows a moving target; without it the roll
trails a ramp by kd / kp times its rate (e_dd + kd e_dot + kp e = -kd roll_e_dot)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.balance import Balance, BalanceState
from control.config import ControllerConfig
from control.nominal import roll_drift, roll_gain
from control.params import TruckParams
from control.residual import ZeroResidual
from control.types import RollBand, TruckState

P = TruckParams.paper_nominal()
BAND = RollBand(math.radians(-30.0), math.radians(30.0))
SPEED = 2.5  # [m/s]
RAMP = math.radians(4.0)  # [rad/s] of the target


def ramp_error(time_constant: float, seconds: float = 3.0) -> tuple[float, np.ndarray]:
    """Run the law on its own (nominal) model against a target that ramps at ``RAMP`` from
    -4 deg; return the final roll - target [rad] and the targets the law reported."""
    cfg = ControllerConfig().with_fields("balance", integral=False, bem_rate_time_constant=time_constant)
    balance = Balance(P, cfg, ZeroResidual())
    st = BalanceState()
    dt = cfg.dt
    roll, rate = math.radians(-4.0), 0.0
    err, targets = 0.0, []
    for k in range(round(seconds / dt)):
        target = math.radians(-4.0) + RAMP * k * dt
        u_plan = -P.gravity * math.tan(target) / SPEED  # the plan whose BEM is that target
        obs = TruckState(k * dt, 0.0, 0.0, 0.0, roll, rate, SPEED, 0.0, 0.0, SPEED, 0.0)
        out, st = balance.step(st, obs, "balance", np.array([[0.0, u_plan]] * 5), None, BAND, 0.0, 0.0, lambda u: 0.0)
        targets.append(out.roll_target)
        err = roll - out.roll_target
        roll_dd = roll_drift(P, roll) + roll_gain(P, roll, SPEED) * out.u_yaw
        rate += dt * roll_dd
        roll += dt * rate
    return err, np.array(targets)


def test_without_the_rate_the_roll_trails_a_ramp_by_kd_over_kp() -> None:
    bc = ControllerConfig().balance
    err, targets = ramp_error(0.0)
    assert np.diff(targets) == pytest.approx(RAMP * ControllerConfig().dt, rel=1e-3)  # the target ramps
    assert err == pytest.approx(-bc.kd / bc.kp * RAMP, rel=0.1)


@pytest.mark.parametrize("time_constant", [0.05, 0.1, 0.2])
def test_with_the_rate_the_roll_follows_the_ramp(time_constant: float) -> None:
    lag, _ = ramp_error(0.0)
    err, _ = ramp_error(time_constant)
    assert abs(err) < 0.1 * abs(lag)


def test_a_steady_target_is_held_alike() -> None:
    """The rate is zero for a target that does not move: the law is the same either way."""
    cfg = ControllerConfig().with_fields("balance", integral=False)
    outs = []
    for tc in (0.0, 0.1):
        c = cfg.with_fields("balance", bem_rate_time_constant=tc)
        balance, st = Balance(P, c, ZeroResidual()), BalanceState()
        obs = TruckState(0.0, 0.0, 0.0, 0.0, math.radians(1.0), 0.05, SPEED, 0.0, 0.0, SPEED, 0.0)
        for _ in range(3):
            out, st = balance.step(st, obs, "balance", np.array([[0.0, -0.2]] * 5), None, BAND, 0.0, 0.0, lambda u: 0.0)
        outs.append(out.u_yaw)
    assert outs[0] == pytest.approx(outs[1], abs=1e-12)


def test_the_mpc_predicts_the_roll_the_law_makes() -> None:
    """The safe planner's rollout (control.mpc) and the roll law (control.balance, the default:
    no target rate) on its own nominal model give the same roll under the same plan of yaw
    rates: the MPC plans for the loop the law closes. (With the target rate it does not: the
    option's cost, docs/design.md section 5.)"""
    from control.mpc import RollLoopModel, closed_loop_rollout

    cfg = ControllerConfig().with_fields("balance", integral=False)
    dt, h = cfg.dt, 15
    plan = np.column_stack([np.zeros(h), 0.4 * np.sin(np.arange(h) * 0.3) - 0.1])  # [u_v, u_yaw]
    roll0, rate0 = math.radians(1.0), 0.05
    # the law, closed on the nominal model at a constant speed, one cycle per planned step
    balance, st = Balance(P, cfg, ZeroResidual()), BalanceState()
    roll, rate, law_rolls = roll0, rate0, []
    for k in range(h):
        obs = TruckState(k * dt, 0.0, 0.0, 0.0, roll, rate, SPEED, 0.0, 0.0, SPEED, 0.0)
        out, st = balance.step(st, obs, "balance", plan[k:], None, BAND, 0.0, 0.0, lambda u: 0.0)
        rate += dt * (roll_drift(P, roll) + roll_gain(P, roll, SPEED) * out.u_yaw)
        roll += dt * rate
        law_rolls.append(roll)
    # the MPC's prediction from the same start: a straight run at SPEED, no offsets
    k_steer = P.mass * P.l_g / P.roll_inertia
    model = RollLoopModel(kp=cfg.balance.kp, kd=cfg.balance.kd, k_gravity=P.gravity * k_steer,
                          k_steer=k_steer, gravity=P.gravity)  # fmt: skip
    s0 = np.array([0.0, 0.0, SPEED, 0.0, roll0, rate0])
    predicted = closed_loop_rollout(s0, plan, np.zeros((h, 2)), model, dt).s[1:, 4]
    # the rollout's speed drifts by its lateral acceleration's second-order terms (~1e-4)
    np.testing.assert_allclose(predicted, law_rolls, atol=2e-4)
