"""Hand a trained GP to the controller: ``control.residual.ResidualModel`` over a
``learning.predictor.ResidualPredictor`` (the controller knows no feature sets, the
learning package no controller; only scenarios/ joins them), and the default GP.

Default GP (``residual_for_plant``): ``--gp FILE`` if given; else for the analytic plant
the paper's GP, 1000 excitation points of the analytic plant against the paper's nominal
model (``learning.gp.fit_default_paper_gp``, causal features without the steer rate),
fitted once (~20-40 s) and cached as
``$SKISTUNT_CACHE`` (default ``~/.cache/skistunt``)/default-gp-analytic-v3.npz; for the
twin the file shipped as ``scenarios/data/default-gp-twin.npz`` (2500 points of randomised
twins; it stores the factors of its ``"subset"`` variance, so loading builds no (3, N, N)
Cholesky factors, ``learning.io``; the command that made it is in its metadata,
``extra.reproduce``, and in README.md).

Consistency with the controller. A GP file records the feature set, the nominal variant
and the nominal parameters it was trained against. The controller always plans with the
*simplified* nominal model and its own parameters (``scenarios.runner.nominal_params``).
When the GP's nominal model differs, :class:`GPResidual` re-bases the mean onto the
controller's model, so that controller nominal + adapted mean = GP nominal + GP mean:

    mu_ctrl(q) = mu_gp(q) + a_nom,gp(q) - a_nom,ctrl(q)

with a_nom from ``learning.residuals.nominal_accelerations`` at the query (d v / dt = 0:
the query has no speed rate; the u_v parts of the planar rows cancel exactly, so this
only drops the speed-rate part of the extended model's yaw acceleration). The variance is
unchanged (a known shift), d mu / d roll gains the shift's derivative (central difference).
A GP whose features need accelerations (the paper's set) is refused.

Trust. The controller also asks the GP at states it has not visited yet: the BEM at the
planned steer and its equilibrium roll. Where the data are thin the posterior mean can
still be large (twin-obstacle at 1.5 m/s: at the planned 20 deg steer the roll mean was
-5.5 rad/s^2 with sigma 3.3 of the prior's 4.6, and the BEM put the equilibrium at +10 deg
for a planned LEFT turn). So the learned mean is weighted by how much the data pin it down,

    w = clip((r_hi - r) / (r_hi - r_lo), 0, 1),   r = sigma / sigma_prior   (per output),

full weight while sigma is below ``trust_ratio[0]`` of the prior's, none above
``trust_ratio[1]`` (the nominal model alone there). At the controller's own states on the
twin r is ~0.1 (sigma 0.4-0.7 rad/s^2 in roll), so w = 1 there. The variance is returned
unchanged (the margins still see the GP's uncertainty); d mean / d roll is weighted alike.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from control.params import TruckParams
from control.residual import ResidualPrediction, ResidualQuery
from learning.features import velocity_direction

# sigma / sigma_prior below which the learned mean counts in full, above which not at all
DEFAULT_TRUST_RATIO = (0.3, 0.6)
CACHE_VERSION = "v3"  # v3: zero-mean prior (learning.gp.GPConfig.zero_mean_prior)
DEFAULT_POINTS = 1000
# Each plant's GP features (``skistunt collect``'s and the recipe's default): the twin's floor
# is the same in every direction, so its GP learns nothing that turns with the heading
# (``causal_body``); the paper's plant has a heading term in its unmodelled dynamics
# (``learning.synthetic``), which needs the world-frame velocities.
PLANT_FEATURE_SETS = {"twin": "causal_body", "analytic": "causal"}


class GPResidual:
    """ResidualModel for the controller. Features that are accelerations (the paper's
    9-D set) are not available inside the controller: the query has no accelerations, so
    that set is refused here (DESIGN 2 item 5).

    ``controller_params``: the controller's nominal parameters; with them (and the GP's own
    nominal variant and parameters from the model file) the mean is re-based onto the
    controller's simplified nominal model when the two differ (module docstring)."""

    def __init__(  # type: ignore[no-untyped-def]
        self,
        predictor,
        name: str = "gp",
        controller_params: TruckParams | None = None,
        trust_ratio: tuple[float, float] | None = DEFAULT_TRUST_RATIO,
    ) -> None:
        self.predictor = predictor
        self.name = name
        if trust_ratio is not None and not 0.0 <= trust_ratio[0] < trust_ratio[1]:
            raise ValueError(f"trust_ratio must satisfy 0 <= lo < hi, got {trust_ratio}")
        self.trust_ratio = trust_ratio
        model = getattr(predictor, "model", None)
        # the prior variance per output, once (the trust weight needs it on every query)
        self._prior_var = None if model is None else model.signal_variance_physical()
        self.columns = predictor.feature_set.columns
        self.planar_frame = predictor.feature_set.planar_frame  # the adapter answers in the world's
        bad = [c for c in self.columns if c.endswith("_dd")]
        if bad:
            raise ValueError(
                f"the GP's feature set needs accelerations {bad}; the controller cannot supply them (use the causal set)"
            )
        self.gp_variant: str = getattr(model, "nominal_variant", "simplified")
        recorded = getattr(getattr(model, "metadata", None), "nominal_params", None) or {}
        self.gp_params: TruckParams | None = TruckParams(**recorded) if recorded else None
        self.controller_params = controller_params
        base = controller_params or self.gp_params
        if self.gp_variant != "simplified" and base is None:
            raise ValueError(
                f"the GP was trained against the {self.gp_variant} nominal model but records no "
                "nominal parameters: cannot re-base it onto the controller's simplified model"
            )
        gp_params = self.gp_params or base
        self.rebase: bool = self.gp_variant != "simplified" or (
            controller_params is not None and gp_params != controller_params
        )
        self._gp_params, self._ctrl_params = gp_params, base

    def _shift(self, q: ResidualQuery, roll: np.ndarray) -> np.ndarray:
        """a_nom,gp - a_nom,ctrl at the query with ``roll`` (n, 3)."""
        from learning.residuals import nominal_accelerations

        yaw = np.arctan2(np.asarray(q.y_dot, float), np.asarray(q.x_dot, float))
        common = dict(
            speed=q.speed, yaw=yaw, roll=roll, roll_rate=q.roll_rate, steer=q.steer,
            steer_rate=q.steer_rate, speed_rate=np.zeros_like(roll),
        )  # fmt: skip
        gp = nominal_accelerations(self._gp_params, variant=self.gp_variant, **common)  # type: ignore[arg-type]
        ctrl = nominal_accelerations(self._ctrl_params, variant="simplified", **common)  # type: ignore[arg-type]
        return gp - ctrl

    def trust_weight(self, variance: np.ndarray, output: int | None = None) -> np.ndarray:
        """w in [0, 1] per query and output (module docstring), from the latent variance
        (n, 3) and the GP's prior variance; of one ``output`` for its variance (n,)."""
        assert self.trust_ratio is not None and self._prior_var is not None
        lo, hi = self.trust_ratio
        prior = self._prior_var if output is None else self._prior_var[output]
        r = np.sqrt(np.maximum(variance, 0.0) / prior)
        # clip to [0, 1] as maximum then minimum (np.clip's dispatch costs more than both)
        return np.minimum(np.maximum((hi - r) / (hi - lo), 0.0), 1.0)

    def _features(self, q: ResidualQuery) -> np.ndarray:
        """The GP's features of the query: the function that builds the training rows."""
        return self.predictor.feature_set.build_from_columns(q)

    def predict(
        self, query: ResidualQuery, *, variance: bool = True, roll_gradient: bool = True
    ) -> ResidualPrediction:
        x = self._features(query)
        trusted = self.trust_ratio is not None
        droll, var = None, None
        if variance or trusted:  # the trust weight needs the variance
            pred = self.predictor.predict(x, mean_roll_grad=roll_gradient)
            mean, var, droll = pred.mean, pred.variance, pred.mean_droll
        elif roll_gradient:  # the BEM's Newton steps: no variance, skip the triangular solves
            mean, droll = self.predictor.mean_and_roll_grad(x)
        else:
            mean = self.predictor.mean(x)
        mean = np.atleast_2d(mean)
        droll = np.zeros_like(mean) if droll is None else np.atleast_2d(droll)
        if trusted:
            w = self.trust_weight(np.atleast_2d(var))
            mean, droll = w * mean, w * droll
        var = np.atleast_2d(var) if variance else np.zeros_like(mean)
        if self.planar_frame != "world":
            fs, d = self.predictor.feature_set, velocity_direction(query.x_dot, query.y_dot)
            mean, var = fs.planar_to_world(d, mean, var)
            if roll_gradient:
                droll, _ = fs.planar_to_world(d, droll)
        if self.rebase:
            shift, slope = self._shift_and_slope(query, roll_gradient)
            mean, droll = mean + shift, droll + slope
        return ResidualPrediction(mean, var, droll)

    def _shift_and_slope(self, q: ResidualQuery, slope: bool) -> tuple[np.ndarray, np.ndarray]:
        """The re-basing shift (n, 3) at the query and, if ``slope``, its d / d roll (n, 3)
        by a central difference (the shift is smooth, so eps = 1e-6 rad is ample), else 0."""
        roll = np.asarray(q.roll, dtype=float)
        shift = self._shift(q, roll)
        if not slope:
            return shift, np.zeros_like(shift)
        eps = 1e-6  # [rad]
        return shift, (self._shift(q, roll + eps) - self._shift(q, roll - eps)) / (2 * eps)

    def predict_roll(self, query: ResidualQuery) -> tuple[np.ndarray, np.ndarray]:
        """``control.residual.ResidualModel.predict_roll``: :meth:`predict`'s roll column
        (mean and d / d roll, trust-weighted and re-based) from the roll output alone."""
        x = self._features(query)
        trusted = self.trust_ratio is not None
        mean, var, droll = self.predictor.output_prediction(x, 2, variance=trusted)
        if trusted:
            assert var is not None
            w = self.trust_weight(var, 2)
            mean, droll = w * mean, w * droll
        if self.rebase:
            shift, slope = self._shift_and_slope(query, True)
            mean, droll = mean + shift[:, 2], droll + slope[:, 2]
        return mean, droll

    def predict_along(self, query: ResidualQuery) -> ResidualPrediction:
        """``control.residual.ResidualModel.predict_along``: mean and variance at the state
        (query 0), the mean alone at the states ahead, every row weighted by the state's
        trust. The variance is the costly part of a query (the low-rank one reads an (N, N)
        projection per point), and only the state's is used."""
        n = len(query)
        mean, var0 = self.predictor.mean_and_first_variance(self._features(query))
        var0 = var0[None, :]
        if self.trust_ratio is not None:
            mean = self.trust_weight(var0) * mean
        if self.planar_frame != "world":  # every row in its own velocity's frame, the variance the state's
            fs, (c, s) = self.predictor.feature_set, velocity_direction(query.x_dot, query.y_dot)
            mean, _ = fs.planar_to_world((c, s), mean)
            var0 = fs.planar_to_world((c[:1], s[:1]), mean[:1], var0)[1]
        if self.rebase:
            mean = mean + self._shift_and_slope(query, False)[0]
        var = np.repeat(var0, n, axis=0)
        return ResidualPrediction(mean, var, np.zeros_like(var))


