"""GP fit on synthetic paper-plant data and the fast predictor (agreement, gradients, variance)."""

from __future__ import annotations

import numpy as np
import pytest

from learning.dataset import synthetic_dataset
from learning.features import CAUSAL
from learning.gp import FitResult, GPConfig, evaluate, fit_dataset
from learning.predictor import ResidualPredictor, ZeroResidual, benchmark_predictor

NOISE = (0.01, 0.01, 0.05)  # [m/s^2, m/s^2, rad/s^2] measurement noise on the targets


@pytest.fixture(scope="module")
def fit() -> FitResult:
    train = synthetic_dataset(300, 1, noise_std=NOISE)
    val = synthetic_dataset(300, 2, noise_std=NOISE)  # another seed: held out
    return fit_dataset(train, GPConfig(max_points=300), validation=val)


@pytest.fixture(scope="module")
def predictor(fit: FitResult) -> ResidualPredictor:
    return ResidualPredictor(fit.model)


@pytest.fixture(scope="module")
def heldout() -> np.ndarray:
    return synthetic_dataset(200, 3, noise_std=NOISE).features


def test_fit_cuts_heldout_error_by_a_large_factor(fit: FitResult) -> None:
    rep = {o.name: o for o in fit.report.outputs}
    assert fit.report.n_train == 300 and fit.report.n_holdout == 300
    for name in ("x_dd", "y_dd", "roll_dd"):
        o = rep[name]
        assert o.rmse_gp is not None and o.rmse_nominal is not None
        assert o.rmse_gp < o.rmse_nominal / 10, (name, o.rmse_nominal, o.rmse_gp)
    # the dominant residual (J_t mismatch, ~13 rad/s^2 rms) down to the noise level's order
    assert rep["roll_dd"].rmse_gp < rep["roll_dd"].rmse_nominal / 50
    # a calibrated GP covers ~95 % of held-out observations within 2 sigma
    for o in fit.report.outputs:
        assert 0.85 <= o.coverage_2sigma <= 0.995, (o.name, o.coverage_2sigma)
        assert np.isfinite(o.nll)
    assert "rmse nominal" in fit.report.summary()


def test_model_records_hyperparameters_and_provenance(fit: FitResult) -> None:
    m = fit.model
    assert m.feature_set == "causal" and m.feature_names == CAUSAL.columns
    assert m.x_train.shape == (300, 7) and m.chol.shape == (3, 300, 300)
    assert m.length_scales.shape == (3, 7) and np.all(m.length_scales > 0)
    assert m.metadata.n_train == 300 and m.metadata.seeds == (1, 0)
    assert len(m.metadata.data_hash) == 64 and m.metadata.fit_time_s > 0
    assert m.metadata.n_restarts_optimizer == 0
    # bounded hyperparameters
    cfg = GPConfig()
    assert np.all(m.length_scales <= cfg.length_scale_bounds[1] * (1 + 1e-9))
    assert np.all(m.noise_variance >= cfg.noise_variance_bounds[0] * (1 - 1e-9))
    # noise estimate in physical units is of the order of the injected noise
    noise_std = np.sqrt(m.noise_variance_physical())
    assert np.all(noise_std < 3 * np.array(NOISE)), noise_std


