"""Guidance planner: a lattice search (hybrid A*) over motion primitives the truck can follow.

A node is a pose (x, y, yaw) [m, rad] with a speed level v_i [m/s] and a lateral-
acceleration level a_j [m/s^2] (a = v^2 kappa; the levels are fractions
``A_LEVELS`` of the turn set's limit on that side, so a level means "this much lean"). A
primitive lasts ``primitive_s``: the speed ramps linearly to a neighbouring level (at
most one step of the speed grid, within the braking and acceleration limits), the lateral
acceleration ramps toward its new level at the turn set's rate limit and then holds, and
the curvature is kappa(t) = a(t) / v(t)^2, capped by the steering. So every chain of
primitives stays inside the turn set (``control.turns``) by construction: braking shrinks
the turns, and the lean changes no faster than the roll loop can follow. The analytic shot
that ends a plan (below) keeps the turn set's limits but not its rate: its arc is entered
and left with a step of lateral acceleration, which keeps its time and clearance in closed
form. The follower (``control.follower``) reads that step as an impulse of curvature.

Primitives are integrated once per turn set in the body frame (``PrimitiveTable``) and
placed by a rigid transform; a batch of nodes is expanded at once with numpy.

Search: weighted A* (f = g + w h) on time, with a closed set on a grid of (x, y, yaw, v_i,
a_j). g is the planned time plus small penalties for lean and for passing close to an
obstacle; h is the time of the faster "turn at the limit, then straight" path to the
target (``turn_then_straight_lengths``), turned at the node's speed or after braking to the
slowest one and speeding up to the top speed on the straight, or of the shortest way round
the obstacles (``DistanceField``), whichever is longer. Each new node also tries those paths
as analytic "shots" (collision-checked, as in hybrid A*), and the one at its own speed
throughout: a shot that cannot brake would make a fast truck's first plan a wide circle the
search has no reason to improve on, since every node's h then overestimates by as much. A
node ``horizon_s`` into the plan ends it there instead, its heuristic standing in for the rest.
The best of these ends the search once no open node can beat it. Obstacles are discs the
path's samples must stay out of. A search that runs out of its budget returns the path to
the node with the best f (``reached`` False).

Deterministic: the same inputs give the same path (ties in the heap break on insertion
order; numpy's elementwise operations are exact and ordered).
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from control.config import PlannerConfig
from control.paths import PlannedPath
from control.turns import TurnSet

# lateral acceleration levels, as fractions of the limit on their side (> 0 left)
A_LEVELS: tuple[float, ...] = (-1.0, -0.5, 0.0, 0.5, 1.0)
N_SUB = 10  # integration steps of one primitive
CHECK_EVERY = 2  # collision-check every this many sub-steps (and the end)
LEAN_PENALTY = 0.1  # [s per s] x (a / a_side)^2: prefer the gentler of two equal routes
NEAR_PENALTY = 0.5  # [s per s] x (1 - edge distance / NEAR_DISTANCE)^2 ...
NEAR_DISTANCE = 1.5  # [m] ... within this of a keep-out disc
XY_RESOLUTION = 0.5  # [m] closed-set grid
YAW_BINS = 36
SHOT_ARC_SAMPLES = 8
SHOT_LINE_STEP = 0.5  # [m] collision-check spacing of a shot's straight part
BATCH = 12  # nodes expanded together (numpy's per-call cost is paid per batch)


@dataclass(frozen=True)
class PlanStart:
    """Where the plan starts: pose [m, rad], speed [m/s], lateral acceleration [m/s^2]."""

    x: float
    y: float
    yaw: float
    speed: float
    lateral_accel: float = 0.0


@dataclass(frozen=True)
class PlanTarget:
    """A point to reach within ``tolerance`` [m]."""

    x: float
    y: float
    tolerance: float


@dataclass(frozen=True)
class Disc:
    """A keep-out disc for the plan: centre [m] and a radius that grows with the speed v at
    which the plan passes, sqrt(r^2 + speed_coef v^2) + extra [m]: an obstacle barrier with
    gains (k0, k1) lets a straight pass at speed v go only as close as d^2 - rho^2 >= c v^2,
    c = (k1^2 / k0 - 2) / k0 (``barrier_speed_coefficient``), so a plan that passes closer is
    one the barrier will not let the truck follow."""

    x: float
    y: float
    r: float
    speed_coef: float = 0.0
    extra: float = 0.0

    def radius(self, speed: np.ndarray | float) -> np.ndarray | float:
        return np.sqrt(self.r * self.r + self.speed_coef * speed * speed) + self.extra

    def shrunk_to(self, limit: float, speed: float) -> Disc:
        """This disc, no larger than ``limit`` [m] at ``speed`` (a fixed radius then)."""
        here = float(self.radius(speed))
        return self if here <= limit else Disc(self.x, self.y, max(limit, 0.0))


def barrier_speed_coefficient(k0: float, k1: float) -> float:
    """[s^2] c of ``Disc``: the HOCBF h_dd + k1 h_d + k0 h >= 0 with h = d^2 - rho^2 along a
    straight pass at speed v (h = d_min^2 - rho^2 + v^2 t^2) is smallest at t = -k1 / k0, where
    it is 2 v^2 - k1^2 v^2 / k0 + k0 (d_min^2 - rho^2); >= 0 needs d_min^2 - rho^2 >= c v^2."""
    return max((k1 * k1 / k0 - 2.0) / k0, 0.0)


def speed_levels(v_min: float, v_max: float, step: float) -> np.ndarray:
    """Evenly spaced speeds [m/s] from v_min to v_max with spacing <= ``step``."""
    if v_max <= v_min + 1e-9:
        return np.array([v_max])
    n = math.ceil((v_max - v_min) / step - 1e-9) + 1
    return np.linspace(v_min, v_max, n)


def level_accel(turns: TurnSet, frac: np.ndarray) -> np.ndarray:
    """Lateral acceleration [m/s^2] of level fractions (> 0 left, a_left; < 0 right, a_right)."""
    return np.where(frac >= 0, frac * turns.a_left, frac * turns.a_right)


def integrate_primitives(
    turns: TurnSet,
    v0: np.ndarray,
    a0: np.ndarray,
    v1: np.ndarray,
    a1: np.ndarray,
    duration: np.ndarray,
    n_sub: int = N_SUB,
) -> dict[str, np.ndarray]:
    """Integrate primitives from the body-frame origin (heading 0), shape (P,) inputs:
    speed v0 -> v1 linearly over ``duration`` [s], lateral acceleration a0 -> a1 at the rate
    limit, then held; kappa = a / v^2 within the steering caps. Returns arrays of shape
    (P, n_sub + 1) ``x, y, yaw, kappa, v`` (sample 0 = the start) (midpoint rule)."""
    p = v0.shape[0]
    dt = duration / n_sub
    x = np.zeros((p, n_sub + 1))
    y = np.zeros((p, n_sub + 1))
    yaw = np.zeros((p, n_sub + 1))
    kap = np.zeros((p, n_sub + 1))
    vel = np.zeros((p, n_sub + 1))
    rate = turns.a_rate_max

    def state(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v = v0 + (v1 - v0) * (tau / duration)
        a = a0 + np.clip(a1 - a0, -rate * tau, rate * tau)
        k = a / np.maximum(v, 1e-3) ** 2
        return np.clip(k, -turns.kappa_cap_right, turns.kappa_cap_left), v

    k, v = state(np.zeros(p))
    kap[:, 0], vel[:, 0] = k, v
    for i in range(n_sub):
        km, vm = state((i + 0.5) * dt)
        heading_mid = yaw[:, i] + 0.5 * dt * vm * km
        x[:, i + 1] = x[:, i] + dt * vm * np.cos(heading_mid)
        y[:, i + 1] = y[:, i] + dt * vm * np.sin(heading_mid)
        yaw[:, i + 1] = yaw[:, i] + dt * vm * km
        kap[:, i + 1], vel[:, i + 1] = state((i + 1.0) * dt)
    return {"x": x, "y": y, "yaw": yaw, "kappa": kap, "v": vel}


@dataclass(frozen=True)
class PrimitiveTable:
    """Every primitive between grid states, body frame. ``children[vi][aj]`` lists the ids of
    the primitives leaving (v_i, a_j); per id: the end speed and level indices, the body-
    frame samples (P, N_SUB + 1) and the penalty-free cost (its duration)."""

    speeds: np.ndarray
    accel: np.ndarray  # (n_levels,) lateral acceleration of each level [m/s^2]
    children: tuple[tuple[np.ndarray, ...], ...]
    to_v: np.ndarray
    to_a: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    kappa: np.ndarray
    v: np.ndarray
    duration: float
    lean_cost: np.ndarray  # (P,) [s]

    @staticmethod
    def build(turns: TurnSet, speeds: np.ndarray, duration: float) -> PrimitiveTable:
        fr = np.array(A_LEVELS)
        acc = level_accel(turns, fr)
        n_v, n_a = len(speeds), len(fr)
        src_v, src_a, dst_v, dst_a = [], [], [], []
        for i in range(n_v):
            for j in range(n_a):
                for k in (i - 1, i, i + 1):
                    if not 0 <= k < n_v:
                        continue
                    dv = speeds[k] - speeds[i]
                    if dv > turns.accel_max * duration + 1e-9 or -dv > turns.brake_max * duration + 1e-9:
                        continue
                    for m in range(n_a):
                        if abs(acc[m] - acc[j]) <= turns.a_rate_max * duration + 1e-9:
                            src_v.append(i)
                            src_a.append(j)
                            dst_v.append(k)
                            dst_a.append(m)
        sv, sa, dv_, da = (np.array(z, dtype=int) for z in (src_v, src_a, dst_v, dst_a))
        prims = integrate_primitives(
            turns, speeds[sv], acc[sa], speeds[dv_], acc[da], np.full(len(sv), duration)
        )
        side = np.where(acc[da] >= 0, turns.a_left, turns.a_right)
        lean = LEAN_PENALTY * duration * (acc[da] / side) ** 2
        children = tuple(
            tuple(np.flatnonzero((sv == i) & (sa == j)) for j in range(n_a)) for i in range(n_v)
        )
        return PrimitiveTable(
            speeds=speeds, accel=acc, children=children, to_v=dv_, to_a=da, duration=duration,
            lean_cost=lean, **prims,
        )  # fmt: skip


def turn_then_straight_lengths(
    px: np.ndarray, py: np.ndarray, yaw: np.ndarray, gx: float, gy: float, radius: np.ndarray,
    side: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Vectorised ``control.pursuit.turn_then_straight_length``: per node, the length [m] of
    "straight s (only while the goal is inside the turning circle), turn at ``radius`` to
    ``side`` (+1 left) until the heading points at the goal, then straight", with the
    straight part s and the turn angle [rad] (both >= 0)."""
    ch, sh = np.cos(yaw), np.sin(yaw)
    cx, cy = px - side * radius * sh, py + side * radius * ch
    wx, wy = gx - cx, gy - cy
    d2 = wx * wx + wy * wy
    r2 = radius * radius
    inside = d2 < r2
    wh = wx * ch + wy * sh
    s = np.where(inside, wh + np.sqrt(np.maximum(wh * wh - d2 + r2, 0.0)), 0.0)
    wx, wy = wx - s * ch, wy - s * sh
    d2 = np.where(inside, r2, d2)
    d = np.sqrt(d2)
    beta = np.arctan2(wy, wx)
    theta_t = beta - side * np.arccos(np.minimum(radius / np.maximum(d, 1e-12), 1.0))
    turn = np.mod(side * (theta_t + side * 0.5 * np.pi - yaw), 2.0 * np.pi)
    turn = np.where(turn > 2.0 * np.pi - 1e-9, 0.0, turn)
    return s + radius * turn + np.sqrt(np.maximum(d2 - r2, 0.0)), s, turn


