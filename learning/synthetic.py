"""Excitation data on the paper's analytic plant, without rollouts (Sec. IV-A).

The paper generated its GP data "using the nominal model with arbitrarily designed input to
excite the system". Here states and inputs are drawn independently and uniformly from
:class:`ExcitationRanges` and the plant's true accelerations are evaluated pointwise by
:func:`paper_plant_accelerations` -- the one place the paper's simulation plant is written
down, so ``twin/analytic.py`` can be cross-checked against it.

Against the nominal model ``TruckParams.paper_nominal()`` (J_t = 1) the residual is

    x_dd:    f_ux = 0.5 v cos^2(yaw) sin(yaw)                 (= 0.5 x_dot^2 y_dot / v^2)
    y_dd:    f_uy = 0.5 v cos(yaw) sin(yaw)                   (= 0.5 x_dot y_dot / v)
    roll_dd: (1/1.35 - 1) (m g l_G sin roll + m v l_G cos roll u_yaw)
             + 0.25 v^2 sin(roll) - 0.25 roll_rate,

a smooth function of the causal features, which the GP should fit well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from control import nominal
from control.params import TruckParams
from learning.samples import Samples

_yaw_rate_from_steer = np.vectorize(nominal.yaw_rate_from_steer, otypes=[np.float64])

# The paper's "unmodeled dynamics" coefficients (Sec. IV-A); f_u = [f_ux, f_uy, f_uroll]
# (the printed [f_ux, f_ux, f_uroll] is a typo, DESIGN 2 item 6).
F_UX_GAIN = 0.5  # [1/s] times v cos^2(yaw) sin(yaw)
F_UY_GAIN = 0.5  # [1/s] times v cos(yaw) sin(yaw)
F_UROLL_V2_GAIN = 0.25  # [1/m^2] times v^2 sin(roll) -> rad/s^2 (the paper gives no units)
F_UROLL_DAMPING = 0.25  # [1/s] times roll_rate


def paper_unmodeled(
    speed: np.ndarray, yaw: np.ndarray, roll: np.ndarray, roll_rate: np.ndarray
) -> np.ndarray:
    """The paper's f_u = [f_ux, f_uy, f_uroll], shape ``(N, 3)`` [m/s^2, m/s^2, rad/s^2]."""
    v, yaw, roll, roll_rate = (
        np.atleast_1d(np.asarray(a, float)) for a in (speed, yaw, roll, roll_rate)
    )
    c, s = np.cos(yaw), np.sin(yaw)
    return np.column_stack(
        [
            F_UX_GAIN * v * c * c * s,
            F_UY_GAIN * v * c * s,
            F_UROLL_V2_GAIN * v * v * np.sin(roll) - F_UROLL_DAMPING * roll_rate,
        ]
    )


def paper_plant_accelerations(
    true_params: TruckParams,
    *,
    speed: np.ndarray,
    yaw: np.ndarray,
    roll: np.ndarray,
    roll_rate: np.ndarray,
    u_v: np.ndarray,
    u_yaw: np.ndarray,
) -> np.ndarray:
    """True accelerations of the paper's simulation plant, shape ``(N, 3)``.

        [x_dd, y_dd] = g_r(v, yaw) [u_v, u_yaw] + [f_ux, f_uy]
        roll_dd = (m g l_G sin roll + m v l_G cos roll u_yaw) / J_t + f_uroll

    with the *true* inertia ``true_params.roll_inertia`` (Table I: 1.35 kg m^2; the nominal
    model uses 1) and f_u from :func:`paper_unmodeled`. ``u_v`` = dv/dt [m/s^2], ``u_yaw`` =
    yaw rate [rad/s]; inputs are ``(N,)`` arrays (or scalars). Units SI, radians.
    """
    v, yaw, roll, roll_rate, u_v, u_yaw = (
        np.atleast_1d(np.asarray(a, float)) for a in (speed, yaw, roll, roll_rate, u_v, u_yaw)
    )
    p = true_params
    c, s = np.cos(yaw), np.sin(yaw)
    mlg = p.mass * p.l_g
    nominal_part = np.column_stack(
        [
            c * u_v - v * s * u_yaw,
            s * u_v + v * c * u_yaw,
            (mlg * p.gravity * np.sin(roll) + mlg * v * np.cos(roll) * u_yaw) / p.roll_inertia,
        ]
    )
    return nominal_part + paper_unmodeled(v, yaw, roll, roll_rate)


