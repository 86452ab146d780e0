"""Physics and maths of control/: Jacobians against finite differences, barrier and BEM
properties, the QP built once and solved two ways."""

from __future__ import annotations

import math

import numpy as np
import pytest

import control
from control import nominal
from control.barriers import (
    HocbfGains,
    obstacle_hocbf,
    roll_barrier,
    roll_input_interval,
    roll_rate_barrier,
)
from control.bem import bem_gradient, bem_newton
from control.mpc import (
    MpcObstacle,
    MpcProblem,
    RollLoopModel,
    build_mpc_qp,
    closed_loop_step,
    mpc_shape,
)
from control.params import TruckParams
from control.qp import ClarabelQP, CvxpyQP

P = TruckParams.paper_nominal()


def fd(fun, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        cols.append((np.asarray(fun(x + e)) - np.asarray(fun(x - e))) / (2 * eps))
    return np.stack(cols, axis=-1)


def test_control_is_this_project() -> None:
    # python-control is also imported as "control": ours must win in this environment.
    assert getattr(control, "SKISTUNT_CONTROL", False)


def test_balance_angle_of_table1() -> None:
    assert math.degrees(TruckParams.paper_table1().phi_g) == pytest.approx(40.76, abs=0.01)


@pytest.mark.parametrize("roll,speed,u", [(0.1, 2.5, 0.3), (-0.4, 4.0, -0.8), (0.0, 1.5, 1.2)])
def test_roll_accel_jacobian_matches_fd(roll: float, speed: float, u: float) -> None:
    j = nominal.roll_accel_jacobian(P, roll, speed, u)
    num = fd(lambda z: nominal.roll_accel(P, z[0], z[1], z[2]), np.array([roll, speed, u]))
    np.testing.assert_allclose(j, num, rtol=1e-6, atol=1e-6)


def test_planar_accel_jacobian_matches_fd() -> None:
    z0 = np.array([2.3, 0.7, 0.4, -0.9])
    j = nominal.planar_accel_jacobian(*z0)
    num = fd(lambda z: nominal.planar_accel(*z), z0)
    np.testing.assert_allclose(j, num, rtol=1e-6, atol=1e-7)


def test_steer_yaw_rate_round_trip() -> None:
    for steer in (-0.4, -0.05, 0.2, 0.5):
        r = nominal.yaw_rate_from_steer(P, 3.0, steer, 0.1)
        assert nominal.steer_from_yaw_rate(P, 3.0, r, 0.1) == pytest.approx(steer, abs=1e-12)


def test_closed_loop_step_jacobians_match_fd() -> None:
    m = RollLoopModel(
        kp=35, kd=12, k_gravity=42.8, k_steer=4.36, gravity=9.81, roll_mu=0.1, roll_e_offset=0.01
    )
    s0 = np.array([1.0, 2.0, 1.5, 1.8, 0.05, 0.2])
    u0 = np.array([0.1, 0.3])
    off = np.array([0.05, -0.02])
    lin = closed_loop_step(s0, u0, off, m, 0.02)
    np.testing.assert_allclose(
        lin.a_mat, fd(lambda s: closed_loop_step(s, u0, off, m, 0.02).s_next, s0), atol=1e-7
    )
    np.testing.assert_allclose(
        lin.b_mat, fd(lambda u: closed_loop_step(s0, u, off, m, 0.02).s_next, u0), atol=1e-7
    )
    np.testing.assert_allclose(
        lin.da_ds, fd(lambda s: closed_loop_step(s, u0, off, m, 0.02).accel, s0), atol=1e-6
    )


def test_closed_loop_roll_prediction_counter_steers() -> None:
    """Planning a left turn (u_yaw > 0) first accelerates the truck to the right: the
    non-minimum-phase response the MPC must see (DESIGN 2c)."""
    m = RollLoopModel(kp=35, kd=12, k_gravity=42.8, k_steer=4.36, gravity=9.81)
    s0 = np.array([0.0, 0.0, 2.5, 0.0, 0.0, 0.0])
    lat_now = closed_loop_step(s0, np.array([0.0, 0.5]), np.zeros(2), m, 0.02).accel[1]
    assert lat_now < 0


def test_obstacle_hocbf_gradients_match_fd() -> None:
    gains = HocbfGains.from_poles(1.0, 2.0)
    c = np.array([5.0, 5.0])
    p0 = np.array([1.0, 1.5, 1.6, 1.9])
    u0 = np.array([0.2, 0.3])
    off = np.array([0.05, 0.1])
    lin = obstacle_hocbf(p0, u0, off, c, 3.0, gains)
    np.testing.assert_allclose(
        lin.d_p, fd(lambda p: obstacle_hocbf(p, u0, off, c, 3.0, gains).value, p0), atol=1e-5
    )
    np.testing.assert_allclose(
        lin.d_u, fd(lambda u: obstacle_hocbf(p0, u, off, c, 3.0, gains).value, u0), atol=1e-6
    )


def test_obstacle_barrier_is_positive_outside() -> None:
    gains = HocbfGains.from_poles(1.0, 2.0)
    far = obstacle_hocbf(
        np.array([0.0, 0.0, 1.0, 0.0]), np.zeros(2), np.zeros(2), np.array([10.0, 0.0]), 3.0, gains
    )
    inside = obstacle_hocbf(
        np.array([9.0, 0.0, 1.0, 0.0]), np.zeros(2), np.zeros(2), np.array([10.0, 0.0]), 3.0, gains
    )
    assert far.h > 0 > inside.h


def test_head_on_singularity_has_no_yaw_authority() -> None:
    """L_G L_F h = 2 v [(y - yc) cos yaw - (x - xc) sin yaw] vanishes pointing at the centre."""
    gains = HocbfGains.from_poles(1.0, 2.0)
    v = 2.5
    lin = obstacle_hocbf(
        np.array([0.0, 0.0, v / math.sqrt(2), v / math.sqrt(2)]),
        np.zeros(2),
        np.zeros(2),
        np.array([5.0, 5.0]),
        3.0,
        gains,
    )
    assert abs(lin.d_u[1]) < 1e-9


def test_paper_gains_have_complex_poles() -> None:
    assert not HocbfGains.paper(1.0, 1.5).has_real_poles()
    assert HocbfGains.from_poles(1.0, 2.0).has_real_poles()
    with pytest.raises(ValueError):
        HocbfGains.from_poles(-1.0, 2.0)


@pytest.mark.parametrize("speed,u", [(1.5, 0.4), (3.0, -0.6), (5.0, 0.2), (2.0, 0.0)])
def test_bem_newton_is_a_root(speed: float, u: float) -> None:
    def residual(roll: float) -> tuple[float, float]:  # a smooth learned-like term
        return 0.3 * math.sin(2 * roll) + 0.1, 0.6 * math.cos(2 * roll)

    r = bem_newton(P, speed, u, residual, tol=1e-9)
    f = (
        nominal.roll_drift(P, r.roll_e)
        + residual(r.roll_e)[0]
        + nominal.roll_gain(P, r.roll_e, speed) * u
    )
    assert r.converged and abs(f) < 1e-9 and r.iterations <= 5
    plain = bem_newton(P, speed, u)
    assert plain.roll_e == pytest.approx(nominal.balance_roll_closed_form(P, speed, u), abs=1e-12)


def test_bem_paper_gradient_in_degrees_converges() -> None:
    seed = math.radians(3.0)  # away from the root
    r = bem_gradient(P, 3.0, 0.4, seed=seed, alpha=0.05, eps=0.005)
    assert r.converged
    assert r.roll_e == pytest.approx(nominal.balance_roll_closed_form(P, 3.0, 0.4), abs=0.02)


@pytest.mark.parametrize(
    "roll,rate", [(-0.3, 0.6), (0.05, 0.5), (0.08, -0.4), (-0.7, 0.0), (0.0, 0.85)]
)
def test_roll_filter_interval_satisfies_both_cbfs(roll: float, rate: float) -> None:
    gains = HocbfGains.from_poles(8.0, 8.0)
    drift, gain = nominal.roll_drift(P, roll), nominal.roll_gain(P, roll, 3.0)
    kw = dict(
        roll_max=math.radians(5.0),
        roll_rate_max=math.radians(50.0),
        phi_g=P.phi_g,
        gains=gains,
        rate_pole=8.0,
    )
    iv = roll_input_interval(roll, rate, drift, gain, **kw)
    candidates = [u for u in np.linspace(-5, 5, 201) if iv.lo <= u <= iv.hi]
    assert candidates, "interval empty in a reachable state"
    for u in candidates:
        rdd = drift + gain * u
        s = roll + P.phi_g
        h = roll_barrier(roll, kw["roll_max"], P.phi_g)
        h_d = -2 * s * rate
        h_dd = -2 * rate**2 - 2 * s * rdd
        assert h_dd + gains.k1 * h_d + gains.k0 * h >= -1e-9
        hr = roll_rate_barrier(rate, kw["roll_rate_max"])
        assert -2 * rate * rdd + 8.0 * hr >= -1e-9


def _mpc_problem(h: int, n_obs: int, rng: np.random.Generator) -> MpcProblem:
    m = RollLoopModel(kp=35, kd=12, k_gravity=42.8, k_steer=4.36, gravity=9.81)
    obs = tuple(MpcObstacle(5.0 + 3 * i, 5.0 + rng.normal(), 3.0) for i in range(n_obs))
    u_nom = np.tile([0.0, 0.1], (h, 1))
    ref = np.zeros((h, 6))
    for k in range(h):
        ref[k] = [0.05 * (k + 1), 0.05 * (k + 1), 0.0, 1.77, 1.77, 0.0]
    return MpcProblem(
        dt=0.02,
        s0=np.array([0.0, 0.0, 1.77, 1.77, 0.0, 0.0]),
        u_bar=u_nom.copy(),
        u_nom=u_nom,
        ref=ref,
        accel_offset=np.zeros((h, 2)),
        roll_model=m,
        obstacles=obs,
        gains=HocbfGains.from_poles(1.0, 2.0),
        w_state=np.array([20, 20, 20, 10, 10, 10.0]),
        w_input=np.array([5, 5.0]),
        slack_weight=1e4,
        roll_band=(-0.17, 0.17),
        speed_band=0.2,
        u_yaw_step_max=0.1,
    )


@pytest.mark.parametrize("h,n_obs", [(1, 1), (5, 1), (10, 3)])
def test_mpc_qp_same_solution_both_backends(h: int, n_obs: int) -> None:
    rng = np.random.default_rng(h)
    shape = mpc_shape(h, n_obs)
    fast, ref = ClarabelQP(shape), CvxpyQP(shape)
    for _ in range(3):  # built once, solved with new data each time
        data, _ = build_mpc_qp(_mpc_problem(h, n_obs, rng))
        data.validate(shape)
        a, b = fast.solve(data), ref.solve(data)
        assert a.status == b.status == "solved"
        np.testing.assert_allclose(a.z, b.z, atol=1e-4)
    assert fast.n_builds == 1


def test_brake_band_lets_the_barrier_slow_down_instead_of_using_slack() -> None:
    """Obstacle dead ahead and close, the yaw rate held near 0 (a narrow BEM band): no turn
    clears it. With the braking room the plan brakes (u_v below the speed loop's, at most
    brake_band more) and needs less slack; without it u_v stays in the speed band."""
    from dataclasses import replace

    m = RollLoopModel(kp=35, kd=12, k_gravity=42.8, k_steer=4.36, gravity=9.81)
    h = 5
    u_nom = np.zeros((h, 2))
    ref = np.array([[2.5 * 0.02 * (k + 1), 0.0, 0.0, 2.5, 0.0, 0.0] for k in range(h)])
    base = MpcProblem(
        dt=0.02, s0=np.array([0.0, 0.0, 2.5, 0.0, 0.0, 0.0]), u_bar=u_nom.copy(), u_nom=u_nom,
        ref=ref, accel_offset=np.zeros((h, 2)), roll_model=m,
        obstacles=(MpcObstacle(4.0, 0.0, 2.5),), gains=HocbfGains.from_poles(1.0, 2.0),
        w_state=np.array([20, 20, 20, 10, 10, 10.0]), w_input=np.array([5, 5.0]),
        slack_weight=1e4, roll_band=(-0.005, 0.005), speed_band=0.2,
    )  # fmt: skip
    shape = mpc_shape(h, 1)
    solver = ClarabelQP(shape)

    def solve(brake: float) -> tuple[np.ndarray, float]:
        data, _ = build_mpc_qp(replace(base, brake_band=brake))
        res = solver.solve(data)
        assert res.status == "solved"
        return res.z[: 2 * h].reshape(h, 2), float(np.sum(res.z[2 * h :]))

    plan0, slack0 = solve(0.0)
    plan1, slack1 = solve(1.3)
    assert slack0 > 0  # without braking the barrier cannot be met
    assert np.all(plan0[:, 0] >= -0.2 - 1e-6)
    assert plan1[0, 0] < -0.2 - 1e-3 and np.all(plan1[:, 0] >= -1.5 - 1e-6)
    assert slack1 < slack0
