"""The GP's steer-rate dependence as a change of the roll law's input gain
(``learning.gp_steer_rate = "input_gain"``, ``control.balance``): the yaw rate the law chooses
makes the roll acceleration it wants under the model *with* the steer rate that yaw rate's
command will make through the servo, and without a learnt rate slope it is the quasi-steady
law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.balance import Balance, BalanceState
from control.config import ControllerConfig
from control.nominal import roll_drift, roll_gain
from control.params import TruckParams
from control.residual import ResidualPrediction, ResidualQuery
from control.types import RollBand, TruckState

P = TruckParams.paper_nominal()
BAND = RollBand(math.radians(-12.0), math.radians(6.0))


class RateResidual:
    """mu_roll = offset + slope * steer_rate + steer_slope * steer."""

    name = "rate"

    def __init__(self, offset: float, slope: float, steer_slope: float = 0.0) -> None:
        self.offset, self.slope, self.steer_slope = offset, slope, steer_slope

    def _roll(self, q: ResidualQuery) -> np.ndarray:
        return self.offset + self.slope * q.steer_rate + self.steer_slope * q.steer

    def predict(self, query: ResidualQuery, *, variance: bool = True, roll_gradient: bool = True) -> ResidualPrediction:
        n = len(query)
        mean = np.zeros((n, 3))
        mean[:, 2] = self._roll(query)
        return ResidualPrediction(mean, np.zeros((n, 3)), np.zeros((n, 3)))

    def predict_roll(self, query: ResidualQuery) -> tuple[np.ndarray, np.ndarray]:
        return self._roll(query), np.zeros(len(query))

    def predict_along(self, query: ResidualQuery) -> ResidualPrediction:
        return self.predict(query)


def _cfg(mode: str, tau: float = 0.02) -> ControllerConfig:
    cfg = ControllerConfig().with_fields("learning", gp_steer_rate=mode).with_fields("balance", integral=False)
    return cfg.with_fields("steering", servo_time_constant=tau)


def _law(cfg: ControllerConfig, residual: RateResidual, obs: TruckState, steer_prev: float) -> tuple[float, float]:
    """(u_yaw, roll target) of one balance cycle."""

    def steer_of(u: float) -> float:
        v = max(obs.speed, cfg.steering.min_speed)
        return math.atan(u * P.wheelbase * math.cos(obs.roll + P.phi_g) / v)

    plan = np.array([[0.0, -0.3]] * 5)
    mu_state = float(residual.predict_roll(ResidualQuery.single(
        obs.x_dot, obs.y_dot, obs.roll, obs.roll_rate, obs.steer, obs.speed, 0.0))[0][0])  # fmt: skip
    out, _ = Balance(P, cfg, residual).step(
        BalanceState(), obs, "balance", plan, None, BAND, obs.steer, mu_state, steer_of, steer_prev
    )
    return out.u_yaw, out.roll_target


@pytest.mark.parametrize("tau", [0.0, 0.02, 0.05])
def test_the_law_makes_its_roll_acceleration_with_the_rate_its_command_makes(tau: float) -> None:
    cfg = _cfg("input_gain", tau)
    residual = RateResidual(offset=0.3, slope=2.5)
    obs = TruckState(0.0, 0.0, 0.0, 0.0, math.radians(2.0), 0.1, 2.5, 0.04, -0.2, 2.5, 0.0)
    steer_prev = 0.03
    u, roll_e = _law(cfg, residual, obs, steer_prev)
    bc = cfg.balance
    wanted = -bc.kp * (obs.roll - roll_e) - bc.kd * obs.roll_rate
    # the model the law inverted: the servo moves beta of the set-point change in a period
    v = max(obs.speed, cfg.steering.min_speed)
    steer = math.atan(u * P.wheelbase * math.cos(obs.roll + P.phi_g) / v)
    beta = 1.0 - math.exp(-cfg.dt / tau) if tau > 0 else 1.0
    rate = beta * (steer - steer_prev) / cfg.dt
    mu = float(residual.predict_roll(ResidualQuery.single(0.0, 0.0, obs.roll, 0.0, obs.steer, obs.speed, rate))[0][0])
    made = roll_drift(P, obs.roll) + roll_gain(P, obs.roll, v) * u + mu
    assert made == pytest.approx(wanted, abs=2e-3 * max(1.0, abs(wanted)))
    # the quasi-steady law asks for a different yaw rate: the term is not negligible here
    u_zero, _ = _law(_cfg("zero", tau), residual, obs, steer_prev)
    assert abs(u_zero - u) > 1e-2


def test_without_a_learnt_rate_slope_it_is_the_quasi_steady_law() -> None:
    residual = RateResidual(offset=0.3, slope=0.0, steer_slope=0.5)
    obs = TruckState(0.0, 0.0, 0.0, 0.0, math.radians(-4.0), -0.2, 2.0, -0.02, 0.3, 2.0, 0.0)
    u_gain, _ = _law(_cfg("input_gain"), residual, obs, obs.steer)
    u_zero, _ = _law(_cfg("zero"), residual, obs, obs.steer)
    assert u_gain == pytest.approx(u_zero, abs=1e-9)


def test_the_roll_filter_gets_the_law_s_own_model_with_the_integral() -> None:
    """The roll term handed to the roll filter is the one the law used: the GP's plus the
    roll integral's estimate (a filter on the nominal model alone would hold the roll short
    of a target at the band's edge by that estimate / (p1 p2))."""
    cfg = ControllerConfig()
    residual = RateResidual(offset=0.3, slope=0.0)
    obs = TruckState(0.0, 0.0, 0.0, 0.0, math.radians(2.0), 0.0, 2.5, 0.04, -0.2, 2.5, 0.0)
    plan = np.array([[0.0, -0.3]] * 5)
    steer_of = lambda u: math.atan(u * P.wheelbase * math.cos(obs.roll + P.phi_g) / obs.speed)  # noqa: E731
    held = BalanceState(roll_err_int=0.05)
    out, st = Balance(P, cfg, residual).step(held, obs, "balance", plan, None, BAND, obs.steer, 0.3, steer_of)
    assert out.roll_mu == pytest.approx(0.3 + cfg.balance.roll_ki * st.roll_err_int)
    assert st.roll_err_int != 0.0
    # and the law's input makes, on that model, the roll acceleration the law asks for
    bc = cfg.balance
    wanted = -bc.kp * (obs.roll - out.roll_target) - bc.kd * obs.roll_rate
    v = max(obs.speed, cfg.steering.min_speed)
    made = roll_drift(P, obs.roll) + out.roll_mu + roll_gain(P, obs.roll, v) * out.u_yaw
    assert made == pytest.approx(wanted, rel=1e-9, abs=1e-9)
    # without the integral terms it is the GP's alone
    off = cfg.with_fields("balance", integral=False)
    out0, _ = Balance(P, off, residual).step(BalanceState(), obs, "balance", plan, None, BAND, obs.steer, 0.3, steer_of)
    assert out0.roll_mu == pytest.approx(0.3)
