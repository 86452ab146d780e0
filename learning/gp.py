"""One GP per residual output, fitted by marginal likelihood with scikit-learn (paper Sec. II-C).

Model, per output o in (x_dd, y_dd, roll_dd), on standardised inputs z = (xi - x_mean) / x_scale
and standardised targets t = (y - y_mean) / y_scale (y_mean = 0 by default,
``GPConfig.zero_mean_prior``: the residual's prior is the nominal model, y_scale its RMS):

    k_o(z, z') = s2_o exp(-1/2 sum_i (z_i - z'_i)^2 / l_oi^2)  +  n2_o delta(z, z')
               = ConstantKernel * RBF(ARD, one l per feature)   +  WhiteKernel

(the paper's eq 10 with W = diag(1 / l^2), sigma_f^2 = s2, sigma_0^2 = n2). Hyperparameters
maximise the log marginal likelihood (eq 10) with L-BFGS-B inside bounds
(:class:`GPConfig`); restarts are configurable but default to 0 (DESIGN 2c: they did not
improve the optimum).

The fit returns a frozen, array-only :class:`ResidualGP` (what ``learning.io`` saves and
``learning.predictor`` evaluates), plus a :class:`FitReport` with the hyperparameters in
physical units, the log marginal likelihood and held-out metrics.

With K = k(Z, Z) + (n2 + jitter) I = L L^T and alpha = K^-1 t (standardised units):

    mean_o(xi)     = y_mean_o + y_scale_o k*^T alpha
    var_o(xi)      = y_scale_o^2 (s2_o - k*^T K^-1 k*)          (latent f, eq 11)
    var_obs_o(xi)  = var_o(xi) + y_scale_o^2 n2_o                (a new noisy observation)
"""

from __future__ import annotations

import json
import time
import warnings
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from learning.dataset import ResidualDataset, array_digest
from learning.features import FeatureSet, get_feature_set
from learning.residuals import TARGET_NAMES, NominalVariant, check_variant


@dataclass(frozen=True)
class GPConfig:
    """Fit settings. Variances and length scales are in *standardised* units.

    ``max_points`` caps the training set (random subset, seeded by ``seed``; the GP cost is
    O(N^3) to fit and O(N) / O(N^2) per mean / variance query). When no validation set is
    given, ``holdout_fraction`` of the data is held out (before the cap) for the report.
    """

    n_restarts_optimizer: int = 0
    max_points: int | None = 1000
    holdout_fraction: float = 0.2
    seed: int = 0
    length_scale_init: float = 1.0
    length_scale_bounds: tuple[float, float] = (1e-2, 1e3)
    signal_variance_init: float = 1.0
    signal_variance_bounds: tuple[float, float] = (1e-3, 1e4)
    noise_variance_init: float = 1e-2
    noise_variance_bounds: tuple[float, float] = (1e-6, 1.0)
    jitter: float = 1e-10  # sklearn's alpha: extra diagonal for numerical safety
    # Zero prior mean for the residual (targets scaled by their RMS, not centred): far from
    # the data the model is the nominal one. False centres the targets on their mean.
    zero_mean_prior: bool = True
    # BLAS threads during the fit (threadpoolctl); None leaves the process setting. One
    # thread is the robust default on a shared 2-core machine (DESIGN 2c).
    fit_threads: int | None = 1

    def __post_init__(self) -> None:
        if self.n_restarts_optimizer < 0:
            raise ValueError("GPConfig.n_restarts_optimizer must be >= 0")
        if self.max_points is not None and self.max_points < 2:
            raise ValueError("GPConfig.max_points must be >= 2 or None")
        if not 0.0 <= self.holdout_fraction < 1.0:
            raise ValueError("GPConfig.holdout_fraction must be in [0, 1)")
        for name in ("length_scale_bounds", "signal_variance_bounds", "noise_variance_bounds"):
            lo, hi = getattr(self, name)
            if not (0 < lo < hi):
                raise ValueError(f"GPConfig.{name} must satisfy 0 < lo < hi")
        if self.fit_threads is not None and self.fit_threads < 1:
            raise ValueError("GPConfig.fit_threads must be >= 1 or None")
        if not self.jitter >= 0:
            raise ValueError("GPConfig.jitter must be >= 0")


