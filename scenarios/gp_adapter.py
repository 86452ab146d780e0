"""Hand a trained GP to the controller: ``control.residual.ResidualModel`` over a
``learning.predictor.ResidualPredictor`` (the controller knows no feature sets, the
learning package no controller; only scenarios/ joins them), and the default GP.

Default GP (``residual_for_plant``): ``--gp FILE`` if given; else for the analytic plant
the paper's GP, 1000 excitation points of the analytic plant against the paper's nominal
model (``learning.gp.fit_default_paper_gp``, causal features without the steer rate),
fitted once (~20-40 s) and cached as
``$SKISTUNT_CACHE`` (default ``~/.cache/skistunt``)/default-gp-analytic-v1.npz; for the
twin the file shipped as ``scenarios/data/default-gp-twin.npz`` when present.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from control.residual import ResidualPrediction, ResidualQuery

CACHE_VERSION = "v2"
DEFAULT_POINTS = 1000


class GPResidual:
    """ResidualModel for the controller. Features that are accelerations (the paper's
    9-D set) are not available inside the controller: the query has no accelerations, so
    that set is refused here (DESIGN 2 item 5)."""

    def __init__(self, predictor, name: str = "gp") -> None:  # type: ignore[no-untyped-def]
        self.predictor = predictor
        self.name = name
        self.columns = predictor.feature_set.columns
        bad = [c for c in self.columns if c.endswith("_dd")]
        if bad:
            raise ValueError(
                f"the GP's feature set needs accelerations {bad}; the controller cannot supply them (use the causal set)"
            )

    def _features(self, q: ResidualQuery) -> np.ndarray:
        return np.column_stack([np.asarray(getattr(q, c), dtype=float) for c in self.columns])

    def predict(
        self, query: ResidualQuery, *, variance: bool = True, roll_gradient: bool = True
    ) -> ResidualPrediction:
        x = self._features(query)
        grad = None
        if variance:
            pred = self.predictor.predict(x, mean_grad=roll_gradient)
            mean, var, grad = pred.mean, pred.variance, pred.mean_grad
        elif roll_gradient:  # the BEM's Newton steps: no variance, skip the triangular solves
            mean, grad = self.predictor.mean_and_grad(x)
            var = np.zeros_like(mean)
        else:
            mean = self.predictor.mean(x)
            var = np.zeros_like(mean)
        droll = (
            np.zeros_like(mean)
            if grad is None
            else grad @ self.predictor.feature_set.roll_jacobian()
        )
        return ResidualPrediction(np.atleast_2d(mean), np.atleast_2d(var), np.atleast_2d(droll))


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


def residual_for_plant(plant: str, gp_path: Path | None, variance: str = "lowrank") -> GPResidual:
    """The GP the controller uses. ``variance="lowrank"`` (default) is the predictor's
    truncated-eigenbasis variance: never below the exact one, with a proven bound on the
    excess (``learning.predictor``), at about half the cost of the exact triangular solves
    (~0.35 vs 0.75 ms a query at N = 1000); ``"exact"`` is the reference."""
    from threadpoolctl import threadpool_limits

    from learning.io import load_model
    from learning.predictor import ResidualPredictor

    if gp_path is None:
        gp_path = ensure_default_analytic_gp() if plant == "analytic" else default_gp_path(plant)
    model = load_model(gp_path)
    with threadpool_limits(
        limits=1
    ):  # the eigendecompositions: 1 s on one thread, 35 s on two contended
        predictor = ResidualPredictor(model, variance=variance)  # type: ignore[arg-type]
    return GPResidual(predictor, name=f"gp:{Path(gp_path).name}:{variance}")
