"""Balance equilibrium manifold (BEM, eq 19): the roll angle roll_e at which the roll
acceleration vanishes for the planned yaw rate u_yaw,

    F(roll) = f_roll(roll) + f_mu,roll(roll) + g_roll(roll) u_yaw = 0.

Nominal closed form (DESIGN 2 item 4): tan(roll_e) = -v u_yaw / g. With the GP term a
scalar Newton iteration from that seed converges in 1-2 steps. The paper's gradient
descent on Gamma = F^2 is kept as an option with the gradient corrected,
dGamma/droll = 2 F dF/droll (the paper prints 2 Gamma (...)), and the step taken in
DEGREES: in radians alpha = 0.05 diverges at the first step (DESIGN 2c).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from control.nominal import balance_roll_closed_form, roll_drift, roll_gain
from control.params import TruckParams

# (roll) -> (residual roll acceleration mean, its derivative w.r.t. roll)
RollResidual = Callable[[float], tuple[float, float]]


def zero_roll_residual(_roll: float) -> tuple[float, float]:
    return 0.0, 0.0


@dataclass(frozen=True)
class BemResult:
    roll_e: float  # [rad]
    residual: float  # F(roll_e) [rad/s^2]
    iterations: int
    converged: bool


def _f_and_df(
    p: TruckParams, roll: float, speed: float, u_yaw: float, residual: RollResidual
) -> tuple[float, float]:
    mu, dmu = residual(roll)
    k = p.mass * p.l_g / p.roll_inertia
    f = roll_drift(p, roll) + mu + roll_gain(p, roll, speed) * u_yaw
    df = k * (p.gravity * math.cos(roll) - speed * math.sin(roll) * u_yaw) + dmu
    return f, df


def bem_newton(
    p: TruckParams,
    speed: float,
    u_yaw: float,
    residual: RollResidual = zero_roll_residual,
    *,
    tol: float = 1e-3,
    max_iter: int = 8,
    roll_limit: float = math.radians(60.0),
) -> BemResult:
    """Newton on F from the closed-form seed; steps are clipped to +-0.2 rad and the
    result to +-roll_limit so a poor GP derivative cannot throw it away. ``tol`` on |F|
    [rad/s^2]: 1e-3 is a roll error of ~2e-5 rad (F' ~ m g l_G / J_t ~ 40 1/s^2), and each
    iteration costs a GP query in the control loop."""
    roll = balance_roll_closed_form(p, speed, u_yaw)
    f, df = _f_and_df(p, roll, speed, u_yaw, residual)
    it = 0
    while abs(f) > tol and it < max_iter:
        if abs(df) < 1e-9:
            break
        roll -= max(-0.2, min(0.2, f / df))
        roll = max(-roll_limit, min(roll_limit, roll))
        f, df = _f_and_df(p, roll, speed, u_yaw, residual)
        it += 1
    return BemResult(roll, f, it, abs(f) <= tol)


def bem_gradient(
    p: TruckParams,
    speed: float,
    u_yaw: float,
    residual: RollResidual = zero_roll_residual,
    *,
    alpha: float = 0.05,
    eps: float = 0.005,
    max_iter: int = 2000,
    seed: float | None = None,
) -> BemResult:
    """The paper's gradient descent on Gamma = F^2 (eq 20), corrected, in degrees:
    roll_deg <- roll_deg - alpha dGamma/droll_deg, dGamma/droll_deg = 2 F F' pi/180,
    until Gamma <= eps. Seeded at ``seed`` (default: the closed form)."""
    roll = balance_roll_closed_form(p, speed, u_yaw) if seed is None else seed
    deg = math.degrees(roll)
    it = 0
    f, df = _f_and_df(p, roll, speed, u_yaw, residual)
    while f * f > eps and it < max_iter:
        deg -= alpha * 2.0 * f * df * math.pi / 180.0
        roll = math.radians(deg)
        f, df = _f_and_df(p, roll, speed, u_yaw, residual)
        it += 1
        if not math.isfinite(f):
            break
    return BemResult(roll, f, it, f * f <= eps)
