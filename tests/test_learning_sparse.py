"""The FITC sparse posterior (learning.sparse): exact when the inducing set is the data,
a proper posterior otherwise, calibrated on held-out data, gradients that match finite
differences."""

from __future__ import annotations

import numpy as np
import pytest

from learning.dataset import synthetic_dataset
from learning.gp import GPConfig, ResidualGP, fit_dataset
from learning.predictor import ResidualPredictor
from learning.sparse import SparsePredictor


@pytest.fixture(scope="module")
def model() -> ResidualGP:
    ds = synthetic_dataset(300, 2, noise_std=(0.02, 0.02, 0.05))
    return fit_dataset(ds, GPConfig(max_points=300, holdout_fraction=0.0, seed=2)).model


def test_all_points_inducing_is_the_exact_posterior(model: ResidualGP) -> None:
    X = synthetic_dataset(80, 9).features
    exact = ResidualPredictor(model).predict(X)
    idx = np.tile(np.arange(model.n_train), (3, 1))
    full = SparsePredictor(model, inducing=idx).predict(X)
    scale = np.sqrt(model.signal_variance_physical())
    np.testing.assert_allclose(full.mean, exact.mean, atol=1e-4 * scale.max())
    np.testing.assert_allclose(full.variance, exact.variance, atol=1e-4 * scale.max() ** 2)


def test_sparse_variance_is_a_posterior_variance(model: ResidualGP) -> None:
    X = synthetic_dataset(200, 5).features
    sp = SparsePredictor(model, n_inducing=60)
    got = sp.predict(X)
    prior = model.signal_variance_physical()
    assert np.all(got.variance >= 0.0)
    assert np.all(got.variance <= prior * (1 + 1e-6))
    # far from every datum the posterior returns to the prior mean and variance
    far = np.full((1, model.x_train.shape[1]), 1e3) * model.x_scale + model.x_mean
    p = sp.predict(far[0])
    np.testing.assert_allclose(p.variance, prior, rtol=1e-6)
    np.testing.assert_allclose(p.mean, model.y_mean, atol=1e-9)


def test_sparse_coverage_on_held_out_data(model: ResidualGP) -> None:
    ds = synthetic_dataset(400, 11, noise_std=(0.02, 0.02, 0.05))
    sp = SparsePredictor(model, n_inducing=80)
    pred = sp.predict(ds.features, include_noise=True)
    inside = np.abs(ds.targets - pred.mean) <= 2.0 * np.sqrt(pred.variance)
    coverage = inside.mean(axis=0)
    assert np.all(coverage >= 0.85) and np.all(coverage <= 1.0), coverage
    # and the mean explains most of the held-out variance (it is a fit, not the prior)
    resid = np.var(ds.targets - pred.mean, axis=0)
    assert np.all(resid < 0.5 * np.var(ds.targets, axis=0))


def test_sparse_mean_gradient_matches_finite_difference(model: ResidualGP) -> None:
    sp = SparsePredictor(model, n_inducing=60)
    x = synthetic_dataset(1, 4).features[0]
    _, g = sp.mean_and_grad(x)
    eps = 1e-5 * model.x_scale
    num = np.stack(
        [(sp.mean(x + e) - sp.mean(x - e)) / (2 * e[i]) for i, e in enumerate(np.diag(eps))], axis=1
    )
    np.testing.assert_allclose(g, num, rtol=1e-4, atol=1e-7 * np.abs(g).max())
    # the roll derivative, and the state's variance beside the means ahead
    pr = sp.predict(x, mean_roll_grad=True)
    np.testing.assert_allclose(pr.mean_droll, g @ sp.feature_set.roll_jacobian(), rtol=1e-12)
    X = synthetic_dataset(5, 8).features
    mean_along, var_first = sp.mean_and_first_variance(X)
    np.testing.assert_allclose(mean_along, sp.mean(X), rtol=1e-12)
    np.testing.assert_allclose(var_first, sp.predict(X[0]).variance, rtol=1e-6, atol=1e-10)
    mu2, var2, droll2 = sp.output_prediction(X, 2)
    whole = sp.predict(X, mean_roll_grad=True)
    np.testing.assert_allclose(mu2, whole.mean[:, 2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(var2, whole.variance[:, 2], rtol=1e-12)
    np.testing.assert_allclose(droll2, whole.mean_droll[:, 2], rtol=1e-12)


def test_batch_equals_single_queries(model: ResidualGP) -> None:
    sp = SparsePredictor(model, n_inducing=60)
    X = synthetic_dataset(15, 6).features
    batch = sp.predict_batch(X)
    singles = [sp.predict(x) for x in X]
    np.testing.assert_allclose(
        batch.mean, np.stack([s.mean for s in singles]), rtol=1e-8, atol=1e-9
    )
    np.testing.assert_allclose(
        batch.variance, np.stack([s.variance for s in singles]), rtol=1e-5, atol=1e-9
    )
    with pytest.raises(ValueError, match="features"):
        sp.predict(np.zeros(3))


def test_greedy_pivots_are_nested() -> None:
    """The first m of a greedy pivoted Cholesky's M > m pivots are its m-point answer, which
    lets a sparse posterior of m inducing points take them from a file's stored subset."""
    from learning.predictor import subset_factors

    ds = synthetic_dataset(200, 4, noise_std=(0.02, 0.02, 0.05))
    m = fit_dataset(ds, GPConfig(max_points=200, holdout_fraction=0.0, seed=1)).model
    big, small = subset_factors(m, 80), subset_factors(m, 30)
    np.testing.assert_array_equal(big.idx[:, :30], small.idx)


def test_triangular_factor_gives_the_dense_factors_variance(model: ResidualGP) -> None:
    """The stored T (upper triangular, QR of R) gives |T k| = |R k|: the variance of the
    module docstring's dense R, to round-off, at single and batched queries."""
    from learning.sparse import _kernel_unscaled, fitc_factors

    sp = SparsePredictor(model, n_inducing=50)
    X = synthetic_dataset(30, 13).features
    Z = (X - model.x_mean) / model.x_scale
    got = sp.predict(X).variance
    targets = sp._targets(model, np.ascontiguousarray(model.x_train), sp._w)
    for o in range(3):
        t_o = sp._T_s2[o]
        assert np.allclose(t_o, np.triu(t_o))
        s2 = float(model.signal_variance[o])
        n2 = float(model.noise_variance[o] + model.jitter)
        _, r = fitc_factors(model.x_train, targets[o], sp._U[o], sp._w[o], s2, n2)
        k = s2 * _kernel_unscaled(sp._U[o], Z, sp._w[o])  # (M, n)
        dense = (s2 - np.sum((r @ k) ** 2, axis=0)) * model.y_scale[o] ** 2
        np.testing.assert_allclose(got[:, o], np.maximum(dense, 0.0), rtol=1e-8, atol=1e-10 * s2 * model.y_scale[o] ** 2)
        one = np.array([sp.predict(x).variance[o] for x in X[:5]])  # dtrmv, not dtrmm
        np.testing.assert_allclose(one, got[:5, o], rtol=1e-8, atol=1e-10 * s2 * model.y_scale[o] ** 2)