def cache_dir() -> Path:
    return Path(os.environ.get("SKISTUNT_CACHE", Path.home() / ".cache" / "skistunt"))


def default_gp_path(plant: str) -> Path:
    if plant == "twin":
        return Path(__file__).parent / "data" / "default-gp-twin.npz"
    return cache_dir() / f"default-gp-analytic-{CACHE_VERSION}.npz"


def ensure_default_analytic_gp(path: Path | None = None, n_points: int = DEFAULT_POINTS) -> Path:
    """Fit and cache the analytic plant's default GP if it is not there yet."""
    from learning.gp import fit_default_paper_gp
    from learning.io import save_model

    path = path or default_gp_path("analytic")
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        # The paper's plant has no steering-rate term, and the controller's steer rate
        # (up to steer_rate_max) would sit far outside the excitation's range: leave it out.
        result = fit_default_paper_gp(n_points=n_points, seed=0, feature_set="causal_no_rate")
        save_model(path, result.model)
    return path


def residual_for_plant(plant: str, gp_path: Path | None, variance: str | None = None) -> GPResidual:
    """The GP the controller uses (``gp_path`` or the plant's default, see the module
    docstring), re-based onto the controller's nominal model of ``plant`` if needed.

    ``variance`` (``learning.predictor``): ``"exact"`` is the reference; ``"lowrank"`` (the
    analytic plant's default) a truncated eigenbasis, never below the exact variance, with a
    proven bound on the excess, about half the cost of the exact solves (~0.35 vs 0.75 ms a
    query at N = 1000) when the spectrum decays, as for the paper's GP; ``"subset"`` (the
    twin's default) the exact posterior variance given 250 pivoted-Cholesky points of the
    1000, also never below the exact one: the twin GP's spectrum does not decay (low rank
    ~ N), and ``subset`` stays under 0.2 ms a query; ``"sparse"`` (``learning.sparse``) the
    FITC posterior on all the GP's data through ``learning.sparse.DEFAULT_INDUCING``
    greedy-variance inducing points per output, ~0.1 ms a query: its mean is FITC's, not the
    fitted GP's; on held-out excitation data it scores as well, in the closed loop it does
    worse (docs/learning.md has the figures), so it is not the default."""
    if variance is None:
        variance = "lowrank" if plant == "analytic" else "subset"
    from learning.io import load_model
    from learning.sparse import make_predictor
    from scenarios.runner import nominal_params

    if gp_path is None:
        gp_path = ensure_default_analytic_gp() if plant == "analytic" else default_gp_path(plant)
    model = load_model(gp_path)
    predictor = make_predictor(model, variance)
    return GPResidual(
        predictor,
        name=f"gp:{Path(gp_path).name}:{variance}",
        controller_params=nominal_params(plant),
    )
