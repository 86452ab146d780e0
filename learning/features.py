"""GP input features as named column lists (DESIGN 2 item 5).

A :class:`FeatureSet` is a name plus an ordered tuple of raw columns (see
``learning.samples.RAW_COLUMNS``); the feature vector is those raw values, unscaled
(the GP standardises them itself). Built-in sets:

``causal`` (default, d = 7)
    xi = [x_dot, y_dot, roll, roll_rate, steer, speed, steer_rate].
    Only state and input: every entry is known inside an MPC prediction. ``steer_rate`` is
    the rate of the **applied** steer angle, d steer / dt [rad/s] (the plant's servo output,
    not the command). Inside the MPC it is computed from the planned steering sequence,
    ``(steer_k - steer_{k-1}) / dt`` with ``steer_k`` from the planned yaw rate by the inverse
    of eq 3 and ``steer_{-1}`` the currently applied steer. It is what lets the GP learn the
    yaw-acceleration roll term the paper drops (DESIGN 2b).
``causal_no_rate`` (d = 6)
    The causal set without ``steer_rate`` (ablation: cannot represent the yaw_dd term).
``paper`` (d = 9)
    The paper's xi = [x_dot, y_dot, x_dd, y_dd, roll, roll_rate, roll_dd, steer, v].
    **Leaks the target**: it contains the measured accelerations whose residual is being
    learned, so the GP can fit the training data almost trivially, and those
    accelerations are unknown inside the MPC prediction. Kept only to reproduce the paper.

``causal_body`` (d = 5)
    xi = [roll, roll_rate, steer, speed, steer_rate]: the causal set without the world-frame
    velocities, so nothing the GP learns depends on the heading (the floor is the same in
    every direction: with x_dot, y_dot as features the shipped twin GP's roll mean moved by
    ~1 rad/s^2 with the heading alone at a fixed roll, steer and speed, and a truck turning
    at a held roll saw it as a drifting disturbance). Its planar targets are in the
    velocity's frame (``planar_frame = "velocity"``): [a_t, a_n] = R(-theta) [x_dd, y_dd],
    theta = atan2(y_dot, x_dot), the along-track and leftward-normal residuals, which are
    heading-free too; ``FeatureSet.planar_to_world`` turns predictions back
    (``velocity_direction`` gives the rotation both take).

Derivatives with respect to roll. The MPC and the BEM need d mu / d roll. The feature
Jacobian :meth:`FeatureSet.roll_jacobian` is the *partial* derivative with every other
column held fixed: x_dot, y_dot (and speed, steer, steer_rate, and in the paper set the
accelerations) are taken as given inputs, not as functions of roll. For both built-in sets
this is the unit vector e_roll. A caller whose steer depends on roll (steer from a planned
u_yaw through eq 3) adds ``grad[:, steer] * d steer / d roll`` itself.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from learning.samples import RAW_COLUMNS, RAW_UNITS, Samples


def _names(columns: object) -> frozenset[str]:
    """The column names ``columns`` holds: a Samples every raw column, a mapping its keys,
    another object its attributes."""
    if isinstance(columns, Samples):
        return frozenset(RAW_COLUMNS)
    if isinstance(columns, Mapping):
        return frozenset(columns)
    return frozenset(dir(columns))


PlanarFrame = Literal["world", "velocity"]


@dataclass(frozen=True)
class FeatureSet:
    """An ordered list of raw columns used as GP input. ``dim`` = len(columns).
    ``planar_frame``: the frame of the planar targets (x_dd, y_dd) a GP on this set learns,
    ``"world"`` or ``"velocity"`` (module docstring); the roll target has no frame."""

    name: str
    columns: tuple[str, ...]
    description: str = ""
    leaks_target: bool = False
    planar_frame: PlanarFrame = "world"

    def __post_init__(self) -> None:
        unknown = [c for c in self.columns if c not in RAW_COLUMNS]
        if unknown:
            raise ValueError(f"FeatureSet {self.name!r}: unknown columns {unknown}")
        if len(set(self.columns)) != len(self.columns):
            raise ValueError(f"FeatureSet {self.name!r}: duplicate columns {self.columns}")
        if not self.columns:
            raise ValueError(f"FeatureSet {self.name!r}: no columns")

    @property
    def dim(self) -> int:
        return len(self.columns)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(RAW_UNITS[c] for c in self.columns)

    def index(self, column: str) -> int:
        """Position of ``column`` in the feature vector (``ValueError`` if absent)."""
        try:
            return self.columns.index(column)
        except ValueError:
            raise ValueError(f"feature set {self.name!r} has no column {column!r}") from None

    def build(self, samples: Samples) -> np.ndarray:
        """Feature matrix, shape ``(N, dim)``, float64: :meth:`build_from_columns` of the
        samples' columns (data sets are built with it)."""
        return self.build_from_columns(samples)

    def build_from_columns(self, columns: Mapping[str, ArrayLike] | Samples | object) -> np.ndarray:
        """Feature matrix ``(N, dim)`` float64 from this set's columns, each ``(N,)`` or a
        scalar (broadcast), taken by name from ``columns``: a mapping, a :class:`Samples`, or
        any object holding them as attributes (a ``control.residual.ResidualQuery``, a
        ``TruckState``). Extra names are ignored; one query point gives ``(1, dim)``.

        The one feature function: training data (``build``, ``make_dataset``) and the
        controller's queries both go through it, so a query made from the same observed
        state and steer rate as a training row gives that row's features bit for bit."""
        try:
            if isinstance(columns, Mapping | Samples):
                vals = [np.asarray(columns[c], dtype=np.float64) for c in self.columns]
            else:
                vals = [np.asarray(getattr(columns, c), dtype=np.float64) for c in self.columns]
        except (KeyError, AttributeError):
            have = _names(columns)
            missing = [c for c in self.columns if c not in have]
            raise KeyError(f"feature set {self.name!r} needs columns {missing}") from None
        n = vals[0].shape
        if len(n) != 1 or any(v.shape != n for v in vals):  # scalars or mixed: broadcast
            vals = [np.atleast_1d(v) for v in np.broadcast_arrays(*vals)]
        # column by column into one (N, dim) block: np.stack's own checks cost more than
        # the copy for a query of a few points
        out = np.empty((vals[0].shape[0], len(vals)))
        for j, v in enumerate(vals):
            out[:, j] = v
        return out

    def vector(self, **values: float) -> np.ndarray:
        """One feature vector, shape ``(dim,)``, from keyword values (e.g. inside the MPC)."""
        try:
            return np.array([values[c] for c in self.columns], dtype=np.float64)
        except KeyError as exc:
            raise KeyError(f"feature set {self.name!r} needs column {exc.args[0]!r}") from None

    def planar_from_world(self, direction: tuple[np.ndarray, np.ndarray], values: np.ndarray) -> np.ndarray:
        """``values`` (N, 3) = [x_dd, y_dd, roll_dd] with the planar pair in this set's frame
        (a copy; the same array for the world frame): R(-theta) [x_dd, y_dd], ``direction`` =
        (cos theta, sin theta) of the velocity (``velocity_direction``), each (N,)."""
        if self.planar_frame == "world":
            return values
        c, s = direction
        out = np.array(values, dtype=np.float64)
        out[:, 0] = c * values[:, 0] + s * values[:, 1]
        out[:, 1] = c * values[:, 1] - s * values[:, 0]
        return out

    def planar_to_world(
        self, direction: tuple[np.ndarray, np.ndarray], mean: np.ndarray, variance: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """A prediction in this set's frame back to the world's, ``direction`` as in
        :meth:`planar_from_world`: the mean (N, 3) (and any other (N, 3) linear in it, e.g.
        d mean / d roll) rotated by R(theta), and the variance (N, 3) of independent outputs,
        var_x = c^2 var_t + s^2 var_n, var_y = s^2 var_t + c^2 var_n (their sum, the planar
        total, is the frame's). Copies, or the arrays themselves for the world frame."""
        if self.planar_frame == "world":
            return mean, variance
        c, s = direction
        m = np.array(mean, dtype=np.float64)
        m[:, 0] = c * mean[:, 0] - s * mean[:, 1]
        m[:, 1] = s * mean[:, 0] + c * mean[:, 1]
        if variance is None:
            return m, None
        v = np.array(variance, dtype=np.float64)
        c2, s2 = c * c, s * s
        v[:, 0] = c2 * variance[:, 0] + s2 * variance[:, 1]
        v[:, 1] = s2 * variance[:, 0] + c2 * variance[:, 1]
        return m, v

    def roll_jacobian(self) -> np.ndarray:
        """d xi / d roll, shape ``(dim,)``: the unit vector at ``roll`` (others held fixed)."""
        e = np.zeros(self.dim)
        if "roll" in self.columns:
            e[self.index("roll")] = 1.0
        return e


CAUSAL = FeatureSet(
    name="causal",
    columns=("x_dot", "y_dot", "roll", "roll_rate", "steer", "speed", "steer_rate"),
    description="state and applied input incl. applied steer rate; computable inside the MPC",
)
CAUSAL_NO_RATE = FeatureSet(
    name="causal_no_rate",
    columns=("x_dot", "y_dot", "roll", "roll_rate", "steer", "speed"),
    description="causal set without steer_rate (cannot represent the yaw_dd roll term)",
)
CAUSAL_BODY = FeatureSet(
    name="causal_body",
    columns=("roll", "roll_rate", "steer", "speed", "steer_rate"),
    description="causal set without the world-frame velocities, planar targets in the velocity's frame: heading-free",
    planar_frame="velocity",
)
PAPER = FeatureSet(
    name="paper",
    columns=("x_dot", "y_dot", "x_dd", "y_dd", "roll", "roll_rate", "roll_dd", "steer", "speed"),
    description="the paper's 9-D xi; contains the measured accelerations (leaks the target)",
    leaks_target=True,
)

FEATURE_SETS: dict[str, FeatureSet] = {
    fs.name: fs for fs in (CAUSAL, CAUSAL_NO_RATE, CAUSAL_BODY, PAPER)
}
DEFAULT_FEATURE_SET = CAUSAL


def velocity_direction(x_dot: ArrayLike, y_dot: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(cos theta, sin theta) of the velocity (x_dot, y_dot) [m/s], each (N,); (1, 0) at
    rest. Computed once per query and shared by every rotation of it (the controller's loop
    asks for one each cycle)."""
    vx = np.atleast_1d(np.asarray(x_dot, dtype=np.float64))
    vy = np.atleast_1d(np.asarray(y_dot, dtype=np.float64))
    v = np.hypot(vx, vy)
    moving = v > 1e-9
    safe = np.where(moving, v, 1.0)
    return np.where(moving, vx / safe, 1.0), np.where(moving, vy / safe, 0.0)


def get_feature_set(name: str) -> FeatureSet:
    """Built-in feature set by name (``ValueError`` naming the known ones otherwise)."""
    try:
        return FEATURE_SETS[name]
    except KeyError:
        raise ValueError(
            f"unknown feature set {name!r}; known: {', '.join(FEATURE_SETS)}"
        ) from None


def build_features(feature_set: FeatureSet | str, samples: Samples) -> np.ndarray:
    """Feature matrix ``(N, d)`` of ``samples`` for ``feature_set`` (object or name)."""
    fs = get_feature_set(feature_set) if isinstance(feature_set, str) else feature_set
    return fs.build(samples)
