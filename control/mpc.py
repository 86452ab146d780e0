"""CBF-MPC (eq 18) as a condensed QP: building it is separate from solving it.

Prediction model: the paper's planar model driven by the ROLL CLOSED LOOP (DESIGN 2c:
roll inside the MPC exactly as printed fails, because the roll law overrides the planned
yaw rate; predicting roll as the closed loop it is works). State and input:

    s = [x, y, x_dot, y_dot, roll, roll_rate],   u = [u_v, u_yaw]   (u_yaw = PLANNED yaw rate)

The planned yaw rate sets the BEM target roll_e = atan(-v u_yaw / g) + roll_e_offset (the
offset carries the GP term of the BEM); the roll law (eq 21) makes the roll follow it,
    roll_dd = -kp (roll - roll_e) - kd roll_rate,
and the yaw rate actually applied is whatever produces that roll acceleration,
    u_applied = (roll_dd - f_roll(roll) - mu_roll) / g_roll(roll, v),
so the lateral acceleration is  lat = v u_applied = (roll_dd - K1 sin roll - mu_roll) / (K2 cos roll)
(K1 = m g l_G / J_t, K2 = m l_G / J_t). Planar acceleration with heading (c, s) = vel / v:
    a = u_v [c, s] + lat [-s, c] + f_mu,xy.
This captures the non-minimum-phase response: to turn left the truck first steers right
to lean left. Discretised with the input held over a step (semi-implicit for roll):
    pos+ = pos + dt vel + dt^2/2 a,  vel+ = vel + dt a,  w+ = w + dt roll_dd,  roll+ = roll + dt w+,
and linearised about a nominal rollout (s_bar_k, u_bar_k), k = 0..H-1 (the previous plan
shifted), so that s_k = s_bar_k + Gamma_k (U - U_bar), U = [u_0; ...; u_{H-1}].

Decision vector z = [U (2H); S (n_obs H)], one L1 slack per obstacle barrier and step.

Cost (least squares, the paper's W1, W2 on chi = [x, y, roll, x_dot, y_dot, roll_dot]):
    sum_{k=1..H} |W1^(1/2) (chi_d,k - chi_k)|^2 + sum_k |W2^(1/2) (u_k - u_nom,k)|^2 + w_s 1^T S.

Constraints:
    obstacle HOCBF at each step:  psi_i(s_k, u_k) >= -s_ik,  s_ik >= 0 (``hocbf_terms``),
    BEM roll band: roll_min <= atan(-v u_yaw,k / g) <= roll_max  (bounds on u_yaw,k),
    speed band: |u_v,k - u_v,nom,k| <= speed_band  (the paper holds v constant),
    plan rate: |u_yaw,k - u_yaw,k-1| <= u_yaw_step_max (u_yaw,-1 = last cycle's plan).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from control.barriers import HocbfGains, obstacle_hocbf
from control.qp import QPData, QPShape

STATE_DIM = 6
INPUT_DIM = 2


@dataclass(frozen=True)
class MpcObstacle:
    """Obstacle as the MPC sees it: centre [m], keep-out radius rho (R + R_eps + sigma
    margin) [m] and an additive margin on h [m^2] (the paper's variance form)."""

    x: float
    y: float
    rho: float
    h_margin: float = 0.0


@dataclass(frozen=True)
class RollLoopModel:
    """Constants of the predicted roll closed loop (see module docstring)."""

    kp: float
    kd: float
    k_gravity: float  # K1 = m g l_G / J_t [1/s^2]
    k_steer: float  # K2 = m l_G / J_t [1/m]
    gravity: float
    roll_mu: float = 0.0  # GP roll residual mean [rad/s^2]
    roll_e_offset: float = 0.0  # BEM shift from the GP term [rad]


@dataclass(frozen=True)
class StepLinearization:
    s_next: np.ndarray  # (6,)
    a_mat: np.ndarray  # (6, 6) d s_next / d s
    b_mat: np.ndarray  # (6, 2) d s_next / d u
    accel: np.ndarray  # (2,) planar acceleration
    da_ds: np.ndarray  # (2, 6)
    da_du: np.ndarray  # (2, 2)


def closed_loop_step(
    s: np.ndarray, u: np.ndarray, accel_offset: np.ndarray, model: RollLoopModel, dt: float
) -> StepLinearization:
    """One prediction step and its Jacobians (formulas in the module docstring)."""
    vx, vy, r, w = float(s[2]), float(s[3]), float(s[4]), float(s[5])
    uv, uy = float(u[0]), float(u[1])
    v = max(math.hypot(vx, vy), 1e-3)
    c, sn = vx / v, vy / v
    g = model.gravity
    q = -v * uy / g
    den = 1.0 + q * q
    re = math.atan(q) + model.roll_e_offset
    dre_dv, dre_duy = (-uy / g) / den, (-v / g) / den
    rdd = -model.kp * (r - re) - model.kd * w
    # d rdd / d [vx, vy, r, w, uy]
    drdd_vx, drdd_vy = model.kp * dre_dv * c, model.kp * dre_dv * sn
    drdd_r, drdd_w, drdd_uy = -model.kp, -model.kd, model.kp * dre_duy
    cr = math.cos(r)
    k2c = model.k_steer * cr
    lat = (rdd - model.k_gravity * math.sin(r) - model.roll_mu) / k2c
    dlat_r = (drdd_r - model.k_gravity * cr) / k2c + lat * math.tan(r)
    dlat_w, dlat_vx, dlat_vy, dlat_uy = drdd_w / k2c, drdd_vx / k2c, drdd_vy / k2c, drdd_uy / k2c
    v3 = v * v * v
    dc_vx, dc_vy = vy * vy / v3, -vx * vy / v3
    ds_vx, ds_vy = -vx * vy / v3, vx * vx / v3
    nx, ny = -sn, c
    # plain floats, one array construction each: this runs H times per 20 ms cycle
    ax = uv * c + lat * nx + float(accel_offset[0])
    ay = uv * sn + lat * ny + float(accel_offset[1])
    dax = (
        0.0,
        0.0,
        uv * dc_vx - lat * ds_vx + nx * dlat_vx,
        uv * dc_vy - lat * ds_vy + nx * dlat_vy,
        nx * dlat_r,
        nx * dlat_w,
    )
    day = (
        0.0,
        0.0,
        uv * ds_vx + lat * dc_vx + ny * dlat_vx,
        uv * ds_vy + lat * dc_vy + ny * dlat_vy,
        ny * dlat_r,
        ny * dlat_w,
    )
    dux, duy = (c, nx * dlat_uy), (sn, ny * dlat_uy)
    drdd = (0.0, 0.0, drdd_vx, drdd_vy, drdd_r, drdd_w)
    h2 = 0.5 * dt * dt
    x, y = float(s[0]), float(s[1])
    w_next = w + dt * rdd
    s_next = np.array(
        [
            x + dt * vx + h2 * ax,
            y + dt * vy + h2 * ay,
            vx + dt * ax,
            vy + dt * ay,
            r + dt * w_next,
            w_next,
        ]
    )
    eye = (
        (1, 0, 0, 0, 0, 0),
        (0, 1, 0, 0, 0, 0),
        (0, 0, 1, 0, 0, 0),
        (0, 0, 0, 1, 0, 0),
        (0, 0, 0, 0, 1, 0),
        (0, 0, 0, 0, 0, 1),
    )
    row_w = [eye[5][j] + dt * drdd[j] for j in range(6)]
    # roll+ = roll + dt w+, so d roll+/ds = e_roll + dt d w+/ds
    row_r = [eye[4][j] + dt * row_w[j] for j in range(6)]
    a_mat = np.array(
        [
            [eye[0][j] + dt * eye[2][j] + h2 * dax[j] for j in range(6)],
            [eye[1][j] + dt * eye[3][j] + h2 * day[j] for j in range(6)],
            [eye[2][j] + dt * dax[j] for j in range(6)],
            [eye[3][j] + dt * day[j] for j in range(6)],
            row_r,
            row_w,
        ]
    )
    bw = (0.0, dt * drdd_uy)
    b_mat = np.array(
        [
            [h2 * dux[0], h2 * dux[1]],
            [h2 * duy[0], h2 * duy[1]],
            [dt * dux[0], dt * dux[1]],
            [dt * duy[0], dt * duy[1]],
            [dt * bw[0], dt * bw[1]],
            list(bw),
        ]
    )
    accel = np.array([ax, ay])
    da_ds = np.array([dax, day])
    da_du = np.array([dux, duy])
    return StepLinearization(s_next, a_mat, b_mat, accel, da_ds, da_du)


@dataclass(frozen=True)
class MpcProblem:
    """Everything one cycle's QP depends on. Shapes: H = horizon, n = number of obstacles."""

    dt: float
    s0: np.ndarray  # (6,) [x, y, x_dot, y_dot, roll, roll_rate]
    u_bar: np.ndarray  # (H, 2) linearisation inputs
    u_nom: np.ndarray  # (H, 2) nominal (planar) control
    ref: np.ndarray  # (H, 6) desired chi = [x, y, roll, x_dot, y_dot, roll_dot] at steps 1..H
    accel_offset: np.ndarray  # (H, 2) GP mean of the planar residual along the plan
    roll_model: RollLoopModel
    obstacles: tuple[MpcObstacle, ...]
    gains: HocbfGains
    w_state: np.ndarray  # (6,) W1 diagonal for chi
    w_input: np.ndarray  # (2,) W2 diagonal
    slack_weight: float
    roll_band: tuple[float, float]  # (roll_min, roll_max) [rad] for the BEM of the plan
    speed_band: float  # [m/s^2]
    u_yaw_prev: float = 0.0  # planned yaw rate of the previous cycle [rad/s]
    u_yaw_step_max: float = math.inf  # [rad/s per step]

    @property
    def horizon(self) -> int:
        return int(self.u_bar.shape[0])


@dataclass(frozen=True)
class MpcLinearization:
    s_bar: np.ndarray  # (H+1, 6) nominal rollout, s_bar[0] = s0
    gamma: np.ndarray  # (H+1, 6, 2H) sensitivities d s_k / d U
    psi_bar: np.ndarray  # (n_obs, H) HOCBF values along the nominal rollout
    h_bar: np.ndarray  # (n_obs, H) barrier values along the nominal rollout


# chi = [x, y, roll, x_dot, y_dot, roll_dot] in terms of s = [x, y, x_dot, y_dot, roll, roll_rate]
CHI_FROM_S = (0, 1, 4, 2, 3, 5)


def mpc_shape(horizon: int, n_obstacles: int) -> QPShape:
    """Fixed shape per (horizon, obstacle count): the QP is built once per shape."""
    h, n = horizon, n_obstacles
    n_u = INPUT_DIM * h
    n_var = n_u + n * h
    n_ls = 6 * h + n_u
    lb_mask = (True,) * n_var
    ub_mask = (True,) * n_u + (False,) * (n * h)
    lpat = np.zeros((n_ls, n_var), dtype=bool)
    for k in range(1, h + 1):  # state at step k depends on u_0..u_{k-1}
        lpat[6 * (k - 1) : 6 * k, : INPUT_DIM * k] = True
    for k in range(h):
        lpat[6 * h + INPUT_DIM * k, INPUT_DIM * k] = True
        lpat[6 * h + INPUT_DIM * k + 1, INPUT_DIM * k + 1] = True
    gpat = np.zeros((n * h + 2 * h, n_var), dtype=bool)
    for i in range(n):
        for k in range(h):
            row = i * h + k
            gpat[row, : INPUT_DIM * (k + 1)] = True
            gpat[row, n_u + row] = True
    for k in range(h):
        for row in (n * h + 2 * k, n * h + 2 * k + 1):
            gpat[row, INPUT_DIM * k + 1] = True
            if k > 0:
                gpat[row, INPUT_DIM * (k - 1) + 1] = True
    return QPShape(
        n_var=n_var,
        n_ls=n_ls,
        n_ineq=n * h + 2 * h,
        lb_mask=lb_mask,
        ub_mask=ub_mask,
        L_pattern=tuple(map(tuple, lpat)),
        G_pattern=tuple(map(tuple, gpat)),
    )


def hocbf_terms(
    s: np.ndarray,
    u: np.ndarray,
    accel_offset: np.ndarray,
    center: np.ndarray,
    rho: float,
    gains: HocbfGains,
    margin: float,
) -> tuple[float, float, np.ndarray, np.ndarray]:
    """psi = h_dd + k1 h_d + k0 h for h = |r - c|^2 - rho^2 - margin at the PREDICTED state
    s_k, with h_dd taken for the PLANNED input (a = g_r(v, yaw) u + f_mu, eq 18c: the MPC
    certifies u_s). Using the roll loop's momentary acceleration here instead would make the
    step-0 constraint fight the counter-steer (to turn left the truck first accelerates
    right) and flip the plan; the lag itself is in the predicted positions.
    Returns h, psi, d psi/d s (6,), d psi/d u (2,)."""
    lin = obstacle_hocbf(s[:4], u, accel_offset, center, rho, gains, margin)
    dpsi_ds = np.zeros(6)
    dpsi_ds[:4] = lin.d_p
    return lin.h, lin.value, dpsi_ds, lin.d_u


def build_mpc_qp(problem: MpcProblem) -> tuple[QPData, MpcLinearization]:
    """Assemble the condensed QP (module docstring) and its linearisation."""
    pr = problem
    h, dt = pr.horizon, pr.dt
    n_obs = len(pr.obstacles)
    n_u = INPUT_DIM * h
    n_var = n_u + n_obs * h
    s_bar = np.zeros((h + 1, STATE_DIM))
    gamma = np.zeros((h + 1, STATE_DIM, n_u))
    s_bar[0] = pr.s0
    lins: list[StepLinearization] = []
    for k in range(h):
        lin = closed_loop_step(s_bar[k], pr.u_bar[k], pr.accel_offset[k], pr.roll_model, dt)
        lins.append(lin)
        s_bar[k + 1] = lin.s_next
        gamma[k + 1] = lin.a_mat @ gamma[k]
        gamma[k + 1][:, INPUT_DIM * k : INPUT_DIM * (k + 1)] += lin.b_mat
    u_bar_flat = pr.u_bar.reshape(-1)

    sw = np.sqrt(pr.w_state)
    su = np.sqrt(pr.w_input)
    L = np.zeros((6 * h + n_u, n_var))
    l = np.zeros(6 * h + n_u)
    idx = list(CHI_FROM_S)
    for k in range(1, h + 1):
        rows = slice(6 * (k - 1), 6 * k)
        g_chi = gamma[k][idx]  # (6, 2H)
        L[rows, :n_u] = sw[:, None] * g_chi
        l[rows] = sw * (pr.ref[k - 1] - s_bar[k][idx] + g_chi @ u_bar_flat)
    for k in range(h):
        r0 = 6 * h + INPUT_DIM * k
        L[r0, INPUT_DIM * k] = su[0]
        L[r0 + 1, INPUT_DIM * k + 1] = su[1]
        l[r0 : r0 + 2] = su * pr.u_nom[k]

    c = np.zeros(n_var)
    c[n_u:] = pr.slack_weight

    G = np.zeros((n_obs * h + 2 * h, n_var))
    hv = np.zeros(n_obs * h + 2 * h)
    psi_bar = np.zeros((n_obs, h))
    h_bar = np.zeros((n_obs, h))
    for i, ob in enumerate(pr.obstacles):
        center = np.array([ob.x, ob.y])
        for k in range(h):
            hk, psi, dpsi_ds, dpsi_du = hocbf_terms(
                s_bar[k], pr.u_bar[k], pr.accel_offset[k], center, ob.rho, pr.gains, ob.h_margin
            )
            psi_bar[i, k], h_bar[i, k] = psi, hk
            row = i * h + k
            grad = dpsi_ds @ gamma[k]
            grad[INPUT_DIM * k : INPUT_DIM * (k + 1)] += dpsi_du
            # psi_bar + grad (U - U_bar) + s >= 0
            G[row, :n_u] = -grad
            G[row, n_u + row] = -1.0
            hv[row] = psi - grad @ u_bar_flat
    step = pr.u_yaw_step_max if math.isfinite(pr.u_yaw_step_max) else 1e6
    for k in range(h):
        for j, sign in enumerate((1.0, -1.0)):
            row = n_obs * h + 2 * k + j
            G[row, INPUT_DIM * k + 1] = sign
            if k > 0:
                G[row, INPUT_DIM * (k - 1) + 1] = -sign
                hv[row] = step
            else:
                hv[row] = step + sign * pr.u_yaw_prev

    lb = np.zeros(n_var)
    ub = np.full(n_var, np.inf)
    g = pr.roll_model.gravity
    for k in range(h):
        v = max(math.hypot(s_bar[k, 2], s_bar[k, 3]), 0.1)
        lb[INPUT_DIM * k] = pr.u_nom[k, 0] - pr.speed_band
        ub[INPUT_DIM * k] = pr.u_nom[k, 0] + pr.speed_band
        lb[INPUT_DIM * k + 1] = -g * math.tan(pr.roll_band[1]) / v
        ub[INPUT_DIM * k + 1] = -g * math.tan(pr.roll_band[0]) / v
    return QPData(L=L, l=l, c=c, G=G, h=hv, lb=lb, ub=ub), MpcLinearization(
        s_bar, gamma, psi_bar, h_bar
    )
