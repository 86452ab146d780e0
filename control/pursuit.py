"""Planar goal approach with asymmetric turning limits: the shorter Dubins-like path.

Next to a training wheel the roll band is asymmetric (e.g. [-15, +4] deg), so a truck on its
right wheels turns left on a radius several times tighter than right (BEM: the turn radius
is v^2 / (g tan roll), roll > 0 for right turns). "Turn toward the goal" then often picks
the long way round: a 270 deg left loop on a 2.4 m radius beats a 90 deg right turn on a
9 m radius whose circle holds the goal. This module compares, for each side, the length of
the path "(straight until the goal leaves the turning circle,) turn at the limit, then
straight to the goal" and returns the side of the shorter one.

All functions are pure and work on plain floats: they run H times per 20 ms control cycle.
Geometry: position (px, py) [m], heading yaw [rad] (x axis = 0, counter-clockwise > 0),
turning radii [m], side +1 = left (counter-clockwise), -1 = right.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def _ccw_angle(a: float) -> float:
    """a wrapped into [0, 2 pi)."""
    return a % TWO_PI


def turn_then_straight_length(
    px: float, py: float, yaw: float, gx: float, gy: float, radius: float, side: float
) -> float:
    """Length [m] of the path: straight for s >= 0 (only as far as needed for the goal to
    leave the turning circle), an arc of ``radius`` turning to ``side`` until the heading
    points at the goal along the circle's tangent, then straight to the goal.

    With c the circle's centre (radius to the side of the heading), w = g - c, d = |w|:
    * d >= R: s = 0; the tangent from the circle to g has length sqrt(d^2 - R^2), and the
      tangent point sits at angle beta - side acos(R / d) about c (beta = angle of w).
    * d < R: moving straight by s shifts c along the heading h; |w - s h| = R gives
      s = w.h + sqrt((w.h)^2 - d^2 + R^2) > 0, after which the goal lies on the circle.
    """
    ch, sh = math.cos(yaw), math.sin(yaw)
    cx, cy = px - side * radius * sh, py + side * radius * ch
    wx, wy = gx - cx, gy - cy
    d2 = wx * wx + wy * wy
    r2 = radius * radius
    straight = 0.0
    if d2 < r2:
        wh = wx * ch + wy * sh
        straight = wh + math.sqrt(max(wh * wh - d2 + r2, 0.0))
        wx, wy = wx - straight * ch, wy - straight * sh
        d2 = r2
    d = math.sqrt(d2)
    beta = math.atan2(wy, wx)
    theta_t = beta - side * math.acos(min(radius / max(d, 1e-12), 1.0))
    # Heading on a left (ccw) circle at angle theta is theta + pi/2; on a right one theta - pi/2.
    heading_t = theta_t + side * 0.5 * math.pi
    turn = _ccw_angle(side * (heading_t - yaw))
    if turn > TWO_PI - 1e-9:
        turn = 0.0
    return straight + radius * turn + math.sqrt(max(d2 - r2, 0.0))


def goal_is_inside_turn(
    px: float, py: float, yaw: float, gx: float, gy: float, radius: float, side: float
) -> bool:
    """True when the goal lies inside the turning circle on ``side``: no turn that way
    reaches it before the truck has driven straight for a while."""
    cx = px - side * radius * math.sin(yaw)
    cy = py + side * radius * math.cos(yaw)
    return math.hypot(gx - cx, gy - cy) < radius


def turn_miss_distance(
    px: float, py: float, yaw: float, gx: float, gy: float, radius: float, side: float
) -> float:
    """[m] How far from the goal a turn of ``radius`` to ``side`` passes at its closest:
    | |g - c| - R | with c the circle's centre. Small when the goal lies just inside the
    circle: the limit turn then still brushes past it, no loop needed."""
    cx = px - side * radius * math.sin(yaw)
    cy = py + side * radius * math.cos(yaw)
    return abs(math.hypot(gx - cx, gy - cy) - radius)


def shorter_turn_side(
    px: float,
    py: float,
    yaw: float,
    gx: float,
    gy: float,
    radius_left: float,
    radius_right: float,
    prefer_left_by: float = 0.0,
) -> float:
    """+1 (left) or -1 (right): the side whose turn-then-straight path is shorter.
    ``prefer_left_by`` [m] biases ties to the left, the side with the larger roll margin
    for a truck on its right wheels (and gives the choice some hysteresis)."""
    left = turn_then_straight_length(px, py, yaw, gx, gy, radius_left, 1.0)
    right = turn_then_straight_length(px, py, yaw, gx, gy, radius_right, -1.0)
    return 1.0 if left <= right + prefer_left_by else -1.0


def lateral_reach(distance: float, curvature: float) -> float:
    """[m] How far sideways a truck gets within ``distance`` [m] of travel by turning at
    ``curvature`` [1/m] from straight: (1 - cos(kappa s)) / kappa up to a quarter turn,
    then straight sideways (1/kappa + the rest of the distance)."""
    kappa = max(curvature, 1e-9)
    theta = kappa * max(distance, 0.0)
    if theta <= 0.5 * math.pi:
        return (1.0 - math.cos(theta)) / kappa
    return 1.0 / kappa + max(distance, 0.0) - 0.5 * math.pi / kappa


def left_pass_is_easier(
    lateral_offset: float,
    distance: float,
    rho: float,
    kappa_left: float,
    kappa_right: float,
) -> bool:
    """Whether passing an obstacle on its LEFT asks for less of the turning ability than
    passing it on its right. ``lateral_offset`` [m]: the centre's offset from the heading
    line (> 0 left); ``distance`` [m] left to reach the obstacle's edge; ``rho`` [m] its
    radius plus buffer. Passing left needs rho + offset sideways to the left, right
    rho - offset to the right; each is divided by what that side's limit curvature reaches
    in the distance. With a symmetric band this is just offset < 0."""
    need_left = (rho + lateral_offset) / max(lateral_reach(distance, kappa_left), 1e-9)
    need_right = (rho - lateral_offset) / max(lateral_reach(distance, kappa_right), 1e-9)
    return need_left < need_right
