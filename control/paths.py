"""A planned motion as dense samples, and where the truck is on it.

A ``PlannedPath`` holds samples every ``dt`` [s] of planned time: position (x, y) [m] of C2,
heading yaw [rad], curvature kappa [1/m] and speed v [m/s]. Past its last sample it goes on
straight along its last heading (``extension``; a line reference replaces that by the line
itself). The follower projects the truck onto it every cycle, so the hot paths work on
plain Python floats (a numpy call costs ~1 us, a float operation ~50 ns, and a projection
looks at a dozen samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def wrap_angle(a: float) -> float:
    """a wrapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class PathPoint:
    """The truck's place on a path: sample index ``index`` + fraction ``frac`` of the way to the
    next one, the signed lateral offset ``offset`` [m] (> 0: the truck is left of the path),
    the heading error ``yaw_error`` [rad] (truck minus path, wrapped) and the path's own
    heading, curvature and speed there."""

    index: int
    frac: float
    offset: float
    yaw_error: float
    yaw: float
    kappa: float
    speed: float


@dataclass(frozen=True)
class PlannedPath:
    """Dense samples (n >= 2) of a plan, made at time ``t0`` [s]; ``cost`` [s] is the
    planner's (time plus penalties), ``reached`` whether it ends at its target, ``kind`` what
    made it ("plan", "straight", "line")."""

    t0: float
    dt: float
    x: tuple[float, ...]
    y: tuple[float, ...]
    yaw: tuple[float, ...]
    kappa: tuple[float, ...]
    v: tuple[float, ...]
    cost: float = 0.0
    reached: bool = False
    kind: str = "plan"
    expansions: int = 0
    plan_ms: float = 0.0
    # the arrays, for drawing and tests
    arrays: dict[str, np.ndarray] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        n = len(self.x)
        if n < 2 or not (len(self.y) == len(self.yaw) == len(self.kappa) == len(self.v) == n):
            raise ValueError("a planned path needs n >= 2 samples of every field")

    @staticmethod
    def from_arrays(
        t0: float, dt: float, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, kappa: np.ndarray,
        v: np.ndarray, **kw: object
    ) -> PlannedPath:  # fmt: skip
        arrays = {"x": x, "y": y, "yaw": yaw, "kappa": kappa, "v": v}
        lists = {k: tuple(float(e) for e in a) for k, a in arrays.items()}
        return PlannedPath(t0=t0, dt=dt, arrays=arrays, **lists, **kw)  # type: ignore[arg-type]

    @staticmethod
    def straight(t0: float, x: float, y: float, yaw: float, speed: float, length: float) -> PlannedPath:
        """A straight path of ``length`` [m] from (x, y) along ``yaw`` at ``speed``."""
        n = max(2, int(length / max(speed * 0.1, 0.05)) + 1)
        s = np.linspace(0.0, length, n)
        c, sn = math.cos(yaw), math.sin(yaw)
        z = np.zeros(n)
        return PlannedPath.from_arrays(
            t0, length / max(speed, 1e-3) / (n - 1), x + s * c, y + s * sn, z + yaw, z, z + speed,
            kind="straight",
        )  # fmt: skip

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def duration(self) -> float:
        return self.dt * (self.n - 1)

    def end_pose(self) -> tuple[float, float, float]:
        return self.x[-1], self.y[-1], self.yaw[-1]

    def locate(self, px: float, py: float, yaw: float, hint: int = 0, window: int = 40) -> PathPoint:
        """Project (px, py) onto the segments [hint - 2, hint + window] and describe the
        nearest point (``PathPoint``). Past the end the path goes on straight."""
        xs, ys = self.x, self.y
        n = len(xs)
        lo, hi = max(0, hint - 2), min(n - 1, hint + window)
        best, best_i, best_f = math.inf, lo, 0.0
        for i in range(lo, max(hi, lo + 1)):
            if i + 1 >= n:
                break
            ax, ay = xs[i], ys[i]
            dx, dy = xs[i + 1] - ax, ys[i + 1] - ay
            seg2 = dx * dx + dy * dy
            f = ((px - ax) * dx + (py - ay) * dy) / seg2 if seg2 > 1e-12 else 0.0
            f = min(max(f, 0.0), 1.0)
            ex, ey = px - (ax + f * dx), py - (ay + f * dy)
            d = ex * ex + ey * ey
            if d < best:
                best, best_i, best_f = d, i, f
        i, f = best_i, best_f
        if i == n - 2 and f >= 1.0:  # past the end: on the straight extension
            ex_yaw = self.yaw[-1]
            c, s = math.cos(ex_yaw), math.sin(ex_yaw)
            rx, ry = px - xs[-1], py - ys[-1]
            along = rx * c + ry * s
            if along > 0:
                off = -rx * s + ry * c
                return PathPoint(n - 1, along, off, wrap_angle(yaw - ex_yaw), ex_yaw, 0.0, self.v[-1])
        pyaw = self.yaw[i] + f * wrap_angle(self.yaw[i + 1] - self.yaw[i])
        c, s = math.cos(pyaw), math.sin(pyaw)
        qx, qy = xs[i] + f * (xs[i + 1] - xs[i]), ys[i] + f * (ys[i + 1] - ys[i])
        off = -(px - qx) * s + (py - qy) * c
        kappa = self.kappa[i] + f * (self.kappa[i + 1] - self.kappa[i])
        v = self.v[i] + f * (self.v[i + 1] - self.v[i])
        return PathPoint(i, f, off, wrap_angle(yaw - pyaw), pyaw, kappa, v)

    def ahead(self, point: PathPoint, seconds: float) -> tuple[float, float]:
        """(kappa, v) of the path ``seconds`` [s] of planned time after ``point`` (0 curvature
        and the last speed past the end)."""
        pos = point.index + point.frac + seconds / self.dt
        if pos >= self.n - 1:
            return 0.0, self.v[-1]
        i = int(pos)
        f = pos - i
        return (
            self.kappa[i] + f * (self.kappa[i + 1] - self.kappa[i]),
            self.v[i] + f * (self.v[i + 1] - self.v[i]),
        )

    def remaining_time(self, point: PathPoint) -> float:
        """Planned time [s] from ``point`` to the end."""
        return max(0.0, self.duration - (point.index + point.frac) * self.dt)
