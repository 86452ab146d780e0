"""The controller's view of a trained GP (scenarios.gp_adapter.GPResidual)."""

from __future__ import annotations

import numpy as np
import pytest

from control.residual import ResidualQuery
from learning.dataset import synthetic_dataset
from learning.features import velocity_direction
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


# ---------------------------------------------------------------- nominal re-basing
def _query_arrays(q: ResidualQuery) -> dict[str, np.ndarray]:
    return {k: np.asarray(getattr(q, k), float) for k in q.__dataclass_fields__}


def test_gp_on_another_nominal_is_rebased_onto_the_controllers() -> None:
    """controller nominal + adapted mean == GP's own nominal + GP mean, at any query."""
    from control.params import TruckParams
    from learning.residuals import nominal_accelerations

    ds = synthetic_dataset(80, 5, feature_set="causal", nominal_variant="extended",
                           noise_std=(0.01, 0.01, 0.05))  # fmt: skip
    pred = ResidualPredictor(fit_dataset(ds, GPConfig(max_points=80, seed=5)).model)
    ctrl = TruckParams.paper_table1()
    ad = GPResidual(pred, controller_params=ctrl)
    assert ad.rebase and ad.gp_variant == "extended"
    q = ResidualQuery.single(2.0, 1.0, 0.05, 0.3, 0.1, 2.24, 0.8)
    a = _query_arrays(q)
    yaw = np.arctan2(a["y_dot"], a["x_dot"])
    common = dict(speed=a["speed"], yaw=yaw, roll=a["roll"], roll_rate=a["roll_rate"],
                  steer=a["steer"], steer_rate=a["steer_rate"], speed_rate=np.zeros(1))  # fmt: skip
    gp_side = nominal_accelerations(ds.nominal_params, variant="extended", **common)
    ctrl_side = nominal_accelerations(ctrl, variant="simplified", **common)
    x = np.column_stack([a[c] for c in pred.feature_set.columns])
    out = ad.predict(q)
    np.testing.assert_allclose(ctrl_side + out.mean, gp_side + pred.mean(x), rtol=1e-10)
    np.testing.assert_allclose(out.variance, pred.predict(x).variance, rtol=1e-12)
    # the roll gradient includes the shift's
    eps = 1e-5
    hi = ad.predict(ResidualQuery.single(2.0, 1.0, 0.05 + eps, 0.3, 0.1, 2.24, 0.8)).mean
    lo = ad.predict(ResidualQuery.single(2.0, 1.0, 0.05 - eps, 0.3, 0.1, 2.24, 0.8)).mean
    np.testing.assert_allclose(out.dmean_droll, (hi - lo) / (2 * eps), rtol=1e-4, atol=1e-6)


def test_gp_on_the_controllers_own_nominal_is_used_as_is(adapter: GPResidual) -> None:
    same = GPResidual(adapter.predictor, controller_params=adapter.gp_params)
    assert not same.rebase


# ------------------------------------------------------------ the shipped twin GP
def test_shipped_twin_gp_loads_and_behaves() -> None:
    from learning.io import SCHEMA_VERSION, load_model, read_metadata
    from scenarios.gp_adapter import default_gp_path, residual_for_plant

    path = default_gp_path("twin")
    assert path.is_file() and path.stat().st_size < 2_000_000
    meta = read_metadata(path)
    assert meta["schema_version"] == SCHEMA_VERSION and meta["factors"] == "recomputed"
    model = load_model(path)
    assert model.feature_set == "causal_body" and model.nominal_variant == "simplified"
    assert model.metadata.extra["reproduce"].startswith("skistunt gp-recipe")
    assert 500 <= model.n_train <= 2500

    gp = residual_for_plant("twin", None)
    assert not gp.rebase  # trained against the twin controller's own nominal model
    X_train = model.x_train * model.x_scale + model.x_mean
    rng = np.random.default_rng(0)
    near = X_train[rng.integers(0, model.n_train, 50)]
    far = near + 10.0 * model.x_scale  # far outside the data, in every feature (past the longest length scale)
    cols = gp.predictor.feature_set.columns

    def query(X: np.ndarray) -> ResidualQuery:
        """The features' columns, and a velocity along x at the speed (a heading-free GP
        reads none; at heading 0 its planar frame is the world's)."""
        given = {c: X[:, i] for i, c in enumerate(cols)}
        speed = given["speed"]
        return ResidualQuery(**{"x_dot": speed, "y_dot": np.zeros_like(speed), **given})

    pn, pf = gp.predict(query(near)), gp.predict(query(far))
    for p in (pn, pf):
        assert np.all(np.isfinite(p.mean)) and np.all(np.isfinite(p.variance))
        assert np.all(p.variance >= 0)
    prior = model.signal_variance_physical()
    # variance shrinks at the data and returns to the prior far from it
    assert np.all(np.median(pn.variance, axis=0) < 0.2 * prior)
    assert np.all(pf.variance > 0.9 * prior) and np.all(pf.variance <= prior * (1 + 1e-9))
    # trusted where the data pin it down, the nominal model (zero residual) far from them
    assert np.all(gp.trust_weight(pn.variance)[np.sqrt(pn.variance / prior) < 0.3] == 1.0)
    assert np.all(pf.mean == 0.0) and np.all(pf.dmean_droll == 0.0)
    # the controller's subset variance never undercuts the exact one
    exact = ResidualPredictor(model, variance="exact").predict(near).variance
    assert np.all(pn.variance >= exact * (1 - 1e-9) - 1e-12)


