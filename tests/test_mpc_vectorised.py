"""The vectorised MPC builder (control/mpc.py) against a per-step reference and finite
differences: same QP to round-off on random problems (horizons 1-15, 0-3 obstacles)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control.barriers import HocbfGains, obstacle_hocbf, obstacle_hocbf_batch
from control.mpc import (
    CHI_FROM_S,
    MpcObstacle,
    MpcProblem,
    RollLoopModel,
    build_mpc_qp,
    closed_loop_rollout,
    closed_loop_step,
    input_sensitivities,
    mpc_shape,
)

CASES = [(1, 0), (1, 1), (2, 3), (5, 0), (5, 2), (10, 1), (15, 1), (15, 3)]


def _random_problem(h: int, n_obs: int, rng: np.random.Generator) -> MpcProblem:
    """A cycle's problem around a truck at 1.5-4 m/s, obstacles ahead, every term nonzero."""
    speed, yaw = rng.uniform(1.5, 4.0), rng.uniform(-math.pi, math.pi)
    s0 = np.array(
        [*rng.normal(0, 2, 2), speed * math.cos(yaw), speed * math.sin(yaw), *rng.normal(0, 0.1, 2)]
    )
    ahead = s0[:2] + rng.uniform(3, 8, (n_obs, 1)) * np.array([math.cos(yaw), math.sin(yaw)])
    obs = tuple(
        MpcObstacle(float(x), float(y), rng.uniform(1.0, 3.0), rng.uniform(0.0, 0.3))
        for x, y in ahead + rng.normal(0, 1.5, (n_obs, 2))
    )
    u_nom = np.column_stack([rng.normal(0, 0.3, h), rng.normal(0, 0.4, h)])
    ref = rng.normal(0, 1, (h, 6)) + s0[list(CHI_FROM_S)]
    return MpcProblem(
        dt=0.02,
        s0=s0,
        u_bar=u_nom + rng.normal(0, 0.05, (h, 2)),
        u_nom=u_nom,
        ref=ref,
        accel_offset=rng.normal(0, 0.3, (h, 2)),
        roll_model=RollLoopModel(
            kp=35,
            kd=12,
            k_gravity=42.8,
            k_steer=4.36,
            gravity=9.81,
            roll_mu=0.3,
            roll_e_offset=0.02,
        ),
        obstacles=obs,
        gains=HocbfGains.from_poles(1.0, 2.0),
        w_state=rng.uniform(5, 20, 6),
        w_input=rng.uniform(1, 5, 2),
        slack_weight=1e4,
        roll_band=(-0.17, 0.2),
        speed_band=0.2,
        u_yaw_prev=float(rng.normal(0, 0.3)),
        u_yaw_step_max=float(rng.choice([0.1, math.inf])),
    )