def test_predictor_matches_sklearn(fit: FitResult, predictor: ResidualPredictor, heldout) -> None:
    m = fit.model
    X = np.vstack([heldout[:50], m.x_train[:20] * m.x_scale + m.x_mean])
    pred = predictor.predict(X, include_noise=True)
    latent = predictor.predict(X)
    Z = (X - m.x_mean) / m.x_scale
    for o, gpr in enumerate(fit.regressors):
        mu, sd = gpr.predict(Z, return_std=True)
        mu = mu * m.y_scale[o] + m.y_mean[o]
        sd = sd * m.y_scale[o]
        np.testing.assert_allclose(pred.mean[:, o], mu, rtol=1e-8, atol=1e-6 * m.y_scale[o])
        np.testing.assert_allclose(pred.std[:, o], sd, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(
            pred.variance[:, o] - latent.variance[:, o], predictor.noise_variance[o], rtol=1e-12
        )
    # single-point and batch paths agree
    for i in (0, 7, 60):
        p1 = predictor.predict(X[i])
        # (alpha = K^-1 y has large alternating entries: summation order shows at ~1e-10)
        np.testing.assert_allclose(p1.mean, latent.mean[i], rtol=1e-8, atol=1e-9)
        np.testing.assert_allclose(p1.variance, latent.variance[i], rtol=1e-6, atol=1e-12)
        np.testing.assert_allclose(predictor.mean(X[i]), latent.mean[i], rtol=1e-8, atol=1e-9)


def test_variance_shrinks_at_data(fit: FitResult, predictor: ResidualPredictor) -> None:
    m = fit.model
    X_train = m.x_train * m.x_scale + m.x_mean
    at_data = predictor.predict(X_train[:50]).variance
    far = predictor.predict(X_train[:50] + 8.0 * m.x_scale).variance  # 8 sigma away
    prior = m.signal_variance_physical()
    assert np.all(at_data.max(axis=0) < 1e-2 * far.min(axis=0))
    assert np.all(far <= prior * (1 + 1e-9))  # latent variance never exceeds the prior
    assert np.all(at_data >= 0)


def test_mean_and_variance_gradients_match_finite_differences(
    fit: FitResult, predictor: ResidualPredictor, heldout
) -> None:
    m = fit.model

    def central(fn, x: np.ndarray, rel: float) -> np.ndarray:
        out = np.empty((3, 7))
        for i in range(7):
            e = np.zeros(7)
            e[i] = rel * m.x_scale[i]
            out[:, i] = (fn(x + e) - fn(x - e)) / (2 * e[i])
        return out

    rng = np.random.default_rng(0)
    for x in heldout[:5]:
        p = predictor.predict(x, mean_grad=True, variance_grad=True)
        assert p.mean_grad is not None and p.variance_grad is not None
        assert p.mean_grad.shape == (3, 7) and p.variance_grad.shape == (3, 7)
        # alpha = K^-1 y has large entries: a moderate step keeps round-off below truncation
        fd_m = central(predictor.mean, x, 1e-3)
        scale_m = np.abs(fd_m).max(axis=1, keepdims=True)
        np.testing.assert_allclose(p.mean_grad / scale_m, fd_m / scale_m, atol=1e-5)
        # var = s2 - k^T K^-1 k: for roll_dd var/s2 ~ 1e-8 here, so a float64 difference
        # quotient is round-off (checked against an extended-precision one while writing
        # this); the variance gradient is checked on x_dd, y_dd here and on every output of
        # the noisier model in test_variance_gradient_on_noisy_model
        xv = x + 0.5 * m.x_scale * rng.choice([-1.0, 1.0], 7)
        pv = predictor.predict(xv, variance_grad=True)
        assert pv.variance_grad is not None
        fd_v = central(lambda y: predictor.predict(y).variance, xv, 1e-4)
        scale_v = np.abs(fd_v).max(axis=1, keepdims=True)
        np.testing.assert_allclose(
            pv.variance_grad[:2] / scale_v[:2], fd_v[:2] / scale_v[:2], atol=1e-4
        )
        mean, grad = predictor.mean_and_grad(x)
        np.testing.assert_allclose(grad, p.mean_grad, rtol=1e-12)
        np.testing.assert_allclose(mean, p.mean, rtol=1e-12)
        # d mean / d roll through the feature Jacobian = the roll column (summed in another
        # order: round-off only)
        roll_col = p.mean_grad[:, CAUSAL.index("roll")]
        np.testing.assert_allclose(predictor.mean_grad_roll(x), roll_col, rtol=1e-9, atol=1e-12)
        pr = predictor.predict(x, mean_roll_grad=True)
        np.testing.assert_allclose(pr.mean_droll, roll_col, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(pr.mean, p.mean, rtol=1e-12)
    # one kernel evaluation for a state and the points ahead: the batch's means, the
    # state's variance
    mean_along, var_first = predictor.mean_and_first_variance(heldout[:6])
    np.testing.assert_allclose(mean_along, predictor.mean(heldout[:6]), rtol=1e-12)
    np.testing.assert_allclose(var_first, predictor.predict(heldout[0]).variance, rtol=1e-6, atol=1e-10)
    # one output alone: predict's column, at a third of the kernels
    whole = predictor.predict(heldout[:6], mean_roll_grad=True)
    for o in range(3):
        mu_o, var_o, droll_o = predictor.output_prediction(heldout[:6], o)
        np.testing.assert_allclose(mu_o, whole.mean[:, o], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(var_o, whole.variance[:, o], rtol=1e-6, atol=1e-10)
        np.testing.assert_allclose(droll_o, whole.mean_droll[:, o], rtol=1e-9, atol=1e-12)
    batch = predictor.predict_batch(heldout[:15], mean_grad=True, variance_grad=True)
    assert batch.mean_grad is not None and batch.mean_grad.shape == (15, 3, 7)
    single = predictor.predict(heldout[3], mean_grad=True, variance_grad=True)
    np.testing.assert_allclose(batch.mean_grad[3], single.mean_grad, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(batch.variance_grad[3], single.variance_grad, rtol=1e-6, atol=1e-12)


@pytest.fixture(scope="module")
def noisy_fit() -> FitResult:
    """Noisier data and a noise floor: well conditioned, and where low rank pays off."""
    train = synthetic_dataset(200, 21, noise_std=(0.1, 0.1, 1.0))
    return fit_dataset(
        train, GPConfig(max_points=200, holdout_fraction=0, noise_variance_bounds=(1e-2, 1.0))
    )


def test_variance_gradient_on_noisy_model(noisy_fit: FitResult) -> None:
    m = noisy_fit.model
    pred = ResidualPredictor(m)
    for x in synthetic_dataset(4, 23).features:
        g = pred.predict(x, variance_grad=True).variance_grad
        assert g is not None
        fd = np.empty((3, 7))
        for i in range(7):
            e = np.zeros(7)
            e[i] = 1e-4 * m.x_scale[i]
            fd[:, i] = (pred.predict(x + e).variance - pred.predict(x - e).variance) / (2 * e[i])
        scale = np.abs(fd).max(axis=1, keepdims=True)
        np.testing.assert_allclose(g / scale, fd / scale, atol=1e-5)


def test_lowrank_variance_is_conservative_and_within_its_bound(noisy_fit: FitResult) -> None:
    res, train = noisy_fit, synthetic_dataset(200, 21, noise_std=(0.1, 0.1, 1.0))
    exact = ResidualPredictor(res.model)
    approx = ResidualPredictor(res.model, variance="lowrank", lowrank_tol=1e-3)
    assert np.any(approx.lowrank_rank < res.model.n_train // 2), approx.lowrank_rank
    X = np.vstack([synthetic_dataset(200, 22).features, train.features[:50]])
    ve, va = exact.predict(X).variance, approx.predict(X).variance
    err = va - ve
    tol = 1e-12 * res.model.signal_variance_physical()
    assert np.all(err >= -tol), err.min(axis=0)  # never optimistic
    assert np.all(err <= approx.variance_error_bound + tol)  # the documented bound holds
    np.testing.assert_allclose(approx.mean(X), exact.mean(X), rtol=1e-12, atol=1e-12)
    g_e = exact.predict(X[:3], variance_grad=True).variance_grad
    g_a = approx.predict(X[:3], variance_grad=True).variance_grad
    assert g_e is not None and g_a is not None and g_a.shape == g_e.shape


def test_evaluate_and_zero_residual(fit: FitResult, heldout: np.ndarray) -> None:
    val = synthetic_dataset(100, 9, noise_std=NOISE)
    metrics = evaluate(fit.model, val.features, val.targets)
    assert np.all(metrics.rmse_gp < metrics.rmse_nominal)
    z = ZeroResidual()
    p = z.predict(heldout[:4], include_noise=True, mean_grad=True, variance_grad=True)
    assert p.mean.shape == (4, 3) and not np.any(p.mean) and not np.any(p.variance)
    assert p.mean_grad is not None and p.mean_grad.shape == (4, 3, 7)
    assert z.mean(heldout[0]).shape == (3,)
    mean, grad = z.mean_and_grad(heldout[0])
    assert mean.shape == (3,) and grad.shape == (3, 7) and not np.any(grad)
    assert z.mean_grad_roll(heldout[0]).shape == (3,)
    with pytest.raises(ValueError):
        z.predict(np.zeros(5))


def test_benchmark_runs(predictor: ResidualPredictor) -> None:
    out = benchmark_predictor(predictor, n_queries=40, horizon=5)
    for key in ("mean_us", "mean_var_us", "mean_grad_us", "batch_mean_var_per_point_us"):
        assert out[key] > 0  # timings are reported, never asserted


def test_bad_inputs_are_rejected(predictor: ResidualPredictor) -> None:
    with pytest.raises(ValueError, match="shape"):
        predictor.predict(np.zeros(6))
    with pytest.raises(ValueError):
        GPConfig(noise_variance_bounds=(1.0, 0.1))
    with pytest.raises(ValueError):
        ResidualPredictor(predictor.model, variance="approx")  # type: ignore[arg-type]
