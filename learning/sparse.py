"""Sparse GP posterior on all the training data (FITC), for the control loop.

The exact posterior of a :class:`learning.gp.ResidualGP` evaluates its kernel at all N
training points per query (N = 1000-2500: ~0.4-0.6 ms for the three outputs here). A sparse
posterior keeps the hyperparameters of the scikit-learn fit and conditions on every
training point through M << N inducing inputs U_o per output (the M points of a greedy
pivoted Cholesky of the noise-free kernel, ``learning.predictor.subset_factors``: each pivot
is the training point the ones before it explain worst, so U spreads over the data).

FITC (Snelson & Ghahramani 2006), per output, standardised units, kernel k (s2, ARD):

    Q_ff = K_fu K_uu^-1 K_uf,   Lambda = diag(K_ff - Q_ff) + n2        (N,)
    Sigma = (K_uu + K_uf Lambda^-1 K_fu)^-1
    mean(x) = k_u(x)^T Sigma K_uf Lambda^-1 t           = k_u(x)^T a
    var(x)  = s2 - k_u^T K_uu^-1 k_u + k_u^T Sigma k_u  = s2 - |R k_u(x)|^2

with t = K alpha the standardised targets (recovered from the model's alpha), and
R^T R = K_uu^-1 - Sigma (positive semi-definite: Sigma <= K_uu^-1). Numerically, with
L_u L_u^T = K_uu, V = L_u^-1 K_uf and A = I + V Lambda^-1 V^T = L_A L_A^T:

    a = L_u^-T A^-1 V Lambda^-1 t,   I - A^-1 = C C^T (A's eigenvectors),  R = C^T L_u^-1.

Only |R k| enters the variance, so R is stored as the upper-triangular T of its QR
factorisation R = Q T (|R k| = |T k| for orthogonal Q): a triangular product reads half the
numbers of a dense one, and the variance is memory bound (three dense (M, M) factors at
M = 250 are 1.5 MB, more than this machine's 1.25 MB of L2 per core; the triangles fit).
A query costs three kernels of M points, an (M,)-product for the mean and a triangular one
for the variance per output (``python -m learning.bench`` gives the times). Where the
inducing points explain the data (the Nystrom residual at them is ~0), mean and variance
agree with the exact posterior; away from them FITC's variance grows back to the prior.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.linalg import blas, cho_solve, cholesky, eigh, qr, solve_triangular

from learning.features import FeatureSet, get_feature_set
from learning.gp import ResidualGP
from learning.predictor import (
    Prediction,
    ResidualPredictor,
    as_query_block,
    horizon_block,
    kernel_exponent_rows,
    subset_factors,
    unscaled_kernels,
)
from learning.residuals import TARGET_NAMES

JITTER = 1e-8  # relative to s2, on K_uu
# M per output. The variance's triangular products grow as M^2: on a 2-core Haswell VM a
# horizon batch of 15 takes 0.24-0.25 ms at M = 200 and 0.17-0.20 ms at M = 150 (the bound
# is 0.2 ms); on held-out twin data M = 150, 200 and 250 score the same (roll_dd cut and 2-sigma
# coverage, docs/learning.md)
DEFAULT_INDUCING = 150


def _kernel_unscaled(A: np.ndarray, B: np.ndarray, w: np.ndarray) -> np.ndarray:
    """exp(-1/2 sum_i w_i (a_i - b_i)^2) for rows of A (n, d) and B (m, d) -> (n, m)."""
    aw = A * w
    d2 = np.sum(aw * A, axis=1)[:, None] + np.sum(B * B * w, axis=1)[None, :] - 2.0 * aw @ B.T
    return np.exp(-0.5 * np.maximum(d2, 0.0))


def fitc_factors(
    x: np.ndarray, t: np.ndarray, u: np.ndarray, w: np.ndarray, s2: float, n2: float
) -> tuple[np.ndarray, np.ndarray]:
    """(a (M,), R (M, M)) of the module docstring for one output: training inputs x (N, d),
    standardised targets t (N,), inducing inputs u (M, d), inverse squared length scales w
    (d,), signal and noise variances s2, n2 (standardised)."""
    m = u.shape[0]
    k_uu = s2 * _kernel_unscaled(u, u, w) + JITTER * s2 * np.eye(m)
    k_uf = s2 * _kernel_unscaled(u, x, w)  # (M, N)
    l_u = cholesky(k_uu, lower=True)
    v = solve_triangular(l_u, k_uf, lower=True)  # (M, N)
    lam = np.maximum(s2 - np.sum(v * v, axis=0), 0.0) + n2  # (N,)
    vl = v / lam  # V Lambda^-1
    a_mat = np.eye(m) + vl @ v.T
    l_a = cholesky(a_mat, lower=True)
    a = solve_triangular(l_u.T, cho_solve((l_a, True), vl @ t), lower=False)
    evals, evecs = eigh(a_mat)
    c = evecs * np.sqrt(np.maximum(1.0 - 1.0 / evals, 0.0))  # I - A^-1 = C C^T
    r = c.T @ solve_triangular(l_u, np.eye(m), lower=True)
    return a, r


def make_predictor(model: ResidualGP, mode: str, n_inducing: int = DEFAULT_INDUCING) -> Any:
    """The predictor of ``model`` a mode names: ``"sparse"`` (this module, ``n_inducing``
    points per output) or a variance mode of :class:`learning.predictor.ResidualPredictor`
    (``"exact"``, ``"lowrank"``, ``"subset"``), built on one BLAS thread: the factorisations
    take ~1 s there and ~35 s on two contended threads, and the subset's pivots depend on the
    thread count (``subset_factors``)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        if mode == "sparse":
            return SparsePredictor(model, n_inducing=n_inducing)
        return ResidualPredictor(model, variance=mode)  # type: ignore[arg-type]


