"""The paper's nominal model (eqs 1-8) as pure functions with analytic Jacobians.

Planar (eqs 1-2):  x_dot = v cos(yaw), y_dot = v sin(yaw),
                   [x_dd, y_dd]^T = g_r(v, yaw) [u_v, u_yaw]^T,
                   g_r = [[cos yaw, -v sin yaw], [sin yaw, v cos yaw]].
Yaw rate (eq 3):   yaw_rate = v tan(steer) / (l1 cos(roll + phi_G)).
Roll (eqs 5-7):    J_t roll_dd - m g l_G sin(roll) = m v l_G cos(roll) u_yaw,
                   roll_dd = f_roll(roll) + g_roll(roll, v) u_yaw.
Extended (option, DESIGN 2b): the term the paper drops from tau,
                   + m l_G x_G yaw_dd cos(roll) / J_t.

Units: SI, radians. ``u_v`` = dv/dt [m/s^2], ``u_yaw`` = yaw rate [rad/s].
"""

from __future__ import annotations

import math

import numpy as np

from control.params import TruckParams


def roll_drift(p: TruckParams, roll: float) -> float:
    """f_roll = m g l_G sin(roll) / J_t [rad/s^2]."""
    return p.mass * p.gravity * p.l_g * math.sin(roll) / p.roll_inertia


def roll_gain(p: TruckParams, roll: float, speed: float) -> float:
    """g_roll = m v l_G cos(roll) / J_t [1/s], so roll_dd = f_roll + g_roll u_yaw."""
    return p.mass * speed * p.l_g * math.cos(roll) / p.roll_inertia


def roll_accel(p: TruckParams, roll: float, speed: float, u_yaw: float) -> float:
    """Nominal roll acceleration f_roll + g_roll u_yaw [rad/s^2]."""
    return roll_drift(p, roll) + roll_gain(p, roll, speed) * u_yaw


def roll_accel_jacobian(p: TruckParams, roll: float, speed: float, u_yaw: float) -> np.ndarray:
    """d roll_dd / d [roll, speed, u_yaw], shape (3,)."""
    k = p.mass * p.l_g / p.roll_inertia
    return np.array(
        [
            k * (p.gravity * math.cos(roll) - speed * math.sin(roll) * u_yaw),
            k * math.cos(roll) * u_yaw,
            k * speed * math.cos(roll),
        ]
    )


def yaw_accel_roll_term(p: TruckParams, roll: float, yaw_accel: float) -> float:
    """The extended model's extra roll acceleration m l_G x_G yaw_dd cos(roll) / J_t."""
    return p.mass * p.l_g * p.x_g * yaw_accel * math.cos(roll) / p.roll_inertia


def planar_input_matrix(speed: float, yaw: float) -> np.ndarray:
    """g_r(v, yaw), shape (2, 2): [x_dd, y_dd] = g_r [u_v, u_yaw]."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -speed * s], [s, speed * c]])


def planar_accel(speed: float, yaw: float, u_v: float, u_yaw: float) -> np.ndarray:
    """[x_dd, y_dd] = g_r(v, yaw) [u_v, u_yaw], shape (2,)."""
    return planar_input_matrix(speed, yaw) @ np.array([u_v, u_yaw])


def planar_accel_jacobian(speed: float, yaw: float, u_v: float, u_yaw: float) -> np.ndarray:
    """d [x_dd, y_dd] / d [speed, yaw, u_v, u_yaw], shape (2, 4)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [-s * u_yaw, -s * u_v - speed * c * u_yaw, c, -speed * s],
            [c * u_yaw, c * u_v - speed * s * u_yaw, s, speed * c],
        ]
    )


def accelerations(
    p: TruckParams, speed: float, yaw: float, roll: float, u_v: float, u_yaw: float
) -> np.ndarray:
    """Nominal [x_dd, y_dd, roll_dd] = f + g u (eq 8), shape (3,)."""
    a = planar_accel(speed, yaw, u_v, u_yaw)
    return np.array([a[0], a[1], roll_accel(p, roll, speed, u_yaw)])


def yaw_rate_from_steer(p: TruckParams, speed: float, steer: float, roll: float) -> float:
    """Eq 3: yaw_rate = v tan(steer) / (l1 cos(roll + phi_G)) [rad/s]."""
    return speed * math.tan(steer) / (p.wheelbase * math.cos(roll + p.phi_g))


def steer_from_yaw_rate(p: TruckParams, speed: float, yaw_rate: float, roll: float) -> float:
    """Inverse of eq 3: steer = atan(yaw_rate l1 cos(roll + phi_G) / v) [rad].

    Singular as v -> 0 (DESIGN 2, item 10): callers bound speed from below and saturate
    steer and steer rate (``control.steering``).
    """
    return math.atan(yaw_rate * p.wheelbase * math.cos(roll + p.phi_g) / speed)


def yaw_accel(
    p: TruckParams,
    speed: float,
    speed_rate: float,
    steer: float,
    steer_rate: float,
    roll: float,
    roll_rate: float,
) -> float:
    """Time derivative of eq 3 [rad/s^2]:

    d/dt [v tan(d) / (l1 cos(r))] with r = roll + phi_G
      = (v_dot tan d + v sec^2(d) d_dot) / (l1 cos r) + v tan(d) sin(r) r_dot / (l1 cos^2 r).
    """
    r = roll + p.phi_g
    cr = math.cos(r)
    t = math.tan(steer)
    return (speed_rate * t + speed * steer_rate / math.cos(steer) ** 2) / (
        p.wheelbase * cr
    ) + speed * t * math.sin(r) * roll_rate / (p.wheelbase * cr * cr)


def balance_roll_closed_form(p: TruckParams, speed: float, u_yaw: float) -> float:
    """Nominal BEM in closed form: f_roll + g_roll u_yaw = 0  <=>  tan(roll_e) = -v u_yaw / g."""
    return math.atan(-speed * u_yaw / p.gravity)
