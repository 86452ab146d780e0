"""Path following: the curvature and speed that bring the truck onto a planned path.

With the lateral offset e (> 0: left of the path) and heading error psi_e (truck minus
path), the kinematics near the path are  e_dot = v sin(psi_e),  psi_e_dot = v (kappa -
kappa_path). The law

    kappa = kappa_path(s + v T_p) - (omega^2 / v^2) e - (2 zeta omega / v) sin(psi_e)

gives  e_dd + 2 zeta omega e_dot + omega^2 e = 0  for small errors: a lateral error that
decays at ``follow_bandwidth`` omega [1/s] whatever the speed. The path's curvature and
speed are read ``follow_preview_s`` T_p ahead: the truck's turn follows a commanded curvature
about that late (the roll law follows a ramp of its target kd / kp = 0.34 s late, the MPC's
plan-rate limit and the lean's non-minimum-phase start add to it), so it leans into a turn
when the path does. The result is clipped to the turn set at the truck's speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control.config import PlannerConfig
from control.paths import PathPoint, PlannedPath
from control.turns import TurnSet


@dataclass(frozen=True)
class FollowCommand:
    """Curvature [1/m] and speed [m/s] to command, and where the truck is on the path."""

    kappa: float
    speed: float
    point: PathPoint


def follow_path(
    path: PlannedPath,
    x: float,
    y: float,
    yaw: float,
    speed: float,
    turns: TurnSet,
    cfg: PlannerConfig,
    preview_s: float,
    hint: int = 0,
    window: int = 40,
) -> FollowCommand:
    """The path-following law of the module docstring at the pose (x, y, yaw) [m, rad] and
    ``speed`` [m/s], reading the path ``preview_s`` [s] ahead; ``hint`` is the sample index of
    the last projection (progress is searched from there)."""
    point = path.locate(x, y, yaw, hint, window)
    kappa_path, v_path = path.ahead(point, preview_s)
    v = max(speed, 1e-3)
    w = cfg.follow_bandwidth
    kappa = (
        kappa_path
        - (w * w / (v * v)) * point.offset
        - (2.0 * cfg.follow_damping * w / v) * math.sin(point.yaw_error)
    )
    return FollowCommand(turns.clip_kappa(speed, kappa), v_path, point)
