"""The truck's own roll residual, learnt while it drives: a small GP on what the fleet GP
misses, conditioned on this run's measured residuals.

Why. The shipped GP is fitted on a fleet of randomised trucks. What a model of the state
cannot know is how *this* truck differs from the fleet: on the twin, each truck's CoM
height draw (+-1 cm) moves its balance angle and so its roll acceleration by a nearly
constant amount, and the steady model error of a run follows the draw (correlation
0.99-1.00, docs/learning.md). The paper trains its GP on the truck's own data; here the
controller does so online, on top of the fleet's GP as the prior mean.

Measured residual. From the observed roll rate p_k of three consecutive balanced cycles,
the roll acceleration at the middle one by a central difference (zero phase: it is paired
with the state of that same cycle, as the offline targets are), minus what the controller's
model says there:

    y_k-1 = (p_k - p_k-2) / (2 dt) - [ f_roll(roll) + g_roll(roll, v) r(steer) ] - mu_fleet(q')

with the nominal roll model (``control.nominal``), r(steer) the kinematic yaw rate of the
measured steer (eq 3: the yaw rate the law's steer conversion assumes) and mu_fleet the
base model's trust-weighted roll mean at the query q the controller made that cycle, all
at cycle k-1, but with the measured steer rate (s_k - s_k-2) / (2 dt) in q': the fleet GP
knows the roll response to a steer *rate* (the yaw acceleration the nominal model drops,
~2.5 rad/s^2 per rad/s on the twin) that the controller's quasi-steady queries leave out,
and a truck turning in would otherwise teach the online GP that response as an offset.
In balance on the twin y has a sd of 0.1-0.4 rad/s^2.

Model. d(x) ~ GP(0, k) on x = (roll [rad], steer [rad], speed [m/s]) of the query,

    k(x, x') = s_b^2 + s_l^2 exp(-1/2 sum_i ((x_i - x'_i) / l_i)^2),

a per-truck offset (s_b) plus a local correction (s_l, l); observations y = d(x) + n,
n ~ N(0, s_n^2). Posterior mean on the last ``online_samples`` accepted samples
(one every ``online_every`` cycles), m(x) = k(x, X) alpha, alpha = (K + s_n^2 I)^-1 y,
refitted (one Cholesky of at most 100 x 100) each time a sample is added. The posterior is
a state value (``OnlinePosterior``) the controller carries from cycle to cycle like every
layer's, so a cycle stays a function of (state, observation, reference). A sample whose
innovation |y - m(x)| exceeds ``online_gate`` times its predictive sd (var(x) + s_n^2)^1/2
is dropped (a training-wheel touch or a bump is no part of the truck's model), as is one
outside the roll band (the caller's: the training wheel lies past its upper edge). Nothing
is learnt in the first ``online_settle_s`` after the truck comes onto two wheels or back
into the band: the handover's and the training wheel's transients (residuals of +-4 rad/s^2
for ~0.2 s on the twin, against a sd of 0.1-0.4 in balance) are contact dynamics, not the
balanced truck's.

What it changes. The correction is added to the base model's roll mean wherever the
controller asks (the state, the plan's states, the BEM and the roll law), and its roll
slope to d mean / d roll. The variance stays the base's: the fleet GP was fitted on
randomised trucks, so its noise and variance already cover a truck's spread about the
fleet, and the margins keep that cover (conservative: the online part only ever narrows the
truck's error, never the margin).

This is not an integral of the tracking error: it regresses the measured *acceleration*
residual on the state, so it learns the model and leaves the tracking to the law; a target
that moves leaves no trace in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import cho_solve, cholesky, solve_triangular

from control.config import LearningConfig
from control.nominal import roll_drift, roll_gain, yaw_rate_from_steer
from control.params import TruckParams
from control.residual import ResidualModel, ResidualPrediction, ResidualQuery


@dataclass(frozen=True)
class OnlineSample:
    """What one balanced cycle leaves for the learner: the controller's residual query at the
    state (one row: its roll, steer and speed are the online GP's features), the roll rate
    observed then [rad/s], the nominal roll acceleration at the measured steer [rad/s^2], and
    the measured steer [rad]."""

    query: ResidualQuery
    roll_rate: float
    nominal_roll_dd: float
    measured_steer: float


def online_sample(p: TruckParams, obs_roll: float, obs_roll_rate: float, obs_speed: float,
                  measured_steer: float, query: ResidualQuery, min_speed: float) -> OnlineSample:  # fmt: skip
    """One cycle's sample: the nominal roll acceleration at the measured steer (eq 3's yaw
    rate, speed floored at ``min_speed`` as the law floors it) beside the state's query."""
    v = max(obs_speed, min_speed)
    r = yaw_rate_from_steer(p, v, measured_steer, obs_roll)
    nominal = roll_drift(p, obs_roll) + roll_gain(p, obs_roll, v) * r
    return OnlineSample(query.rows(slice(0, 1)), obs_roll_rate, nominal, measured_steer)


