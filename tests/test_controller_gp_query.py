"""How the controller queries a learned residual: the steer rate it asks at and whether
the planar mean enters the plan (``LearningConfig.gp_steer_rate``, ``gp_planar``)."""

from __future__ import annotations

import math

import numpy as np

from control.config import ControllerConfig
from control.controller import SkiStuntController
from control.params import TruckParams
from control.residual import ResidualPrediction, ResidualQuery
from control.types import Reference, TruckState


class RecordingResidual:
    """A residual model that returns a fixed mean and remembers every query."""

    name = "recording"

    def __init__(self, mean: tuple[float, float, float]) -> None:
        self.mean = np.array(mean)
        self.queries: list[ResidualQuery] = []

    def predict(
        self, query: ResidualQuery, *, variance: bool = True, roll_gradient: bool = True
    ) -> ResidualPrediction:
        self.queries.append(query)
        n = len(query)
        z = np.zeros((n, 3))
        return ResidualPrediction(np.tile(self.mean, (n, 1)), z + 1e-4, z.copy())

    def predict_along(self, query: ResidualQuery) -> ResidualPrediction:
        return self.predict(query)

    def predict_roll(self, query: ResidualQuery) -> tuple[np.ndarray, np.ndarray]:
        p = self.predict(query)
        return p.mean[:, 2], p.dmean_droll[:, 2]


def _state(t: float, steer: float) -> TruckState:
    v = 2.5
    return TruckState(
        t=t, x=v * t, y=0.0, yaw=0.0, roll=0.01, roll_rate=0.0, speed=v, steer=steer,
        yaw_rate=0.0, x_dot=v, y_dot=0.0,
    )  # fmt: skip


def _controller(cfg: ControllerConfig, residual: RecordingResidual) -> SkiStuntController:
    ctl = SkiStuntController(TruckParams.paper_table1(), cfg, (), residual)
    ctl.reset(_state(0.0, 0.0))
    return ctl


REF = Reference(kind="goal", speed=2.5, goal=(40.0, 5.0))


def test_default_query_is_quasi_steady_steer_rate_zero() -> None:
    res = RecordingResidual((0.0, 0.0, 0.3))
    ctl = _controller(ControllerConfig().with_fields("learning", gp_input_iterations=2), res)
    for k, steer in enumerate((0.0, 0.05, -0.04)):  # the applied steer jumps every cycle
        ctl.step(_state(0.02 * k, steer), REF)
    assert res.queries
    assert all(np.all(q.steer_rate == 0.0) for q in res.queries)


def test_measured_query_uses_the_applied_steer_change() -> None:
    res = RecordingResidual((0.0, 0.0, 0.3))
    ctl = _controller(ControllerConfig().with_fields("learning", gp_steer_rate="measured"), res)
    ctl.step(_state(0.0, 0.0), REF)
    res.queries.clear()
    ctl.step(_state(0.02, 0.05), REF)
    first = res.queries[0]  # the cycle's state query comes first
    assert math.isclose(float(first.steer_rate[0]), 0.05 / 0.02, rel_tol=1e-12)


def test_planar_mean_moves_the_plan_only_when_enabled() -> None:
    sideways = (0.0, 1.5, 0.0)  # a learned 1.5 m/s^2 push to the left (normal to heading)

    def plan(cfg: ControllerConfig, mean: tuple[float, float, float]) -> float:
        ctl = _controller(cfg, RecordingResidual(mean))
        return ctl.step(_state(0.0, 0.0), REF)[1].u_plan[1]

    base = ControllerConfig().with_fields("guidance", guidance="paper")
    none = plan(base, (0.0, 0.0, 0.0))
    assert plan(base.with_fields("learning", gp_planar=False), sideways) == none
    # pushed left, the plan turns right (less yaw rate) to hold its course to the goal
    assert plan(base, sideways) < none - 1e-3


