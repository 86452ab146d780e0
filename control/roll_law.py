"""Roll law (eq 21) and the conversion of yaw rate to steering with explicit bounds.

    u_yaw = g_roll^-1 ( -f_roll - f_mu,roll + roll_e_dd - kp e - kd e_dot ),
    e = roll - roll_e,  e_dot = roll_rate - roll_e_dot,

which gives the closed loop e_dd + kd e_dot + kp e = 0 for a perfect model.
Speed scheduling (DESIGN 2b): steering per unit roll acceleration scales as 1/v^2, so at
low speed the same kp, kd ask for far more steering and limit-cycle with servo delay;
with ``schedule_speed`` > 0 the gains are multiplied by (v / schedule_speed)^2 below it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control.nominal import roll_drift, roll_gain, steer_from_yaw_rate
from control.params import TruckParams


@dataclass(frozen=True)
class RollLawGains:
    kp: float
    kd: float


def scheduled_gains(kp: float, kd: float, speed: float, schedule_speed: float) -> RollLawGains:
    """Gains scaled by (v / v_s)^2 for v < v_s (no scaling when v_s <= 0)."""
    if schedule_speed <= 0 or speed >= schedule_speed:
        return RollLawGains(kp, kd)
    s = (max(speed, 0.1) / schedule_speed) ** 2
    return RollLawGains(kp * s, kd * s)


def roll_law_yaw_rate(
    p: TruckParams,
    roll: float,
    roll_rate: float,
    speed: float,
    roll_e: float,
    roll_e_dot: float,
    roll_e_dd: float,
    gains: RollLawGains,
    residual_roll: float = 0.0,
    min_speed: float = 0.5,
) -> float:
    """Eq 21 [rad/s]; the speed in g_roll is floored at ``min_speed`` (g_roll -> 0 at v = 0)."""
    g = roll_gain(p, roll, max(speed, min_speed))
    e = roll - roll_e
    e_dot = roll_rate - roll_e_dot
    return (-roll_drift(p, roll) - residual_roll + roll_e_dd - gains.kp * e - gains.kd * e_dot) / g


@dataclass(frozen=True)
class SteerCommand:
    steer: float  # [rad], after both limits
    unclipped: float  # [rad], from the yaw rate before any limit
    saturated: bool  # the angle limit was hit
    rate_limited: bool  # the rate limit was hit


def steer_for_yaw_rate(
    p: TruckParams,
    u_yaw: float,
    speed: float,
    roll: float,
    previous_steer: float,
    *,
    steer_max: float,
    steer_rate_max: float,
    dt: float,
    min_speed: float,
) -> SteerCommand:
    """tan(steer) = u_yaw l1 cos(roll + phi_G) / v (eq 3 inverted, v floored at min_speed),
    then |steer| <= steer_max and |steer - previous| <= steer_rate_max dt (DESIGN 2 item 10).
    The roll + phi_G used is clamped to [0, 80 deg] so that cos stays positive."""
    r = min(max(roll, -p.phi_g), math.radians(80.0) - p.phi_g)
    raw = steer_from_yaw_rate(p, max(speed, min_speed), u_yaw, r)
    sat = max(-steer_max, min(steer_max, raw))
    step = steer_rate_max * dt
    out = max(previous_steer - step, min(previous_steer + step, sat))
    return SteerCommand(out, raw, sat != raw, out != sat)
