"""The plain values that cross the controller's boundary (DESIGN section 3: ``control/`` holds
them; ``twin/`` and ``scenarios/`` import them from here, never the other way round).

Coordinates and units are the paper's (SI, radians):

* position (x, y) of the rear contact point C2 in the inertial frame [m],
* yaw psi [rad] (x axis = 0, counter-clockwise > 0), yaw rate [rad/s],
* roll measured from the balanced two-wheel pose [rad]: 0 = CoM above the contact line
  C1C2, -phi_G = four wheels on the ground, > 0 leans toward the training wheel /
  full rollover; a left turn (yaw rate > 0) is balanced at roll < 0,
* speed v along the heading [m/s] and planar velocity (x_dot, y_dot) [m/s],
* steer angle of the (virtual, bicycle) front wheel [rad], positive = left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class TruckState:
    """Observed state of the truck at time ``t`` [s] (paper coordinates, SI, radians)."""

    t: float
    x: float
    y: float
    yaw: float
    roll: float
    roll_rate: float
    speed: float
    steer: float
    yaw_rate: float
    x_dot: float
    y_dot: float

    def as_array(self) -> np.ndarray:
        """[t, x, y, yaw, roll, roll_rate, speed, steer, yaw_rate, x_dot, y_dot], shape (11,)."""
        return np.array([getattr(self, name) for name in self.field_names()], dtype=float)

    @staticmethod
    def field_names() -> tuple[str, ...]:
        return (
            "t",
            "x",
            "y",
            "yaw",
            "roll",
            "roll_rate",
            "speed",
            "steer",
            "yaw_rate",
            "x_dot",
            "y_dot",
        )


@dataclass(frozen=True)
class Command:
    """What the controller asks of the plant for one control period.

    ``speed`` [m/s] is the set-point of the drive's speed loop; ``steer`` [rad] the
    set-point of the steering servo (the plant applies its own rate limit, if any).
    """

    speed: float
    steer: float


@dataclass(frozen=True)
class Obstacle:
    """Circular obstacle (a cylinder in the twin). ``buffer`` is the paper's R_eps [m]."""

    x: float
    y: float
    radius: float
    buffer: float = 0.0


@dataclass(frozen=True)
class Ramp:
    """A wedge ramp under one side of the truck (twin only).

    ``x, y`` is the foot of the ramp [m], ``yaw`` its direction of travel [rad], ``length``
    along it [m], ``width`` across [m], ``height`` at its end [m]; ``lateral_offset`` moves
    it sideways from the path of C2 [m] (positive = left).
    """

    x: float
    y: float
    yaw: float
    length: float
    width: float
    height: float
    lateral_offset: float = 0.0

    def keep_out(self) -> Obstacle:
        """The disc round the ramp's footprint (centre, half its diagonal) as an obstacle:
        past the lift the ramp is in the way like any other (a truck on two wheels that
        meets it stops dead and rolls over)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        cx = self.x - s * self.lateral_offset + c * self.length / 2
        cy = self.y + c * self.lateral_offset + s * self.length / 2
        return Obstacle(cx, cy, math.hypot(self.length / 2, self.width / 2))


@dataclass(frozen=True)
class RollBand:
    """A closed roll interval [lo, hi] [rad], lo < hi (roll from the balanced pose)."""

    lo: float
    hi: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo < self.hi):
            raise ValueError(f"a roll band needs finite lo < hi, got [{self.lo}, {self.hi}]")

    def intersect(self, other: RollBand) -> RollBand:
        """The band allowed by both (ValueError if they do not overlap)."""
        return RollBand(max(self.lo, other.lo), min(self.hi, other.hi))

    def clip(self, roll: float) -> float:
        return min(max(roll, self.lo), self.hi)

    def degrees(self) -> tuple[float, float]:
        return (math.degrees(self.lo), math.degrees(self.hi))


@dataclass(frozen=True)
class Reference:
    """What the truck is to do in the plane.

    * ``goal``: reach the point ``goal`` [m] (within the scenario's tolerance);
    * ``line``: track r_d(t) = origin + velocity t [m] (the moving point is the target, so the
      along-track error is closed by the speed);
    * ``free``: no planar target: drive straight, balanced (obstacles still count).

    ``speed`` [m/s] is the cruise speed (for a line: |velocity|), ``tolerance`` [m] the goal's."""

    kind: Literal["goal", "line", "free"]
    speed: float
    goal: tuple[float, float] = (0.0, 0.0)
    origin: tuple[float, float] = (0.0, 0.0)
    velocity: tuple[float, float] = (0.0, 0.0)
    tolerance: float = 0.5  # [m] a goal counts as reached within this

    def point(self, t: float) -> np.ndarray:
        """The target point at time ``t`` [s]: the goal, the line's point, or NaN (free)."""
        if self.kind == "goal":
            return np.array(self.goal)
        if self.kind == "free":
            return np.array((math.nan, math.nan))
        return np.array(self.origin) + t * np.array(self.velocity)

    def line_direction(self) -> tuple[float, float]:
        """Unit vector along a line reference."""
        vx, vy = self.velocity
        n = max(math.hypot(vx, vy), 1e-12)
        return (vx / n, vy / n)
