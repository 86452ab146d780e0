"""The online GP on the truck's own roll residual (``control.adaptation``): it recovers an
offset the base model misses from the roll rates it is fed, waits out contact transients,
drops outliers, and changes only the roll column's mean (and slope) of the base model."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from control.adaptation import OnlinePosterior, OnlineRollResidual, OnlineSample, online_sample
from control.config import ControllerConfig
from control.nominal import roll_drift, roll_gain, yaw_rate_from_steer
from control.params import TruckParams
from control.residual import ResidualPrediction, ResidualQuery, ZeroResidual

CFG = ControllerConfig().learning
DT = ControllerConfig().dt
P = TruckParams.paper_nominal()


def query(roll: float, steer: float = 0.05, speed: float = 2.5) -> ResidualQuery:
    return ResidualQuery.single(speed, 0.0, roll, 0.0, steer, speed, 0.0)


def observe(model: OnlineRollResidual, sample: OnlineSample | None) -> None:
    """One cycle as the controller makes it: update the posterior, then answer from it."""
    model.use(model.update(model.posterior, sample))


def feed(model: OnlineRollResidual, accel, n: int, seed: int = 0, noise: float = 0.3) -> None:
    """``n`` cycles whose roll acceleration beyond the (zero) nominal is ``accel(roll)`` plus
    white noise [rad/s^2], the roll sweeping +-4 deg so that the samples cover a range."""
    rng = np.random.default_rng(seed)
    rate = 0.0
    for k in range(n):
        roll = math.radians(4.0) * math.sin(0.05 * k)
        observe(model, OnlineSample(query(roll), rate, 0.0, 0.0))
        rate += DT * (accel(roll) + noise * rng.standard_normal())


def test_recovers_a_constant_offset_the_base_model_misses() -> None:
    model = OnlineRollResidual(ZeroResidual(), CFG, DT)
    feed(model, lambda roll: 0.4, 600)
    assert model.posterior.samples == CFG.online_samples
    mean, _ = model.correction(query(0.0))
    assert mean[0] == pytest.approx(0.4, abs=0.1)


def test_learns_nothing_while_the_truck_settles_onto_two_wheels() -> None:
    model = OnlineRollResidual(ZeroResidual(), CFG, DT)
    settle = round(CFG.online_settle_s / DT)
    feed(model, lambda roll: 0.4, settle - 1)
    assert model.posterior.samples == 0
    observe(model, None)  # off two wheels: the settling starts again
    feed(model, lambda roll: 0.4, settle + 4)
    assert 0 < model.posterior.samples <= 3


def test_an_outlier_is_not_learnt() -> None:
    model = OnlineRollResidual(ZeroResidual(), CFG, DT)
    feed(model, lambda roll: 0.4, 300)
    held = model.posterior.samples
    before = model.correction(query(0.0))[0][0]
    # a 20 rad/s^2 jolt (a bump) between two consecutive samples
    last = model.posterior.recent[-1]
    for jolt in (0.0, 20.0 * 2 * DT, 20.0 * 2 * DT):
        observe(model, replace(last, roll_rate=last.roll_rate + jolt))
    assert model.posterior.samples == held
    assert model.correction(query(0.0))[0][0] == pytest.approx(before)


def test_roll_slope_matches_a_central_difference() -> None:
    model = OnlineRollResidual(ZeroResidual(), CFG, DT)
    feed(model, lambda roll: 0.3 + 8.0 * roll, 400, noise=0.1)
    eps = 1e-6
    for roll in np.radians([-3.0, 0.0, 2.0]):
        _, slope = model.correction(query(roll))
        hi, lo = model.correction(query(roll + eps))[0], model.correction(query(roll - eps))[0]
        assert slope[0] == pytest.approx((hi[0] - lo[0]) / (2 * eps), rel=1e-5, abs=1e-6)
    assert model.correction(query(math.radians(3.0)))[0][0] > model.correction(query(math.radians(-3.0)))[0][0]


class ConstantBase:
    """A base model with a known prediction in every column."""

    name = "constant"

    def predict(self, q: ResidualQuery, *, variance: bool = True, roll_gradient: bool = True) -> ResidualPrediction:
        n = len(q)
        return ResidualPrediction(np.tile([1.0, 2.0, 3.0], (n, 1)), np.tile([0.1, 0.2, 0.3], (n, 1)), np.tile([0.0, 0.0, 0.5], (n, 1)))

    def predict_roll(self, q: ResidualQuery) -> tuple[np.ndarray, np.ndarray]:
        return np.full(len(q), 3.0), np.full(len(q), 0.5)

    def predict_along(self, q: ResidualQuery) -> ResidualPrediction:
        return self.predict(q)


def test_only_the_roll_mean_changes_and_the_learnt_part_is_relative_to_the_base() -> None:
    model = OnlineRollResidual(ConstantBase(), CFG, DT)  # type: ignore[arg-type]
    # the measured residual is the base's 3.0 plus 0.4: the online part learns the 0.4
    feed(model, lambda roll: 3.4, 600)
    q = query(0.01)
    corr, slope = model.correction(q)
    assert corr[0] == pytest.approx(0.4, abs=0.1)
    for pred in (model.predict(q), model.predict_along(q)):
        assert pred.mean[0, :2] == pytest.approx([1.0, 2.0])
        assert pred.mean[0, 2] == pytest.approx(3.0 + corr[0])
        assert pred.variance[0] == pytest.approx([0.1, 0.2, 0.3])  # the fleet's cover stays
    mean, droll = model.predict_roll(q)
    assert mean[0] == pytest.approx(3.0 + corr[0]) and droll[0] == pytest.approx(0.5 + slope[0])
    model.use(OnlinePosterior())
    assert model.predict_roll(q)[0][0] == pytest.approx(3.0)


def test_sample_nominal_is_the_law_model_at_the_measured_steer() -> None:
    roll, speed, steer = math.radians(-5.0), 2.0, math.radians(8.0)
    s = online_sample(P, roll, 0.1, speed, steer, query(roll, 0.0, speed), min_speed=0.5)
    expected = roll_drift(P, roll) + roll_gain(P, roll, speed) * yaw_rate_from_steer(P, speed, steer, roll)
    assert s.nominal_roll_dd == pytest.approx(expected)
    assert s.query.steer[0] == 0.0  # the features are the query's (the low-passed steer), not the measured one
    assert s.measured_steer == steer


def test_an_update_leaves_the_posterior_it_was_given_unchanged() -> None:
    """The posterior is a state value: learning makes a new one."""
    model = OnlineRollResidual(ZeroResidual(), CFG, DT)
    feed(model, lambda roll: 0.4, 200)
    post = model.posterior
    x, y = post.x.copy(), post.y.copy()
    again = model.update(post, replace(post.recent[-1], roll_rate=post.recent[-1].roll_rate + 0.01))
    assert again is not post
    assert np.array_equal(post.x, x) and np.array_equal(post.y, y)


@pytest.mark.slow
def test_on_the_twin_the_online_gp_takes_off_a_trucks_own_model_error(run_builtin) -> None:
    """A truck whose CoM sits 5 % higher than the fleet's: with the fleet GP alone its steady
    roll model error (true roll acceleration minus the law's model, ``scenarios.roll_tracking``)
    stays; with the online GP most of it is learnt away, and the run is repeatable."""
    from scenarios.gp_adapter import default_gp_path
    from scenarios.roll_tracking import truck_split
    from scenarios.runner import nominal_params

    def run(online: bool):
        _, rec = run_builtin("twin-obstacle", "twin.com_height_scale=1.05", f"controller.online={str(online).lower()}",
                             plant="twin", seed=3, gp=default_gp_path("twin"))  # fmt: skip
        split = truck_split(rec.trajectory, nominal_params("twin"), rec.summary["kd"], None)
        assert split is not None and rec.summary["online_gp"] is online
        return rec, split["bias"]

    with_online, bias_on = run(True)
    without, bias_off = run(False)
    assert abs(bias_off) > 0.1  # the fleet GP does not know this truck
    assert abs(bias_on) < 0.5 * abs(bias_off)
    assert with_online.trajectory["online_samples"].max() == ControllerConfig().learning.online_samples
    assert np.all(without.trajectory["online_roll"] == 0.0)
    again, _ = run(True)
    np.testing.assert_array_equal(again.trajectory["roll"], with_online.trajectory["roll"])