def _segment_min_dist2(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray,
                       qx: np.ndarray, qy: np.ndarray) -> np.ndarray:  # fmt: skip
    """Squared distance from the points q to the segments a -> b (broadcasting)."""
    dx, dy = bx - ax, by - ay
    seg2 = np.maximum(dx * dx + dy * dy, 1e-12)
    f = np.minimum(np.maximum(((qx - ax) * dx + (qy - ay) * dy) / seg2, 0.0), 1.0)
    ex, ey = qx - (ax + f * dx), qy - (ay + f * dy)
    return ex * ex + ey * ey


def _disc_table(discs: tuple[Disc, ...]) -> np.ndarray:
    """(M, 5) rows x, y, r, speed_coef, extra of the discs."""
    return np.array([(d.x, d.y, d.r, d.speed_coef, d.extra) for d in discs], dtype=float).reshape(-1, 5)


def _disc_radii(table: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Radii (N, M) of the discs of ``table`` at the speeds (N,) (``Disc.radius``)."""
    return np.sqrt(table[None, :, 2] ** 2 + table[None, :, 3] * speed[:, None] ** 2) + table[None, :, 4]


def _disc_arrays(discs: tuple[Disc, ...], speed: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Disc centres (1, M) and radii at the speeds (N, 1) -> (N, M), for broadcasting."""
    a = _disc_table(discs)
    return a[None, :, 0], a[None, :, 1], _disc_radii(a, speed)


def shot_is_clear(
    px: np.ndarray, py: np.ndarray, yaw: np.ndarray, s0: np.ndarray, turn: np.ndarray,
    radius: np.ndarray, side: float | np.ndarray, target: PlanTarget, discs: tuple[Disc, ...],
    speed: np.ndarray, speed_arc: np.ndarray | None = None, speed_last: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """Whether the turn-then-straight paths (straight s0, arc of ``radius`` turning ``turn``
    [rad] to ``side``, straight to the target) stay out of every disc, in closed form: a
    segment's distance from a centre is that of the nearest point; an arc's is |D - R| when
    the centre's direction lies within the swept angle, else that of the nearer end. The
    discs' radii are taken at ``speed`` on the first straight, ``speed_arc`` on the arc and
    ``speed_last`` on the last straight [m/s] (each defaults to ``speed``): the fastest each
    piece goes."""
    if not discs:
        return np.ones(px.shape, dtype=bool)
    table = _disc_table(discs)
    dx, dy = table[None, :, 0], table[None, :, 1]
    r2_first = _disc_radii(table, speed) ** 2
    r2_arc = r2_first if speed_arc is None else _disc_radii(table, speed_arc) ** 2
    r2_last = r2_first if speed_last is None else _disc_radii(table, speed_last) ** 2
    ch, sh = np.cos(yaw), np.sin(yaw)
    bx, by = px + s0 * ch, py + s0 * sh
    cx, cy = bx - side * radius * sh, by + side * radius * ch
    theta_b = np.arctan2(by - cy, bx - cx)
    theta_e = theta_b + side * turn
    ex, ey = cx + radius * np.cos(theta_e), cy + radius * np.sin(theta_e)
    col = lambda a: a[:, None]  # noqa: E731
    px_, py_, bx_, by_, ex_, ey_, cx_, cy_ = map(col, (px, py, bx, by, ex, ey, cx, cy))
    blocked = _segment_min_dist2(px_, py_, bx_, by_, dx, dy) < r2_first
    blocked |= _segment_min_dist2(ex_, ey_, target.x, target.y, dx, dy) < r2_last
    qx, qy = dx - cx_, dy - cy_
    side_c = col(side) if isinstance(side, np.ndarray) else side
    within = np.mod(side_c * (np.arctan2(qy, qx) - col(theta_b)), 2.0 * np.pi) <= col(turn)
    ends = np.minimum((dx - bx_) ** 2 + (dy - by_) ** 2, (dx - ex_) ** 2 + (dy - ey_) ** 2)
    arc_d2 = np.where(within, (np.sqrt(qx * qx + qy * qy) - col(radius)) ** 2, ends)
    blocked |= arc_d2 < r2_arc
    return ~np.any(blocked, axis=1)


def speed_up_time(length: np.ndarray, v0: np.ndarray, v_top: float, accel: float) -> np.ndarray:
    """[s] to cover ``length`` [m] from speed ``v0`` [m/s], speeding up at ``accel`` [m/s^2]
    to ``v_top`` and holding it (a v0 at or over v_top is held):
        d_a = (v_top^2 - v0^2) / (2 a);  t = (v_top - v0) / a + (L - d_a) / v_top  if L >= d_a,
        else t = (sqrt(v0^2 + 2 a L) - v0) / a."""
    top = np.maximum(v_top, v0)
    d_acc = (top * top - v0 * v0) / (2.0 * accel)
    full = (top - v0) / accel + np.maximum(length - d_acc, 0.0) / np.maximum(top, 1e-3)
    part = (np.sqrt(v0 * v0 + 2.0 * accel * np.maximum(length, 0.0)) - v0) / accel
    return np.where(length >= d_acc, full, part)


def around_discs_length(px: np.ndarray, py: np.ndarray, target: PlanTarget, discs: tuple[Disc, ...]) -> np.ndarray:
    """Per point, a lower bound [m] of the way to the target outside the discs: the straight
    distance, or for each disc the straight line crosses, the shortest way round that disc
    alone (tangent, arc, tangent); the largest of these."""
    gx, gy = target.x, target.y
    best = np.hypot(gx - px, gy - py)
    for d in discs:
        rr = d.r + d.extra  # the radius at standstill: the smallest, so a bound
        ax, ay = px - d.x, py - d.y
        bx, by = gx - d.x, gy - d.y
        d1, d2 = np.hypot(ax, ay), math.hypot(bx, by)
        outside = (d1 > rr) & (d2 > rr)
        crosses = _segment_min_dist2(px, py, gx, gy, d.x, d.y) < rr * rr
        cosang = (ax * bx + ay * by) / np.maximum(d1 * d2, 1e-12)
        theta = np.arccos(np.clip(cosang, -1.0, 1.0))
        r1 = np.arccos(np.minimum(rr / np.maximum(d1, 1e-12), 1.0))
        r2 = math.acos(min(rr / max(d2, 1e-12), 1.0))
        arc = np.maximum(theta - r1 - r2, 0.0)
        way = np.sqrt(np.maximum(d1 * d1 - rr * rr, 0.0)) + math.sqrt(max(d2 * d2 - rr * rr, 0.0)) + rr * arc
        best = np.where(outside & crosses, np.maximum(best, way), best)
    return best


class DistanceField:
    """Shortest distance [m] to a target around keep-out discs, on a grid: Dijkstra on the
    8-connected grid of cells whose centres lie outside every disc (``scipy.sparse.csgraph``),
    from the target's cell, over a box around the start, the target and the discs. The grid
    metric is the octile one (at most 8 % over the Euclidean); bilinear interpolation between
    cell centres; a point outside the box or next to a blocked cell falls back to the
    straight-line bound. It is the obstacle-aware half of the search's heuristic: the
    single-disc bound of ``around_discs_length`` says nothing of a row of discs."""

    def __init__(self, target: PlanTarget, discs: tuple[Disc, ...], around: tuple[float, float], margin: float = 12.0,
                 max_cells: int = 4000) -> None:  # fmt: skip
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        # discs at their standstill radius, the smallest: the field is a lower bound
        xs = [target.x, around[0]] + [d.x - d.r - d.extra for d in discs] + [d.x + d.r + d.extra for d in discs]
        ys = [target.y, around[1]] + [d.y - d.r - d.extra for d in discs] + [d.y + d.r + d.extra for d in discs]
        x0, x1 = min(xs) - margin, max(xs) + margin
        y0, y1 = min(ys) - margin, max(ys) + margin
        res = max(0.5, math.sqrt((x1 - x0) * (y1 - y0) / max_cells))
        nx, ny = math.ceil((x1 - x0) / res) + 1, math.ceil((y1 - y0) / res) + 1
        self.x0, self.y0, self.res, self.nx, self.ny = x0, y0, res, nx, ny
        cx = x0 + res * np.arange(nx)
        cy = y0 + res * np.arange(ny)
        gx, gy = np.meshgrid(cx, cy)
        free = np.ones((ny, nx), dtype=bool)
        for d in discs:
            free &= (gx - d.x) ** 2 + (gy - d.y) ** 2 > (d.r + d.extra) ** 2
        idx = np.arange(nx * ny).reshape(ny, nx)
        rows, cols, wts = [], [], []
        for dy, dx, c in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2.0)), (1, -1, math.sqrt(2.0))):
            ys_a = slice(0, ny - dy)
            ys_b = slice(dy, ny)
            xs_a = slice(0, nx - dx) if dx >= 0 else slice(-dx, nx)
            xs_b = slice(dx, nx) if dx >= 0 else slice(0, nx + dx)
            ok = free[ys_a, xs_a] & free[ys_b, xs_b]
            rows.append(idx[ys_a, xs_a][ok])
            cols.append(idx[ys_b, xs_b][ok])
            wts.append(np.full(int(ok.sum()), c * res))
        graph = csr_matrix(
            (np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))), shape=(nx * ny, nx * ny)
        )
        ti = round((target.x - x0) / res)
        tj = round((target.y - y0) / res)
        ti, tj = min(max(ti, 0), nx - 1), min(max(tj, 0), ny - 1)
        dist = dijkstra(graph, directed=False, indices=int(idx[tj, ti]))
        # the target's own offset within its cell
        self.dist = dist.reshape(ny, nx) + math.hypot(target.x - (x0 + res * ti), target.y - (y0 + res * tj))
        self.target = target

    def __call__(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """Distance [m] at the points (N,); NaN where the grid has no answer."""
        fx = (px - self.x0) / self.res
        fy = (py - self.y0) / self.res
        i = np.floor(fx).astype(int)
        j = np.floor(fy).astype(int)
        inside = (i >= 0) & (j >= 0) & (i < self.nx - 1) & (j < self.ny - 1)
        i = np.clip(i, 0, self.nx - 2)
        j = np.clip(j, 0, self.ny - 2)
        u, w = fx - i, fy - j
        d = self.dist
        val = (d[j, i] * (1 - u) * (1 - w) + d[j, i + 1] * u * (1 - w)
               + d[j + 1, i] * (1 - u) * w + d[j + 1, i + 1] * u * w)  # fmt: skip
        return np.where(inside & np.isfinite(val), val, np.nan)


class LatticePlanner:
    """Plans for one turn set and speed range; ``plan`` is a pure function of its inputs.
    Build once per scene (and again when the turn set or the top speed change)."""

    def __init__(self, turns: TurnSet, cfg: PlannerConfig, v_max: float) -> None:
        self.turns = turns
        self.cfg = cfg
        v_top = max(min(v_max, turns.v_max), turns.v_min)
        self.table = PrimitiveTable.build(
            turns, speed_levels(turns.v_min, v_top, cfg.speed_step), cfg.primitive_s
        )
        self.v_top = float(self.table.speeds[-1])
        self._field: DistanceField | None = None
        self._field_key: tuple[object, ...] | None = None

    def _use_field(self, start: PlanStart, target: PlanTarget, discs: tuple[Disc, ...]) -> None:
        """The distance field for this target and these discs (made again only when they
        change, or the start leaves its box)."""
        if not discs:
            self._field = None
            return
        key = (round(target.x, 1), round(target.y, 1), discs)
        f = self._field
        if key != self._field_key or f is None or not (
            f.x0 < start.x < f.x0 + f.res * (f.nx - 1) and f.y0 < start.y < f.y0 + f.res * (f.ny - 1)
        ):
            self._field = DistanceField(target, discs, (start.x, start.y))
            self._field_key = key

    # ------------------------------------------------------------------ helpers
    def _evaluate(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray,
                  target: PlanTarget, discs: tuple[Disc, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """Per node: the heuristic h [s], and the time [s], side and speed profile of the
        fastest collision-free shot (inf if every one is blocked).

        A shot is "turn at the limit, then straight" (``turn_then_straight_lengths``) with one
        of three speed profiles: 0 holds the node's speed v; 1 turns at v
        and then speeds up to the plan's top speed at ``accel_max``; 2 first brakes to v_min on
        a straight at ``brake_max`` (d_b = (v^2 - v_min^2) / (2 b)), turns at v_min, where the
        circle is (v / v_min)^2 smaller, and then speeds up. Discs are checked at each piece's
        fastest speed.

        h = min over profiles 1, 2 of max(T_profile, T_around), T_around the time to cover the
        shortest way round the discs that block the straight line (``DistanceField`` or
        ``around_discs_length``) speeding up from v: no path of the truck beats either (up to
        the lateral-acceleration ramp, which the shots leave out)."""
        t = self.turns
        if self._field is not None:
            around = self._field(x, y)
            gap = np.isnan(around)
            if np.any(gap):
                around = np.where(gap, around_discs_length(x, y, target, discs), around)
        else:
            around = around_discs_length(x, y, target, discs)
        n = x.shape[0]
        acc, brake, v_top = t.accel_max, t.brake_max, self.v_top
        # four geometries at once: (turn at v, brake to v_min and turn there) x (left, right)
        ones = np.ones(n)
        sides = np.concatenate([ones, -ones, ones, -ones])
        v_min = np.full(n, t.v_min)
        v_turn = np.concatenate([v, v, np.minimum(v_min, v), np.minimum(v_min, v)])
        v_from = np.tile(v, 4)
        d_brake = (v_from * v_from - v_turn * v_turn) / (2.0 * brake)
        t_brake = (v_from - v_turn) / brake
        radius = np.where(
            sides > 0,
            np.maximum(v_turn * v_turn / t.a_left, 1.0 / t.kappa_cap_left),
            np.maximum(v_turn * v_turn / t.a_right, 1.0 / t.kappa_cap_right),
        )
        yaw4 = np.tile(yaw, 4)
        x4 = np.tile(x, 4) + d_brake * np.cos(yaw4)
        y4 = np.tile(y, 4) + d_brake * np.sin(yaw4)
        length, s0, turn = turn_then_straight_lengths(x4, y4, yaw4, target.x, target.y, radius, sides)
        bend = s0 + radius * turn
        last = length - bend
        t_speed_up = t_brake + bend / v_turn + speed_up_time(last, v_turn, v_top, acc)
        t_around = speed_up_time(around, v, v_top, acc)
        h = np.min(np.maximum(t_speed_up, np.tile(t_around, 4)).reshape(4, n), axis=0)
        # the three profiles' shots, in blocks of (profile, side, node): profiles 0 and 1 share
        # the geometry of the turn at v; profile 2 starts its first straight at the node
        own, low = slice(0, 2 * n), slice(2 * n, 4 * n)
        pick = lambda z_own, z_low: np.concatenate([z_own, z_own, z_low])  # noqa: E731
        v2 = np.tile(v, 2)
        top2 = np.maximum(v_top, v2)
        clear = shot_is_clear(
            pick(x4[own], np.tile(x, 2)), pick(y4[own], np.tile(y, 2)), pick(yaw4[own], yaw4[low]),
            pick(s0[own], s0[low] + d_brake[low]), pick(turn[own], turn[low]), pick(radius[own], radius[low]),
            pick(sides[own], sides[low]), target, discs,
            np.tile(v2, 3), pick(v2, v_turn[low]), np.concatenate([v2, top2, top2]),
        )  # fmt: skip
        times = np.concatenate([length[own] / v2, t_speed_up[own], t_speed_up[low]])
        times = np.where(clear, times, np.inf).reshape(6, n)  # rows: (profile, side)
        k = np.argmin(times, axis=0)
        shot_t = times[k, np.arange(n)]
        shot_profile = (k // 2).astype(float)
        shot_side = np.where(k % 2 == 0, 1.0, -1.0)
        return h, shot_t, shot_side, shot_profile

    def estimate_time(self, x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray,
                      target: PlanTarget, discs: tuple[Disc, ...]) -> np.ndarray:  # fmt: skip
        """The search's heuristic [s] at poses (x, y, yaw) and speeds v, shape (N,): a lower
        bound of the time to the target (``_evaluate``)."""
        self._use_field(PlanStart(float(x[0]), float(y[0]), float(yaw[0]), float(v[0])), target, discs)
        return self._evaluate(x, y, yaw, v, target, discs)[0]

    def _shot_radius(self, v: np.ndarray, side: float) -> np.ndarray:
        t = self.turns
        a_side, cap = (t.a_left, t.kappa_cap_left) if side > 0 else (t.a_right, t.kappa_cap_right)
        return np.maximum(v * v / a_side, 1.0 / cap)

    def _shot_samples(self, x: float, y: float, yaw: float, v: float, side: float, profile: int,
                      target: PlanTarget) -> dict[str, np.ndarray]:  # fmt: skip
        """Samples (every ~0.1 s of the turn's speed) of the shot from a node at speed ``v`` to
        ``side`` with speed ``profile`` (``_evaluate``): the speed along the path is
        sqrt(v^2 - 2 b s) while braking, the turn's speed on the arc, and min(sqrt(v_t^2 + 2 a s),
        v_top) on the last straight when the profile speeds up."""
        t = self.turns
        v_turn = min(t.v_min, v) if profile == 2 else v
        d_brake = (v * v - v_turn * v_turn) / (2.0 * t.brake_max)
        radius = float(self._shot_radius(np.array([v_turn]), side)[0])
        arr = lambda z: np.array([z], dtype=float)  # noqa: E731
        c, s = math.cos(yaw), math.sin(yaw)
        _, s0a, turna = turn_then_straight_lengths(
            arr(x + d_brake * c), arr(y + d_brake * s), arr(yaw), target.x, target.y, arr(radius), side
        )  # fmt: skip
        s0, turn = float(s0a[0]) + d_brake, float(turna[0])
        step = max(v_turn * 0.1, 0.05)
        bx, by = x + s0 * c, y + s0 * s
        cx, cy = bx - side * radius * s, by + side * radius * c
        eyaw = yaw + side * turn
        ex, ey = cx + side * radius * math.sin(eyaw), cy - side * radius * math.cos(eyaw)
        rest = math.hypot(target.x - ex, target.y - ey)
        n0 = int(s0 / step)
        na = max(int(radius * turn / step), SHOT_ARC_SAMPLES if turn > 0 else 0)
        nr = max(int(rest / step), 1)
        d0 = s0 * np.arange(1, n0 + 1) / max(n0, 1)
        th = yaw + side * turn * np.arange(1, na + 1) / max(na, 1)
        dr = rest * np.arange(1, nr + 1) / nr
        ce, se = math.cos(eyaw), math.sin(eyaw)
        px = np.concatenate([x + d0 * c, cx + side * radius * np.sin(th), ex + dr * ce])
        py = np.concatenate([y + d0 * s, cy - side * radius * np.cos(th), ey + dr * se])
        pyaw = np.concatenate([np.full(n0, yaw), th, np.full(nr, eyaw)])
        pk = np.concatenate([np.zeros(n0), np.full(na, side / radius), np.zeros(nr)])
        v_first = np.sqrt(np.maximum(v * v - 2.0 * t.brake_max * d0, v_turn * v_turn))
        if profile == 0:
            v_last = np.full(nr, v)
        else:
            v_last = np.minimum(np.sqrt(v_turn * v_turn + 2.0 * t.accel_max * dr), max(self.v_top, v_turn))
        pv = np.concatenate([v_first, np.full(na, v_turn), v_last])
        return {"x": px, "y": py, "yaw": pyaw, "kappa": pk, "v": pv}

    @staticmethod
    def _near_cost(px: np.ndarray, py: np.ndarray, pv: np.ndarray, discs: tuple[Disc, ...], duration: float) -> tuple[np.ndarray, np.ndarray]:
        """(blocked (N,), proximity penalty (N,)) of sample sets (N, m) at speeds pv (N, m)."""
        if not discs:
            return np.zeros(px.shape[0], dtype=bool), np.zeros(px.shape[0])
        n, m = px.shape
        dx, dy, dr = _disc_arrays(discs, pv.reshape(-1))
        dist = np.sqrt((px[:, :, None] - dx[None]) ** 2 + (py[:, :, None] - dy[None]) ** 2) - dr.reshape(n, m, -1)
        edge = np.min(dist, axis=1)  # (N, M): each disc's nearest approach
        blocked = np.any(edge < 0.0, axis=1)
        close = np.minimum(np.maximum(1.0 - edge / NEAR_DISTANCE, 0.0), 1.0)
        return blocked, NEAR_PENALTY * duration * np.sum(close * close, axis=1)

    # ------------------------------------------------------------------ search
    def plan(self, t0: float, start: PlanStart, target: PlanTarget, discs: tuple[Disc, ...]) -> PlannedPath:
        """The fastest path found from ``start`` to ``target`` outside ``discs`` (module
        docstring); ``t0`` [s] is stamped on the result. If none reaches the target (a truck
        fast and close to an obstacle may have no way past the discs as they grow with speed)
        the discs are relaxed once to their standstill radius less the clearance, and the
        plan reports ``reached`` as that search does: the barrier, not the plan, keeps the
        real obstacle out."""
        wall0 = time.perf_counter()
        path = self._plan(t0, start, target, discs)
        if not path.reached and any(d.speed_coef > 0 or d.extra > 0 for d in discs):
            relaxed = tuple(Disc(d.x, d.y, d.r) for d in discs)
            second = self._plan(t0, start, target, relaxed)
            if second.reached or second.cost < path.cost:
                path = second
        return replace(path, plan_ms=(time.perf_counter() - wall0) * 1e3)

    def _plan(self, t0: float, start: PlanStart, target: PlanTarget, discs: tuple[Disc, ...]) -> PlannedPath:
        wall0 = time.perf_counter()
        tb, cfg, tset = self.table, self.cfg, self.turns
        self._use_field(start, target, discs)
        # a disc the truck is already inside (tracking error, a margin that grew) only keeps the
        # plan from going deeper: shrink it to just inside the start
        discs = tuple(d.shrunk_to(math.hypot(start.x - d.x, start.y - d.y) - 0.05, start.speed) for d in discs)
        n_v = len(tb.speeds)
        w = cfg.heuristic_weight
        cap = cfg.max_expansions * 16 + 64
        nx = np.zeros(cap)
        ny = np.zeros(cap)
        nyaw = np.zeros(cap)
        ng = np.zeros(cap)
        nvi = np.zeros(cap, dtype=int)
        naj = np.zeros(cap, dtype=int)
        parent = np.full(cap, -1, dtype=int)
        prim = np.full(cap, -1, dtype=int)
        root_samples: dict[int, dict[str, np.ndarray]] = {}

        # root: from the measured speed and lateral acceleration to every grid state nearby
        a0 = min(max(start.lateral_accel, -tset.a_right), tset.a_left)
        v0 = start.speed
        vi_near = int(np.argmin(np.abs(tb.speeds - v0)))
        cand_v = [k for k in (vi_near - 1, vi_near, vi_near + 1) if 0 <= k < n_v]
        rv, ra, rdur = [], [], []
        for k in cand_v:
            dv = tb.speeds[k] - v0
            t_v = dv / tset.accel_max if dv > 0 else -dv / tset.brake_max
            for m in range(len(tb.accel)):
                t_a = abs(tb.accel[m] - a0) / tset.a_rate_max
                rv.append(k)
                ra.append(m)
                rdur.append(max(cfg.primitive_s, t_v, t_a))
        rv_a, ra_a, rdur_a = np.array(rv), np.array(ra), np.array(rdur)
        rp = integrate_primitives(
            tset, np.full(len(rv), v0), np.full(len(rv), a0), tb.speeds[rv_a], tb.accel[ra_a], rdur_a
        )
        c0, s0 = math.cos(start.yaw), math.sin(start.yaw)
        wx = start.x + c0 * rp["x"] - s0 * rp["y"]
        wy = start.y + s0 * rp["x"] + c0 * rp["y"]
        rv_s = rp["v"][:, ::CHECK_EVERY]
        blocked, near = self._near_cost(wx[:, ::CHECK_EVERY], wy[:, ::CHECK_EVERY], rv_s, discs, cfg.primitive_s)
        side_frac = np.where(tb.accel[ra_a] >= 0, tset.a_left, tset.a_right)
        g_root = rdur_a + LEAN_PENALTY * rdur_a * (tb.accel[ra_a] / side_frac) ** 2 + near

        count = 1
        nx[0], ny[0], nyaw[0] = start.x, start.y, start.yaw
        open_heap: list[tuple[float, int, int]] = []
        closed: dict[tuple[int, ...], float] = {}
        best: tuple[float, int, float, int] = (math.inf, -1, 1.0, 0)  # (cost, node, shot side, shot profile)
        best_partial: tuple[float, int] = (math.inf, 0)

        def admit(idx: np.ndarray) -> None:
            """Shoot from the new nodes, then push the ones not dominated in the closed set."""
            nonlocal best, best_partial
            v = tb.speeds[nvi[idx]]
            h, t_shot, side, profile = self._evaluate(nx[idx], ny[idx], nyaw[idx], v, target, discs)
            beyond = ng[idx] >= cfg.horizon_s
            # a shot ends at the target; a node past the horizon ends the plan there, the
            # heuristic standing in for the rest (side 0: no shot)
            total = np.where(beyond, ng[idx] + h, ng[idx] + t_shot)
            side = np.where(beyond & ~(t_shot <= h * 1.0001), 0.0, side)
            j_best = int(np.argmin(total))
            if total[j_best] < best[0]:
                best = (float(total[j_best]), int(idx[j_best]), float(side[j_best]), int(profile[j_best]))
            f_all = np.where(beyond, np.inf, ng[idx] + w * h)
            keys = np.stack(
                [
                    np.round(nx[idx] / XY_RESOLUTION).astype(int),
                    np.round(ny[idx] / XY_RESOLUTION).astype(int),
                    np.round(nyaw[idx] / (2 * math.pi / YAW_BINS)).astype(int) % YAW_BINS,
                    nvi[idx],
                ],
                axis=1,
            ).tolist()
            for j, node in enumerate(idx.tolist()):
                f = float(f_all[j])
                if f == math.inf:
                    continue
                if f < best_partial[0]:
                    best_partial = (f, node)
                key = tuple(keys[j])
                g = float(ng[node])
                if closed.get(key, math.inf) <= g:
                    continue
                closed[key] = g
                heapq.heappush(open_heap, (f, node, node))

        if np.all(blocked) and discs:
            # the truck is heading into a disc it cannot turn away from within one primitive:
            # the discs that close give way by that primitive's length (the barrier still
            # keeps the real obstacle out); the plan then leads away from them
            reach = max(v0, tset.v_min) * cfg.primitive_s
            discs = tuple(d.shrunk_to(math.hypot(start.x - d.x, start.y - d.y) - reach, v0) for d in discs)
            blocked, near = self._near_cost(wx[:, ::CHECK_EVERY], wy[:, ::CHECK_EVERY], rv_s, discs, cfg.primitive_s)
            g_root = rdur_a + LEAN_PENALTY * rdur_a * (tb.accel[ra_a] / side_frac) ** 2 + near
        ok = np.flatnonzero(~blocked)
        n_root = len(ok)
        sl = slice(count, count + n_root)
        nx[sl], ny[sl] = wx[ok, -1], wy[ok, -1]
        nyaw[sl] = start.yaw + rp["yaw"][ok, -1]
        ng[sl] = g_root[ok]
        nvi[sl], naj[sl] = rv_a[ok], ra_a[ok]
        parent[sl] = 0
        for j, i in enumerate(ok.tolist()):
            root_samples[count + j] = {k: rp[k][i] for k in ("x", "y", "yaw", "kappa", "v")}
        idx = np.arange(count, count + n_root)
        count += n_root
        # the root itself may already see the target (when it is not turning hard)
        if abs(a0) < 0.25 * min(tset.a_left, tset.a_right):
            _, t0_shot, side0, profile0 = self._evaluate(
                np.array([start.x]), np.array([start.y]), np.array([start.yaw]),
                np.array([max(v0, tset.v_min)]), target, discs,
            )  # fmt: skip
            if t0_shot[0] < best[0]:
                best = (float(t0_shot[0]), 0, float(side0[0]), int(profile0[0]))
        if n_root:
            admit(idx)

        expansions = 0
        while open_heap and expansions < cfg.max_expansions:
            batch: list[int] = []
            while open_heap and len(batch) < BATCH:
                f, _, node = heapq.heappop(open_heap)
                if f >= best[0]:
                    open_heap.clear()
                    break
                batch.append(node)
            if not batch:
                break
            expansions += len(batch)
            par, pid = [], []
            for node in batch:
                kids = tb.children[nvi[node]][naj[node]]
                par.extend([node] * len(kids))
                pid.extend(kids.tolist())
            if not pid:
                continue
            par_a, pid_a = np.array(par), np.array(pid)
            c, s = np.cos(nyaw[par_a])[:, None], np.sin(nyaw[par_a])[:, None]
            bx, by = tb.x[pid_a], tb.y[pid_a]
            wx = nx[par_a][:, None] + c * bx - s * by
            wy = ny[par_a][:, None] + s * bx + c * by
            blocked, near = self._near_cost(wx[:, ::CHECK_EVERY], wy[:, ::CHECK_EVERY], tb.v[pid_a][:, ::CHECK_EVERY], discs, tb.duration)
            keep = np.flatnonzero(~blocked)
            if len(keep) == 0:
                continue
            if count + len(keep) > cap:
                break
            sl = slice(count, count + len(keep))
            nx[sl], ny[sl] = wx[keep, -1], wy[keep, -1]
            nyaw[sl] = nyaw[par_a[keep]] + tb.yaw[pid_a[keep], -1]
            ng[sl] = ng[par_a[keep]] + tb.duration + tb.lean_cost[pid_a[keep]] + near[keep]
            nvi[sl], naj[sl] = tb.to_v[pid_a[keep]], tb.to_a[pid_a[keep]]
            parent[sl], prim[sl] = par_a[keep], pid_a[keep]
            idx = np.arange(count, count + len(keep))
            count += len(keep)
            admit(idx)

        reached = best[1] >= 0
        end_node = best[1] if reached else best_partial[1]
        shot = None
        if reached and best[2] != 0.0:
            v_end = float(tb.speeds[nvi[end_node]]) if end_node > 0 else max(v0, tset.v_min)
            shot = self._shot_samples(float(nx[end_node]), float(ny[end_node]),
                                      float(nyaw[end_node]), v_end, best[2], best[3], target)  # fmt: skip
        cost = best[0] if reached else float(ng[end_node])
        path = self._assemble(end_node, shot, start, parent, prim, root_samples, nx, ny, nyaw)
        return PlannedPath.from_arrays(
            t0, path["dt"], path["x"], path["y"], path["yaw"], path["kappa"], path["v"],
            cost=cost, reached=reached, kind="plan", expansions=expansions,
            plan_ms=(time.perf_counter() - wall0) * 1e3,
        )  # fmt: skip

    def _assemble(self, end_node: int, shot: dict[str, np.ndarray] | None, start: PlanStart,
                  parent: np.ndarray, prim: np.ndarray, root_samples: dict[int, dict[str, np.ndarray]],
                  nx: np.ndarray, ny: np.ndarray, nyaw: np.ndarray) -> dict[str, np.ndarray]:  # fmt: skip
        """Samples of the node chain root -> end_node, then the shot; resampled to equal time
        steps (dt = primitive_s / N_SUB)."""
        chain = []
        node = end_node
        while node > 0:
            chain.append(node)
            node = int(parent[node])
        chain.reverse()
        tb = self.table
        xs, ys, yaws, ks, vs, ts = [np.array([start.x])], [np.array([start.y])], [np.array([start.yaw])], [], [], [np.array([0.0])]
        t_now = 0.0
        first = True
        for node in chain:
            if node in root_samples:
                smp = root_samples[node]
                bx, by, byaw, bk, bv = smp["x"], smp["y"], smp["yaw"], smp["kappa"], smp["v"]
                ox, oy, oyaw = start.x, start.y, start.yaw
            else:
                pid = int(prim[node])
                bx, by, byaw, bk, bv = tb.x[pid], tb.y[pid], tb.yaw[pid], tb.kappa[pid], tb.v[pid]
                par = int(parent[node])
                ox, oy, oyaw = float(nx[par]), float(ny[par]), float(nyaw[par])
            c, s = math.cos(oyaw), math.sin(oyaw)
            if first:
                ks.append(bk[:1])
                vs.append(bv[:1])
                first = False
            seg_len = np.hypot(np.diff(bx), np.diff(by))
            dts = seg_len / np.maximum(0.5 * (bv[1:] + bv[:-1]), 1e-3)
            xs.append(ox + c * bx[1:] - s * by[1:])
            ys.append(oy + s * bx[1:] + c * by[1:])
            yaws.append(oyaw + byaw[1:])
            ks.append(bk[1:])
            vs.append(bv[1:])
            ts.append(t_now + np.cumsum(dts))
            t_now = float(ts[-1][-1])
        if first:
            ks.append(np.array([start.lateral_accel / max(start.speed, 1e-3) ** 2]))
            vs.append(np.array([start.speed]))
        if shot is not None and len(shot["x"]) > 0:
            px, py = float(xs[-1][-1]), float(ys[-1][-1])
            seg = np.hypot(np.diff(np.concatenate([[px], shot["x"]])), np.diff(np.concatenate([[py], shot["y"]])))
            xs.append(shot["x"])
            ys.append(shot["y"])
            yaws.append(shot["yaw"])
            ks.append(shot["kappa"])
            vs.append(shot["v"])
            ts.append(t_now + np.cumsum(seg / np.maximum(shot["v"], 1e-3)))
        t = np.concatenate(ts)
        x, y = np.concatenate(xs), np.concatenate(ys)
        yaw, k, v = np.unwrap(np.concatenate(yaws)), np.concatenate(ks), np.concatenate(vs)
        keep = np.concatenate([[True], np.diff(t) > 1e-9])
        t, x, y, yaw, k, v = t[keep], x[keep], y[keep], yaw[keep], k[keep], v[keep]
        dt = self.cfg.primitive_s / N_SUB
        if len(t) < 2:
            t = np.array([0.0, dt])
            x = np.array([start.x, start.x + dt * start.speed * math.cos(start.yaw)])
            y = np.array([start.y, start.y + dt * start.speed * math.sin(start.yaw)])
            yaw, k, v = np.full(2, start.yaw), np.zeros(2), np.full(2, start.speed)
        tt = np.arange(0.0, t[-1] + 1e-9, dt)
        if len(tt) < 2:
            tt = np.array([0.0, t[-1]])
            dt = float(t[-1])
        return {
            "dt": dt, "x": np.interp(tt, t, x), "y": np.interp(tt, t, y), "yaw": np.interp(tt, t, yaw),
            "kappa": np.interp(tt, t, k), "v": np.interp(tt, t, v),
        }  # fmt: skip
