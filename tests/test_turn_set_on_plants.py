"""The turn set (control.turns) against the plants: a steady turn at its bound holds the roll
at the band's edge, on the analytic plant and on the MuJoCo twin; inside the band, the
yaw-rate integral on the BEM target makes the twin turn at the planned rate.

The turn is driven through the controller's own balance layers (BEM, roll law, roll filter,
steering) with a constant certified plan: what guidance asks when it plans with the turn set.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.balance import Balance, BalanceState
from control.config import ControllerConfig
from control.params import TruckParams
from control.residual import ZeroResidual
from control.roll_filter import filter_yaw_rate, roll_barrier_gains
from control.steering import SteeringState, steer_command
from control.turns import two_wheel_turns, usable_roll_band
from control.types import Command
from twin.interface import StartPose

pytestmark = pytest.mark.slow


def _plant(name: str):  # type: ignore[no-untyped-def]
    if name == "analytic":
        from twin.analytic import AnalyticPlant, AnalyticPlantConfig

        return AnalyticPlant(AnalyticPlantConfig(unmodeled=False)), TruckParams.paper_nominal()
    from twin.mujoco_twin import TruckTwin, TwinConfig

    return TruckTwin(TwinConfig(randomize=False)), TruckParams.paper_table1()


def steady_turn(plant_name: str, speed: float, u_yaw: float, cfg: ControllerConfig, seconds: float = 12.0):  # type: ignore[no-untyped-def]
    """Balance at ``speed`` [m/s] with the planned yaw rate held at ``u_yaw`` [rad/s]; returns
    (band, times, true roll, observed roll, yaw rate) over the run."""
    plant, p = _plant(plant_name)
    obs = plant.reset(StartPose(speed=speed, mode="two-wheel"), seed=0)
    band = usable_roll_band(cfg.safety, plant.roll_limits())
    balance = Balance(p, cfg, ZeroResidual())
    gains = roll_barrier_gains(cfg)
    bs, ss = BalanceState(), SteeringState(obs.steer, obs.steer)
    plan = np.tile([0.0, u_yaw], (cfg.horizon, 1))
    t, roll, roll_obs, rate = [], [], [], []
    for k in range(round(seconds / cfg.dt)):
        planned = steer_command(p, cfg, ss, obs, u_yaw, rate_limited=False).steer

        def steer_of(u: float, ss: SteeringState = ss, obs=obs) -> float:  # type: ignore[no-untyped-def]
            return steer_command(p, cfg, ss, obs, u).steer

        b, bs = balance.step(bs, obs, "balance", plan, u_yaw if k else None, band, planned, 0.0, steer_of)
        f = filter_yaw_rate(p, cfg, gains, obs, b.u_yaw, 0.0, band.hi)
        steer = steer_command(p, cfg, ss, obs, f.u_yaw)
        ss = SteeringState(steer.steer, obs.steer)
        plant.apply(Command(speed, steer.steer))
        obs = plant.advance(cfg.dt)
        true = plant.true_state()
        t.append(true.t)
        roll.append(true.roll)
        roll_obs.append(obs.roll)
        rate.append(true.yaw_rate)
        assert not plant.flags().rolled_over
    return band, np.array(t), np.array(roll), np.array(roll_obs), np.array(rate)


@pytest.mark.parametrize("plant_name", ["analytic", "twin"])
@pytest.mark.parametrize("side", ["left", "right"])
def test_a_steady_turn_at_the_bound_holds_the_roll_at_the_bands_edge(plant_name: str, side: str) -> None:
    """At the turn set's tightest curvature each way (at 2.5 m/s) the observed roll settles
    at that side's edge of the band (within 0.6 deg) and the true roll never passes the
    upper edge by more than the stop clearance (the training wheel is not touched)."""
    cfg = ControllerConfig()
    plant, p = _plant(plant_name)
    band = usable_roll_band(cfg.safety, plant.roll_limits())
    turns = two_wheel_turns(p, band, cfg.turns, cfg.steering)
    v = 2.5
    kl, kr = turns.kappa_limits(v)
    u_yaw = v * kl if side == "left" else -v * kr
    band, t, roll, roll_obs, _ = steady_turn(plant_name, v, u_yaw, cfg)
    late = t > 6.0
    edge = band.lo if side == "left" else band.hi
    assert abs(float(np.median(roll_obs[late])) - edge) < math.radians(0.6)
    assert roll.max() < band.hi + cfg.safety.stop_clearance


def test_the_yaw_rate_integral_makes_the_twin_turn_at_the_planned_rate() -> None:
    """Inside the band, at 1.5 m/s: with the nominal BEM alone the twin turns at another rate
    than planned (its tyres turn a leaning truck, which the BEM's map leaves out: ~1-2 % on
    the nominal twin, more where a GP's map is off); with the yaw-rate integral on the target
    the realised rate comes within half a per cent, and closer than without it."""
    v, u_yaw = 1.5, -0.25  # a right turn well inside the band
    base = ControllerConfig()

    def shortfall(ki: float) -> float:
        cfg = base.with_fields("balance", bem_yaw_ki=ki)
        _, t, _, _, rate = steady_turn("twin", v, u_yaw, cfg, seconds=14.0)
        late = t > 8.0
        return abs(1.0 - float(np.median(rate[late])) / u_yaw)

    off, on = shortfall(0.0), shortfall(0.5)
    assert on < 0.005
    assert on < 0.5 * off