class SparsePredictor:
    """The FITC posterior of a :class:`ResidualGP` (module docstring), with the interface of
    :class:`learning.predictor.ResidualPredictor` (``mean``, ``predict``, ``mean_and_grad``,
    ``mean_grad_roll``, ``predict_batch``). ``inducing`` (3, M) indices into the training set,
    default the model's greedy-variance subset of M = ``n_inducing`` points per output."""

    variance_mode = "sparse"

    def __init__(
        self,
        model: ResidualGP,
        n_inducing: int = DEFAULT_INDUCING,
        inducing: np.ndarray | None = None,
    ) -> None:
        self.model = model
        self.feature_set: FeatureSet = get_feature_set(model.feature_set)
        n, d = model.x_train.shape
        self.n_train, self.dim = n, d
        self.output_names: tuple[str, ...] = TARGET_NAMES
        if inducing is None:
            m = min(n_inducing, n - 1)
            # a greedy pivoted Cholesky's first m pivots are its m-point answer, so a file's
            # stored subset of >= m points gives them without the (N, N) factorisation
            sub = model.subset
            inducing = (
                sub.idx[:, :m]
                if sub is not None and sub.size >= m
                else subset_factors(model, m).idx
            )
        self.inducing = np.asarray(inducing, dtype=np.int64)
        self.n_inducing = self.inducing.shape[1]
        self._x_mean = model.x_mean.copy()
        self._inv_x_scale = 1.0 / model.x_scale
        self._y_mean = model.y_mean.copy()
        self._y_scale = model.y_scale.copy()
        self._var_scale = self._y_scale**2
        self._s2 = model.signal_variance.copy()
        self.noise_variance = model.noise_variance_physical()
        x = np.ascontiguousarray(model.x_train)
        w = 1.0 / model.length_scales**2  # (3, d)
        self._w = w
        targets = self._targets(model, x, w)
        m = self.n_inducing
        self._U = np.stack([x[self.inducing[o]] for o in range(3)])  # (3, M, d)
        self._a_s2 = np.empty((3, m))
        # T_o s2_o, upper triangular (M, M), Fortran order for BLAS dtrmv / dtrmm
        self._T_s2: list[np.ndarray] = []
        for o in range(3):
            n2 = float(model.noise_variance[o] + model.jitter)
            a, r = fitc_factors(x, targets[o], self._U[o], w[o], float(self._s2[o]), n2)
            self._a_s2[o] = a * self._s2[o]  # folds s2 in: k_u = s2 e
            # float64: var = s2 - |T k|^2 cancels to the posterior variance, and T has
            # entries far larger than |T k| where K_uu is ill-conditioned (close inducing
            # points): in single precision the round-off of the products alone moved a test
            # GP's variances by up to 100 % of their value
            t_tri = qr(r * self._s2[o], mode="r", check_finite=False)[0]  # zeros below
            self._T_s2.append(np.asfortranarray(t_tri))
        # (3M, 2d + 1): row block o gives output o's kernel exponents, one product for all three
        self._A = kernel_exponent_rows([self._U[o] for o in range(3)], w)
        self._roll_jac = self.feature_set.roll_jacobian()

    @property
    def lowrank_rank(self) -> tuple[int, int, int]:
        """Inducing points per output (the rank of the sparse posterior)."""
        return (self.n_inducing,) * 3

    @staticmethod
    def _targets(model: ResidualGP, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """The standardised training targets t_o = K_o alpha_o (3, N)."""
        out = np.empty_like(model.alpha)
        for o in range(3):
            k = model.signal_variance[o] * _kernel_unscaled(x, x, w[o])
            k[np.diag_indices_from(k)] += model.noise_variance[o] + model.jitter
            out[o] = k @ model.alpha[o]
        return out

    # -- core -----------------------------------------------------------------------------
    def _kernel(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Standardised queries Zq (n, d) and unscaled kernels E (3, M, n) at the inducing
        inputs (C order)."""
        Zq = (X - self._x_mean) * self._inv_x_scale
        return Zq, unscaled_kernels(self._A, Zq, self.n_inducing)

    def _mean(self, E: np.ndarray) -> np.ndarray:
        return np.matmul(self._a_s2[:, None, :], E)[:, 0, :].T * self._y_scale + self._y_mean

    def _latent_variance_one(self, e: np.ndarray) -> np.ndarray:
        """Latent variance (3,) [physical units^2] of one query from its unscaled kernels e
        (3, M): y_scale^2 (s2 - |T k|^2), a BLAS triangular matrix-vector product per output."""
        quad = np.empty(3)
        for o in range(3):
            q = blas.dtrmv(self._T_s2[o], e[o])
            quad[o] = q @ q
        return np.maximum(self._s2 - quad, 0.0) * self._var_scale

    def _mean_grad(self, E: np.ndarray, Zq: np.ndarray) -> np.ndarray:
        """d mean / d features (n, 3, d)."""
        g = np.empty((Zq.shape[0], 3, self.dim))
        for o in range(3):
            coef = E[o] * self._a_s2[o][:, None]  # (M, n)
            g[:, o, :] = (coef.T @ self._U[o] - coef.sum(axis=0)[:, None] * Zq) * self._w[o]
        return g * (self._y_scale[None, :, None] * self._inv_x_scale[None, None, :])

    # -- public ---------------------------------------------------------------------------
    def mean(self, features: np.ndarray) -> np.ndarray:
        X, single = as_query_block(features, self.dim)
        m = self._mean(self._kernel(X)[1])
        return m[0] if single else m

    def predict(self, features: np.ndarray, *, include_noise: bool = False, mean_grad: bool = False,
                variance_grad: bool = False, mean_roll_grad: bool = False) -> Prediction:  # fmt: skip
        """Mean and latent variance (+ the noise if ``include_noise``); ``variance_grad`` is
        not offered by the sparse posterior (the controller never asks it)."""
        if variance_grad:
            raise NotImplementedError("the sparse posterior has no variance gradient")
        X, single = as_query_block(features, self.dim)
        if X.shape[0] == 1 and not (mean_grad or mean_roll_grad):
            mean1, var1 = self._predict_one(X[0], include_noise)
            return Prediction(mean1, var1) if single else Prediction(mean1[None], var1[None])
        Zq, E = self._kernel(X)
        mean = self._mean(E)
        # |T_o k|^2 for every query: one BLAS triangular product per output (numpy's stacked
        # matmul loops slowly), written in place into a copy of E: Q[o] (M, n) in C order is
        # Q[o]^T (n, M) in Fortran order, so Q[o]^T <- Q[o]^T T_o^T needs no transposed copy
        Q = E.copy()
        for o in range(3):
            blas.dtrmm(1.0, self._T_s2[o], Q[o].T, side=1, trans_a=1, overwrite_b=1)
        quad = np.einsum("omq,omq->qo", Q, Q)
        var = np.maximum(self._s2 - quad, 0.0) * self._var_scale
        if include_noise:
            var = var + self.noise_variance
        g = self._mean_grad(E, Zq) if mean_grad or mean_roll_grad else None
        mg = g if mean_grad else None
        droll = g @ self._roll_jac if g is not None and mean_roll_grad else None
        if single:
            return Prediction(
                mean[0], var[0], None if mg is None else mg[0], None, None if droll is None else droll[0]
            )
        return Prediction(mean, var, mg, None, droll)

    def _predict_one(self, x: np.ndarray, include_noise: bool) -> tuple[np.ndarray, np.ndarray]:
        """(mean (3,), variance (3,)) of one query (d,): the sums of the batch path as
        matrix-vector products (a (M, 1) matrix product costs twice as much here)."""
        z = (x - self._x_mean) * self._inv_x_scale
        arg = self._A @ np.concatenate([z, z * z, (1.0,)])
        np.minimum(arg, 0.0, out=arg)
        e = np.exp(arg, out=arg).reshape(3, self.n_inducing)
        mean = np.einsum("om,om->o", self._a_s2, e) * self._y_scale + self._y_mean
        var = self._latent_variance_one(e)
        if include_noise:
            var = var + self.noise_variance
        return mean, var

    def predict_batch(self, features: np.ndarray, **kwargs: bool) -> Prediction:
        return self.predict(horizon_block(features, self.dim), **kwargs)

    def mean_and_grad(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X, single = as_query_block(features, self.dim)
        Zq, E = self._kernel(X)
        mean, g = self._mean(E), self._mean_grad(E, Zq)
        return (mean[0], g[0]) if single else (mean, g)

    def mean_grad_roll(self, features: np.ndarray) -> np.ndarray:
        _, g = self.mean_and_grad(features)
        return g @ self._roll_jac

    def mean_and_first_variance(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean (n, 3), latent variance (3,) of query 0), one kernel evaluation."""
        X, _ = as_query_block(features, self.dim)
        _, E = self._kernel(X)
        return self._mean(E), self._latent_variance_one(E[:, :, 0])

    def output_prediction(
        self, features: np.ndarray, output: int, *, variance: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """One output's (mean (n,), latent variance (n,) or None, d mean / d roll (n,))."""
        X, _ = as_query_block(features, self.dim)
        p = self.predict(X, mean_roll_grad=True)
        assert p.mean_droll is not None
        return p.mean[:, output], (p.variance[:, output] if variance else None), p.mean_droll[:, output]

    def mean_and_roll_grad(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m, g = self.mean_and_grad(features)
        return m, g @ self._roll_jac
