"""Barrier functions and their (high-order) CBF constraints.

Barriers (DESIGN 2, items 1 and 8, and the paper's Sec. IV-A):

* obstacle i, safe OUTSIDE (the paper's printed sign is inverted):
      h_obs = |r - c_i|^2 - rho_i^2 - m_paper,       rho_i = R_i + R_eps,i (+ delta_sigma)
* roll angle (paper's form):
      h_roll = (roll_max + phi_G)^2 - (roll + phi_G)^2 - m_roll
  which for roll > -phi_G is the upper bound roll <= roll_max (shrunk by the margin),
* roll rate:  h_rate = roll_rate_max^2 - roll_rate^2.

High-order CBF for relative degree 2 (planar position and roll angle):
      psi = h_dd + k1 h_d + k0 h >= 0,
with gains from real negative poles -p1, -p2: k1 = p1 + p2, k0 = p1 p2 (DESIGN 2 item 2),
or the paper's gamma = [1, 1.5]: k0 = 1, k1 = 1.5 (complex poles). Relative degree 1
(roll rate): h_d + p h >= 0.

Margins (``margin_kind``): "none"; "paper" subtracts the GP variance from h as printed
(mixes units, DESIGN 2 item 8); "sigma" grows the keep-out radius by the displacement an
acceleration error of std sigma causes in T_m seconds at z-score z_eta:
      delta = z_eta * sigma * T_m^2 / 2   [m]   (or [rad] for roll),
which keeps h in m^2 (rad^2) and states the probability eta it is meant for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtri


@dataclass(frozen=True)
class HocbfGains:
    """psi = h_dd + k1 h_d + k0 h >= 0."""

    k0: float
    k1: float
    source: str

    @staticmethod
    def from_poles(p1: float, p2: float) -> HocbfGains:
        if not (p1 > 0 and p2 > 0):
            raise ValueError(
                f"CBF poles must be real and negative (give p1, p2 > 0), got {p1}, {p2}"
            )
        return HocbfGains(k0=p1 * p2, k1=p1 + p2, source=f"poles -{p1:g}, -{p2:g}")

    @staticmethod
    def paper(gamma0: float = 1.0, gamma1: float = 1.5) -> HocbfGains:
        return HocbfGains(k0=gamma0, k1=gamma1, source=f"paper gamma = [{gamma0:g}, {gamma1:g}]")

    def has_real_poles(self) -> bool:
        return self.k1 * self.k1 >= 4.0 * self.k0


def z_score(probability: float) -> float:
    """Two-sided z for probability eta: P(|N(0,1)| <= z) = eta, i.e.
    z = Phi^-1((1 + eta) / 2) with Phi the standard normal CDF (``scipy.special.ndtri``, a
    ufunc of about a microsecond: ``scipy.stats`` would cost 0.7 s of import for it)."""
    return float(ndtri(0.5 + 0.5 * probability))


def sigma_margin(sigma_acc: float, probability: float, horizon_s: float) -> float:
    """delta = z_eta sigma T^2 / 2: displacement bound from an acceleration error (module doc)."""
    return z_score(probability) * sigma_acc * horizon_s * horizon_s / 2.0


def margin_horizon(margin_time: float, speed: float, brake: float) -> float:
    """The time T [s] over which an acceleration error displaces the truck: ``margin_time``,
    but never longer than the truck takes to stop braking at ``brake`` [m/s^2] from ``speed``
    [m/s], v / brake (a braked truck moves no further). Without the cap the margin grows as
    the truck slows (the GP's sigma rises off its data) and the keep-out widens faster than
    a braked truck can turn away from it."""
    return min(margin_time, max(speed, 0.0) / brake)


# --------------------------------------------------------------------- obstacle
def planar_accel_and_jacobians(
    vel: np.ndarray, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """a(vel, u) = M(vel) u with M = [[vx/v, -vy], [vy/v, vx]] (= g_r(v, yaw) in velocity
    coordinates: v cos yaw = vx, v sin yaw = vy).

    Returns a (2,), da/dvel (2, 2), M = da/du (2, 2).
    """
    vx, vy = float(vel[0]), float(vel[1])
    v = math.hypot(vx, vy)
    v = max(v, 1e-6)
    uv, uy = float(u[0]), float(u[1])
    m = np.array([[vx / v, -vy], [vy / v, vx]])
    v3 = v * v * v
    da_dvel = np.array(
        [
            [uv * vy * vy / v3, -uv * vx * vy / v3 - uy],
            [-uv * vx * vy / v3 + uy, uv * vx * vx / v3],
        ]
    )
    return m @ np.array([uv, uy]), da_dvel, m


@dataclass(frozen=True)
class ObstacleHocbf:
    """Linearisation of psi_obs at (p, u): psi ~ value + d_p (p' - p) + d_u (u' - u).

    p = [x, y, x_dot, y_dot] (4,), u = [u_v, u_yaw] (2,).
    """

    h: float
    h_dot: float
    value: float
    d_p: np.ndarray  # (4,)
    d_u: np.ndarray  # (2,)


def obstacle_barrier(pos: np.ndarray, center: np.ndarray, rho: float, margin: float = 0.0) -> float:
    """h = |r - c|^2 - rho^2 - margin [m^2]; >= 0 is safe (outside)."""
    d = np.asarray(pos, dtype=float) - center
    return float(d @ d - rho * rho - margin)


def obstacle_hocbf(
    p: np.ndarray,
    u: np.ndarray,
    accel_offset: np.ndarray,
    center: np.ndarray,
    rho: float,
    gains: HocbfGains,
    margin: float = 0.0,
) -> ObstacleHocbf:
    """psi = h_dd + k1 h_d + k0 h for h = |r - c|^2 - rho^2 - margin, with
    h_d = 2 (r - c).vel, h_dd = 2 |vel|^2 + 2 (r - c).a, a = M(vel) u + accel_offset
    (accel_offset = GP mean of the planar residual, treated as constant here)."""
    # plain floats: this runs (obstacles x H) times per 20 ms cycle
    dx, dy = float(p[0]) - float(center[0]), float(p[1]) - float(center[1])
    vx, vy = float(p[2]), float(p[3])
    uv, uy = float(u[0]), float(u[1])
    v = max(math.hypot(vx, vy), 1e-6)
    v3 = v * v * v
    # a = M(vel) u + offset, M = [[vx/v, -vy], [vy/v, vx]] (see planar_accel_and_jacobians)
    ax = vx / v * uv - vy * uy + float(accel_offset[0])
    ay = vy / v * uv + vx * uy + float(accel_offset[1])
    j00, j01 = uv * vy * vy / v3, -uv * vx * vy / v3 - uy
    j10, j11 = -uv * vx * vy / v3 + uy, uv * vx * vx / v3
    k0, k1 = gains.k0, gains.k1
    h = dx * dx + dy * dy - rho * rho - margin
    h_dot = 2.0 * (dx * vx + dy * vy)
    h_dd = 2.0 * (vx * vx + vy * vy) + 2.0 * (dx * ax + dy * ay)
    value = h_dd + k1 * h_dot + k0 * h
    d_p = np.array(
        [
            2.0 * ax + 2.0 * k1 * vx + 2.0 * k0 * dx,
            2.0 * ay + 2.0 * k1 * vy + 2.0 * k0 * dy,
            4.0 * vx + 2.0 * (dx * j00 + dy * j10) + 2.0 * k1 * dx,
            4.0 * vy + 2.0 * (dx * j01 + dy * j11) + 2.0 * k1 * dy,
        ]
    )
    d_u = np.array([2.0 * (dx * vx + dy * vy) / v, 2.0 * (-dx * vy + dy * vx)])
    return ObstacleHocbf(h=h, h_dot=h_dot, value=value, d_p=d_p, d_u=d_u)


@dataclass(frozen=True)
class ObstacleHocbfBatch:
    """``obstacle_hocbf`` for n obstacles at H points at once; fields as there, with
    shapes h, h_dot, value (n, H), d_p (n, H, 4), d_u (n, H, 2)."""

    h: np.ndarray
    h_dot: np.ndarray
    value: np.ndarray
    d_p: np.ndarray
    d_u: np.ndarray


def obstacle_hocbf_batch(
    p: np.ndarray,
    u: np.ndarray,
    accel_offset: np.ndarray,
    centers: np.ndarray,
    rho: np.ndarray,
    gains: HocbfGains,
    margin: np.ndarray,
) -> ObstacleHocbfBatch:
    """``obstacle_hocbf`` at H points for n obstacles (the MPC's n obstacles x H steps):
    p (H, 4), u and accel_offset (H, 2) (or (H, 3): the planar columns are read), centers
    (n, 2), rho and margin (n,). The scalar function stays the readable reference.

    Each (obstacle, step) pair is a few dozen float operations, so they run on plain
    floats (~50 ns an operation, against ~1 us a numpy call on arrays of a few elements),
    with the scalar function's expressions in its order; the speeds come from one np.hypot
    over the H velocities (math.hypot can differ from it in the last bit, and the MPC's
    rows are to be the same floats whichever way they are computed). The results land in
    one (H, n, 9) array whose views are the fields."""
    n, h = centers.shape[0], p.shape[0]
    k0, k1 = gains.k0, gains.k1
    two_k0, two_k1 = 2.0 * k0, 2.0 * k1
    obstacles = [
        (cx, cy, r * r, m) for (cx, cy), r, m in zip(centers.tolist(), rho.tolist(), margin.tolist(), strict=True)
    ]  # fmt: skip
    speeds = np.maximum(np.hypot(p[:, 2], p[:, 3]), 1e-6).tolist()
    flat: list[float] = []
    for (x, y, vx, vy), (uv, uy), off, v in zip(p.tolist(), u.tolist(), accel_offset.tolist(), speeds, strict=True):
        v3 = v * v * v
        # a = M(vel) u + offset, M = [[vx/v, -vy], [vy/v, vx]] (see planar_accel_and_jacobians)
        ax = vx / v * uv - vy * uy + off[0]
        ay = vy / v * uv + vx * uy + off[1]
        j00, j01 = uv * vy * vy / v3, -uv * vx * vy / v3 - uy
        j10, j11 = -uv * vx * vy / v3 + uy, uv * vx * vx / v3
        vel2 = 2.0 * (vx * vx + vy * vy)
        px, py = 2.0 * ax + two_k1 * vx, 2.0 * ay + two_k1 * vy
        for cx, cy, rho2, m in obstacles:
            dx, dy = x - cx, y - cy
            hv = dx * dx + dy * dy - rho2 - m
            h_dot = 2.0 * (dx * vx + dy * vy)
            value = vel2 + 2.0 * (dx * ax + dy * ay) + k1 * h_dot + k0 * hv
            flat += (
                hv, h_dot, value,
                px + two_k0 * dx,
                py + two_k0 * dy,
                4.0 * vx + 2.0 * (dx * j00 + dy * j10) + two_k1 * dx,
                4.0 * vy + 2.0 * (dx * j01 + dy * j11) + two_k1 * dy,
                h_dot / v,
                2.0 * (-dx * vy + dy * vx),
            )  # fmt: skip
    out = np.array(flat, dtype=float).reshape(h, n, 9).transpose(1, 0, 2)  # (n, H, 9) view
    return ObstacleHocbfBatch(
        h=out[:, :, 0], h_dot=out[:, :, 1], value=out[:, :, 2], d_p=out[:, :, 3:7], d_u=out[:, :, 7:9]
    )


def head_on_alignment(pos: np.ndarray, yaw: float, center: np.ndarray, rho: float) -> float:
    """Lateral offset of the obstacle centre from the heading line, over rho (signed,
    > 0 = centre to the left). |value| << 1 with the obstacle ahead is the head-on
    singularity: L_G L_F h = 2 v [(y - yc) cos yaw - (x - xc) sin yaw] ~ 0 (DESIGN 2 item 3)."""
    d = np.asarray(center, dtype=float) - pos
    lateral = -math.sin(yaw) * d[0] + math.cos(yaw) * d[1]
    return float(lateral / rho)


# ------------------------------------------------------------------------- roll
def roll_barrier(roll: float, roll_max: float, phi_g: float, margin: float = 0.0) -> float:
    """h_roll = (roll_max + phi_G)^2 - (roll + phi_G)^2 - margin [rad^2]."""
    return (roll_max + phi_g) ** 2 - (roll + phi_g) ** 2 - margin


def roll_rate_barrier(roll_rate: float, roll_rate_max: float) -> float:
    """h_rate = roll_rate_max^2 - roll_rate^2 [rad^2/s^2]."""
    return roll_rate_max**2 - roll_rate**2


@dataclass(frozen=True)
class InputInterval:
    """Admissible yaw-rate input lo <= u_yaw <= hi [rad/s] from the roll barriers, and
    which barrier set each end (for diagnostics)."""

    lo: float
    hi: float
    lo_by: str
    hi_by: str

    @property
    def feasible(self) -> bool:
        return self.lo <= self.hi


def roll_input_interval(
    roll: float,
    roll_rate: float,
    drift: float,
    gain: float,
    *,
    roll_max: float,
    roll_rate_max: float,
    phi_g: float,
    gains: HocbfGains,
    rate_pole: float,
    roll_margin: float = 0.0,
) -> InputInterval:
    """Interval of u_yaw that satisfies both roll CBFs at the current state, for the roll
    dynamics roll_dd = drift + gain u_yaw (drift = f_roll + GP mean, gain = g_roll > 0).

    Roll angle (relative degree 2), with s = roll + phi_G > 0:
        h_d = -2 s roll_rate,  h_dd = -2 roll_rate^2 - 2 s roll_dd,
        h_dd + k1 h_d + k0 h >= 0
        <=>  2 s gain u <= -2 roll_rate^2 - 2 s drift + k1 h_d + k0 h     (upper bound).
    Roll rate (relative degree 1): h_d = -2 roll_rate roll_dd >= -p h, so
        roll_rate > 0: gain u <= p h / (2 roll_rate) - drift  (upper bound),
        roll_rate < 0: gain u >= p h / (2 roll_rate) - drift  (lower bound).
    """
    lo, hi, lo_by, hi_by = -math.inf, math.inf, "", ""
    if gain <= 1e-9:
        return InputInterval(lo, hi, lo_by, hi_by)
    s = roll + phi_g
    h = roll_barrier(roll, roll_max, phi_g, roll_margin)
    h_d = -2.0 * s * roll_rate
    if s > 1e-6:
        bound = (-2.0 * roll_rate**2 - 2.0 * s * drift + gains.k1 * h_d + gains.k0 * h) / (
            2.0 * s * gain
        )
        if bound < hi:
            hi, hi_by = bound, "roll"
    hr = roll_rate_barrier(roll_rate, roll_rate_max)
    if roll_rate > 1e-9:
        bound = (rate_pole * hr / (2.0 * roll_rate) - drift) / gain
        if bound < hi:
            hi, hi_by = bound, "roll_rate"
    elif roll_rate < -1e-9:
        bound = (rate_pole * hr / (2.0 * roll_rate) - drift) / gain
        if bound > lo:
            lo, lo_by = bound, "roll_rate"
    return InputInterval(lo, hi, lo_by, hi_by)