@dataclass(frozen=True)
class GPMetadata:
    """Provenance of a fit (all JSON-serialisable)."""

    n_samples: int  # size of the data set handed to the fit
    n_train: int
    n_holdout: int
    seeds: tuple[int, ...]  # data seeds followed by the fit seed
    data_hash: str  # sha256 of the training features and targets
    fit_time_s: float
    n_restarts_optimizer: int
    sklearn_version: str
    created_utc: str
    model_hash: str = ""
    source: str = ""
    nominal_params: dict[str, float] = field(default_factory=dict)
    # free provenance (e.g. the command that reproduces the file, the data file's hash)
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["seeds"] = list(self.seeds)
        return d

    @staticmethod
    def from_json_dict(d: dict[str, Any]) -> GPMetadata:
        d = dict(d)
        d["seeds"] = tuple(int(s) for s in d["seeds"])
        return GPMetadata(**d)


def model_array_shapes(n: int, d: int) -> dict[str, tuple[int, ...]]:
    """Shape of every array of a fitted model with n training points of d features (three
    outputs); the model checks itself and its file loader against the same table."""
    return {
        "x_mean": (d,),
        "x_scale": (d,),
        "y_mean": (3,),
        "y_scale": (3,),
        "alpha": (3, n),
        "chol": (3, n, n),  # absent (None) when the factors are rebuilt on first use
        "length_scales": (3, d),
        "signal_variance": (3,),
        "noise_variance": (3,),
        "log_marginal_likelihood": (3,),
    }


DEFAULT_SUBSET = 250  # m, the points per output of the predictor's "subset" variance


@dataclass(frozen=True, eq=False)
class SubsetFactors:
    """What the predictor's ``"subset"`` variance needs, per output o (``learning.predictor``,
    ``_inducing_factors``): the m pivots S_o of a greedy pivoted Cholesky of the noise-free
    kernel and the explicit inverse of the Cholesky factor of K_o[S_o, S_o] (with its noise),

        var_S(z) = s2 - |L_S^-1 k_S(z)|^2,   L_S L_S^T = K[S, S].

    Kept with the model (and in its file) so that loading needs neither the (3, N, N) factors
    nor the pivoting: O(m^2) numbers instead of O(N^3) work (N = 2500, m = 250: 1.5 MB, and
    ~2 s of load time and 0.3 GB of memory saved). The pivots depend on the last bits of
    K = L L^T (near-ties in the greedy choice), so computing them once, on one BLAS thread,
    also makes the variance independent of the thread count of the machine that loads.

    ``idx`` (3, m) int64 indices into the training set; ``linv`` (3, m, m) lower triangular
    [1 / standardised target units]; ``residual`` (3,) the largest Nystrom residual at the
    training points over s2 (a diagnostic, 0 at S).
    """

    idx: np.ndarray
    linv: np.ndarray
    residual: np.ndarray

    @property
    def size(self) -> int:
        """m, the number of points of each subset."""
        return int(self.idx.shape[1])

    def check(self, n_train: int) -> None:
        """Shapes, index range and uniqueness, triangularity and a positive diagonal
        (ValueError naming the problem); consistency with a kernel is
        :meth:`ResidualGP.check_subset`."""
        m = self.idx.shape[1] if self.idx.ndim == 2 else -1
        if self.idx.shape != (3, m) or not 0 < m < n_train:
            raise ValueError(
                f"subset indices have shape {self.idx.shape}, expected (3, m), 0 < m < {n_train}"
            )
        if self.linv.shape != (3, m, m) or self.residual.shape != (3,):
            raise ValueError(
                f"subset factors have shapes {self.linv.shape}, {self.residual.shape}, "
                f"expected (3, {m}, {m}), (3,)"
            )
        if self.idx.min() < 0 or self.idx.max() >= n_train:
            raise ValueError(f"subset indices must lie in [0, {n_train})")
        if any(np.unique(row).size != m for row in self.idx):
            raise ValueError("subset indices must be distinct within each output")
        if np.any(np.triu(self.linv, k=1)):
            raise ValueError("subset factors must be lower triangular")
        if not np.all(np.diagonal(self.linv, axis1=1, axis2=2) > 0):
            raise ValueError("subset factors must have a positive diagonal")


