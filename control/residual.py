"""What the controller needs from a learned residual model, without knowing GPs.

A ``ResidualModel`` predicts the residual accelerations f_mu = [x_dd, y_dd, roll_dd]
(measured minus nominal, [m/s^2, m/s^2, rad/s^2]) for a batch of queries given as the
physical quantities the features are built from; ``learning.controller_adapter`` turns a
trained GP into one. ``ZeroResidual`` is the no-GP case.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class ResidualQuery:
    """n query points; every field has shape (n,). SI units, radians."""

    x_dot: np.ndarray
    y_dot: np.ndarray
    roll: np.ndarray
    roll_rate: np.ndarray
    steer: np.ndarray
    speed: np.ndarray
    steer_rate: np.ndarray

    @staticmethod
    def single(
        x_dot: float,
        y_dot: float,
        roll: float,
        roll_rate: float,
        steer: float,
        speed: float,
        steer_rate: float,
    ) -> ResidualQuery:
        a = np.array
        return ResidualQuery(
            a([x_dot]),
            a([y_dot]),
            a([roll]),
            a([roll_rate]),
            a([steer]),
            a([speed]),
            a([steer_rate]),
        )

    def __len__(self) -> int:
        return int(self.roll.shape[0])

    def rows(self, sl: slice) -> ResidualQuery:
        """The queries ``sl`` selects."""
        return ResidualQuery(**{f.name: getattr(self, f.name)[sl] for f in fields(self)})


@dataclass(frozen=True)
class ResidualPrediction:
    """mean, variance (latent, no noise) and d mean / d roll, each shape (n, 3); the last
    two are zeros when the caller did not ask for them."""

    mean: np.ndarray
    variance: np.ndarray
    dmean_droll: np.ndarray


class ResidualModel(Protocol):
    name: str

    def predict(
        self, query: ResidualQuery, *, variance: bool = True, roll_gradient: bool = True
    ) -> ResidualPrediction:
        """Mean (n, 3); variance (zeros unless ``variance``); d mean / d roll (zeros unless
        ``roll_gradient``). Skipping what is not needed keeps the 20 ms loop cheap."""
        ...

    def predict_roll(self, query: ResidualQuery) -> tuple[np.ndarray, np.ndarray]:
        """The roll residual alone [rad/s^2] (n,) and its derivative w.r.t. the roll
        [1/s^2] (n,), each query weighted by its own trust, as ``predict``'s column 2: what
        the BEM and the roll law need, at a third of the cost."""
        ...

    def predict_along(self, query: ResidualQuery) -> ResidualPrediction:
        """Along a predicted trajectory: query 0 is the state, the rest the states ahead of it.
        Mean (n, 3) at every query; the variance is the state's, in every row (the states
        ahead are as well or as badly known as the one they are predicted from, and only the
        state's enters the margins); d mean / d roll zeros."""
        ...


class ZeroResidual:
    """No learned correction: f_mu = 0 with zero variance."""

    name = "none"

    def predict(
        self, query: ResidualQuery, *, variance: bool = True, roll_gradient: bool = True
    ) -> ResidualPrediction:
        z = np.zeros((len(query), 3))
        return ResidualPrediction(z, z.copy(), z.copy())

    def predict_along(self, query: ResidualQuery) -> ResidualPrediction:
        return self.predict(query, variance=False, roll_gradient=False)

    def predict_roll(self, query: ResidualQuery) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(len(query)), np.zeros(len(query))