def test_the_residual_is_asked_along_the_plan_in_one_batch() -> None:
    """Each cycle asks the GP once at the observed state and at the states the last plan
    predicted for the rest of the horizon (steps 2..H of the last plan), and the MPC's
    prediction uses each step's own residual."""
    h = 5
    res = RecordingResidual((0.0, 0.0, 0.3))
    cfg = ControllerConfig().with_fields("mpc", horizon=h)
    ctl = _controller(cfg, res)
    ctl.step(_state(0.0, 0.0), REF)
    predicted = ctl.state.safe_planner.predicted
    assert predicted is not None and predicted.shape == (h + 1, 6)
    res.queries.clear()
    obs = _state(0.02, 0.0)
    ctl.step(obs, REF)
    batch = res.queries[0]
    assert len(batch) == h
    assert batch.roll[0] == obs.roll and batch.x_dot[0] == obs.x_dot
    np.testing.assert_array_equal(batch.roll[1:], predicted[2:, 4])
    np.testing.assert_array_equal(batch.x_dot[1:], predicted[2:, 2])
    assert np.all(batch.steer_rate == 0.0)


def test_a_roll_residual_along_the_plan_moves_the_prediction() -> None:
    """The MPC's rollout takes the roll residual per step: a residual on the later steps only
    changes the prediction after them (the roll law cancels it, so it moves the lateral
    acceleration and with it the path), not before."""
    from dataclasses import replace

    from control.mpc import RollLoopModel, closed_loop_rollout

    model = RollLoopModel(kp=35.0, kd=12.0, k_gravity=50.0, k_steer=5.0, gravity=9.81)
    s0 = np.array([0.0, 0.0, 2.5, 0.0, 0.0, 0.0])
    u = np.tile([0.0, 0.1], (6, 1))
    flat = closed_loop_rollout(s0, u, np.zeros((6, 3)), model, 0.02).s
    later = np.zeros((6, 3))
    later[3:, 2] = 2.0
    moved = closed_loop_rollout(s0, u, later, model, 0.02).s
    np.testing.assert_array_equal(moved[:4], flat[:4])  # states 0..3 precede step 3's residual
    assert np.all(moved[5:, 3] != flat[5:, 3])  # the lateral velocity
    # (H, 2) offsets keep the model's own constant roll residual
    const = closed_loop_rollout(s0, u, np.zeros((6, 2)), replace(model, roll_mu=2.0), 0.02).s
    every = np.zeros((6, 3))
    every[:, 2] = 2.0
    np.testing.assert_allclose(closed_loop_rollout(s0, u, every, model, 0.02).s, const)



def test_the_state_is_asked_at_the_low_passed_steer() -> None:
    """The state's query carries the measured steer through the first-order low-pass of
    ``learning.gp_steer_time_constant``, from the steer at the reset (this truck starts on
    two wheels) or on the first balanced cycle; at 0 it is the measured steer."""
    from control.steering import slow_steer

    tau, dt = 0.15, 0.02
    res = RecordingResidual((0.0, 0.0, 0.3))
    ctl = _controller(ControllerConfig().with_fields("learning", gp_steer_time_constant=tau), res)
    steers = (0.02, 0.06, -0.03, 0.05)
    s = 0.0  # the reset's steer
    for k, steer in enumerate(steers):
        res.queries.clear()
        ctl.step(_state(dt * k, steer), REF)
        s += dt / (tau + dt) * (steer - s)
        assert math.isclose(float(res.queries[0].steer[0]), s, rel_tol=1e-12)
    # a step in the measured steer moves the slow steer by dt / (tau + dt) of it per cycle
    assert slow_steer(0.0, 1.0, tau, dt, True) == dt / (tau + dt)
    assert slow_steer(0.3, 1.0, 0.0, dt, True) == 1.0 and slow_steer(0.3, 1.0, tau, dt, False) == 1.0
    # without the low-pass, or with an ideal steering (no servo lag to close a loop through)
    for cfg in (
        ControllerConfig().with_fields("learning", gp_steer_time_constant=0.0),
        ControllerConfig().with_fields("steering", servo_time_constant=0.0),
    ):
        raw = RecordingResidual((0.0, 0.0, 0.3))
        ctl = _controller(cfg, raw)
        for k, steer in enumerate(steers):
            raw.queries.clear()
            ctl.step(_state(dt * k, steer), REF)
            assert float(raw.queries[0].steer[0]) == steer