@dataclass(frozen=True, eq=False)
class ResidualGP:
    """A fitted residual GP as plain arrays (standardised units unless noted).

    Shapes (d features, N training points, 3 outputs):

    * ``x_train`` (N, d): standardised training inputs, shared by the three outputs
      (one data set, one input scaler, so one copy);
    * ``alpha`` (3, N): K_o^-1 t_o;  ``chol`` (3, N, N): lower Cholesky factors of K_o;
    * ``length_scales`` (3, d), ``signal_variance`` (3,), ``noise_variance`` (3,);
    * ``x_mean``, ``x_scale`` (d,) [feature units]; ``y_mean``, ``y_scale`` (3,) [target units];
    * ``log_marginal_likelihood`` (3,) of the standardised targets at the optimum.
    """

    feature_set: str
    feature_names: tuple[str, ...]
    output_names: tuple[str, ...]
    nominal_variant: NominalVariant
    x_mean: np.ndarray
    x_scale: np.ndarray
    y_mean: np.ndarray
    y_scale: np.ndarray
    x_train: np.ndarray
    alpha: np.ndarray
    length_scales: np.ndarray
    signal_variance: np.ndarray
    noise_variance: np.ndarray
    log_marginal_likelihood: np.ndarray
    jitter: float
    metadata: GPMetadata
    # None: rebuilt from x_train and the hyperparameters on first use (:meth:`cholesky`)
    chol: np.ndarray | None = field(default=None, kw_only=True)
    # the "subset" variance's factors, if computed (:class:`SubsetFactors`)
    subset: SubsetFactors | None = field(default=None, kw_only=True)

    def __post_init__(self) -> None:
        n, d = self.x_train.shape
        for name, shape in model_array_shapes(n, d).items():
            if getattr(self, name) is not None and getattr(self, name).shape != shape:
                raise ValueError(
                    f"ResidualGP.{name} has shape {getattr(self, name).shape}, expected {shape}"
                )
        if len(self.feature_names) != d:
            raise ValueError(f"ResidualGP: {len(self.feature_names)} feature names for d = {d}")
        if tuple(self.output_names) != TARGET_NAMES:
            raise ValueError(f"ResidualGP.output_names must be {TARGET_NAMES}")
        fs = get_feature_set(self.feature_set)
        if fs.columns != tuple(self.feature_names):
            raise ValueError(
                f"ResidualGP: feature names {self.feature_names} do not match feature set "
                f"{self.feature_set!r} {fs.columns}"
            )
        check_variant(self.nominal_variant)
        for name in ("x_scale", "y_scale", "length_scales", "signal_variance", "noise_variance"):
            if not np.all(getattr(self, name) > 0):
                raise ValueError(f"ResidualGP.{name} must be > 0")
        if self.chol is not None and not np.all(np.diagonal(self.chol, axis1=1, axis2=2) > 0):
            raise ValueError("ResidualGP.chol must have a positive diagonal")
        if self.subset is not None:
            self.subset.check(n)

    def cholesky(self) -> np.ndarray:
        """The lower Cholesky factors L_o of K_o, (3, N, N): the model's own, or rebuilt by
        :func:`cholesky_factors` on the first call (~1 s and 150 MB at N = 2500) and kept.
        Raises ValueError if a kernel matrix is not positive definite."""
        if self.chol is None:
            try:
                chol = cholesky_factors(
                    self.x_train, self.length_scales, self.signal_variance,
                    self.noise_variance, self.jitter,
                )  # fmt: skip
            except np.linalg.LinAlgError:
                raise ValueError(
                    "kernel matrix is not positive definite (cannot rebuild the Cholesky factors)"
                ) from None
            object.__setattr__(self, "chol", chol)  # a cache: the model's values are unchanged
        assert self.chol is not None
        return self.chol

    def kernel_block(self, o: int, idx: np.ndarray) -> np.ndarray:
        """K_o[S, S] = s2_o exp(-1/2 |z_i - z_j|^2_{W_o}) + (n2_o + jitter) I for the
        training points ``idx`` (m,), (m, m), computed from the hyperparameters."""
        from scipy.spatial.distance import pdist, squareform

        d2 = squareform(pdist(self.x_train[idx] / self.length_scales[o], metric="sqeuclidean"))
        K = self.signal_variance[o] * np.exp(-0.5 * d2)
        K[np.diag_indices_from(K)] += self.noise_variance[o] + self.jitter
        return K

    def check_subset(self, tol: float = 1e-6) -> None:
        """The subset factors belong to this model's kernel: max |L_S^-1 K[S, S] L_S^-T - I|
        <= ``tol`` per output (O(m^3), a few ms). Factors of another kernel are off by O(1);
        the round-off of the right ones grows with cond(K[S, S]) (~1e-13 for the shipped twin
        GP, 1.5e-8 for a freshly fitted paper GP with near-noiseless residuals). Raises
        ValueError naming the output otherwise."""
        if self.subset is None:
            return
        for o in range(3):
            B = self.subset.linv[o]
            err = float(np.abs(B @ self.kernel_block(o, self.subset.idx[o]) @ B.T
                               - np.eye(B.shape[0])).max())  # fmt: skip
            if not err <= tol:
                raise ValueError(
                    f"subset factors of output {self.output_names[o]} do not match the kernel "
                    f"(|L^-1 K L^-T - I| = {err:.3g} > {tol:g})"
                )

    @property
    def n_train(self) -> int:
        return int(self.x_train.shape[0])

    @property
    def dim(self) -> int:
        return int(self.x_train.shape[1])

    def get_feature_set(self) -> FeatureSet:
        return get_feature_set(self.feature_set)

    def length_scales_physical(self) -> np.ndarray:
        """Length scales in feature units, (3, d)."""
        return self.length_scales * self.x_scale[None, :]

    def signal_variance_physical(self) -> np.ndarray:
        """s2 in target units^2, (3,)."""
        return self.signal_variance * self.y_scale**2

    def noise_variance_physical(self) -> np.ndarray:
        """n2 in target units^2, (3,)."""
        return self.noise_variance * self.y_scale**2

    def hyperparameters(self) -> Hyperparameters:
        """This model's kernel in physical units (to refit on more data, ``fixed=``)."""
        return Hyperparameters(
            tuple(self.feature_names),
            self.length_scales_physical(),
            self.signal_variance_physical(),
            self.noise_variance_physical(),
        )