def test_predict_along_is_the_state_s_prediction_with_the_mean_ahead() -> None:
    """Row 0 is the state's full prediction; the rows ahead carry the GP mean at their own
    states, weighted by the state's trust, and the state's variance."""
    from scenarios.gp_adapter import residual_for_plant

    gp = residual_for_plant("twin", None)
    n = 5
    r = np.random.default_rng(3)
    q = ResidualQuery(
        x_dot=2.5 + 0.1 * r.standard_normal(n), y_dot=0.2 * r.standard_normal(n),
        roll=0.03 * r.standard_normal(n), roll_rate=0.1 * r.standard_normal(n),
        steer=0.05 * r.standard_normal(n), speed=np.full(n, 2.5), steer_rate=np.zeros(n),
    )  # fmt: skip
    along = gp.predict_along(q)
    first = gp.predict(q.rows(slice(0, 1)), variance=True, roll_gradient=False)
    # the roll column alone, each row with its own trust, as predict gives it
    roll_mean, roll_d = gp.predict_roll(q)
    whole = gp.predict(q, variance=False, roll_gradient=True)
    np.testing.assert_allclose(roll_mean, whole.mean[:, 2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(roll_d, whole.dmean_droll[:, 2], rtol=1e-7, atol=1e-9)
    # one kernel evaluation for all rows against one per row: round-off only
    np.testing.assert_allclose(along.mean[0], first.mean[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(along.variance, np.repeat(first.variance, n, axis=0), rtol=1e-6, atol=1e-10)
    each = gp.predict(q, variance=True, roll_gradient=False)  # each row with its own trust
    w0 = gp.trust_weight(first.variance)[0]
    ahead = q.rows(slice(1, n))
    direction = velocity_direction(ahead.x_dot, ahead.y_dot)
    raw, _ = gp.predictor.feature_set.planar_to_world(direction, gp.predictor.mean(gp._features(ahead)))
    np.testing.assert_allclose(along.mean[1:], w0 * raw, rtol=1e-12, atol=1e-12)
    assert each.mean.shape == along.mean.shape


def test_a_heading_free_gp_learns_in_the_velocitys_frame_and_answers_in_the_worlds() -> None:
    """``causal_body``: the planar targets are the world's rotated into the velocity's frame
    (the roll target unchanged); the adapter answers in the world's frame, so at one body
    state the roll mean, the planar magnitude and the planar variance's total are the same
    at every heading, and the planar mean turns with the heading."""
    world = synthetic_dataset(150, 3, feature_set="causal", noise_std=(0.01, 0.01, 0.05))
    body = world.with_feature_set("causal_body")
    theta = np.arctan2(world.samples["y_dot"], world.samples["x_dot"])
    c, s = np.cos(theta), np.sin(theta)
    wx, wy = world.targets[:, 0], world.targets[:, 1]
    np.testing.assert_allclose(body.targets[:, 0], c * wx + s * wy, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(body.targets[:, 1], -s * wx + c * wy, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(body.targets[:, 2], world.targets[:, 2])

    gp = GPResidual(ResidualPredictor(fit_dataset(body, GPConfig(max_points=150, seed=3)).model), trust_ratio=None)
    heading = np.linspace(-np.pi, np.pi, 9)
    n = heading.size
    v = 2.2
    q = ResidualQuery(
        x_dot=v * np.cos(heading), y_dot=v * np.sin(heading), roll=np.full(n, 0.05),
        roll_rate=np.full(n, 0.1), steer=np.full(n, 0.1), speed=np.full(n, v), steer_rate=np.zeros(n),
    )  # fmt: skip
    p = gp.predict(q)
    np.testing.assert_allclose(p.mean[:, 2], p.mean[0, 2], rtol=1e-8)
    # the latent variance is prior - k K^-1 k, a difference of near-equal terms: its round-off
    # is relative to the prior's, not to the (here ~1e-4 times smaller) result
    np.testing.assert_allclose(p.variance[:, 2], p.variance[0, 2], rtol=1e-6)
    np.testing.assert_allclose(p.variance[:, 0] + p.variance[:, 1], p.variance[0, 0] + p.variance[0, 1], rtol=1e-9)
    # the planar mean in each query's velocity frame is one vector
    ch, sh = np.cos(heading), np.sin(heading)
    along = ch * p.mean[:, 0] + sh * p.mean[:, 1]
    normal = -sh * p.mean[:, 0] + ch * p.mean[:, 1]
    assert abs(along[0]) + abs(normal[0]) > 1e-6
    np.testing.assert_allclose(along, along[0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(normal, normal[0], rtol=1e-9, atol=1e-12)
    # predict_along answers in the same frame: its first row is predict's
    first = gp.predict_along(q.rows(slice(2, 3)))
    np.testing.assert_allclose(first.mean[0], p.mean[2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(first.variance[0], p.variance[2], rtol=1e-7, atol=1e-12)
    # the roll gradient is the roll column's finite difference
    eps = 1e-5
    up = gp.predict(ResidualQuery(**{**q.__dict__, "roll": q.roll + eps})).mean
    dn = gp.predict(ResidualQuery(**{**q.__dict__, "roll": q.roll - eps})).mean
    np.testing.assert_allclose(p.dmean_droll, (up - dn) / (2 * eps), rtol=1e-4, atol=1e-6)