def _reference_qp(pr: MpcProblem) -> dict[str, np.ndarray]:
    """The QP of ``build_mpc_qp`` built step by step, row by row, from the one-point
    functions (``closed_loop_step``, scalar ``obstacle_hocbf``): the readable reference."""
    h, n_obs, dt = pr.horizon, len(pr.obstacles), pr.dt
    n_u = 2 * h
    n_var = n_u + n_obs * h
    s_bar, gamma = [np.asarray(pr.s0, float)], [np.zeros((6, n_u))]
    for k in range(h):
        lin = closed_loop_step(s_bar[k], pr.u_bar[k], pr.accel_offset[k], pr.roll_model, dt)
        s_bar.append(lin.s_next)
        nxt = lin.a_mat @ gamma[k]
        nxt[:, 2 * k : 2 * k + 2] += lin.b_mat
        gamma.append(nxt)
    u_flat = pr.u_bar.reshape(-1)
    sw, su = np.sqrt(pr.w_state), np.sqrt(pr.w_input)
    L, l = np.zeros((6 * h + n_u, n_var)), np.zeros(6 * h + n_u)
    chi = list(CHI_FROM_S)
    for k in range(1, h + 1):
        rows = slice(6 * (k - 1), 6 * k)
        L[rows, :n_u] = sw[:, None] * gamma[k][chi]
        l[rows] = sw * (pr.ref[k - 1] - s_bar[k][chi] + gamma[k][chi] @ u_flat)
    for k in range(h):
        for j in range(2):
            L[6 * h + 2 * k + j, 2 * k + j] = su[j]
            l[6 * h + 2 * k + j] = su[j] * pr.u_nom[k, j]
    G, hv = np.zeros((n_obs * h + 2 * h, n_var)), np.zeros(n_obs * h + 2 * h)
    psi_bar, h_bar = np.zeros((n_obs, h)), np.zeros((n_obs, h))
    for i, ob in enumerate(pr.obstacles):
        for k in range(h):
            b = obstacle_hocbf(
                s_bar[k][:4],
                pr.u_bar[k],
                pr.accel_offset[k],
                np.array([ob.x, ob.y]),
                ob.rho,
                pr.gains,
                ob.h_margin,
            )
            psi_bar[i, k], h_bar[i, k] = b.value, b.h
            grad = b.d_p @ gamma[k][:4]
            grad[2 * k : 2 * k + 2] += b.d_u
            G[i * h + k, :n_u], G[i * h + k, n_u + i * h + k] = -grad, -1.0
            hv[i * h + k] = b.value - grad @ u_flat
    step = pr.u_yaw_step_max if math.isfinite(pr.u_yaw_step_max) else 1e6
    for k in range(h):
        for j, sign in enumerate((1.0, -1.0)):
            row = n_obs * h + 2 * k + j
            G[row, 2 * k + 1] = sign
            if k > 0:
                G[row, 2 * k - 1] = -sign
            hv[row] = step if k > 0 else step + sign * pr.u_yaw_prev
    lb, ub = np.zeros(n_var), np.full(n_var, np.inf)
    for k in range(h):
        v = max(math.hypot(s_bar[k][2], s_bar[k][3]), 0.1)
        lb[2 * k] = min(pr.u_nom[k, 0], 0.0) - pr.speed_band - pr.brake_band  # (speed_input_floor)
        ub[2 * k] = pr.u_nom[k, 0] + pr.speed_band
        lb[2 * k + 1] = -pr.roll_model.gravity * math.tan(pr.roll_band[1]) / v
        ub[2 * k + 1] = -pr.roll_model.gravity * math.tan(pr.roll_band[0]) / v
    c = np.concatenate([np.zeros(n_u), np.full(n_obs * h, pr.slack_weight)])
    return {
        **dict(L=L, l=l, c=c, G=G, h=hv, lb=lb, ub=ub),
        **dict(s_bar=np.array(s_bar), gamma=np.array(gamma), psi_bar=psi_bar, h_bar=h_bar),
    }


def _close(a: np.ndarray, b: np.ndarray, name: str, rtol: float = 1e-10) -> None:
    """Agreement to round-off relative to the array's scale (psi is ~1e2, L ~1e0)."""
    assert a.shape == b.shape, name
    np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=name)
    fin = np.isfinite(a)
    scale = max(1.0, float(np.max(np.abs(b[fin]), initial=0.0)))
    np.testing.assert_allclose(a[fin], b[fin], rtol=0, atol=rtol * scale, err_msg=name)


@pytest.mark.parametrize("h,n_obs", CASES)
def test_build_matches_per_step_reference(h: int, n_obs: int) -> None:
    rng = np.random.default_rng(100 * h + n_obs)
    shape = mpc_shape(h, n_obs)
    for _ in range(5):
        pr = _random_problem(h, n_obs, rng)
        data, lin = build_mpc_qp(pr)
        data.validate(shape)  # shapes, masks and the declared sparsity
        ref = _reference_qp(pr)
        for name in ("L", "l", "c", "G", "h", "lb", "ub"):
            _close(getattr(data, name), ref[name], name)
        for name in ("s_bar", "gamma", "psi_bar", "h_bar"):
            _close(getattr(lin, name), ref[name], name)


def test_build_does_not_mutate_the_cached_template() -> None:
    rng = np.random.default_rng(7)
    a, _ = build_mpc_qp(_random_problem(5, 2, rng))
    a.G[:] = 123.0  # a caller may scribble on its QP data
    pr = _random_problem(5, 2, rng)
    _close(build_mpc_qp(pr)[0].G, _reference_qp(pr)["G"], "G")


@pytest.mark.parametrize("n_obs", [0, 1, 3])
def test_hocbf_batch_matches_scalar(n_obs: int) -> None:
    rng = np.random.default_rng(n_obs)
    h = 7
    p = np.column_stack([rng.normal(0, 3, (h, 2)), rng.normal(0, 2, (h, 2))])
    u, off = rng.normal(0, 0.5, (h, 2)), rng.normal(0, 0.3, (h, 2))
    centers, rho, margin = (
        rng.normal(0, 3, (n_obs, 2)),
        rng.uniform(1, 3, n_obs),
        rng.uniform(0, 1, n_obs),
    )
    gains = HocbfGains.paper()
    b = obstacle_hocbf_batch(p, u, off, centers, rho, gains, margin)
    assert b.value.shape == (n_obs, h) and b.d_p.shape == (n_obs, h, 4)
    for i in range(n_obs):
        for k in range(h):
            s = obstacle_hocbf(p[k], u[k], off[k], centers[i], rho[i], gains, margin[i])
            for name in ("h", "h_dot", "value"):
                assert getattr(b, name)[i, k] == pytest.approx(
                    getattr(s, name), rel=1e-13, abs=1e-12
                )
            np.testing.assert_allclose(b.d_p[i, k], s.d_p, rtol=1e-13, atol=1e-12)
            np.testing.assert_allclose(b.d_u[i, k], s.d_u, rtol=1e-13, atol=1e-12)