@dataclass(frozen=True)
class OutputReport:
    """Fit summary of one output; variances in target units^2, length scales in feature units.

    Held-out metrics (None without held-out data): ``rmse_nominal`` = rms of the raw
    residual (the error of the nominal model alone), ``rmse_gp`` = rms of residual - GP mean,
    ``coverage_2sigma`` = fraction with |residual - mean| <= 2 sqrt(var + noise) (about
    0.95 for a calibrated GP), ``nll`` = mean Gaussian negative log predictive density
    of the held-out residuals (nats per point).
    """

    name: str
    length_scales: dict[str, float]
    signal_variance: float
    noise_variance: float
    log_marginal_likelihood: float
    rmse_nominal: float | None = None
    rmse_gp: float | None = None
    coverage_2sigma: float | None = None
    nll: float | None = None


@dataclass(frozen=True)
class FitReport:
    outputs: tuple[OutputReport, ...]
    n_train: int
    n_holdout: int
    fit_time_s: float
    warnings: tuple[str, ...] = ()

    def to_json_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary(self) -> str:
        """A short text table (one line per output)."""
        lines = [
            f"GP fit: N_train = {self.n_train}, N_holdout = {self.n_holdout}, "
            f"{self.fit_time_s:.1f} s"
        ]
        for o in self.outputs:
            line = f"  {o.name:8s} s2 = {o.signal_variance:.3g}  n2 = {o.noise_variance:.3g}  "
            line += f"lml = {o.log_marginal_likelihood:.1f}"
            if o.rmse_gp is not None:
                line += (
                    f"  rmse nominal {o.rmse_nominal:.4g} -> gp {o.rmse_gp:.4g}"
                    f"  cover2s {o.coverage_2sigma:.2f}  nll {o.nll:.3f}"
                )
            lines.append(line)
        return "\n".join(lines)

    def to_json(self) -> str:
        return json.dumps(self.to_json_dict(), indent=2)


