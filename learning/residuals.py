"""Residual targets: measured minus nominal accelerations [x_dd, y_dd, roll_dd].

The nominal inputs are defined from the measured state, exactly as the controller's MPC
plans them (so the GP learns what the MPC's model lacks):

    u_v   = measured dv/dt                                   [m/s^2]  (column ``speed_rate``)
    u_yaw = v tan(steer) / (l1 cos(roll + phi_G))            [rad/s]  (eq 3,
            ``control.nominal.yaw_rate_from_steer`` with the *applied* steer)

Note that u_yaw is *not* the measured yaw rate: on the twin the two differ (tyre slip,
servo), and that difference is part of what the GP must learn, because the MPC's u_yaw
is turned into a steer angle through eq 3.

Nominal variants (``NominalVariant``):

``"simplified"`` – the paper's eqs 2 and 7:
    [x_dd, y_dd] = g_r(v, yaw) [u_v, u_yaw],
    roll_dd = (m g l_G sin roll + m v l_G cos roll u_yaw) / J_t.
``"extended"`` – adds the yaw-acceleration term the paper drops (DESIGN 2b):
    roll_dd += m l_G x_G yaw_dd cos(roll) / J_t,
    yaw_dd = d/dt eq 3
           = ``control.nominal.yaw_accel(v, dv/dt, steer, steer_rate, roll, roll_rate)``.

residual = measured - nominal, shape ``(N, 3)``, columns ``TARGET_NAMES``.
All functions are pure and vectorised over ``(N,)`` arrays; the roll and yaw formulas are
``control.nominal``'s own scalar functions (one source of truth), the planar part is eq 2.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from control import nominal
from control.params import TruckParams
from learning.samples import Samples

NominalVariant = Literal["simplified", "extended"]
NOMINAL_VARIANTS: tuple[str, ...] = get_args(NominalVariant)
TARGET_NAMES: tuple[str, str, str] = ("x_dd", "y_dd", "roll_dd")
TARGET_UNITS: tuple[str, str, str] = ("m/s^2", "m/s^2", "rad/s^2")

_yaw_rate_from_steer = np.vectorize(nominal.yaw_rate_from_steer, otypes=[np.float64])
_roll_accel = np.vectorize(nominal.roll_accel, otypes=[np.float64])
_yaw_accel = np.vectorize(nominal.yaw_accel, otypes=[np.float64])
_yaw_accel_roll_term = np.vectorize(nominal.yaw_accel_roll_term, otypes=[np.float64])


def check_variant(variant: str) -> NominalVariant:
    """Return ``variant`` if known, else raise ``ValueError`` naming the known ones."""
    if variant not in NOMINAL_VARIANTS:
        raise ValueError(f"unknown nominal variant {variant!r}; known: {NOMINAL_VARIANTS}")
    return variant  # type: ignore[return-value]


def nominal_inputs(
    params: TruckParams,
    speed: np.ndarray,
    steer: np.ndarray,
    roll: np.ndarray,
    speed_rate: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(u_v, u_yaw), each ``(N,)``: u_v = dv/dt, u_yaw = eq 3 of the applied steer."""
    u_v = np.asarray(speed_rate, dtype=np.float64)
    u_yaw = _yaw_rate_from_steer(params, np.asarray(speed), np.asarray(steer), np.asarray(roll))
    return u_v, np.atleast_1d(u_yaw)


def nominal_accelerations(
    params: TruckParams,
    *,
    speed: np.ndarray,
    yaw: np.ndarray,
    roll: np.ndarray,
    roll_rate: np.ndarray,
    steer: np.ndarray,
    steer_rate: np.ndarray,
    speed_rate: np.ndarray,
    variant: NominalVariant = "simplified",
) -> np.ndarray:
    """Nominal [x_dd, y_dd, roll_dd], shape ``(N, 3)``, from ``(N,)`` state/input arrays.

    ``steer_rate`` and ``roll_rate`` are used only by the ``"extended"`` variant.
    """
    check_variant(variant)
    speed, yaw, roll, roll_rate, steer, steer_rate, speed_rate = (
        np.atleast_1d(np.asarray(a, dtype=np.float64))
        for a in (speed, yaw, roll, roll_rate, steer, steer_rate, speed_rate)
    )
    u_v, u_yaw = nominal_inputs(params, speed, steer, roll, speed_rate)
    c, s = np.cos(yaw), np.sin(yaw)
    x_dd = c * u_v - speed * s * u_yaw  # eq 2, g_r(v, yaw) [u_v, u_yaw]
    y_dd = s * u_v + speed * c * u_yaw
    roll_dd = np.atleast_1d(_roll_accel(params, roll, speed, u_yaw))
    if variant == "extended":
        yaw_dd = _yaw_accel(params, speed, speed_rate, steer, steer_rate, roll, roll_rate)
        roll_dd = roll_dd + _yaw_accel_roll_term(params, roll, yaw_dd)
    return np.column_stack([x_dd, y_dd, roll_dd])


def nominal_from_samples(
    params: TruckParams, samples: Samples, variant: NominalVariant = "simplified"
) -> np.ndarray:
    """:func:`nominal_accelerations` on the columns of ``samples``, shape ``(N, 3)``."""
    return nominal_accelerations(
        params,
        speed=samples["speed"],
        yaw=samples["yaw"],
        roll=samples["roll"],
        roll_rate=samples["roll_rate"],
        steer=samples["steer"],
        steer_rate=samples["steer_rate"],
        speed_rate=samples["speed_rate"],
        variant=variant,
    )


def measured_accelerations(samples: Samples) -> np.ndarray:
    """Measured [x_dd, y_dd, roll_dd] of ``samples``, shape ``(N, 3)``."""
    return np.column_stack([samples[c] for c in TARGET_NAMES])


def residual_targets(
    params: TruckParams, samples: Samples, variant: NominalVariant = "simplified"
) -> np.ndarray:
    """GP targets f_w = measured - nominal, shape ``(N, 3)``, columns ``TARGET_NAMES``."""
    return measured_accelerations(samples) - nominal_from_samples(params, samples, variant)
