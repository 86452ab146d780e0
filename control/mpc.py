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
    obstacle HOCBF at each step:  psi_i(s_k, u_k) >= -s_ik,  s_ik >= 0 (``hocbf_rows``),
    BEM roll band: roll_min <= atan(-v u_yaw,k / g) <= roll_max  (bounds on u_yaw,k),
    speed band: min(u_v,nom,k, 0) - speed_band - brake_band <= u_v,k <= u_v,nom,k + speed_band
        (the paper holds v constant; brake_band lets a barrier slow the truck down, from
        holding the speed where the speed loop would speed up),
    plan rate: |u_yaw,k - u_yaw,k-1| <= u_yaw_step_max (u_yaw,-1 = last cycle's plan).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from control.barriers import HocbfGains, obstacle_hocbf_batch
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


# The kinematic turn in the closed-loop form: stiffness K2 of the fictitious roll loop
# (see ``kinematic_turn_model``) and its poles (double pole at -20 1/s)
KINEMATIC_K_STEER = 100.0  # [1/m]
KINEMATIC_KP, KINEMATIC_KD = 400.0, 40.0


def kinematic_turn_model(gravity: float) -> RollLoopModel:
    """The prediction model for a truck on four wheels: it turns at the planned yaw rate,
    lat = v u_yaw, with no roll loop to go through.

    In the closed-loop form lat = (roll_dd - K1 sin roll) / (K2 cos roll), a "roll" that
    tracks roll_e = atan(-v u_yaw / g) gives lat -> -(K1 / K2) tan(roll_e) = v u_yaw once it
    settles if K1 = g K2. Fast poles (``KINEMATIC_KP``, ``KINEMATIC_KD``) make it settle in
    ~0.2 s, and a stiff K2 shrinks the transient term roll_dd / K2 (the non-minimum-phase
    step of a truck on two wheels, which four wheels do not have) to millimetres. Start the
    rollout with roll = roll_e of the last plan and roll_rate = 0."""
    return RollLoopModel(
        kp=KINEMATIC_KP,
        kd=KINEMATIC_KD,
        k_gravity=gravity * KINEMATIC_K_STEER,
        k_steer=KINEMATIC_K_STEER,
        gravity=gravity,
    )


@dataclass(frozen=True)
class StepLinearization:
    """One prediction step (``closed_loop_step``)."""

    s_next: np.ndarray  # (6,)
    a_mat: np.ndarray  # (6, 6) d s_next / d s
    b_mat: np.ndarray  # (6, 2) d s_next / d u
    accel: np.ndarray  # (2,) planar acceleration
    da_ds: np.ndarray  # (2, 6)
    da_du: np.ndarray  # (2, 2)


@dataclass(frozen=True)
class ClosedLoopRollout:
    """The nominal rollout s_{k+1} = step(s_k, u_k), k = 0..H-1, and each step's Jacobians
    (at (s_k, u_k)); fields as in ``StepLinearization`` with a leading axis H."""

    s: np.ndarray  # (H+1, 6), s[0] = s0
    a_mat: np.ndarray  # (H, 6, 6)
    b_mat: np.ndarray  # (H, 6, 2)
    accel: np.ndarray  # (H, 2)
    da_ds: np.ndarray  # (H, 2, 6)
    da_du: np.ndarray  # (H, 2, 2)


def closed_loop_rollout(
    s0: np.ndarray, u: np.ndarray, accel_offset: np.ndarray, model: RollLoopModel, dt: float
) -> ClosedLoopRollout:
    """Roll the prediction model (module docstring) out from s0 (6,) under u (H, 2) with
    the GP mean along the plan, ``accel_offset`` (H, 2) planar [m/s^2] or (H, 3) with the
    roll residual [rad/s^2] of each step (else ``model.roll_mu`` at every step), and
    linearise every step (the residual enters as a known offset per step: its own state
    dependence is left out of the Jacobians).

    The rollout is sequential, so each step runs on plain floats (a numpy call costs ~1 us
    here, a float operation ~50 ns), the Jacobians' entries included: every entry of A_k and
    B_k is written as the base matrix's entry (I, dt at (x, x_dot) and (y, y_dot)) plus the
    step's term, in the order the matrix form A_k = base + [h2; dt] da/ds + ... would add
    them, and the lists become the (H+1, 6), (H, 6, 6), (H, 6, 2) arrays in one call each.
    Derivatives, with q = -v u_yaw / g and d/dx written x':
        roll_e' : d/dv = (-u_yaw / g) / (1 + q^2),  d/du_yaw = (-v / g) / (1 + q^2)
        roll_dd': [vx, vy] kp roll_e_v [c, s],  roll -kp,  w -kd,  u_yaw kp roll_e_uyaw
        lat'    = roll_dd' / (K2 cos roll), and for roll
                  (-kp - K1 cos roll) / (K2 cos roll) + lat tan roll
        [c, s]' : d c/d[vx, vy] = [vy^2, -vx vy] / v^3,  d s/d[vx, vy] = [-vx vy, vx^2] / v^3
        a'      = u_v [c, s]' + lat [-s, c]' + [-s, c] lat'  (+ [c, s] for u_v)
    and the step's Jacobians follow from pos+ = pos + dt vel + dt^2/2 a, vel+ = vel + dt a,
    w+ = w + dt roll_dd, roll+ = roll + dt w+:
        A_k = I + dt E_pos,vel + [h2 a'_s; dt a'_s; .; dt roll_dd'_s] with row roll+ = row
              roll + dt (row w+),   B_k = [h2 a'_u; dt a'_u; 0; dt roll_dd'_u] likewise."""
    g, kp, kd = model.gravity, model.kp, model.kd
    k1, k2, mu, re_off = model.k_gravity, model.k_steer, model.roll_mu, model.roll_e_offset
    h2 = 0.5 * dt * dt
    atan, cos, sin, tan, hypot = math.atan, math.cos, math.sin, math.tan, math.hypot
    # the roll_dd row of A_k does not depend on the state in its roll and w entries
    w5_r, w5_w = 0.0 + dt * -kp, 1.0 + dt * -kd  # A_k[5, 4], A_k[5, 5]
    w4_r, w4_w = 1.0 + dt * w5_r, 0.0 + dt * w5_w  # A_k[4, 4], A_k[4, 5]
    x, y, vx, vy, r, w = s0.tolist()
    states: list[float] = [x, y, vx, vy, r, w]  # (H + 1) x 6
    a_flat: list[float] = []  # H x 36, A_k row-major
    b_flat: list[float] = []  # H x 12, B_k row-major
    aux: list[float] = []  # H x 14: ax, ay, d[ax, ay]/d[vx, vy, roll, w] (8), d[ax, ay]/du (4)
    offsets = accel_offset.tolist()
    if accel_offset.shape[1] == 2:
        offsets = [(ox, oy, mu) for ox, oy in offsets]
    for (uv, uy), (ox, oy, mu) in zip(u.tolist(), offsets, strict=True):
        v = max(hypot(vx, vy), 1e-3)
        c, sn = vx / v, vy / v
        q = -v * uy / g
        den = 1.0 + q * q
        re = atan(q) + re_off
        dre_dv, dre_duy = (-uy / g) / den, (-v / g) / den
        rdd = -kp * (r - re) - kd * w
        drdd_vx, drdd_vy, drdd_uy = kp * dre_dv * c, kp * dre_dv * sn, kp * dre_duy
        cr = cos(r)
        k2c = k2 * cr
        lat = (rdd - k1 * sin(r) - mu) / k2c
        dlat_r = (-kp - k1 * cr) / k2c + lat * tan(r)
        dlat_w, dlat_vx, dlat_vy, dlat_uy = -kd / k2c, drdd_vx / k2c, drdd_vy / k2c, drdd_uy / k2c
        v3 = v * v * v
        dc_vx, dc_vy = vy * vy / v3, -vx * vy / v3
        ds_vx, ds_vy = -vx * vy / v3, vx * vx / v3
        nx, ny = -sn, c  # left normal of the heading
        ax = uv * c + lat * nx + ox
        ay = uv * sn + lat * ny + oy
        # d[ax, ay] / d[vx, vy, roll, w] and / d[u_v, u_yaw]
        ax_vx = uv * dc_vx - lat * ds_vx + nx * dlat_vx
        ax_vy = uv * dc_vy - lat * ds_vy + nx * dlat_vy
        ax_r, ax_w = nx * dlat_r, nx * dlat_w
        ay_vx = uv * ds_vx + lat * dc_vx + ny * dlat_vx
        ay_vy = uv * ds_vy + lat * dc_vy + ny * dlat_vy
        ay_r, ay_w = ny * dlat_r, ny * dlat_w
        ax_uy, ay_uy = nx * dlat_uy, ny * dlat_uy
        w_next = w + dt * rdd
        x, y, vx_n, vy_n = x + dt * vx, y + dt * vy, vx + dt * ax, vy + dt * ay
        x, y = x + h2 * ax, y + h2 * ay
        r, w = r + dt * w_next, w_next
        vx, vy = vx_n, vy_n
        states += (x, y, vx, vy, r, w)
        w5_vx, w5_vy = 0.0 + dt * drdd_vx, 0.0 + dt * drdd_vy  # A_k[5, 2:4]
        b5 = dt * drdd_uy
        a_flat += (
            1.0, 0.0, dt + h2 * ax_vx, 0.0 + h2 * ax_vy, 0.0 + h2 * ax_r, 0.0 + h2 * ax_w,
            0.0, 1.0, 0.0 + h2 * ay_vx, dt + h2 * ay_vy, 0.0 + h2 * ay_r, 0.0 + h2 * ay_w,
            0.0, 0.0, 1.0 + dt * ax_vx, 0.0 + dt * ax_vy, 0.0 + dt * ax_r, 0.0 + dt * ax_w,
            0.0, 0.0, 0.0 + dt * ay_vx, 1.0 + dt * ay_vy, 0.0 + dt * ay_r, 0.0 + dt * ay_w,
            0.0, 0.0, 0.0 + dt * w5_vx, 0.0 + dt * w5_vy, w4_r, w4_w,
            0.0, 0.0, w5_vx, w5_vy, w5_r, w5_w,
        )  # fmt: skip
        b_flat += (
            h2 * c, h2 * ax_uy, h2 * sn, h2 * ay_uy,
            dt * c, dt * ax_uy, dt * sn, dt * ay_uy,
            0.0, dt * b5, 0.0, b5,
        )  # fmt: skip
        aux += (ax, ay, ax_vx, ax_vy, ax_r, ax_w, ay_vx, ay_vy, ay_r, ay_w, c, ax_uy, sn, ay_uy)
    h = u.shape[0]
    ax_f = np.array(aux, dtype=float).reshape(h, 14)
    da_ds = np.zeros((h, 2, STATE_DIM))  # a does not depend on the position
    da_ds[:, :, 2:] = ax_f[:, 2:10].reshape(h, 2, 4)
    return ClosedLoopRollout(
        s=np.array(states, dtype=float).reshape(h + 1, STATE_DIM),
        a_mat=np.array(a_flat, dtype=float).reshape(h, STATE_DIM, STATE_DIM),
        b_mat=np.array(b_flat, dtype=float).reshape(h, STATE_DIM, INPUT_DIM),
        accel=ax_f[:, :2],
        da_ds=da_ds,
        da_du=ax_f[:, 10:14].reshape(h, 2, INPUT_DIM),
    )


def closed_loop_step(
    s: np.ndarray, u: np.ndarray, accel_offset: np.ndarray, model: RollLoopModel, dt: float
) -> StepLinearization:
    """One prediction step and its Jacobians: s (6,), u and accel_offset (2,)."""
    ro = closed_loop_rollout(
        np.asarray(s, dtype=float),
        np.asarray(u, dtype=float).reshape(1, INPUT_DIM),
        np.asarray(accel_offset, dtype=float).reshape(1, 2),
        model,
        dt,
    )
    return StepLinearization(
        ro.s[1], ro.a_mat[0], ro.b_mat[0], ro.accel[0], ro.da_ds[0], ro.da_du[0]
    )


def input_sensitivities(a_mat: np.ndarray, b_mat: np.ndarray) -> np.ndarray:
    """Gamma_k = d s_k / d U for U = [u_0; ...; u_{H-1}] (2H,): (H+1, 6, 2H), from
        Gamma_0 = 0,  Gamma_{k+1} = A_k Gamma_k + B_k E_k   (E_k selects u_k).
    Gamma_k is block lower triangular: its columns for u_j, j >= k, are zero (causality), so
    only the 2k leading columns are multiplied (H small products instead of H full ones).
    Every B_k is written first, in one assignment: the product of step k reads columns
    < 2k of Gamma_k (B_{k-1} among them) and writes the same columns of Gamma_{k+1}, so it
    never touches the block B_k sits in."""
    h = a_mat.shape[0]
    gamma = np.zeros((h + 1, STATE_DIM, INPUT_DIM * h))
    steps = np.arange(h)
    gamma.reshape(h + 1, STATE_DIM, h, INPUT_DIM)[steps + 1, :, steps, :] = b_mat
    for k in range(1, h):
        cols = INPUT_DIM * k
        np.matmul(a_mat[k], gamma[k, :, :cols], out=gamma[k + 1, :, :cols])
    return gamma


@dataclass(frozen=True)
class MpcProblem:
    """Everything one cycle's QP depends on. Shapes: H = horizon, n = number of obstacles."""

    dt: float
    s0: np.ndarray  # (6,) [x, y, x_dot, y_dot, roll, roll_rate]
    u_bar: np.ndarray  # (H, 2) linearisation inputs
    u_nom: np.ndarray  # (H, 2) nominal (planar) control
    ref: np.ndarray  # (H, 6) desired chi = [x, y, roll, x_dot, y_dot, roll_dot] at steps 1..H
    accel_offset: np.ndarray  # (H, 2) GP planar mean along the plan, or (H, 3) with its roll mean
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
    brake_band: float = 0.0  # [m/s^2] extra room below u_v,nom (braking only)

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


@dataclass(frozen=True)
class _QpTemplate:
    """What the condensed QP of one (horizon, obstacle count) has every cycle: index arrays
    and the constant entries of G (slack -1, plan-rate +-1). Built once, read-only."""

    G: np.ndarray  # (n_obs H + 2H, 2H + n_obs H), constant entries only
    u_diag: np.ndarray  # (2H,) flat indices into L of the input penalty, one per input
    u_input: np.ndarray  # (2H,) which input (0 = u_v, 1 = u_yaw) each of them weighs
    slack: np.ndarray  # (2H + n_obs H,) 1 at the slacks, 0 at the inputs
    chi: np.ndarray  # (6,) CHI_FROM_S as an index array


@lru_cache(maxsize=32)
def _qp_template(horizon: int, n_obstacles: int) -> _QpTemplate:
    h, n = horizon, n_obstacles
    n_u = INPUT_DIM * h
    G = np.zeros((n * h + 2 * h, n_u + n * h))
    cbf = np.arange(n * h)
    G[cbf, n_u + cbf] = -1.0  # psi + grad dU + s >= 0  <=>  -grad dU - s <= psi - ...
    for k in range(h):  # +-(u_yaw,k - u_yaw,k-1) <= step
        for j, sign in enumerate((1.0, -1.0)):
            row = n * h + 2 * k + j
            G[row, INPUT_DIM * k + 1] = sign
            if k > 0:
                G[row, INPUT_DIM * (k - 1) + 1] = -sign
    n_var = n_u + n * h
    tpl = _QpTemplate(
        G=G,
        u_diag=(6 * h + np.arange(n_u)) * n_var + np.arange(n_u),
        u_input=np.arange(n_u) % INPUT_DIM,
        slack=(np.arange(n_var) >= n_u).astype(float),
        chi=np.array(CHI_FROM_S),
    )
    for arr in (tpl.G, tpl.u_diag, tpl.u_input, tpl.slack, tpl.chi):
        arr.setflags(write=False)
    return tpl


def hocbf_rows(
    s_bar: np.ndarray,
    u_bar: np.ndarray,
    accel_offset: np.ndarray,
    obstacles: tuple[MpcObstacle, ...],
    gains: HocbfGains,
    gamma: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The obstacle HOCBF rows of the QP: h, psi (n_obs, H) along the rollout and
    grad (n_obs, H, 2H) = d psi_ik / d U, so that psi_ik(U) ~ psi_ik + grad_ik (U - U_bar).

    psi = h_dd + k1 h_d + k0 h for h = |r - c|^2 - rho^2 - margin at the PREDICTED state
    s_k, with h_dd taken for the PLANNED input (a = g_r(v, yaw) u + f_mu, eq 18c: the MPC
    certifies u_s). Using the roll loop's momentary acceleration here instead would make the
    step-0 constraint fight the counter-steer (to turn left the truck first accelerates
    right) and flip the plan; the lag itself is in the predicted positions. psi depends on
    s_k = [x, y, x_dot, y_dot] only through Gamma_k's first four rows, and on u_k directly:
        grad_ik = d psi/d p (s_k) Gamma_k[:4] + d psi/d u (u_k) E_k.
    s_bar: (H+1, 6) (the last row is unused), u_bar, accel_offset: (H, 2), gamma (H+1, 6, 2H).
    """
    h = u_bar.shape[0]
    n = len(obstacles)
    ob = np.array([(o.x, o.y, o.rho, o.h_margin) for o in obstacles], dtype=float).reshape(n, 4)
    lin = obstacle_hocbf_batch(s_bar[:h, :4], u_bar, accel_offset, ob[:, :2], ob[:, 2], gains, ob[:, 3])
    # (H, n, 4) @ (H, 4, 2H): one batched product over the steps
    grad = np.matmul(lin.d_p.transpose(1, 0, 2), gamma[:h, :4, :])  # (H, n, 2H)
    steps = np.arange(h)
    blocks = grad.reshape(h, n, h, INPUT_DIM)  # view: [k, i, j, :] = d psi_ik / d u_j
    blocks[steps, :, steps, :] += lin.d_u.transpose(1, 0, 2)
    return lin.h, lin.value, grad.transpose(1, 0, 2)


def speed_input_floor(u_v_nom: np.ndarray | float, room: float) -> np.ndarray | float:
    """[m/s^2] The lowest u_v the barriers may plan: ``room`` below the speed loop's u_v,nom,
    or below holding the speed (u_v = 0) where that loop speeds up. A truck the barriers hold
    far below the guidance's speed has a large u_v,nom = k (v_cmd - v), and room measured from
    it alone would leave the barriers no braking at all."""
    return np.minimum(u_v_nom, 0.0) - room


def build_mpc_qp(problem: MpcProblem) -> tuple[QPData, MpcLinearization]:
    """Assemble the condensed QP (module docstring) and its linearisation.

    Rows of L: chi at steps 1..H (6 each, weighted by W1^(1/2)), then the inputs (W2^(1/2));
    rows of G: obstacle i, step k at i H + k, then the plan-rate pair of each step.
    Vectorised over the horizon, except the rollout (sequential: on floats, with its
    Jacobian entries) and the H small products of the Gamma recursion."""
    pr = problem
    h, dt = pr.horizon, pr.dt
    n_obs = len(pr.obstacles)
    n_u = INPUT_DIM * h
    n_var = n_u + n_obs * h
    tpl = _qp_template(h, n_obs)
    rollout = closed_loop_rollout(pr.s0, pr.u_bar, pr.accel_offset, pr.roll_model, dt)
    s_bar = rollout.s
    gamma = input_sensitivities(rollout.a_mat, rollout.b_mat)
    u_bar_flat = pr.u_bar.reshape(-1)

    # tracking: sqrt(W1) (chi_d,k - chi_bar,k - Gamma_chi,k (U - U_bar)), k = 1..H
    sw = np.sqrt(pr.w_state)
    su = np.sqrt(pr.w_input)
    g_chi = gamma[1:, tpl.chi, :]  # (H, 6, 2H)
    L = np.zeros((6 * h + n_u, n_var))
    l = np.empty(6 * h + n_u)
    L[: 6 * h, :n_u] = (sw[:, None] * g_chi).reshape(6 * h, n_u)
    l[: 6 * h] = (sw * (pr.ref - s_bar[1:, tpl.chi] + g_chi @ u_bar_flat)).reshape(-1)
    L.ravel()[tpl.u_diag] = su[tpl.u_input]
    l[6 * h :] = (su * pr.u_nom).reshape(-1)

    c = tpl.slack * pr.slack_weight

    G = tpl.G.copy()
    hv = np.empty(n_obs * h + 2 * h)
    if n_obs:
        h_bar, psi_bar, grad = hocbf_rows(
            s_bar, pr.u_bar, pr.accel_offset, pr.obstacles, pr.gains, gamma
        )
        grad_rows = grad.reshape(n_obs * h, n_u)
        G[: n_obs * h, :n_u] = -grad_rows
        hv[: n_obs * h] = psi_bar.reshape(-1) - grad_rows @ u_bar_flat
    else:
        h_bar = psi_bar = np.zeros((0, h))
    step = pr.u_yaw_step_max if math.isfinite(pr.u_yaw_step_max) else 1e6
    hv[n_obs * h :] = step
    hv[n_obs * h] = step + pr.u_yaw_prev  # step 0: relative to last cycle's plan
    hv[n_obs * h + 1] = step - pr.u_yaw_prev

    # BEM band on the planned yaw rate at the rollout's speed, speed band on u_v
    g = pr.roll_model.gravity
    v = np.maximum(np.hypot(s_bar[:h, 2], s_bar[:h, 3]), 0.1)
    lb = np.zeros(n_var)
    ub = np.full(n_var, np.inf)
    lb[0:n_u:2] = speed_input_floor(pr.u_nom[:, 0], pr.speed_band + pr.brake_band)
    ub[0:n_u:2] = pr.u_nom[:, 0] + pr.speed_band
    lb[1:n_u:2] = -g * math.tan(pr.roll_band[1]) / v
    ub[1:n_u:2] = -g * math.tan(pr.roll_band[0]) / v
    return QPData(L=L, l=l, c=c, G=G, h=hv, lb=lb, ub=ub), MpcLinearization(
        s_bar, gamma, psi_bar, h_bar
    )
