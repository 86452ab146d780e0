"""Fast numpy predictor for a :class:`learning.gp.ResidualGP`, with cached factors.

For a feature vector xi (d,) [feature units], per output o (see ``learning.gp``):

    z        = (xi - x_mean) / x_scale
    k_o      = s2_o exp(-1/2 sum_i (z_i - Z_ji)^2 / l_oi^2),  j = 1..N          (N,)
    mean_o   = y_mean_o + y_scale_o k_o^T alpha_o
    var_o    = y_scale_o^2 (s2_o - k_o^T K_o^-1 k_o)     latent f; + y_scale_o^2 n2_o if
                                                           ``include_noise`` (sklearn's std^2)
    d mean_o / d xi_i = y_scale_o / x_scale_i  sum_j alpha_oj k_oj (Z_ji - z_i) / l_oi^2
    d var_o  / d xi_i = -2 y_scale_o^2 / x_scale_i  sum_j w_oj k_oj (Z_ji - z_i) / l_oi^2,
                        w_o = K_o^-1 k_o

The kernel exponents -||z - Z_j||^2_W_o / 2 = Z_j (w_o * z) - |z|^2_W_o / 2 - |Z_j|^2_W_o / 2
of all three outputs come from one matrix product. The three outputs share the training
inputs Z, so :func:`shared_point_rows` stores each point once as [Z_j, 1, -|Z_j|^2_W_o / 2
for o = 0, 1, 2] (N, d + 4), and :func:`shared_point_kernels` multiplies it by one column
per (output, query), [w_o * z, -|z|^2_W_o / 2, e_o]: N (d + 4) numbers read per product
instead of the 3 N (2 d + 1) of per-output rows (:func:`kernel_exponent_rows`, for
predictors whose outputs have their own points), which is what a one-point query costs.

Variance modes (``variance=``):

``"exact"`` (default)
    k^T K^-1 k = ||v||^2 with L v = k, a BLAS triangular solve with the model's Cholesky
    factor (dtrsv for one point, dtrsm for a batch), as scikit-learn computes it. An
    explicit K^-1 would be no faster (both are memory bound) and loses ~cond(K) eps, which
    shows when n2 << s2 (near-noiseless residuals: cond(K) ~ 1e9). Each query reads half of
    every factor (3 x 4 MB at N = 1000), ~0.2 ms per output here; a batch of H points
    (:meth:`ResidualPredictor.predict_batch`) reads them once.
``"lowrank"``
    K = U diag(lam) U^T (lam = s_i + n2 + jitter, s_i the noise-free eigenvalues) truncated
    to the r leading eigenpairs: k^T K^-1 k ~ sum_{i<=r} (u_i^T k)^2 / lam_i. Every dropped
    term is >= 0, so the approximate variance is never below the exact one (conservative),
    and since sum_i (u_i^T k)^2 / s_i <= s2 (noise-free posterior variance >= 0) the
    over-estimate is bounded:
        0 <= var_lowrank - var_exact <= y_scale^2 s2 max_{i>r} s_i / lam_i.
    r is the smallest rank with that bound <= ``lowrank_tol`` * y_scale^2 s2 (per output);
    ``variance_error_bound`` reports it. The bound is a worst case: on the paper GP
    (N = 1000) the largest actual over-estimate on 300 held-out points was below 1e-7 of it. When the noise is tiny the rank approaches
    N and this mode stops paying; an output whose rank would exceed N/2 stays exact.
    Construction costs an eigendecomposition per output (~1 s at N = 1000, one thread).

Measured here (N = 1000, d = 7, 3 outputs, one BLAS thread, shared 2-core VM; median per
call, ``benchmark_predictor``): mean 43-57 us, mean + d mean/d xi 95-125 us, mean + exact
variance 0.71-0.79 ms, the same in a batch of H = 15 0.27-0.28 ms per point; low rank
(r ~ 210-245 at ``lowrank_tol`` = 1e-3) 0.34-0.41 ms single, 0.13-0.15 ms per point batched.
The variance is memory bound (bytes of factor read per query), so only fewer bytes help.

:class:`ZeroResidual` has the same interface and predicts exactly zero (runs without a GP).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
from scipy.linalg import blas

from learning.features import DEFAULT_FEATURE_SET, FeatureSet, get_feature_set
from learning.gp import DEFAULT_SUBSET, ResidualGP, SubsetFactors
from learning.residuals import TARGET_NAMES

VarianceMode = Literal["exact", "lowrank", "subset"]

_trsv = blas.dtrsv
_trsm = blas.dtrsm


@dataclass(frozen=True, eq=False)
class Prediction:
    """GP prediction in target units. For one query (d,): ``mean``, ``variance`` (3,),
    ``mean_grad``, ``variance_grad`` (3, d); for n queries (n, d): (n, 3) and (n, 3, d).
    Gradients are None unless requested. ``variance`` includes the observation noise only
    if requested (``include_noise=True``). ``mean_droll`` (3,) / (n, 3): d mean / d roll
    with the other physical inputs held (``FeatureSet.roll_jacobian``), if requested."""

    mean: np.ndarray
    variance: np.ndarray
    mean_grad: np.ndarray | None = None
    variance_grad: np.ndarray | None = None
    mean_droll: np.ndarray | None = None

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.variance)


class ResidualModel(Protocol):
    """What the controller needs from a residual model (GP or zero)."""

    feature_set: FeatureSet

    def mean(self, features: np.ndarray) -> np.ndarray: ...

    def predict(
        self,
        features: np.ndarray,
        *,
        include_noise: bool = False,
        mean_grad: bool = False,
        variance_grad: bool = False,
        mean_roll_grad: bool = False,
    ) -> Prediction: ...

    def mean_and_grad(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def mean_grad_roll(self, features: np.ndarray) -> np.ndarray: ...

    def mean_and_roll_grad(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def mean_and_first_variance(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def output_prediction(
        self, features: np.ndarray, output: int, *, variance: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]: ...


def _inducing_factors(
    L: np.ndarray, noise: float, s2: float, m: int
) -> tuple[np.ndarray, np.ndarray, float]:
    """Subset and quadratic form of the ``"subset"`` variance for one output.

    With K = L L^T (noisy) and K_f = K - noise I (noise-free), the m points S are the pivots
    of a greedy pivoted Cholesky of K_f (each step takes the training point worst explained
    by those already taken, so S spreads over the data). The variance is the exact
    posterior variance of the GP given only the observations at S:

        var_S(z) = s2 - |L_S^-1 k_S|^2,   L_S L_S^T = K[S, S]   (m, m; K with its noise),

    which is never below the full posterior variance (conditioning on more data can only
    shrink a Gaussian's variance). The explicit triangular inverse L_S^-1 is stored (one
    matrix-vector product per query; its conditioning is sqrt(cond K_SS), not the cond K_SS
    of K_SS^-1). Returns (S (m,), L_S^-1, max_j Nystrom residual_j / s2), the
    residual K_f,jj - K_f[j, S] K_f[S, S]^-1 K_f[S, j] at the training points (0 at S).
    """
    from scipy.linalg import cholesky, solve_triangular

    K = L @ L.T
    n = K.shape[0]
    diag = K.diagonal() - noise
    G = np.zeros((m, n))
    idx = np.empty(m, dtype=int)
    for i in range(m):
        j = int(np.argmax(diag))
        idx[i] = j
        row = K[j] - G[:i, j] @ G[:i]
        row[j] -= noise  # the noise-free kernel's row
        g = row / np.sqrt(max(diag[j], 1e-300))
        G[i] = g
        diag = np.maximum(diag - g * g, 0.0)
        diag[idx[: i + 1]] = 0.0
    L_s = cholesky(K[np.ix_(idx, idx)], lower=True)
    Linv = solve_triangular(L_s, np.eye(m), lower=True)
    return idx, np.ascontiguousarray(Linv), float(diag.max() / s2)


def subset_factors(model: ResidualGP, n_subset: int = DEFAULT_SUBSET) -> SubsetFactors:
    """The ``"subset"`` variance's factors of ``model`` for m = ``n_subset`` points per
    output (:func:`_inducing_factors` on the model's Cholesky factors), on one BLAS thread:
    the greedy pivots follow the last bits of K = L L^T, which differ between thread counts
    (a different subset on 2 threads than on 1, for the shipped twin GP), and the runner
    computes on one thread (``scenarios.runner.run_scenario``)."""
    from threadpoolctl import threadpool_limits

    n = model.n_train
    if not 0 < n_subset < n:
        raise ValueError(f"n_subset must lie in (0, {n}), got {n_subset}")
    with threadpool_limits(limits=1):
        L = model.cholesky()
        parts = [
            _inducing_factors(
                np.ascontiguousarray(L[o]),
                model.noise_variance[o] + model.jitter,
                model.signal_variance[o],
                n_subset,
            )
            for o in range(3)
        ]
    return SubsetFactors(
        idx=np.stack([p[0] for p in parts]).astype(np.int64),
        linv=np.stack([p[1] for p in parts]),
        residual=np.array([p[2] for p in parts]),
    )


def kernel_exponent_rows(points: list[np.ndarray], w: np.ndarray) -> np.ndarray:
    """Rows [p W_o, -w_o / 2, -|p|^2_W_o / 2] (sum of n_o, 2d + 1) for the points p (n_o, d)
    of each output o with inverse squared length scales w (3, d): against the query row
    [z, z * z, 1] each gives -|z - p|^2_W_o / 2, the exponent of the unscaled ARD kernel."""
    return np.ascontiguousarray(
        np.concatenate([
            np.column_stack([
                pts * w[o], np.broadcast_to(-0.5 * w[o], pts.shape), -0.5 * np.sum(pts**2 * w[o], axis=1)
            ])
            for o, pts in enumerate(points)
        ])
    )  # fmt: skip


def unscaled_kernels(rows: np.ndarray, Zq: np.ndarray, n_per_output: int) -> np.ndarray:
    """exp(-|z - p|^2_W / 2) (3, n_per_output, n) for the standardised queries Zq (n, d)
    against :func:`kernel_exponent_rows` ``rows`` of n_per_output points per output."""
    arg = rows @ np.column_stack([Zq, Zq * Zq, np.ones(Zq.shape[0])]).T
    np.minimum(arg, 0.0, out=arg)  # squared distances are >= 0; clip round-off
    return np.exp(arg, out=arg).reshape(3, n_per_output, Zq.shape[0])


def shared_point_rows(points: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rows [p, 1, -|p|^2_W_0 / 2, -|p|^2_W_1 / 2, -|p|^2_W_2 / 2] (n, d + 4) of points p
    (n, d) that all three outputs share, for inverse squared length scales w (3, d)."""
    return np.ascontiguousarray(
        np.column_stack([points, np.ones(len(points)), -0.5 * (points**2) @ w.T])
    )


_ONE_HOT = np.eye(3)  # row o: e_o, the selector of output o's column of shared_point_rows
_ONE_HOT.setflags(write=False)


def shared_point_kernels(
    rows: np.ndarray, w: np.ndarray, Zq: np.ndarray, outputs: tuple[int, ...] = (0, 1, 2)
) -> np.ndarray:
    """exp(-|z - p|^2_W_o / 2) (len(outputs), n, n_points) for the standardised queries Zq
    (n, d) against :func:`shared_point_rows` ``rows`` (n_points, d + 4): one product of the
    rows [w_o * z, -|z|^2_W_o / 2, e_o] of every output o of ``outputs`` and query z with
    ``rows``^T. An exponent's round-off can leave it ~1e-12 above 0 for a query on a
    training point; exp of it is 1 + 1e-12, which the variance's clip at 0 absorbs, so
    it is not clipped here (a pass as costly as the exp)."""
    n, d = Zq.shape
    k = len(outputs)
    sel = slice(None) if outputs == (0, 1, 2) else list(outputs)  # all three: views
    wo = w[sel]  # (k, d)
    q = np.empty((k, n, d + 4))
    np.multiply(wo[:, None, :], Zq[None, :, :], out=q[:, :, :d])
    q[:, :, d] = -0.5 * ((Zq * Zq) @ wo.T).T
    q[:, :, d + 1 :] = _ONE_HOT[sel][:, None, :]  # e_o
    arg = q.reshape(k * n, d + 4) @ rows.T  # (k n, n_points)
    return np.exp(arg, out=arg).reshape(k, n, rows.shape[0])


def as_query_block(features: np.ndarray, d: int) -> tuple[np.ndarray, bool]:
    """Queries as an (n, d) block and whether one (d,) query was given."""
    x = np.asarray(features, dtype=np.float64)
    single = x.ndim == 1
    X = x[None, :] if single else x
    if X.ndim != 2 or X.shape[1] != d:
        raise ValueError(f"features must have shape ({d},) or (n, {d}), got {x.shape}")
    return X, single


def horizon_block(features: np.ndarray, d: int) -> np.ndarray:
    """An (H, d) block of queries (``predict_batch``), checked."""
    X = np.asarray(features, dtype=np.float64)
    if X.ndim != 2:
        raise ValueError(f"predict_batch needs (H, {d}) features, got {X.shape}")
    return X


class ResidualPredictor:
    """Cached evaluator of a :class:`ResidualGP` (see module docstring for the maths).

    Methods never mutate the predictor. Construction is cheap for ``"exact"`` (views of the
    model's arrays plus the cached Z W; the model rebuilds its Cholesky factors on first use
    if its file did not store them), O(N^3) for ``"lowrank"`` (an eigendecomposition per
    output, ~1-2 s at N = 1000), and for ``"subset"`` cheap when the model carries
    :class:`learning.gp.SubsetFactors` of size ``n_subset`` (a file saved with them), else
    the factors and a pivoted Cholesky (~2 s at N = 2500, :func:`subset_factors`).
    """

    def __init__(
        self,
        model: ResidualGP,
        *,
        variance: VarianceMode = "exact",
        lowrank_tol: float = 1e-3,
        n_subset: int = DEFAULT_SUBSET,
    ) -> None:
        if variance not in ("exact", "lowrank", "subset"):
            raise ValueError(f"variance must be 'exact', 'lowrank' or 'subset', got {variance!r}")
        self.model = model
        self.feature_set: FeatureSet = get_feature_set(model.feature_set)
        self.variance_mode: VarianceMode = variance
        n, d = model.x_train.shape
        self.n_train, self.dim = n, d
        self.output_names: tuple[str, ...] = TARGET_NAMES
        self._x_mean = model.x_mean.copy()
        self._inv_x_scale = 1.0 / model.x_scale
        self._y_mean = model.y_mean.copy()
        self._y_scale = model.y_scale.copy()
        self._s2 = model.signal_variance.copy()
        self._Z = np.ascontiguousarray(model.x_train)
        w = 1.0 / model.length_scales**2  # (3, d) diagonal of W per output
        self._w = w
        # (N, d + 4): every training point once, the three outputs' exponents in one product
        self._rows = shared_point_rows(self._Z, w)
        self._alpha = np.ascontiguousarray(model.alpha)  # (3, N)
        self._alpha_s2 = self._alpha * self._s2[:, None]  # folds s2 into alpha: k = s2 e
        self.noise_variance = model.noise_variance_physical()  # (3,) target units^2
        self._var_scale = self._y_scale**2
        # Per output either the Cholesky factor, as the F-contiguous upper factor L^T that the
        # BLAS triangular solvers read without a copy (exact), or the low-rank projection
        # P = diag(lam^-1/2) U_r^T. The exact path solves L v = k like scikit-learn does:
        # an explicit K^-1 loses ~cond(K) eps, which is visible when n2 << s2.
        self._chol_t: list[np.ndarray | None] = [None, None, None]
        self._proj: list[np.ndarray | None] = [None, None, None]
        self.lowrank_rank = np.full(3, n)
        self.variance_error_bound = np.zeros(3)  # target units^2, upper bound (lowrank only)
        self._ind_idx: list[np.ndarray | None] = [None, None, None]
        self._ind_B: list[np.ndarray | None] = [None, None, None]
        self.subset_residual = np.zeros(3)  # max Nystrom residual / s2 at the data (subset)
        if variance == "subset" and n_subset < n:
            # the model's own factors when they are for this m (a loaded file's), else now
            sub = model.subset
            if sub is None or sub.size != n_subset:
                sub = subset_factors(model, n_subset)
            for o in range(3):
                self._ind_idx[o], self._ind_B[o] = sub.idx[o], sub.linv[o]
                self.subset_residual[o] = sub.residual[o]
                self.lowrank_rank[o] = sub.size
        for o in range(3):
            if self._ind_idx[o] is not None:
                continue
            L = np.ascontiguousarray(model.cholesky()[o])
            if variance == "lowrank":
                lam, U = np.linalg.eigh(L @ L.T)
                lam, U = lam[::-1], U[:, ::-1]  # descending
                s = np.maximum(lam - (model.noise_variance[o] + model.jitter), 0.0)
                ratio = s / lam  # s_i / lam_i, non-increasing
                # r = smallest rank whose first dropped ratio (ratio[r]) is <= tol
                ok = np.nonzero(ratio <= lowrank_tol)[0]
                r = int(ok[0]) if ok.size else n
                if r < n // 2:  # otherwise the triangular solve is about as cheap
                    self._proj[o] = np.ascontiguousarray((U[:, :r] / np.sqrt(lam[:r])).T)
                    self.lowrank_rank[o] = r
                    self.variance_error_bound[o] = self._var_scale[o] * self._s2[o] * ratio[r]
                    continue
            self._chol_t[o] = L.T  # F-contiguous view, upper triangular
        self._roll_jac = self.feature_set.roll_jacobian()
        # d mean_o / d roll = y_scale_o [E_o . (alpha_s2_o * Z c_o) - (E_o . alpha_s2_o) z . c_o]
        # with c_o = w_o * J / x_scale (J the features' roll Jacobian): two dot products
        # per output instead of the (n, d) gradient
        self._roll_c = w * (self._roll_jac * self._inv_x_scale)  # (3, d)
        self._alpha_roll = np.ascontiguousarray(self._alpha_s2 * (self._roll_c @ self._Z.T))  # (3, N)

    # -- core -----------------------------------------------------------------------------
    def _kernel(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Standardised queries Zq (n, d) and unscaled kernel factors E (3, n, N): k = s2 E."""
        Zq = (X - self._x_mean) * self._inv_x_scale
        return Zq, shared_point_kernels(self._rows, self._w, Zq)

    def _mean_of(self, E: np.ndarray) -> np.ndarray:
        """Mean (n, 3) from the unscaled kernels E (3, n, N): one matrix product per output
        (a stacked einsum is several times slower here)."""
        m = np.empty((E.shape[1], 3))
        for o in range(3):
            m[:, o] = E[o] @ self._alpha_s2[o]
        return m * self._y_scale + self._y_mean

    def _reduction(self, E: np.ndarray, need_w: bool) -> tuple[np.ndarray, list[np.ndarray | None]]:
        """q_o = k_o^T K_o^-1 k_o (3, n) and, if ``need_w``, w_o = K_o^-1 k_o (N, n)."""
        q = np.empty((3, E.shape[1]))
        ws: list[np.ndarray | None] = [None, None, None]
        for o in range(3):
            q[o], ws[o] = self._reduction_of(E[o], o, need_w)
        return q, ws

    def _reduction_of(self, Eo: np.ndarray, o: int, need_w: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """q_o (n,) and w_o (N, n) or None for output o's unscaled kernels Eo (n, N)."""
        n_q = Eo.shape[0]
        idx = self._ind_idx[o]
        if idx is not None:
            Linv = self._ind_B[o]  # L_S^-1 (M, M), lower triangular
            # v = L_S^-1 k_S; one point as a matrix-vector product (an (M, 1) matrix
            # product costs about twice as much)
            if n_q == 1:
                v = (Linv @ (Eo[0, idx] * self._s2[o]))[:, None]  # type: ignore[operator]
            else:
                v = Linv @ (Eo[:, idx].T * self._s2[o])  # type: ignore[operator]
            w = None
            if need_w:
                w = np.zeros((self.n_train, n_q))
                w[idx] = Linv.T @ v  # type: ignore[union-attr]  # = K_SS^-1 k_S
            return np.einsum("mn,mn->n", v, v), w
        P = self._proj[o]
        if P is not None:
            pk = P @ Eo.T  # (r, n), unscaled k
            w = (P.T @ pk) * self._s2[o] if need_w else None
            return self._s2[o] ** 2 * np.einsum("rn,rn->n", pk, pk), w
        LT = self._chol_t[o]
        if n_q == 1:
            v = _trsv(LT, Eo[0] * self._s2[o], lower=0, trans=1)  # L v = k
            w = _trsv(LT, v, lower=0, trans=0)[:, None] if need_w else None  # L^T w = v
            return np.array([v @ v]), w
        V = _trsm(1.0, LT, np.asfortranarray(Eo.T * self._s2[o]), side=0, lower=0, trans_a=1)
        w = _trsm(1.0, LT, V, side=0, lower=0, trans_a=0) if need_w else None
        return np.einsum("jn,jn->n", V, V), w

    def _mean_and_droll_of(self, Eo: np.ndarray, Zq: np.ndarray, o: int) -> tuple[np.ndarray, np.ndarray]:
        """Output o's mean and d mean / d roll (n,) each from its unscaled kernels Eo (n, N)."""
        raw = Eo @ self._alpha_s2[o]
        droll = (Eo @ self._alpha_roll[o] - raw * (Zq @ self._roll_c[o])) * self._y_scale[o]
        return raw * self._y_scale[o] + self._y_mean[o], droll

    def _mean_and_droll(self, E: np.ndarray, Zq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mean and d mean / d roll (n, 3) each from the unscaled kernels E (3, n, N)."""
        parts = [self._mean_and_droll_of(E[o], Zq, o) for o in range(3)]
        return np.column_stack([m for m, _ in parts]), np.column_stack([g for _, g in parts])

    def _grad(self, coef: np.ndarray, Zq: np.ndarray, o: int) -> np.ndarray:
        """sum_j coef_jn (Z_j - z_n) W_o  for coef (N, n) -> (n, d), standardised units."""
        return (coef.T @ self._Z - coef.sum(axis=0)[:, None] * Zq) * self._w[o]

    # -- public ---------------------------------------------------------------------------
    def mean(self, features: np.ndarray) -> np.ndarray:
        """Mean residual [x_dd, y_dd, roll_dd]: (3,) for (d,) input, (n, 3) for (n, d)."""
        X, single = as_query_block(features, self.dim)
        _, E = self._kernel(X)
        m = self._mean_of(E)
        return m[0] if single else m

    def predict(
        self,
        features: np.ndarray,
        *,
        include_noise: bool = False,
        mean_grad: bool = False,
        variance_grad: bool = False,
        mean_roll_grad: bool = False,
    ) -> Prediction:
        """Mean, variance and optional gradients w.r.t. the features (see :class:`Prediction`)."""
        X, single = as_query_block(features, self.dim)
        Zq, E = self._kernel(X)
        n_q = X.shape[0]
        droll = None
        if mean_roll_grad:
            mean, droll = self._mean_and_droll(E, Zq)
        else:
            mean = self._mean_of(E)
        q, ws = self._reduction(E, variance_grad)
        var = np.maximum(self._s2[:, None] - q, 0.0).T * self._var_scale  # (n, 3)
        if include_noise:
            var = var + self.noise_variance
        mg = vg = None
        if mean_grad:
            mg = np.empty((n_q, 3, self.dim))
            for o in range(3):
                coef = (E[o] * self._alpha_s2[o]).T
                mg[:, o, :] = self._grad(coef, Zq, o) * (self._y_scale[o] * self._inv_x_scale)
        if variance_grad:
            vg = np.empty((n_q, 3, self.dim))
            for o in range(3):
                coef = E[o].T * self._s2[o] * ws[o]  # type: ignore[operator]
                g = -2.0 * self._grad(coef, Zq, o) * (self._var_scale[o] * self._inv_x_scale)
                # where the variance is clipped at zero its gradient is zero too
                g[(self._s2[o] - q[o]) <= 0.0] = 0.0
                vg[:, o, :] = g
        if single:
            return Prediction(
                mean[0], var[0], None if mg is None else mg[0], None if vg is None else vg[0],
                None if droll is None else droll[0],
            )
        return Prediction(mean, var, mg, vg, droll)

    def predict_batch(self, features: np.ndarray, **kwargs: bool) -> Prediction:
        """:meth:`predict` for an (H, d) block, e.g. the MPC horizon (one matrix product)."""
        return self.predict(horizon_block(features, self.dim), **kwargs)

    def mean_and_grad(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean, d mean / d features): (3,), (3, d) for one query; (n, 3), (n, 3, d) for n.
        Skips the variance, so it costs about twice :meth:`mean`."""
        X, single = as_query_block(features, self.dim)
        Zq, E = self._kernel(X)
        mean = self._mean_of(E)
        mg = np.empty((X.shape[0], 3, self.dim))
        for o in range(3):
            coef = (E[o] * self._alpha_s2[o]).T
            mg[:, o, :] = self._grad(coef, Zq, o) * (self._y_scale[o] * self._inv_x_scale)
        return (mean[0], mg[0]) if single else (mean, mg)

    def mean_grad_roll(self, features: np.ndarray) -> np.ndarray:
        """d mean / d roll (3,) [target units / rad] with the other features held fixed
        (``FeatureSet.roll_jacobian``); (n, 3) for (n, d) input."""
        return self.mean_and_roll_grad(features)[1]

    def mean_and_first_variance(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean (n, 3), latent variance (3,) of query 0) for (n, d) queries, from one
        kernel evaluation: a state and the points ahead of it, of which only the state's
        variance is asked (the variance is the costly part of a query)."""
        X, _ = as_query_block(features, self.dim)
        _, E = self._kernel(X)
        q, _ = self._reduction(E[:, :1], False)
        return self._mean_of(E), np.maximum(self._s2 - q[:, 0], 0.0) * self._var_scale

    def output_prediction(
        self, features: np.ndarray, output: int, *, variance: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """One output's (mean (n,), latent variance (n,) or None, d mean / d roll (n,)) for
        (n, d) queries: a third of the kernels and of the variance's reads of
        :meth:`predict` (the BEM asks the roll output alone)."""
        X, _ = as_query_block(features, self.dim)
        o = output
        Zq = (X - self._x_mean) * self._inv_x_scale
        e = shared_point_kernels(self._rows, self._w, Zq, (o,))[0]  # (n, N)
        mean, droll = self._mean_and_droll_of(e, Zq, o)
        if not variance:
            return mean, None, droll
        qv, _ = self._reduction_of(e, o)
        return mean, np.maximum(self._s2[o] - qv, 0.0) * self._var_scale[o], droll

    def mean_and_roll_grad(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean, d mean / d roll): (3,), (3,) for one query; (n, 3), (n, 3) for n. About
        the cost of :meth:`mean`."""
        X, single = as_query_block(features, self.dim)
        Zq, E = self._kernel(X)
        mean, droll = self._mean_and_droll(E, Zq)
        return (mean[0], droll[0]) if single else (mean, droll)


class ZeroResidual:
    """A residual model that predicts zero mean, zero variance and zero gradients."""

    def __init__(self, feature_set: FeatureSet | str = DEFAULT_FEATURE_SET) -> None:
        self.feature_set: FeatureSet = (
            get_feature_set(feature_set) if isinstance(feature_set, str) else feature_set
        )
        self.dim = self.feature_set.dim
        self.output_names: tuple[str, ...] = TARGET_NAMES
        self.noise_variance = np.zeros(3)
        self.variance_mode = "zero"

    def mean(self, features: np.ndarray) -> np.ndarray:
        X, single = as_query_block(features, self.dim)
        return np.zeros(3) if single else np.zeros((X.shape[0], 3))

    def predict(
        self,
        features: np.ndarray,
        *,
        include_noise: bool = False,
        mean_grad: bool = False,
        variance_grad: bool = False,
        mean_roll_grad: bool = False,
    ) -> Prediction:
        X, single = as_query_block(features, self.dim)
        lead = () if single else (X.shape[0],)
        grad = np.zeros((*lead, 3, self.dim))
        return Prediction(
            np.zeros((*lead, 3)),
            np.zeros((*lead, 3)),
            grad if mean_grad else None,
            grad.copy() if variance_grad else None,
            np.zeros((*lead, 3)) if mean_roll_grad else None,
        )

    def predict_batch(self, features: np.ndarray, **kwargs: bool) -> Prediction:
        return self.predict(np.asarray(features), **kwargs)

    def mean_and_grad(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.predict(features, mean_grad=True)
        assert p.mean_grad is not None
        return p.mean, p.mean_grad

    def mean_grad_roll(self, features: np.ndarray) -> np.ndarray:
        X, single = as_query_block(features, self.dim)
        return np.zeros(3) if single else np.zeros((X.shape[0], 3))

    def mean_and_roll_grad(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = self.mean(features)
        return m, np.zeros_like(m)

    def mean_and_first_variance(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X, _ = as_query_block(features, self.dim)
        return np.zeros((X.shape[0], 3)), np.zeros(3)

    def output_prediction(
        self, features: np.ndarray, output: int, *, variance: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        X, _ = as_query_block(features, self.dim)
        z = np.zeros(X.shape[0])
        return z, (z.copy() if variance else None), z.copy()


def benchmark_predictor(
    model: ResidualGP | ResidualPredictor,
    n_queries: int = 2000,
    *,
    horizon: int = 15,
    seed: int = 0,
    variance: VarianceMode = "exact",
) -> dict[str, float]:
    """Median wall time per call [microseconds] on one BLAS thread (threadpoolctl).

    Queries are training inputs perturbed by 0.1 standard deviation (realistic distances),
    three outputs each. Keys, one point per call: ``mean_us``, ``mean_grad_us`` (mean +
    d mean / d xi), ``mean_var_us`` (mean + latent variance), ``mean_var_grad_us`` (all
    three); ``horizon`` points per call (:meth:`ResidualPredictor.predict_batch`):
    ``batch_mean_var_us``, ``batch_mean_var_grad_us`` and their ``..._per_point_us``;
    plus ``n_train``, ``horizon``, ``n_queries``, ``lowrank_rank_max``.
    """
    from threadpoolctl import threadpool_limits

    # any predictor with ResidualPredictor's interface (learning.sparse too), or a model
    pred = ResidualPredictor(model, variance=variance) if isinstance(model, ResidualGP) else model
    gp = pred.model
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, gp.n_train, n_queries)
    Zq = gp.x_train[idx] + 0.1 * rng.standard_normal((n_queries, gp.dim))
    Xq = Zq * gp.x_scale + gp.x_mean
    n_batches = max(1, n_queries // horizon)
    Xb = [Xq[i * horizon : (i + 1) * horizon] for i in range(n_batches)]
    Xb = [b for b in Xb if b.shape[0] == horizon] or [Xq[:horizon]]

    def median_us(fn: Any, args: list[np.ndarray]) -> float:
        for a in args[:20]:  # warm caches and the allocator
            fn(a)
        ts = np.empty(len(args))
        for i, a in enumerate(args):
            t0 = time.perf_counter()
            fn(a)
            ts[i] = time.perf_counter() - t0
        return float(np.median(ts) * 1e6)

    # One thread: on a shared 2-core machine two BLAS threads made the variance 20x slower
    # (DESIGN 2c), and the control loop runs pinned the same way.
    with threadpool_limits(limits=1):
        rows = list(Xq)
        out = {
            "mean_us": median_us(pred.mean, rows),
            "mean_grad_us": median_us(pred.mean_and_grad, rows),
            "mean_var_us": median_us(lambda x: pred.predict(x), rows),
            "mean_var_grad_us": median_us(lambda x: pred.predict(x, mean_grad=True), rows),
            "batch_mean_var_us": median_us(lambda b: pred.predict_batch(b), Xb),
            "batch_mean_var_grad_us": median_us(
                lambda b: pred.predict_batch(b, mean_grad=True), Xb
            ),
        }
    out["batch_mean_var_per_point_us"] = out["batch_mean_var_us"] / horizon
    out["batch_mean_var_grad_per_point_us"] = out["batch_mean_var_grad_us"] / horizon
    out["n_train"] = float(gp.n_train)
    out["horizon"] = float(horizon)
    out["n_queries"] = float(n_queries)
    out["lowrank_rank_max"] = float(np.max(pred.lowrank_rank))
    if pred.variance_mode != "exact":
        exact = ResidualPredictor(gp, variance="exact")
        held = Xq[: min(500, n_queries)]
        out.update(variance_error(pred, exact, held))
        # the approximate modes' means are exact except the sparse posterior's
        mean_err = np.abs(pred.mean(held) - exact.mean(held)) / (pred._y_scale * np.sqrt(pred._s2))
        out["mean_err_prior_max"] = float(mean_err.max())
        out["mean_err_prior_p50"] = float(np.median(mean_err))
    return out


def variance_error(
    approx: ResidualPredictor, exact: ResidualPredictor, features: np.ndarray
) -> dict[str, float]:
    """Error of an approximate latent variance against the exact one at ``features`` (n, d),
    worst over the three outputs:

    * ``var_err_prior_max`` / ``var_err_prior_p50``: |var_a - var_e| / prior variance
      (y_scale^2 s2), max and median,
    * ``std_rel_err_max`` / ``std_rel_err_p95``: |sigma_a / sigma_e - 1|,
    * ``std_obs_rel_err_max`` / ``std_obs_rel_err_p95``: the same for the standard
      deviation of a new observation (variance + noise n2), what coverage is judged on,
    * ``var_underestimate_frac``: fraction of (point, output) pairs with var_a < var_e
      (a too-small variance is the unsafe direction).
    """
    a = approx.predict(features).variance
    e = exact.predict(features).variance
    prior = approx._var_scale * approx._s2  # (3,)
    rel_prior = np.abs(a - e) / prior
    std_rel = np.abs(np.sqrt(a) / np.sqrt(np.maximum(e, 1e-300)) - 1.0)
    n2 = approx.noise_variance
    std_obs = np.abs(np.sqrt(a + n2) / np.sqrt(e + n2) - 1.0)
    return {
        "std_obs_rel_err_max": float(std_obs.max()),
        "std_obs_rel_err_p95": float(np.percentile(std_obs, 95)),
        "var_err_prior_max": float(rel_prior.max()),
        "var_err_prior_p50": float(np.median(rel_prior)),
        "std_rel_err_max": float(std_rel.max()),
        "std_rel_err_p95": float(np.percentile(std_rel, 95)),
        "var_underestimate_frac": float(np.mean(a < e * (1 - 1e-9))),
    }