@dataclass(frozen=True)
class ExcitationRanges:
    """Uniform sampling box (SI units, radians). Yaw is uniform on [-pi, pi)."""

    speed: tuple[float, float] = (1.2, 5.0)
    roll: tuple[float, float] = (math.radians(-15.0), math.radians(10.0))
    roll_rate: tuple[float, float] = (math.radians(-60.0), math.radians(60.0))
    steer: tuple[float, float] = (math.radians(-30.0), math.radians(30.0))
    steer_rate: tuple[float, float] = (-2.0, 2.0)  # [rad/s], well inside a hobby servo's rate
    speed_rate: tuple[float, float] = (-2.0, 2.0)  # u_v [m/s^2]

    def __post_init__(self) -> None:
        for name in ("speed", "roll", "roll_rate", "steer", "steer_rate", "speed_rate"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"ExcitationRanges.{name} must be finite (lo, hi), lo <= hi")
        if self.speed[0] <= 0:
            raise ValueError("ExcitationRanges.speed must be > 0 (eq 3 is singular at v = 0)")


def generate_excitation(
    n: int,
    seed: int,
    *,
    ranges: ExcitationRanges | None = None,
    true_params: TruckParams | None = None,
    noise_std: tuple[float, float, float] | None = None,
    dt: float = 0.02,
) -> Samples:
    """``n`` independent excitation samples of the paper's plant.

    States/inputs are uniform in ``ranges``; u_yaw = eq 3 of the sampled steer with
    ``true_params`` (the plant's geometry; default Table I, J_t = 1.35); measured
    accelerations = :func:`paper_plant_accelerations` plus optional zero-mean Gaussian
    noise of std ``noise_std`` [m/s^2, m/s^2, rad/s^2]. ``t`` = i * ``dt`` is a label only.
    Deterministic for a given ``seed`` (``numpy.random.Generator``, PCG64).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    r = ranges or ExcitationRanges()
    p = true_params or TruckParams.paper_table1()
    rng = np.random.default_rng(seed)

    def draw(bounds: tuple[float, float]) -> np.ndarray:
        return rng.uniform(bounds[0], bounds[1], n)

    speed = draw(r.speed)
    yaw = rng.uniform(-math.pi, math.pi, n)
    roll = draw(r.roll)
    roll_rate = draw(r.roll_rate)
    steer = draw(r.steer)
    steer_rate = draw(r.steer_rate)
    speed_rate = draw(r.speed_rate)
    u_yaw = np.atleast_1d(_yaw_rate_from_steer(p, speed, steer, roll))
    acc = paper_plant_accelerations(
        p, speed=speed, yaw=yaw, roll=roll, roll_rate=roll_rate, u_v=speed_rate, u_yaw=u_yaw
    )
    if noise_std is not None:
        std = np.asarray(noise_std, dtype=float)
        if std.shape != (3,) or np.any(std < 0) or not np.all(np.isfinite(std)):
            raise ValueError(f"noise_std must be 3 finite values >= 0, got {noise_std!r}")
        acc = acc + rng.standard_normal((n, 3)) * std
    return Samples.from_columns(
        {
            "t": np.arange(n) * dt,
            "yaw": yaw,
            "roll": roll,
            "roll_rate": roll_rate,
            "speed": speed,
            "steer": steer,
            "yaw_rate": u_yaw,
            "steer_rate": steer_rate,
            "speed_rate": speed_rate,
            "x_dd": acc[:, 0],
            "y_dd": acc[:, 1],
            "roll_dd": acc[:, 2],
        }
    )
