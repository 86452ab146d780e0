"""Raw samples: the state, input and measured-acceleration columns everything else is built from.

A :class:`Samples` holds ``N`` time instants as one float matrix ``data`` of shape
``(N, len(RAW_COLUMNS))`` plus a boolean ``training_wheel`` flag of shape ``(N,)``. Keeping
the raw columns (not only a feature matrix) means a data set can be re-featurised for another
:class:`learning.features.FeatureSet` and re-targeted against another nominal model later.

Columns (SI units, radians; paper coordinates as in ``twin.interface.TruckState``):

===========  =========  ==========================================================================
name         unit       meaning
===========  =========  ==========================================================================
t            s          time of the sample
x, y         m          position of the rear contact point C2
yaw          rad        heading psi
roll         rad        roll from the balanced two-wheel pose (0 = CoM above C1C2)
roll_rate    rad/s      d roll / dt
speed        m/s        v along the heading
steer        rad        applied (measured) steer angle of the virtual front wheel
yaw_rate     rad/s      measured yaw rate (kept for diagnostics; the residuals use eq 3 instead)
x_dot, y_dot m/s        planar velocity of C2
steer_rate   rad/s      d steer / dt of the *applied* steer (see ``learning.features``)
speed_rate   m/s^2      d v / dt, the measured u_v
x_dd, y_dd   m/s^2      measured planar acceleration of C2
roll_dd      rad/s^2    measured roll acceleration
cmd_speed    m/s        commanded speed set-point (Command.speed)
cmd_steer    rad        commanded steer set-point (Command.steer)
===========  =========  ==========================================================================

This module does not import ``twin``: the scenario runner turns ``TruckState`` (from
``control.types``), ``Command`` and ``TrueAccelerations`` records into these arrays.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from control.types import TruckState

# the state columns are TruckState's (control.types, which learning/ may use)
RAW_COLUMNS: tuple[str, ...] = (
    *TruckState.field_names(),
    "steer_rate",
    "speed_rate",
    "x_dd",
    "y_dd",
    "roll_dd",
    "cmd_speed",
    "cmd_steer",
)

RAW_UNITS: dict[str, str] = {
    "t": "s",
    "x": "m",
    "y": "m",
    "yaw": "rad",
    "roll": "rad",
    "roll_rate": "rad/s",
    "speed": "m/s",
    "steer": "rad",
    "yaw_rate": "rad/s",
    "x_dot": "m/s",
    "y_dot": "m/s",
    "steer_rate": "rad/s",
    "speed_rate": "m/s^2",
    "x_dd": "m/s^2",
    "y_dd": "m/s^2",
    "roll_dd": "rad/s^2",
    "cmd_speed": "m/s",
    "cmd_steer": "rad",
}

# Columns a caller must supply; the others have documented defaults in ``Samples.from_columns``.
REQUIRED_COLUMNS: tuple[str, ...] = (
    "yaw",
    "roll",
    "roll_rate",
    "speed",
    "steer",
    "steer_rate",
    "speed_rate",
    "x_dd",
    "y_dd",
    "roll_dd",
)

_INDEX = {name: i for i, name in enumerate(RAW_COLUMNS)}
_STATE_FIELDS = (
    "t", "x", "y", "yaw", "roll", "roll_rate", "speed", "steer", "yaw_rate", "x_dot", "y_dot"
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class Samples:
    """``N`` raw samples: ``data`` float64 (N, len(RAW_COLUMNS)), ``training_wheel`` bool (N,).

    ``training_wheel[i]`` is True when the outrigger touched the ground at sample ``i``
    (the contact force is not in the nominal model; callers usually drop those samples
    before fitting, but the flag is kept so that choice stays visible).
    """

    data: np.ndarray
    training_wheel: np.ndarray

    def __post_init__(self) -> None:
        data = np.asarray(self.data, dtype=np.float64)
        tw = np.asarray(self.training_wheel)
        if data.ndim != 2 or data.shape[1] != len(RAW_COLUMNS):
            raise ValueError(
                f"Samples.data must have shape (N, {len(RAW_COLUMNS)}), got {data.shape}"
            )
        if tw.dtype != np.bool_ or tw.shape != (data.shape[0],):
            raise ValueError(
                f"Samples.training_wheel must be bool of shape ({data.shape[0]},), "
                f"got {tw.dtype} {tw.shape}"
            )
        if not np.all(np.isfinite(data)):
            bad = sorted({RAW_COLUMNS[j] for j in np.nonzero(~np.isfinite(data))[1]})
            raise ValueError(f"Samples contain NaN/inf in columns {bad}")
        data.setflags(write=False)
        tw = tw.copy()
        tw.setflags(write=False)
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "training_wheel", tw)

    def __len__(self) -> int:
        return int(self.data.shape[0])

    def __getitem__(self, name: str) -> np.ndarray:
        """Column ``name`` as a read-only ``(N,)`` view."""
        try:
            return self.data[:, _INDEX[name]]
        except KeyError:
            raise KeyError(
                f"unknown raw column {name!r}; known: {', '.join(RAW_COLUMNS)}"
            ) from None

    def select(self, mask_or_index: np.ndarray) -> Samples:
        """Subset of rows (boolean mask or integer index array)."""
        return Samples(self.data[mask_or_index], self.training_wheel[mask_or_index])

    def columns(self) -> dict[str, np.ndarray]:
        """All columns as a dict of ``(N,)`` arrays."""
        return {name: self.data[:, i] for i, name in enumerate(RAW_COLUMNS)}

    @staticmethod
    def concatenate(parts: list[Samples]) -> Samples:
        """Stack several sample sets row-wise."""
        if not parts:
            raise ValueError("Samples.concatenate needs at least one part")
        return Samples(
            np.concatenate([p.data for p in parts], axis=0),
            np.concatenate([p.training_wheel for p in parts], axis=0),
        )

    @staticmethod
    def from_columns(
        columns: Mapping[str, np.ndarray | float], training_wheel: np.ndarray | None = None
    ) -> Samples:
        """Build from named ``(N,)`` arrays (scalars broadcast).

        Required: ``REQUIRED_COLUMNS``. Defaults for the others: ``t`` = 0, ``x`` = ``y`` = 0,
        ``x_dot`` = v cos(yaw), ``y_dot`` = v sin(yaw) (eq 1), ``yaw_rate`` = 0 (diagnostic
        only), ``cmd_speed`` = ``speed``, ``cmd_steer`` = ``steer``; ``training_wheel`` = False.
        Unknown names raise ``ValueError`` (a typo must not silently become a default).
        """
        unknown = sorted(set(columns) - set(RAW_COLUMNS))
        if unknown:
            raise ValueError(f"unknown raw columns {unknown}; known: {', '.join(RAW_COLUMNS)}")
        missing = [c for c in REQUIRED_COLUMNS if c not in columns]
        if missing:
            raise ValueError(f"missing required raw columns {missing}")
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in columns.items()}
        n = max((a.shape[0] for a in arrays.values() if a.ndim == 1), default=1)
        for k, a in arrays.items():
            if a.ndim > 1 or (a.ndim == 1 and a.shape[0] != n):
                raise ValueError(f"raw column {k!r} has shape {a.shape}, expected ({n},)")
        full = {k: np.broadcast_to(a, (n,)) for k, a in arrays.items()}
        speed, yaw = full["speed"], full["yaw"]
        defaults = {
            "t": np.zeros(n),
            "x": np.zeros(n),
            "y": np.zeros(n),
            "x_dot": speed * np.cos(yaw),
            "y_dot": speed * np.sin(yaw),
            "yaw_rate": np.zeros(n),
            "cmd_speed": speed,
            "cmd_steer": full["steer"],
        }
        data = np.column_stack([full[c] if c in full else defaults[c] for c in RAW_COLUMNS])
        tw = np.zeros(n, dtype=bool) if training_wheel is None else np.asarray(training_wheel)
        return Samples(data, tw)


def samples_from_records(
    states: Sequence[Any],
    commands: Sequence[Any],
    accelerations: Sequence[Any],
    *,
    steer_rate: np.ndarray | None = None,
    speed_rate: np.ndarray | None = None,
    training_wheel: np.ndarray | None = None,
) -> Samples:
    """Samples from per-step records, duck-typed so this module needs no ``twin`` import.

    ``states[i]`` has the ``TruckState`` attributes (t, x, y, yaw, roll, roll_rate, speed,
    steer, yaw_rate, x_dot, y_dot), ``commands[i]`` the ``Command`` ones (speed, steer) and
    ``accelerations[i]`` the ``TrueAccelerations`` ones (x_dd, y_dd, roll_dd) over the step
    that ended at ``states[i]``. ``steer_rate`` / ``speed_rate`` (N,) default to backward
    differences of the recorded steer / speed, (q_i - q_{i-1}) / (t_i - t_{i-1}) with the
    first sample copying the second: causal, matching accelerations "over the last step",
    and what the MPC computes from its plan.
    """
    n = len(states)
    if not (len(commands) == len(accelerations) == n):
        raise ValueError(
            f"records differ in length: {n} states, {len(commands)} commands, "
            f"{len(accelerations)} accelerations"
        )
    if n == 0:
        raise ValueError("no records")
    col = {name: np.array([float(getattr(s, name)) for s in states]) for name in _STATE_FIELDS}

    def backward_rate(q: np.ndarray) -> np.ndarray:
        if n == 1:
            return np.zeros(1)
        dt = np.diff(col["t"])
        if np.any(dt <= 0):
            raise ValueError("state times must increase strictly to difference steer/speed")
        r = np.empty(n)
        r[1:] = np.diff(q) / dt
        r[0] = r[1]
        return r

    columns: dict[str, np.ndarray] = dict(col)
    columns["steer_rate"] = (
        backward_rate(col["steer"]) if steer_rate is None else np.asarray(steer_rate, float)
    )
    columns["speed_rate"] = (
        backward_rate(col["speed"]) if speed_rate is None else np.asarray(speed_rate, float)
    )
    for name in ("x_dd", "y_dd", "roll_dd"):
        columns[name] = np.array([float(getattr(a, name)) for a in accelerations])
    columns["cmd_speed"] = np.array([float(c.speed) for c in commands])
    columns["cmd_steer"] = np.array([float(c.steer) for c in commands])
    return Samples.from_columns(columns, training_wheel)
