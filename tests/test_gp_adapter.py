"""The controller's view of a trained GP (scenarios.gp_adapter.GPResidual)."""

from __future__ import annotations

import numpy as np
import pytest

from control.residual import ResidualQuery
from learning.dataset import synthetic_dataset
from learning.gp import GPConfig, fit_dataset
from learning.predictor import ResidualPredictor
from scenarios.gp_adapter import GPResidual


@pytest.fixture(scope="module")
def adapter() -> GPResidual:
    ds = synthetic_dataset(150, 3, feature_set="causal_no_rate", noise_std=(0.01, 0.01, 0.05))
    return GPResidual(ResidualPredictor(fit_dataset(ds, GPConfig(max_points=150, seed=3)).model))


def _query(roll: float) -> ResidualQuery:
    return ResidualQuery.single(2.0, 1.0, roll, 0.1, 0.1, 2.24, 0.0)


def test_adapter_matches_predictor_and_skips_what_is_not_asked(adapter: GPResidual) -> None:
    q = _query(0.05)
    full = adapter.predict(q)
    x = np.array([[2.0, 1.0, 0.05, 0.1, 0.1, 2.24]])
    np.testing.assert_allclose(full.mean, adapter.predictor.mean(x).reshape(1, 3), rtol=1e-12)
    assert np.all(full.variance > 0)
    lean = adapter.predict(q, variance=False, roll_gradient=False)
    np.testing.assert_allclose(lean.mean, full.mean, rtol=1e-12)
    assert not lean.variance.any() and not lean.dmean_droll.any()


def test_adapter_roll_gradient_matches_finite_difference(adapter: GPResidual) -> None:
    eps = 1e-5
    g = adapter.predict(_query(0.05), variance=False).dmean_droll
    num = (adapter.predict(_query(0.05 + eps)).mean - adapter.predict(_query(0.05 - eps)).mean) / (
        2 * eps
    )
    np.testing.assert_allclose(g, num, rtol=1e-4, atol=1e-6)