def test_rollout_is_the_chain_of_single_steps() -> None:
    rng = np.random.default_rng(3)
    pr = _random_problem(12, 0, rng)
    ro = closed_loop_rollout(pr.s0, pr.u_bar, pr.accel_offset, pr.roll_model, pr.dt)
    s = pr.s0
    for k in range(pr.horizon):
        one = closed_loop_step(s, pr.u_bar[k], pr.accel_offset[k], pr.roll_model, pr.dt)
        np.testing.assert_array_equal(ro.s[k + 1], one.s_next)
        for name in ("a_mat", "b_mat", "accel", "da_ds", "da_du"):
            np.testing.assert_array_equal(getattr(ro, name)[k], getattr(one, name), err_msg=name)
        s = one.s_next


def test_da_du_matches_fd() -> None:
    m = RollLoopModel(kp=35, kd=12, k_gravity=42.8, k_steer=4.36, gravity=9.81, roll_mu=0.1)
    s0, u0, off = np.array([1.0, 2.0, 1.5, 1.8, 0.05, 0.2]), np.array([0.1, 0.3]), np.zeros(2)
    eps = 1e-6
    fd = np.column_stack(
        [
            (
                closed_loop_step(s0, u0 + eps * e, off, m, 0.02).accel
                - closed_loop_step(s0, u0 - eps * e, off, m, 0.02).accel
            )
            / (2 * eps)
            for e in np.eye(2)
        ]
    )
    np.testing.assert_allclose(closed_loop_step(s0, u0, off, m, 0.02).da_du, fd, atol=1e-6)


@pytest.mark.parametrize("h,n_obs", [(5, 2), (15, 1)])
def test_qp_rows_match_finite_differences_of_the_rollout(h: int, n_obs: int) -> None:
    """Gamma (hence L) and the HOCBF rows of G are the derivatives of the nonlinear rollout
    and barrier with respect to the stacked inputs U, checked without any linearisation."""
    rng = np.random.default_rng(h + n_obs)
    pr = _random_problem(h, n_obs, rng)
    data, lin = build_mpc_qp(pr)

    def states_and_psi(u_flat: np.ndarray) -> np.ndarray:
        u = u_flat.reshape(h, 2)
        s = closed_loop_rollout(pr.s0, u, pr.accel_offset, pr.roll_model, pr.dt).s
        psi = [
            obstacle_hocbf(
                s[k, :4],
                u[k],
                pr.accel_offset[k],
                np.array([o.x, o.y]),
                o.rho,
                pr.gains,
                o.h_margin,
            ).value
            for o in pr.obstacles
            for k in range(h)
        ]
        return np.concatenate([s.reshape(-1), psi])

    u0, eps = pr.u_bar.reshape(-1), 1e-6
    jac = np.column_stack(
        [
            (states_and_psi(u0 + eps * e) - states_and_psi(u0 - eps * e)) / (2 * eps)
            for e in np.eye(2 * h)
        ]
    )
    n_s = 6 * (h + 1)
    np.testing.assert_allclose(lin.gamma.reshape(n_s, 2 * h), jac[:n_s], atol=1e-6)
    np.testing.assert_allclose(-data.G[: n_obs * h, : 2 * h], jac[n_s:], rtol=1e-6, atol=1e-5)


def test_sensitivities_are_causal() -> None:
    rng = np.random.default_rng(11)
    pr = _random_problem(6, 0, rng)
    ro = closed_loop_rollout(pr.s0, pr.u_bar, pr.accel_offset, pr.roll_model, pr.dt)
    gamma = input_sensitivities(ro.a_mat, ro.b_mat)
    for k in range(7):
        assert not np.any(gamma[k][:, 2 * k :])  # s_k does not depend on u_k, u_k+1, ...
        if k:
            np.testing.assert_array_equal(gamma[k][:, 2 * k - 2 : 2 * k], ro.b_mat[k - 1])
