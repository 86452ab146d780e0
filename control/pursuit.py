"""The paper's own nominal law: head for the goal, or for a point ahead on the line, at the
roll band's curvature, and let the barrier do the avoiding (guidance kind "paper", used by
the paper's scenarios so that Table II shows what the barrier does).

Plain floats: the law runs H times per 20 ms cycle. Geometry: position [m], heading yaw
[rad] (x axis = 0, counter-clockwise > 0), curvature [1/m] (> 0 left).
"""

from __future__ import annotations

import math

from control.paths import wrap_angle


def arc_to_target(px: float, py: float, yaw: float, tx: float, ty: float) -> tuple[float, float]:
    """(alpha, kappa) for the target (tx, ty) seen from (px, py) at heading ``yaw``: the
    bearing error alpha [rad] in [-pi, pi) and the curvature kappa = 2 sin(alpha) / L [1/m]
    of the arc tangent to the heading through it (L: the distance, at least 1e-6 m)."""
    dx, dy = tx - px, ty - py
    alpha = wrap_angle(math.atan2(dy, dx) - yaw)
    return alpha, 2.0 * math.sin(alpha) / max(math.hypot(dx, dy), 1e-6)


def pursuit_curvature(
    px: float, py: float, yaw: float, tx: float, ty: float,
    kappa_left: float, kappa_right: float, gain: float, fixed_target: bool = True,
) -> float:  # fmt: skip
    """Pure pursuit of (tx, ty): ``gain`` x the arc's curvature while the target is ahead,
    else the band's limit toward it (straight behind: LEFT, deliberately, the side with the
    larger roll margin of a truck on its right wheels), within [-kappa_right, kappa_left].
    A ``fixed_target`` (a goal) inside the tightest circle toward it cannot be reached by
    turning: the truck goes straight until it can (with bounded curvature, pursuit would
    otherwise circle it). A point ahead on a line moves on with the truck: that one is
    turned toward at the limit."""
    alpha, kappa = arc_to_target(px, py, yaw, tx, ty)
    left = alpha >= 0 or abs(abs(alpha) - math.pi) < 1e-3
    k_side = kappa_left if left else kappa_right
    if abs(alpha) <= 0.5 * math.pi:
        kappa *= gain
    else:
        kappa = k_side if left else -k_side
    if fixed_target and abs(kappa) >= k_side and _inside_circle(px, py, yaw, tx, ty, 1.0 / max(k_side, 1e-9), 1.0 if left else -1.0):
        return 0.0
    return min(max(kappa, -kappa_right), kappa_left)


def _inside_circle(px: float, py: float, yaw: float, tx: float, ty: float, radius: float, side: float) -> bool:
    """Whether (tx, ty) lies inside the turning circle of ``radius`` on ``side`` (+1 left)."""
    cx, cy = px - side * radius * math.sin(yaw), py + side * radius * math.cos(yaw)
    return math.hypot(tx - cx, ty - cy) < radius


def line_point_ahead(
    px: float, py: float, origin: tuple[float, float], direction: tuple[float, float], ahead: float
) -> tuple[float, float, float]:
    """The point ``ahead`` [m] past (px, py)'s projection on the line (origin, unit
    direction), and the projection's arc length [m] along it."""
    ox, oy = origin
    ux, uy = direction
    s = (px - ox) * ux + (py - oy) * uy
    return ox + (s + ahead) * ux, oy + (s + ahead) * uy, s

