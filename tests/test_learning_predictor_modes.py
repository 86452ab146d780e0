"""The subset variance and the factor-free model files (learning.predictor, learning.io)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from learning.dataset import synthetic_dataset
from learning.gp import GPConfig, ResidualGP, fit_dataset
from learning.io import load_model, read_metadata, save_model
from learning.predictor import ResidualPredictor, benchmark_predictor, variance_error


@pytest.fixture(scope="module")
def model() -> ResidualGP:
    ds = synthetic_dataset(160, 2, noise_std=(0.02, 0.02, 0.05))
    return fit_dataset(ds, GPConfig(max_points=160, holdout_fraction=0.0, seed=2)).model


def test_subset_variance_brackets_the_exact_one(model: ResidualGP) -> None:
    X = synthetic_dataset(200, 9).features
    exact = ResidualPredictor(model).predict(X)
    sub = ResidualPredictor(model, variance="subset", n_subset=40)
    got = sub.predict(X, mean_grad=True)
    np.testing.assert_array_equal(got.mean, exact.mean)  # the mean uses every point
    prior = model.signal_variance_physical()
    assert np.all(got.variance >= exact.variance * (1 - 1e-9) - 1e-12)
    assert np.all(got.variance <= prior * (1 + 1e-9))
    err = variance_error(sub, ResidualPredictor(model), X)
    assert err["var_underestimate_frac"] == 0.0 and 0 < err["var_err_prior_max"] < 1
    # more points, closer to exact
    finer = variance_error(ResidualPredictor(model, variance="subset", n_subset=120),
                           ResidualPredictor(model), X)  # fmt: skip
    assert finer["var_err_prior_max"] < err["var_err_prior_max"]
    # a subset as large as the data is the exact predictor
    full = ResidualPredictor(model, variance="subset", n_subset=model.n_train)
    np.testing.assert_allclose(full.predict(X).variance, exact.variance, rtol=1e-9)


def test_subset_variance_gradient_matches_finite_difference(model: ResidualGP) -> None:
    sub = ResidualPredictor(model, variance="subset", n_subset=40)
    x = synthetic_dataset(1, 4).features[0]
    g = sub.predict(x, variance_grad=True).variance_grad
    eps = 1e-4 * model.x_scale
    num = np.stack(
        [(sub.predict(x + e).variance - sub.predict(x - e).variance) / (2 * e[i])
         for i, e in enumerate(np.diag(eps))],
        axis=1,
    )  # fmt: skip
    np.testing.assert_allclose(g, num, rtol=1e-3, atol=1e-6 * np.abs(g).max())


def test_model_without_factors_predicts_the_same(tmp_path: Path, model: ResidualGP) -> None:
    full = save_model(tmp_path / "full.npz", model)
    lean = save_model(tmp_path / "lean.npz", model, store_factors=False)
    assert read_metadata(lean)["factors"] == "recomputed"
    assert lean.stat().st_size < 0.5 * full.stat().st_size
    X = synthetic_dataset(50, 3).features
    a = ResidualPredictor(load_model(full)).predict(X, include_noise=True)
    b = ResidualPredictor(load_model(lean)).predict(X, include_noise=True)
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-12)
    np.testing.assert_allclose(b.variance, a.variance, rtol=1e-6, atol=1e-12)


def test_benchmark_reports_the_approximation_error(model: ResidualGP) -> None:
    r = benchmark_predictor(ResidualPredictor(model, variance="subset", n_subset=40),
                            n_queries=60, horizon=5)  # fmt: skip
    assert r["mean_var_us"] > 0 and r["var_underestimate_frac"] == 0.0
    assert "std_obs_rel_err_p95" in r
