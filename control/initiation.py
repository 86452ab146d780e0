"""Getting onto two wheels, planned: where and from which heading to begin a sharp turn.

A sharp-turn lift is a maneuver with an outcome: from the pose where the turn begins (at the
entry speed), the truck ends up balanced on two wheels somewhere ahead and to the left,
turned left by a large angle (on the MuJoCo twin ~150-200 deg: the tyres saturate near
g tan(phi_G), so the roll rises slowly while the truck yaws). ``LiftModel`` holds that
outcome in the frame of the entry pose. It comes from the plant's characterisation where
there is one (``scenarios/data/lift-<plant>.json``, made by ``skistunt characterise``: the
median over randomised runs of the controller's own lift), else from the nominal model
(``nominal_lift_model``, which knows no tyre saturation and predicts a quicker, smaller turn).

The approach is planned on four wheels (``plan_sharp_turn_approach``): turn to an entry
heading psi_L at the four-wheel limit, then drive straight while speeding up to the entry
speed and until ``start_s``; the lift then takes the truck to its exit pose. Among entry
headings every 10 deg either way, the one with the least total time -- approach, lift, and
the two-wheel planner's estimate from the exit pose to the target -- is taken, among those
whose approach and lift stay out of the obstacles (if none does, among those that enter them
least). Without a target the lift begins at once.

A lift's turn varies from run to run (on the twin by ~22 deg, ``LiftModel.turn_spread``):
the best candidates are ranked by the two-wheel planner's time averaged over the exits turned
one spread less, as the median, and one spread more, and an entry whose exit, turned one
spread more or less, has no way to the target (it would come out heading into an obstacle at
speed) is not taken while another candidate's has one.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from control.barriers import HocbfGains, roll_input_interval
from control.nominal import roll_drift, roll_gain
from control.params import TruckParams
from control.paths import PlannedPath
from control.planner import Disc
from control.turns import TurnSet

ENTRY_HEADING_STEP = math.radians(10.0)
# (exit x, y, yaw, exit speed) arrays -> estimated time [s] from there to the target
TimeToTarget = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class LiftModel:
    """Outcome of a sharp-turn lift entered at ``entry_speed`` [m/s]: heading change ``turn``
    [rad] (left > 0), exit position ``forward``, ``left`` [m] in the entry pose's frame,
    ``duration`` [s] from the turn's start until the truck is balanced again, ``exit_speed``
    [m/s], and the path on the way (``path_forward``, ``path_left`` [m], same frame) for the
    obstacle check; ``turn_spread`` [rad], the standard deviation of the turn over the plant's
    lifts (0: not known). ``source`` says where it came from."""

    entry_speed: float
    turn: float
    forward: float
    left: float
    duration: float
    exit_speed: float
    path_forward: tuple[float, ...] = ()
    path_left: tuple[float, ...] = ()
    turn_spread: float = 0.0
    source: str = "nominal model"


def lift_speed(p: TruckParams, steer: float, margin: float) -> float:
    """[m/s] Speed at which a sharp turn at ``steer`` lifts the inner wheels, times ``margin``:
    the steering torque must beat gravity at roll = -phi_G,
        v u_yaw > g tan(phi_G),  u_yaw = v tan(steer) / l1   =>   v^2 > g tan(phi_G) l1 / tan(steer)."""
    s = max(abs(steer), math.radians(5.0))
    return margin * math.sqrt(p.gravity * math.tan(p.phi_g) * p.wheelbase / math.tan(s))


def nominal_lift_model(
    p: TruckParams,
    entry_speed: float,
    steer: float,
    handover_roll: float,
    kp: float,
    kd: float,
    roll_max: float,
    roll_rate_max: float,
    steer_max: float,
    dt: float = 0.002,
) -> LiftModel:
    """The lift on the nominal model: the steer held until the roll passes ``handover_roll``,
    then the roll law (kp, kd) toward the balanced pose with the roll barriers (poles 8, 8)
    and the steering bound, at constant speed, until |roll| < 3 deg and |roll rate| < 10 deg/s
    (at most 4 s). Four wheels hold the truck at -phi_G until the steering torque lifts it."""
    roll, rate, yaw, x, y, t = -p.phi_g, 0.0, 0.0, 0.0, 0.0, 0.0
    gains = HocbfGains.from_poles(8.0, 8.0)
    balancing = False
    v = entry_speed
    xs, ys = [0.0], [0.0]
    while t < 4.0:
        if not balancing and roll >= handover_roll:
            balancing = True
        drift, gain = roll_drift(p, roll), roll_gain(p, roll, v)
        if balancing:
            u = (-drift - kp * roll - kd * rate) / gain
        else:
            u = v * math.tan(steer) / (p.wheelbase * math.cos(roll + p.phi_g))
        iv = roll_input_interval(
            roll, rate, drift, gain, roll_max=roll_max, roll_rate_max=roll_rate_max,
            phi_g=p.phi_g, gains=gains, rate_pole=8.0,
        )  # fmt: skip
        if iv.feasible:
            u = min(max(u, iv.lo), iv.hi)
        c = math.cos(roll + p.phi_g)
        st = max(-steer_max, min(steer_max, math.atan(u * p.wheelbase * c / v)))
        u = v * math.tan(st) / (p.wheelbase * c)
        acc = drift + gain * u
        if roll <= -p.phi_g + 1e-12 and acc < 0.0:
            acc, rate = 0.0, 0.0
        rate += acc * dt
        roll = max(roll + rate * dt, -p.phi_g)
        yaw += u * dt
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        t += dt
        if len(xs) < 1 + int(t / 0.1):
            xs.append(x)
            ys.append(y)
        if balancing and abs(roll) < math.radians(3.0) and abs(rate) < math.radians(10.0):
            break
    xs.append(x)
    ys.append(y)
    return LiftModel(entry_speed, yaw, x, y, t, v, tuple(xs), tuple(ys), "nominal model")


@dataclass(frozen=True)
class Approach:
    """The planned four-wheel approach (``path``, whose last sample is where the sharp turn
    begins), the entry heading, and the estimated time [s] to the target it leads to."""

    path: PlannedPath
    entry_yaw: float
    estimate_s: float


def _arc_then_straight(
    x: float, y: float, yaw: float, v: float, turn: float, radius: float, straight: float,
    v_end: float, accel: float, dt: float, t0: float,
) -> PlannedPath:  # fmt: skip
    """Samples every ``dt`` of: an arc turning ``turn`` [rad] (sign = side) at ``radius`` and
    speed v, then ``straight`` [m] accelerating from v to v_end at ``accel``."""
    pts = []
    side = 1.0 if turn >= 0 else -1.0
    arc_len = radius * abs(turn)
    n_arc = max(int(arc_len / max(v * dt, 1e-3)), 0)
    cx, cy = x - side * radius * math.sin(yaw), y + side * radius * math.cos(yaw)
    for i in range(n_arc + 1):
        th = yaw + turn * i / max(n_arc, 1)
        pts.append((cx + side * radius * math.sin(th), cy - side * radius * math.cos(th), th, side / radius if n_arc else 0.0, v))
    ex, ey, eyaw = pts[-1][0], pts[-1][1], yaw + turn
    s, vel = 0.0, v
    while s < straight - 1e-9:
        vel_next = min(v_end, vel + accel * dt) if v_end > vel else vel
        s = min(straight, s + 0.5 * (vel + vel_next) * dt)
        vel = vel_next
        pts.append((ex + s * math.cos(eyaw), ey + s * math.sin(eyaw), eyaw, 0.0, vel))
    if len(pts) < 2:
        pts.append((ex + 1e-3 * math.cos(eyaw), ey + 1e-3 * math.sin(eyaw), eyaw, 0.0, v))
    a = np.array(pts)
    return PlannedPath.from_arrays(t0, dt, a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], kind="approach")


def plan_sharp_turn_approach(
    t_now: float,
    x: float,
    y: float,
    yaw: float,
    speed: float,
    start_s: float,
    four_wheel: TurnSet,
    lift: LiftModel,
    discs: tuple[Disc, ...],
    time_to_target: TimeToTarget | None,
    dt: float = 0.05,
    refine: Callable[[float, float, float, float], float] | None = None,
    refine_best: int = 3,
) -> Approach:
    """The approach of the module docstring from the pose (x, y, yaw) at ``speed`` [m/s] at
    time ``t_now`` [s]. ``time_to_target`` estimates the time from the lift's exit pose to the
    target (None: no target, the lift begins as soon as speed and time allow, straight ahead).
    ``refine`` (exit x, y, yaw, speed -> time [s], inf if no way): the ``refine_best``
    candidates with the best estimates are ranked by it instead (a lower bound cannot tell an
    exit that heads into an obstacle at speed from one that can still turn away)."""
    v = max(speed, 0.5)
    v_entry = lift.entry_speed
    accel = four_wheel.accel_max
    t_speed = max(0.0, (v_entry - v) / accel)
    d_speed = max(0.0, (v_entry * v_entry - v * v) / (2.0 * accel))
    if time_to_target is None:
        wait = max(0.0, start_s - t_now - t_speed)
        straight = d_speed + wait * max(v_entry, v)
        path = _arc_then_straight(x, y, yaw, v, 0.0, 1.0, max(straight, 0.0), v_entry, accel, dt, t_now)
        return Approach(path, yaw, t_speed + wait)
    radius = four_wheel.turn_radius(v, True)
    turns = np.arange(-math.pi, math.pi + 1e-9, ENTRY_HEADING_STEP)
    t_turn = radius * np.abs(turns) / v
    wait = np.maximum(0.0, start_s - t_now - t_turn - t_speed)
    straight = d_speed + wait * max(v_entry, v)
    t_approach = t_turn + t_speed + wait
    side = np.where(turns >= 0, 1.0, -1.0)
    entry_yaw = yaw + turns
    # entry point: end of the arc, then the straight
    cx = x - side * radius * math.sin(yaw)
    cy = y + side * radius * math.cos(yaw)
    ax = cx + side * radius * np.sin(entry_yaw)
    ay = cy - side * radius * np.cos(entry_yaw)
    c, s = np.cos(entry_yaw), np.sin(entry_yaw)
    px, py = ax + straight * c, ay + straight * s
    exit_x = px + lift.forward * c - lift.left * s
    exit_y = py + lift.forward * s + lift.left * c
    exit_yaw = entry_yaw + lift.turn
    total = t_approach + lift.duration + time_to_target(
        exit_x, exit_y, exit_yaw, np.full(turns.shape, lift.exit_speed)
    )
    intrusion = _approach_intrusion(x, y, yaw, turns, radius, side, straight, px, py, c, s, lift, discs)
    free = intrusion <= 0.0
    if not np.any(free):
        # every entry's approach or lift enters a disc (an obstacle close ahead): take the ones
        # that enter it least, within 0.1 m, rather than the straight one by default
        free = intrusion <= float(np.min(intrusion)) + 0.1
    total = np.where(free, total, np.inf)
    if refine is not None and np.any(np.isfinite(total)):
        total = _refined(total, t_approach + lift.duration, exit_x, exit_y, exit_yaw, lift, refine, refine_best)
    i = int(np.argmin(total)) if np.any(np.isfinite(total)) else int(np.argmin(np.abs(turns)))
    path = _arc_then_straight(
        x, y, yaw, v, float(turns[i]), radius, float(straight[i]), v_entry, accel, dt, t_now
    )
    return Approach(path, float(entry_yaw[i]), float(total[i]))


def _refined(
    estimate: np.ndarray, base: np.ndarray, exit_x: np.ndarray, exit_y: np.ndarray,
    exit_yaw: np.ndarray, lift: LiftModel, refine: Callable[[float, float, float, float], float],
    n_best: int,
) -> np.ndarray:  # fmt: skip
    """Candidates' totals: the ``n_best`` best by ``estimate`` whose exit the two-wheel planner
    plans through, at ``base`` + that plan's time; the others inf. Where the lift's turn is
    known to vary (``lift.turn_spread`` sigma > 0) the plan's time is its mean over the exits
    turned -sigma, 0 and +sigma: an exit that is fast only if the lift turns as the median
    does (one that needs a turn on the weak side, which a lift turned sigma more makes twice as
    long) loses to one that is good whichever way the lift goes. A candidate with no plan from
    one of those exits is passed over for the next one (at most 3 ``n_best`` looked at); if
    none passes, the median-exit plans of the first ``n_best`` stand, and if none of those has
    a plan either, the estimates."""
    order = [int(j) for j in np.argsort(estimate) if np.isfinite(estimate[j])]
    out = np.full(estimate.shape, np.inf)
    fallback: dict[int, float] = {}
    accepted = 0
    for j in order[: 3 * n_best]:
        x, y, yaw = float(exit_x[j]), float(exit_y[j]), float(exit_yaw[j])
        t = refine(x, y, yaw, lift.exit_speed)
        if len(fallback) < n_best:
            fallback[j] = t
        if not math.isfinite(t):
            continue
        if lift.turn_spread > 0:
            spread = [refine(x, y, yaw + k * lift.turn_spread, lift.exit_speed) for k in (-1.0, 1.0)]
            if not all(math.isfinite(ts) for ts in spread):
                continue
            t = (t + sum(spread)) / 3.0
        out[j] = base[j] + t
        accepted += 1
        if accepted == n_best:
            break
    if accepted == 0:
        if not any(math.isfinite(t) for t in fallback.values()):
            return estimate  # no exit planned through: the lower bounds are all there is
        for j, t in fallback.items():
            out[j] = base[j] + t
    return out


def _approach_intrusion(
    x: float, y: float, yaw: float, turns: np.ndarray, radius: float, side: np.ndarray,
    straight: np.ndarray, px: np.ndarray, py: np.ndarray, c: np.ndarray, s: np.ndarray,
    lift: LiftModel, discs: tuple[Disc, ...],
) -> np.ndarray:  # fmt: skip
    """Per candidate: how deep [m] the arc, the straight or the lift's path enters a disc at
    its deepest sample (<= 0: it stays out)."""
    if not discs:
        return np.zeros(turns.shape)
    frac = np.linspace(0.0, 1.0, 9)[None, :]
    th = yaw + turns[:, None] * frac
    cx = (x - side * radius * math.sin(yaw))[:, None]
    cy = (y + side * radius * math.cos(yaw))[:, None]
    arc_x = cx + side[:, None] * radius * np.sin(th)
    arc_y = cy - side[:, None] * radius * np.cos(th)
    sx = arc_x[:, -1:] + straight[:, None] * frac * c[:, None]
    sy = arc_y[:, -1:] + straight[:, None] * frac * s[:, None]
    lf = np.array(lift.path_forward or (0.0, lift.forward))[None, :]
    ll = np.array(lift.path_left or (0.0, lift.left))[None, :]
    lx = px[:, None] + lf * c[:, None] - ll * s[:, None]
    ly = py[:, None] + lf * s[:, None] + ll * c[:, None]
    allx = np.concatenate([arc_x, sx, lx], axis=1)
    ally = np.concatenate([arc_y, sy, ly], axis=1)
    depth = np.full(turns.shape, -np.inf)
    for d in discs:
        r = float(d.radius(lift.entry_speed))  # the approach runs at about the entry speed
        dist = np.sqrt(np.min((allx - d.x) ** 2 + (ally - d.y) ** 2, axis=1))
        depth = np.maximum(depth, r - dist)
    return depth