@dataclass(frozen=True, eq=False)
class FitResult:
    """``model`` (save it), ``report``, and the scikit-learn regressors (standardised units;
    for tests and inspection only, never saved)."""

    model: ResidualGP
    report: FitReport
    regressors: tuple[Any, ...]


@dataclass(frozen=True)
class HeldOutMetrics:
    """Per-output arrays (3,): see :class:`OutputReport`."""

    rmse_nominal: np.ndarray
    rmse_gp: np.ndarray
    coverage_2sigma: np.ndarray
    nll: np.ndarray


def cholesky_factors(
    x_train: np.ndarray,
    length_scales: np.ndarray,
    signal_variance: np.ndarray,
    noise_variance: np.ndarray,
    jitter: float,
) -> np.ndarray:
    """Lower Cholesky factors (3, N, N) of K_o = s2_o exp(-1/2 |z - z'|^2_{W_o}) + (n2_o +
    jitter) I on the standardised inputs ``x_train`` (N, d), built the way scikit-learn's
    ``GaussianProcessRegressor.fit`` builds ``L_`` (pdist of Z / l, then
    ``cholesky(lower=True)``), so a model saved without its factors predicts the same.
    Raises ``numpy.linalg.LinAlgError`` if a K_o is not positive definite."""
    from scipy.linalg import cholesky
    from scipy.spatial.distance import pdist, squareform

    Z = np.asarray(x_train, dtype=np.float64)
    n = Z.shape[0]
    out = np.empty((3, n, n))
    for o in range(3):
        d2 = squareform(pdist(Z / length_scales[o], metric="sqeuclidean"))
        K = signal_variance[o] * np.exp(-0.5 * d2)
        K[np.diag_indices_from(K)] += noise_variance[o] + jitter
        out[o] = cholesky(K, lower=True, check_finite=False)
    return out