@dataclass(frozen=True)
class OnlinePosterior:
    """The online GP's posterior, a state value (``control.controller.ControllerState``):
    the held samples' scaled features ``x`` (n, 3) and residuals ``y`` (n,), oldest first,
    ``k`` = K + s_n^2 I (n, n), its lower Cholesky factor and alpha = k^-1 y (n,); the last (at most three) cycles' samples; and the cycles since the truck last
    came onto two wheels inside the band. Arrays are never written in place: every update
    makes new ones."""

    x: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    y: np.ndarray = field(default_factory=lambda: np.empty(0))
    k: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    chol: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    alpha: np.ndarray = field(default_factory=lambda: np.empty(0))
    recent: tuple[OnlineSample, ...] = ()
    cycle: int = 0

    @property
    def samples(self) -> int:
        """How many samples the posterior holds."""
        return int(self.y.shape[0])


class OnlineRollResidual:
    """``control.residual.ResidualModel``: the base model with the learnt per-truck roll
    correction added (module docstring), at the posterior last given to ``use``.
    ``update`` is the learning step, a pure function of (posterior, sample)."""

    def __init__(self, base: ResidualModel, cfg: LearningConfig, dt: float) -> None:
        self.base = base
        self.name = f"{base.name}+online"
        self.cfg = cfg
        self.dt = dt
        self._scale = 1.0 / np.array([cfg.online_roll_scale, cfg.online_steer_scale, cfg.online_speed_scale])
        self._prior_var = cfg.online_bias_sd**2 + cfg.online_local_sd**2  # k(x, x)
        self.posterior = OnlinePosterior()

    def use(self, posterior: OnlinePosterior) -> None:
        """Answer queries from ``posterior`` (the controller sets this cycle's first)."""
        self.posterior = posterior

    def _features(self, query: ResidualQuery) -> np.ndarray:
        """The scaled features (roll, steer, speed) / length scales of each query (n, 3)."""
        return np.stack([query.roll, query.steer, query.speed], axis=1) * self._scale

    # ------------------------------------------------------------------ learning
    def update(self, post: OnlinePosterior, sample: OnlineSample | None) -> OnlinePosterior:
        """The posterior after this cycle's sample, or None off two wheels or outside the
        band (which breaks the difference and restarts the settling time). Every
        ``online_every`` cycles, once the truck has been balancing for ``online_settle_s``,
        the middle of the last three samples becomes a datum.

        Cost: one kernel row against the held samples (the new datum's, for both the gate
        and the kernel matrix, whose other entries are kept from the last update), one
        Cholesky of at most ``online_samples`` squared and its solves."""
        if sample is None:
            return replace(post, recent=(), cycle=0)
        recent = (*post.recent, sample)[-3:]
        cycle = post.cycle + 1
        post = replace(post, recent=recent, cycle=cycle)
        settled = cycle * self.dt >= self.cfg.online_settle_s
        if not settled or len(recent) < 3 or cycle % self.cfg.online_every:
            return post
        first, mid, last = recent
        roll_dd = (last.roll_rate - first.roll_rate) / (2.0 * self.dt)
        steer_rate = (last.measured_steer - first.measured_steer) / (2.0 * self.dt)
        base_mu = float(self.base.predict_roll(replace(mid.query, steer_rate=np.array([steer_rate])))[0][0])
        y = roll_dd - mid.nominal_roll_dd - base_mu
        x = self._features(mid.query)[0]
        kx = self._kernel(x[None, :], post.x)[0]  # (n,)
        # the gate: the innovation against the predictive sd (the prior's before any datum)
        mean, var = 0.0, self._prior_var
        if post.samples:
            v = solve_triangular(post.chol, kx, lower=True, check_finite=False)
            mean, var = float(kx @ post.alpha), max(self._prior_var - float(v @ v), 0.0)
        noise = self.cfg.online_noise_sd**2
        if abs(y - mean) > self.cfg.online_gate * math.sqrt(var + noise):
            return post
        drop = max(post.samples - (self.cfg.online_samples - 1), 0)  # the oldest, over the window
        n = post.samples - drop
        k = np.empty((n + 1, n + 1))
        k[:n, :n] = post.k[drop:, drop:]
        k[n, :n] = k[:n, n] = kx[drop:]
        k[n, n] = self._prior_var + noise
        xs = np.vstack([post.x[drop:], x[None, :]])
        ys = np.append(post.y[drop:], y)
        chol = cholesky(k, lower=True, check_finite=False)
        alpha = cho_solve((chol, True), ys, check_finite=False)
        return replace(post, x=xs, y=ys, k=k, chol=chol, alpha=alpha)

    def _kernel(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """k(a, b) for scaled features a (n, 3), b (m, 3): (n, m)."""
        c = self.cfg
        d2 = np.sum((a[:, None, :] - b[None, :, :]) ** 2, axis=2)
        return c.online_bias_sd**2 + c.online_local_sd**2 * np.exp(-0.5 * d2)

    def correction(self, query: ResidualQuery) -> tuple[np.ndarray, np.ndarray]:
        """The learnt roll correction m(x) [rad/s^2] (n,) and d m / d roll [1/s^2] (n,) at
        the posterior in use: m = s_b^2 sum(alpha) + local(x, X) alpha."""
        post = self.posterior
        x = self._features(query)
        if post.samples == 0:
            z = np.zeros(len(x))
            return z, z.copy()
        diff = x[:, None, :] - post.x[None, :, :]
        local = self.cfg.online_local_sd**2 * np.exp(-0.5 * np.sum(diff * diff, axis=2))
        mean = self.cfg.online_bias_sd**2 * float(post.alpha.sum()) + local @ post.alpha
        # d/d roll of the local part: -(x_roll - X_roll) / l_roll per pair, in scaled units
        slope = (-diff[:, :, 0] * self._scale[0] * local) @ post.alpha
        return mean, slope

    # ------------------------------------------------------------------ ResidualModel
    def predict(
        self, query: ResidualQuery, *, variance: bool = True, roll_gradient: bool = True
    ) -> ResidualPrediction:
        pred = self.base.predict(query, variance=variance, roll_gradient=roll_gradient)
        mean, slope = self.correction(query)
        m, d = pred.mean.copy(), pred.dmean_droll.copy()
        m[:, 2] += mean
        if roll_gradient:
            d[:, 2] += slope
        return ResidualPrediction(m, pred.variance, d)

    def predict_roll(self, query: ResidualQuery) -> tuple[np.ndarray, np.ndarray]:
        mean, droll = self.base.predict_roll(query)
        c_mean, c_slope = self.correction(query)
        return mean + c_mean, droll + c_slope

    def predict_along(self, query: ResidualQuery) -> ResidualPrediction:
        pred = self.base.predict_along(query)
        m = pred.mean.copy()
        m[:, 2] += self.correction(query)[0]
        return ResidualPrediction(m, pred.variance, pred.dmean_droll)
