"""The roll filter, the fourth layer: the applied yaw rate re-checked against both roll
barriers (DESIGN 2 item 9: Algorithm 1 applies the roll law's output, which the MPC did not
certify). For the roll dynamics roll_dd = drift + gain u_yaw the two CBFs bound u_yaw to an
interval in closed form (``control.barriers.roll_input_interval``); the yaw rate is clipped
into it. If the interval is empty the roll-angle barrier wins: it is the one that prevents
the rollover.

The roll-rate bound is shrunk by ``sampled_rate_margin``: the CBF holds in continuous time,
but the input is held for a control period.
"""

from __future__ import annotations

from dataclasses import dataclass

from control.barriers import HocbfGains, roll_input_interval
from control.config import ControllerConfig
from control.nominal import roll_drift, roll_gain
from control.params import TruckParams
from control.types import TruckState


@dataclass(frozen=True)
class FilteredYawRate:
    """The yaw rate to apply [rad/s], whether the filter changed it, whether its interval was
    empty."""

    u_yaw: float
    active: bool
    infeasible: bool


def roll_barrier_gains(cfg: ControllerConfig) -> HocbfGains:
    b = cfg.barriers
    return HocbfGains.paper(*b.paper_gamma) if b.cbf_gains == "paper" else HocbfGains.from_poles(*b.roll_poles)


def filter_yaw_rate(
    p: TruckParams,
    cfg: ControllerConfig,
    gains: HocbfGains,
    obs: TruckState,
    u_yaw: float,
    roll_mu: float,
    roll_max: float,
    roll_margin: float = 0.0,
    gain_change: float = 0.0,
) -> FilteredYawRate:
    """``u_yaw`` [rad/s] filtered by the roll barriers at the observed state; ``roll_mu`` the
    roll term [rad/s^2] in the drift: the one the roll law used (the GP's and the roll
    integral's estimate, ``BalanceOutput.roll_mu``), ``roll_max`` [rad] the upper bound in use,
    ``roll_margin`` [rad^2] the paper's variance margin on h_roll, ``gain_change`` the GP's
    change of the input gain [rad/s^2 per rad/s] (``control.balance``: the same model as the
    roll law's)."""
    speed = max(obs.speed, cfg.steering.min_speed)
    iv = roll_input_interval(
        obs.roll,
        obs.roll_rate,
        roll_drift(p, obs.roll) + roll_mu,
        roll_gain(p, obs.roll, speed) + gain_change,
        roll_max=roll_max,
        roll_rate_max=cfg.safety.roll_rate_max * (1.0 - cfg.barriers.sampled_rate_margin),
        phi_g=p.phi_g,
        gains=gains,
        rate_pole=cfg.barriers.roll_rate_pole,
        roll_margin=roll_margin,
    )
    if iv.feasible:
        out = min(max(u_yaw, iv.lo), iv.hi)
        return FilteredYawRate(out, out != u_yaw, False)
    out = iv.hi if iv.hi_by == "roll" else 0.5 * (iv.lo + iv.hi)
    return FilteredYawRate(out, out != u_yaw, True)