def _scale(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mean = a.mean(axis=0)
    std = a.std(axis=0)
    # A constant column (e.g. steer_rate = 0 everywhere) gets scale 1: its length scale then
    # runs to the upper bound, which is what "irrelevant" means to an ARD kernel.
    std = np.where(std > 1e-12 * np.maximum(1.0, np.abs(mean)), std, 1.0)
    return mean, std


def evaluate(
    model: ResidualGP, features: np.ndarray, targets: np.ndarray, predictor: Any = None
) -> HeldOutMetrics:
    """Held-out metrics of ``model`` on ``features`` (M, d) and residual ``targets`` (M, 3),
    with its exact posterior or ``predictor`` (one of ``model``'s, e.g. the sparse one)."""
    from learning.predictor import ResidualPredictor  # predictor imports this module

    pred = (predictor or ResidualPredictor(model)).predict(features, include_noise=True)
    err = targets - pred.mean
    var = np.maximum(pred.variance, 1e-300)
    return HeldOutMetrics(
        rmse_nominal=np.sqrt(np.mean(targets**2, axis=0)),
        rmse_gp=np.sqrt(np.mean(err**2, axis=0)),
        coverage_2sigma=np.mean(np.abs(err) <= 2.0 * np.sqrt(var), axis=0),
        nll=np.mean(0.5 * np.log(2 * np.pi * var) + 0.5 * err**2 / var, axis=0),
    )


@dataclass(frozen=True, eq=False)
class Hyperparameters:
    """Kernel hyperparameters in PHYSICAL units, to refit on other data without optimising:
    ``length_scales`` (3, d) [feature units], ``signal_variance`` and ``noise_variance``
    (3,) [target units^2]. ``ResidualGP.hyperparameters()`` gives a fitted model's."""

    feature_names: tuple[str, ...]
    length_scales: np.ndarray
    signal_variance: np.ndarray
    noise_variance: np.ndarray

    def standardised(self, x_scale: np.ndarray, y_scale: np.ndarray) -> Hyperparameters:
        """The same kernel in the units of data scaled by ``x_scale`` (d,), ``y_scale`` (3,)."""
        return Hyperparameters(
            self.feature_names,
            self.length_scales / x_scale[None, :],
            self.signal_variance / y_scale**2,
            self.noise_variance / y_scale**2,
        )


def _fit_one(
    Z: np.ndarray,
    t: np.ndarray,
    cfg: GPConfig,
    o: int,
    caught: list[str],
    fixed: Hyperparameters | None = None,
) -> Any:
    """One sklearn GP on standardised inputs Z (N, d) and targets t (N,); with ``fixed``
    (standardised units) the kernel is conditioned on the data without optimisation."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    d = Z.shape[1]
    if fixed is None:
        kernel = ConstantKernel(cfg.signal_variance_init, cfg.signal_variance_bounds) * RBF(
            np.full(d, cfg.length_scale_init), cfg.length_scale_bounds
        ) + WhiteKernel(cfg.noise_variance_init, cfg.noise_variance_bounds)
    else:
        kernel = ConstantKernel(float(fixed.signal_variance[o]), "fixed") * RBF(
            fixed.length_scales[o], "fixed"
        ) + WhiteKernel(float(fixed.noise_variance[o]), "fixed")
    gpr = GaussianProcessRegressor(
        kernel=kernel,
        alpha=cfg.jitter,
        optimizer=None if fixed is not None else "fmin_l_bfgs_b",
        n_restarts_optimizer=0 if fixed is not None else cfg.n_restarts_optimizer,
        normalize_y=False,  # standardised by the caller, scalers kept in the model
        random_state=cfg.seed + o,
    )
    with warnings.catch_warnings(record=True) as wlist:
        warnings.simplefilter("always", ConvergenceWarning)
        gpr.fit(Z, t)
    # Bound hits are recorded in the report instead of spamming stderr (a length scale at
    # its upper bound just means "this feature does not matter for this output").
    caught += [f"{TARGET_NAMES[o]}: {w.message}" for w in wlist]
    return gpr


def fit_residual_gp(
    features: np.ndarray,
    targets: np.ndarray,
    *,
    feature_set: FeatureSet | str,
    nominal_variant: NominalVariant,
    config: GPConfig | None = None,
    validation: tuple[np.ndarray, np.ndarray] | None = None,
    seeds: tuple[int, ...] = (),
    model_hash: str = "",
    source: str = "",
    nominal_params: dict[str, float] | None = None,
    fixed: Hyperparameters | None = None,
) -> FitResult:
    """Fit one GP per output on ``features`` (N, d) -> residual ``targets`` (N, 3).

    If ``validation`` = (features (M, d), targets (M, 3)) is None and
    ``config.holdout_fraction`` > 0, a random held-out part is split off first. The training
    part is then capped at ``config.max_points`` (random subset). Returns :class:`FitResult`.

    ``fixed``: keep these hyperparameters (physical units; e.g. another model's) and only
    condition on the data. Used for data aggregation: closed-loop data tie roll to steer
    (the controller sets one from the other), so their marginal likelihood cannot separate
    the two and picks short length scales and no noise; the excitation data's kernel can.
    """
    import sklearn
    from threadpoolctl import threadpool_limits

    cfg = config or GPConfig()
    fs = get_feature_set(feature_set) if isinstance(feature_set, str) else feature_set
    check_variant(nominal_variant)
    X = np.asarray(features, dtype=np.float64)
    Y = np.asarray(targets, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != fs.dim:
        raise ValueError(f"features must have shape (N, {fs.dim}), got {X.shape}")
    if Y.shape != (X.shape[0], 3):
        raise ValueError(f"targets must have shape ({X.shape[0]}, 3), got {Y.shape}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError("features/targets contain NaN or inf")

    if validation is not None:
        Xv, Yv = (np.asarray(a, dtype=np.float64) for a in validation)
        if Xv.ndim != 2 or Xv.shape[1] != fs.dim or Yv.shape != (Xv.shape[0], 3):
            raise ValueError(
                f"validation must be ((M, {fs.dim}), (M, 3)) arrays, got {Xv.shape}, {Yv.shape}"
            )
        validation = (Xv, Yv)

    rng = np.random.default_rng(cfg.seed)
    order = rng.permutation(X.shape[0])
    if validation is None and cfg.holdout_fraction > 0:
        n_val = max(1, round(cfg.holdout_fraction * X.shape[0]))
        val_idx, train_idx = order[:n_val], order[n_val:]
        X_val, Y_val = X[val_idx], Y[val_idx]
    else:
        train_idx = order
        X_val, Y_val = (None, None) if validation is None else validation
    if cfg.max_points is not None and train_idx.size > cfg.max_points:
        train_idx = train_idx[: cfg.max_points]
    train_idx = np.sort(train_idx)  # keep the data's own order: easier to read and diff
    Xt, Yt = X[train_idx], Y[train_idx]
    if Xt.shape[0] < 2:
        raise ValueError(f"need at least 2 training points, got {Xt.shape[0]}")

    x_mean, x_scale = _scale(Xt)
    y_mean, y_scale = _scale(Yt)
    if cfg.zero_mean_prior:
        # The prior mean of the residual is zero (the nominal model), not the data's average:
        # far from the data the GP then hands back the nominal model instead of a constant
        # offset learned elsewhere (a mean of a rad/s^2 in roll is a BEM shift of ~a / 24 rad
        # wherever the GP knows nothing; the twin's pooled data average -0.19). Scale by RMS.
        y_scale = np.sqrt(y_scale**2 + y_mean**2)
        y_mean = np.zeros_like(y_mean)
    Z = (Xt - x_mean) / x_scale
    T = (Yt - y_mean) / y_scale
    caught: list[str] = []
    limits = (
        threadpool_limits(limits=cfg.fit_threads) if cfg.fit_threads is not None else nullcontext()
    )
    t0 = time.perf_counter()
    with limits:
        if fixed is not None and tuple(fixed.feature_names) != fs.columns:
            raise ValueError(
                f"fixed hyperparameters are for features {fixed.feature_names}, not {fs.columns}"
            )
        fixed_std = None if fixed is None else fixed.standardised(x_scale, y_scale)
        regressors = [_fit_one(Z, T[:, o], cfg, o, caught, fixed_std) for o in range(3)]
    fit_time = time.perf_counter() - t0

    def params_of(gpr: Any) -> tuple[float, np.ndarray, float]:
        k = gpr.kernel_
        return (
            float(k.k1.k1.constant_value),
            np.atleast_1d(np.asarray(k.k1.k2.length_scale, dtype=np.float64)),
            float(k.k2.noise_level),
        )

    hyp = [params_of(g) for g in regressors]
    meta = GPMetadata(
        n_samples=int(X.shape[0]),
        n_train=int(Xt.shape[0]),
        n_holdout=0 if X_val is None else int(X_val.shape[0]),
        seeds=(*tuple(int(s) for s in seeds), int(cfg.seed)),
        data_hash=array_digest(Xt, Yt),
        fit_time_s=float(fit_time),
        n_restarts_optimizer=cfg.n_restarts_optimizer,
        sklearn_version=sklearn.__version__,
        created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        model_hash=model_hash,
        source=source,
        nominal_params=dict(nominal_params or {}),
    )
    model = ResidualGP(
        feature_set=fs.name,
        feature_names=fs.columns,
        output_names=TARGET_NAMES,
        nominal_variant=nominal_variant,
        x_mean=x_mean,
        x_scale=x_scale,
        y_mean=y_mean,
        y_scale=y_scale,
        x_train=np.ascontiguousarray(Z),
        alpha=np.stack([np.ravel(g.alpha_) for g in regressors]),
        chol=np.stack([g.L_ for g in regressors]),
        length_scales=np.stack([h[1] for h in hyp]),
        signal_variance=np.array([h[0] for h in hyp]),
        noise_variance=np.array([h[2] for h in hyp]),
        log_marginal_likelihood=np.array([g.log_marginal_likelihood_value_ for g in regressors]),
        jitter=float(cfg.jitter),
        metadata=meta,
    )

    metrics = None if X_val is None else evaluate(model, np.asarray(X_val), np.asarray(Y_val))
    ls_phys = model.length_scales_physical()
    outputs = []
    for o, name in enumerate(TARGET_NAMES):
        outputs.append(
            OutputReport(
                name=name,
                length_scales={c: float(ls_phys[o, i]) for i, c in enumerate(fs.columns)},
                signal_variance=float(model.signal_variance_physical()[o]),
                noise_variance=float(model.noise_variance_physical()[o]),
                log_marginal_likelihood=float(model.log_marginal_likelihood[o]),
                rmse_nominal=None if metrics is None else float(metrics.rmse_nominal[o]),
                rmse_gp=None if metrics is None else float(metrics.rmse_gp[o]),
                coverage_2sigma=None if metrics is None else float(metrics.coverage_2sigma[o]),
                nll=None if metrics is None else float(metrics.nll[o]),
            )
        )
    report = FitReport(
        outputs=tuple(outputs),
        n_train=meta.n_train,
        n_holdout=meta.n_holdout,
        fit_time_s=meta.fit_time_s,
        warnings=tuple(caught),
    )
    return FitResult(model=model, report=report, regressors=tuple(regressors))


def fit_dataset(
    dataset: ResidualDataset,
    config: GPConfig | None = None,
    validation: ResidualDataset | None = None,
    *,
    drop_training_wheel: bool = True,
    fixed: Hyperparameters | None = None,
) -> FitResult:
    """:func:`fit_residual_gp` on a :class:`ResidualDataset` (provenance copied into the
    model's metadata). Training-wheel samples are dropped by default: the outrigger's
    contact force is in neither model and would teach the GP a discontinuity."""
    ds = dataset.without_training_wheel() if drop_training_wheel else dataset
    val = None
    if validation is not None:
        if validation.feature_set.columns != ds.feature_set.columns:
            raise ValueError("validation set uses another feature set")
        if validation.nominal_variant != ds.nominal_variant:
            raise ValueError("validation set uses another nominal variant")
        v = validation.without_training_wheel() if drop_training_wheel else validation
        val = (v.features, v.targets)
    return fit_residual_gp(
        ds.features,
        ds.targets,
        feature_set=ds.feature_set,
        nominal_variant=ds.nominal_variant,
        config=config,
        validation=val,
        seeds=ds.seeds,
        model_hash=ds.model_hash,
        source=ds.source,
        nominal_params=ds.params_dict(),
        fixed=fixed,
    )


def fit_default_paper_gp(
    n_points: int = 1000,
    seed: int = 0,
    *,
    feature_set: FeatureSet | str = "causal",
    nominal_variant: NominalVariant = "simplified",
    noise_std: tuple[float, float, float] | None = (0.01, 0.01, 0.05),
    config: GPConfig | None = None,
) -> FitResult:
    """The paper's GP: ``n_points`` excitation samples of its analytic plant (J_t = 1.35 +
    f_u) against its nominal model (J_t = 1), plus a held-out set of another seed for the
    report. About 20-40 s at 1000 points (DESIGN 2c)."""
    from learning.dataset import synthetic_dataset

    train = synthetic_dataset(
        n_points,
        seed,
        feature_set=feature_set,
        nominal_variant=nominal_variant,
        noise_std=noise_std,
    )
    val = synthetic_dataset(
        max(200, n_points // 4),
        seed + 10_000,
        feature_set=feature_set,
        nominal_variant=nominal_variant,
        noise_std=noise_std,
    )
    cfg = config or GPConfig(max_points=n_points, seed=seed)
    return fit_dataset(train, cfg, validation=val)
