"""Tests for control/qp.py: both QP backends, agreement, references, reuse, failure modes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from control.qp import (
    ClarabelQP,
    CvxpyQP,
    QPData,
    QPResult,
    QPSettings,
    QPShape,
    benchmark_qp,
    make_qp_solver,
    mpc_like_shape,
    random_qp_data,
)

# Tight tolerances so that the two (differently canonicalised) formulations can be compared
# at the 1e-5 level; the production defaults are looser.
TIGHT = QPSettings(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
BACKENDS = ("clarabel", "cvxpy")
FEAS_TOL = 1e-7


def _mixed_shape(n: int, n_ineq: int, seed: int) -> QPShape:
    """Shape with n_ls = 2n (well-conditioned L) and a random mix of present/absent bounds."""
    rng = np.random.default_rng(seed)
    return QPShape(
        n_var=n,
        n_ls=2 * n,
        n_ineq=n_ineq,
        lb_mask=tuple(bool(v) for v in rng.random(n) < 0.7),
        ub_mask=tuple(bool(v) for v in rng.random(n) < 0.5),
    )


def _max_violation(d: QPData, z: np.ndarray) -> float:
    parts = [np.zeros(1), d.G @ z - d.h]
    fin_lb, fin_ub = np.isfinite(d.lb), np.isfinite(d.ub)
    parts.append(d.lb[fin_lb] - z[fin_lb])
    parts.append(z[fin_ub] - d.ub[fin_ub])
    return float(max(np.max(p) for p in parts))


def _objective(d: QPData, z: np.ndarray) -> float:
    r = d.L @ z - d.l
    return float(r @ r + d.c @ z)


# ---------------------------------------------------------------------------------------------
# Data classes
# ---------------------------------------------------------------------------------------------


def test_shape_normalises_masks_and_from_bounds() -> None:
    s = QPShape(n_var=3, n_ls=2, n_ineq=1)
    assert s.lb_mask == (True, True, True) and s.ub_mask == (True, True, True)
    assert s.n_con == 1 + 3 + 3
    s2 = QPShape.from_bounds(2, 1, lb=np.array([0.0, -np.inf, 1.0]), ub=np.full(3, np.inf))
    assert s2.lb_mask == (True, False, True) and s2.ub_mask == (False, False, False)
    assert s2.n_con == 1 + 0 + 2
    np.testing.assert_array_equal(s2.lb_index, [0, 2])
    assert QPShape(3, 2, 1, lb_mask=None) == s  # normalised masks give equal, hashable shapes
    assert hash(QPShape(3, 2, 1)) == hash(s)
    with pytest.raises(ValueError, match="lb_mask"):
        QPShape(n_var=3, n_ls=2, n_ineq=1, lb_mask=(True,))
    with pytest.raises(ValueError, match="n_var"):
        QPShape(n_var=0, n_ls=0, n_ineq=0)
    with pytest.raises(ValueError, match="G_pattern"):
        QPShape(n_var=2, n_ls=0, n_ineq=1, G_pattern=((True,),))


def _good_data() -> tuple[QPShape, QPData]:
    shape = QPShape(n_var=3, n_ls=4, n_ineq=2, ub_mask=(True, False, True))
    d = random_qp_data(shape, np.random.default_rng(0))
    return shape, d


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("L", np.zeros((4, 2))),
        ("L", np.full((4, 3), np.nan)),
        ("l", np.zeros(5)),
        ("c", np.array([0.0, np.inf, 0.0])),
        ("G", np.zeros((3, 3))),
        ("h", np.array([1.0, np.nan])),
        ("lb", np.array([0.0, -np.inf, 0.0])),  # infinite where the mask says finite
        ("ub", np.array([1.0, 1.0, 1.0])),  # finite where the mask says absent
        ("lb", np.array([np.nan, 0.0, 0.0])),
        ("ub", np.array([1.0, np.inf, -np.inf])),
    ],
)
def test_validate_names_bad_field(field: str, value: np.ndarray) -> None:
    shape, d = _good_data()
    d.validate(shape)  # the unmodified instance is fine
    kwargs = {k: getattr(d, k) for k in ("L", "l", "c", "G", "h", "lb", "ub")}
    kwargs[field] = value
    bad = QPData(**kwargs)
    with pytest.raises(ValueError, match=rf"^{field}:"):
        bad.validate(shape)
    # the solvers validate too (a malformed input is a programming error, so it does raise)
    with pytest.raises(ValueError, match=rf"^{field}:"):
        ClarabelQP(shape).solve(bad)


def test_fast_check_accepts_exactly_what_validate_accepts(monkeypatch: pytest.MonkeyPatch) -> None:
    """``QPShape.check`` (the solvers' per-cycle test) never accepts what ``validate`` rejects:
    every single-entry corruption falls through to ``validate`` and its named error, and
    good data pass without it."""
    shape = mpc_like_shape(4, 2, structured=True)
    rng = np.random.default_rng(5)
    good = random_qp_data(shape, rng)
    fields = ("L", "l", "c", "G", "h", "lb", "ub")
    with monkeypatch.context() as m:
        m.setattr(QPData, "validate", lambda self, shape=None: pytest.fail("slow path taken"))
        shape.check(good)
    outside_L = np.argwhere(~shape.L_mask)[0]
    outside_G = np.argwhere(~shape.G_mask)[0]
    n_u = 8
    corruptions: list[tuple[str, tuple[int, ...], float]] = [
        ("L", (0, 0), np.nan),
        ("L", tuple(outside_L), 1e-300),  # tiny, but outside the declared pattern
        ("G", tuple(outside_G), -2.0),
        ("G", (1, 1), np.inf),
        ("l", (3,), -np.inf),
        ("c", (0,), np.nan),
        ("h", (2,), np.nan),
        ("lb", (1,), np.nan),
        ("lb", (1,), -np.inf),  # the mask says finite
        ("lb", (0,), np.inf),
        ("ub", (0,), np.inf),
        ("ub", (n_u,), 1.0),  # finite where the mask has no bound
        ("ub", (n_u,), np.nan),
    ]
    for name, idx, value in corruptions:
        kwargs = {k: np.array(getattr(good, k)) for k in fields}
        kwargs[name][idx] = value
        bad = QPData(**kwargs)
        with pytest.raises(ValueError, match=rf"^{name}:"):
            bad.validate(shape)
        with pytest.raises(ValueError, match=rf"^{name}:"):
            shape.check(bad)
    # wrong dtype or container is not rejected by the fast test, only sent to validate
    as_lists = QPData(**{k: getattr(good, k).tolist() for k in fields})
    shape.check(as_lists)
    ClarabelQP(shape).solve(as_lists)


# ---------------------------------------------------------------------------------------------
# Correctness
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "n_ineq", "seed"), [(10, 8, 0), (25, 30, 1), (40, 60, 2), (60, 90, 3)]
)
def test_backends_agree_on_random_feasible_qps(n: int, n_ineq: int, seed: int) -> None:
    shape = _mixed_shape(n, n_ineq, seed)
    d = random_qp_data(shape, np.random.default_rng(100 + seed))
    ra = ClarabelQP(shape, TIGHT).solve(d)
    rb = CvxpyQP(shape, TIGHT).solve(d)
    assert ra.status == "solved" and rb.status == "solved"
    assert ra.backend == "clarabel" and rb.backend == "cvxpy"
    np.testing.assert_allclose(ra.z, rb.z, atol=1e-5, rtol=0)
    assert ra.objective == pytest.approx(rb.objective, rel=1e-7, abs=1e-5)
    assert ra.objective == pytest.approx(_objective(d, ra.z))
    for r in (ra, rb):
        assert _max_violation(d, r.z) < FEAS_TOL
        assert r.iterations > 0 and r.solve_ms > 0.0


@pytest.mark.parametrize("backend", BACKENDS)
def test_unconstrained_least_squares_matches_lstsq(backend: str) -> None:
    rng = np.random.default_rng(7)
    n, n_ls = 8, 20
    shape = QPShape(n_var=n, n_ls=n_ls, n_ineq=0, lb_mask=(False,) * n, ub_mask=(False,) * n)
    L, l = rng.standard_normal((n_ls, n)), rng.standard_normal(n_ls)
    d = QPData(
        L=L,
        l=l,
        c=np.zeros(n),
        G=np.zeros((0, n)),
        h=np.zeros(0),
        lb=np.full(n, -np.inf),
        ub=np.full(n, np.inf),
    )
    res = make_qp_solver(backend, shape, TIGHT).solve(d)  # type: ignore[arg-type]
    z_ref = np.linalg.lstsq(L, l, rcond=None)[0]
    assert res.status == "solved"
    np.testing.assert_allclose(res.z, z_ref, atol=1e-7)
    assert res.objective == pytest.approx(float(np.sum((L @ z_ref - l) ** 2)), rel=1e-8)

    # with a linear term the optimum solves the normal equations 2 L^T L z = 2 L^T l - c
    c = rng.standard_normal(n)
    d2 = QPData(L=L, l=l, c=c, G=d.G, h=d.h, lb=d.lb, ub=d.ub)
    res2 = make_qp_solver(backend, shape, TIGHT).solve(d2)  # type: ignore[arg-type]
    np.testing.assert_allclose(res2.z, np.linalg.solve(2 * L.T @ L, 2 * L.T @ l - c), atol=1e-7)


@pytest.mark.parametrize("backend", BACKENDS)
def test_box_constrained_matches_scipy_lsq_linear(backend: str) -> None:
    rng = np.random.default_rng(3)
    n, n_ls = 6, 12
    L, l = rng.standard_normal((n_ls, n)), 3.0 * rng.standard_normal(n_ls)
    lb = np.array([-0.5, -np.inf, -0.2, -1.0, -np.inf, 0.0])
    ub = np.array([0.5, 0.3, np.inf, 1.0, np.inf, 0.1])
    shape = QPShape.from_bounds(n_ls, 0, lb, ub)
    d = QPData(L=L, l=l, c=np.zeros(n), G=np.zeros((0, n)), h=np.zeros(0), lb=lb, ub=ub)
    res = make_qp_solver(backend, shape, TIGHT).solve(d)  # type: ignore[arg-type]
    ref = lsq_linear(L, l, bounds=(lb, ub), method="bvls", tol=1e-12)
    assert res.status == "solved"
    np.testing.assert_allclose(res.z, ref.x, atol=1e-6)
    # the reference has active bounds, so this case exercises the bound rows
    assert np.any(ref.active_mask != 0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_active_constraints_are_satisfied(backend: str) -> None:
    shape = _mixed_shape(20, 25, seed=5)
    d = random_qp_data(shape, np.random.default_rng(5))
    res = make_qp_solver(backend, shape, TIGHT).solve(d)  # type: ignore[arg-type]
    assert res.ok
    # the unconstrained minimiser is infeasible, so the constraints genuinely bind...
    z_free = np.linalg.lstsq(2 * d.L.T @ d.L, 2 * d.L.T @ d.l - d.c, rcond=None)[0]
    assert _max_violation(d, z_free) > 1e-2
    # ...and the solution satisfies all of them, with several active (slack ~ 0)
    assert _max_violation(d, res.z) < FEAS_TOL
    slack = np.concatenate(
        [
            d.h - d.G @ res.z,
            (res.z - d.lb)[np.isfinite(d.lb)],
            (d.ub - res.z)[np.isfinite(d.ub)],
        ]
    )
    assert np.sum(np.abs(slack) < 1e-6) >= 1
    # optimality: no feasible random perturbation of the solution does better
    rng = np.random.default_rng(0)
    f_opt = _objective(d, res.z)
    for _ in range(200):
        z = res.z + 1e-3 * rng.standard_normal(shape.n_var)
        if _max_violation(d, z) <= 0.0:
            assert _objective(d, z) >= f_opt - 1e-9


def test_structured_pattern_matches_dense_pattern() -> None:
    dense = mpc_like_shape(5, 3)
    sparse = mpc_like_shape(5, 3, structured=True)
    d = random_qp_data(sparse, np.random.default_rng(11))  # respects the sparse pattern
    rd = ClarabelQP(dense, TIGHT).solve(d)
    solver_s = ClarabelQP(sparse, TIGHT)
    rs = solver_s.solve(d)
    assert rd.status == rs.status == "solved"
    np.testing.assert_allclose(rs.z, rd.z, atol=1e-6)
    assert solver_s.nnz_A < ClarabelQP(dense).nnz_A
    assert solver_s.nnz_P < ClarabelQP(dense).nnz_P
    # data outside a declared pattern would be dropped silently, so it is rejected
    G_bad = d.G.copy()
    G_bad[0, -1] = 1.0
    bad = QPData(L=d.L, l=d.l, c=d.c, G=G_bad, h=d.h, lb=d.lb, ub=d.ub)
    with pytest.raises(ValueError, match=r"^G:"):
        solver_s.solve(bad)


# ---------------------------------------------------------------------------------------------
# Reuse
# ---------------------------------------------------------------------------------------------


def test_clarabel_reuses_solver_and_stays_correct() -> None:
    shape = _mixed_shape(30, 40, seed=9)
    rng = np.random.default_rng(9)
    qp = ClarabelQP(shape, TIGHT)
    assert qp.solver is None and qp.n_builds == 0
    first_solver = None
    for k in range(6):
        d = random_qp_data(shape, rng)
        if k == 5:
            # very different data scale: update() keeps the first call's equilibration, the
            # answer must still be right (only conditioning may suffer)
            d = QPData(L=100.0 * d.L, l=100.0 * d.l, c=d.c, G=1e-2 * d.G, h=1e-2 * d.h,
                       lb=d.lb, ub=d.ub)  # fmt: skip
        res = qp.solve(d)
        if first_solver is None:
            first_solver = qp.solver
        assert qp.solver is first_solver  # same Rust object: updated, not rebuilt
        fresh = ClarabelQP(shape, TIGHT).solve(d)  # independent, freshly built reference
        assert res.status == fresh.status == "solved"
        np.testing.assert_allclose(res.z, fresh.z, atol=1e-6)
    assert qp.n_builds == 1 and qp.n_updates == 5 and qp.n_solves == 6

    qp.reset()
    qp.solve(random_qp_data(shape, rng))
    assert qp.n_builds == 2 and qp.solver is not first_solver


def test_cvxpy_problem_is_dpp_and_reused() -> None:
    shape = _mixed_shape(15, 10, seed=4)
    qp = CvxpyQP(shape, TIGHT)
    assert qp.problem.is_dpp()
    assert qp.is_dpp()
    problem = qp.problem
    rng = np.random.default_rng(4)
    for _ in range(3):
        d = random_qp_data(shape, rng)
        res = qp.solve(d)
        assert res.status == "solved"
        np.testing.assert_allclose(res.z, ClarabelQP(shape, TIGHT).solve(d).z, atol=1e-5)
    assert qp.problem is problem and qp.n_solves == 3


# ---------------------------------------------------------------------------------------------
# Failure modes: never raise, NaN-free z
# ---------------------------------------------------------------------------------------------


def _assert_failed_cleanly(res: QPResult, n: int) -> None:
    assert not res.ok
    assert res.z.shape == (n,) and np.all(np.isfinite(res.z))
    assert math.isfinite(res.solve_ms)


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_inequalities_report_status(backend: str) -> None:
    n = 4
    shape = QPShape(n_var=n, n_ls=n, n_ineq=2, lb_mask=(False,) * n, ub_mask=(False,) * n)
    G = np.zeros((2, n))
    G[0, 0], G[1, 0] = 1.0, -1.0  # z0 <= -1 and z0 >= 1
    d = QPData(
        L=np.eye(n),
        l=2.0 * np.ones(n),  # target outside |z0| <= 1, so the recovered cycle has z0 active
        c=np.zeros(n),
        G=G,
        h=np.array([-1.0, -1.0]),
        lb=np.full(n, -np.inf),
        ub=np.full(n, np.inf),
    )
    qp = make_qp_solver(backend, shape)  # type: ignore[arg-type]
    res = qp.solve(d)
    _assert_failed_cleanly(res, n)
    assert res.status in {"infeasible", "almost_infeasible"}
    np.testing.assert_array_equal(res.z, np.zeros(n))
    assert res.objective == math.inf
    # the same solver object recovers on the next, feasible cycle
    ok = qp.solve(QPData(L=d.L, l=d.l, c=d.c, G=G, h=np.array([1.0, 1.0]), lb=d.lb, ub=d.ub))
    assert ok.status == "solved"
    np.testing.assert_allclose(ok.z, [1.0, 2.0, 2.0, 2.0], atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_crossed_bounds_are_infeasible(backend: str) -> None:
    shape = QPShape(n_var=3, n_ls=3, n_ineq=0)
    d = QPData(
        L=np.eye(3),
        l=np.zeros(3),
        c=np.zeros(3),
        G=np.zeros((0, 3)),
        h=np.zeros(0),
        lb=np.array([0.0, 1.0, 0.0]),
        ub=np.array([1.0, 0.0, 1.0]),
    )
    d.validate(shape)  # lb > ub is a valid (infeasible) problem, not malformed data
    res = make_qp_solver(backend, shape).solve(d)  # type: ignore[arg-type]
    _assert_failed_cleanly(res, 3)
    assert res.status in {"infeasible", "almost_infeasible"}


@pytest.mark.parametrize("backend", BACKENDS)
def test_unbounded_reports_status(backend: str) -> None:
    shape = QPShape(n_var=2, n_ls=0, n_ineq=0, lb_mask=(True, False), ub_mask=(False, False))
    d = QPData(
        L=np.zeros((0, 2)),
        l=np.zeros(0),
        c=np.array([1.0, 1.0]),
        G=np.zeros((0, 2)),
        h=np.zeros(0),
        lb=np.array([0.0, -np.inf]),
        ub=np.full(2, np.inf),
    )
    res = make_qp_solver(backend, shape).solve(d)  # type: ignore[arg-type]
    _assert_failed_cleanly(res, 2)
    assert res.status in {"unbounded", "almost_unbounded"}


@pytest.mark.filterwarnings("ignore:Solution may be inaccurate")
@pytest.mark.parametrize("backend", BACKENDS)
def test_iteration_limit_reports_status(backend: str) -> None:
    shape = _mixed_shape(20, 20, seed=6)
    d = random_qp_data(shape, np.random.default_rng(6))
    res = make_qp_solver(backend, shape, QPSettings(max_iter=1)).solve(d)  # type: ignore[arg-type]
    _assert_failed_cleanly(res, shape.n_var)
    assert res.status == "max_iter"


# ---------------------------------------------------------------------------------------------
# Factory and benchmark
# ---------------------------------------------------------------------------------------------


def test_factory() -> None:
    shape = QPShape(n_var=2, n_ls=2, n_ineq=1)
    assert isinstance(make_qp_solver("clarabel", shape), ClarabelQP)
    assert isinstance(make_qp_solver("cvxpy", shape), CvxpyQP)
    with pytest.raises(ValueError, match="backend"):
        make_qp_solver("osqp", shape)  # type: ignore[arg-type]


def test_benchmark_qp_reports_medians() -> None:
    out = benchmark_qp(mpc_like_shape(2, 2), repeats=3)
    for key in ("clarabel_median_ms", "cvxpy_median_ms", "clarabel_first_ms", "cvxpy_first_ms"):
        assert math.isfinite(out[key]) and out[key] > 0.0
    assert out["clarabel_solved_frac"] == 1.0 and out["cvxpy_solved_frac"] == 1.0
    assert out["n_var"] == 2 * 2 + 2 * 2
