"""Run metrics: the keys of ``summary.json`` (DESIGN.md section 4) from a trajectory.

The trajectory is a dict of equal-length 1-D arrays, one row per control cycle, in SI
units and radians. Columns used (all optional except ``t``, ``x``, ``y``; a missing
column makes the metrics that need it ``None``, written as ``null``):

    t [s], x, y [m] (rear contact point C2), roll [rad], roll_rate [rad/s], speed [m/s],
    steer [rad], yaw_rate [rad/s], h_obs_min [m^2] (smallest obstacle barrier value the
    controller saw), h_roll, h_roll_rate, slack_sum (sum of barrier slacks that cycle),
    cycle_ms [ms], u_yaw_plan, u_yaw_applied [rad/s], filter_active, two_wheel,
    training_wheel, collided, rolled_over (bool), ref_x, ref_y [m].

"Two-wheel phase" = rows with ``two_wheel`` true (all rows if the column is missing and
the start is two-wheel, none if it is four-wheel). Row durations are forward
differences of ``t`` (the last row repeats the median step), so ``two_wheel_s`` and
``training_wheel_s`` add up to at most ``sim_s``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from control.config import BarrierConfig, ControllerConfig
from scenarios.spec import ScenarioSpec

SLACK_EPS = 1e-6  # a cycle "used slack" when slack_sum exceeds this
MIN_CURVATURE_SPEED = 0.1  # [m/s] below this |yaw_rate / v| is not a curvature
ROLL_BOUND_TOL_DEG = 0.5  # roll_max_exceeded tolerates this much [deg] (sampling, slack)

# ``failure_reason`` values, in the order they are tried: the first that applies is the
# reason. Safety first (what happened to the truck), then a run cut short (its success
# criteria were never given the chance), then the success criteria themselves.
FAILURE_REASONS: tuple[str, ...] = (
    "collision",  # collided
    "rollover",  # rolled_over
    "diverged",  # the simulation diverged (the runner's error says so)
    "interrupted",  # Ctrl-C
    "initiation-timeout",  # a four-wheel start's sharp turn or ramp never put it on two wheels
    "error",  # any other error that ended the run
    "goal-not-reached",  # a goal scenario, goal never within goal.tolerance_m
    "tracking-error",  # a line scenario, final tracking error above reference.tolerance_m
    "not-on-two-wheels",  # less than success.min_two_wheel_s on two wheels
    "no-data",  # no control cycle ran
)


def _col(traj: Mapping[str, Any], name: str) -> np.ndarray | None:
    if name not in traj:
        return None
    return np.asarray(traj[name])


def _bool_col(traj: Mapping[str, Any], name: str, n: int) -> np.ndarray | None:
    c = _col(traj, name)
    if c is None:
        return None
    c = c.astype(bool)
    return c if len(c) == n else None


def _fmin(a: np.ndarray | None) -> float | None:
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.min()) if a.size else None


def _fmax(a: np.ndarray | None) -> float | None:
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def row_durations(t: np.ndarray) -> np.ndarray:
    """Duration [s] of each row: t[i+1] - t[i], the last row the median step."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return t
    if t.size == 1:
        return np.array([ControllerConfig.dt])
    d = np.diff(t)
    return np.append(d, np.median(d))


def obstacle_clearance(spec: ScenarioSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray | None:
    """Distance [m] from (x, y) to the nearest obstacle EDGE (|r - c| - R; R_eps not
    subtracted), per row; None without obstacles."""
    if not spec.obstacles:
        return None
    d = [np.hypot(x - o.x, y - o.y) - o.radius for o in spec.obstacles]
    return np.min(np.vstack(d), axis=0)


def geometric_h(spec: ScenarioSpec, x: np.ndarray, y: np.ndarray) -> np.ndarray | None:
    """The paper's obstacle barrier without margin, min over obstacles of
    |r - c|^2 - (R + R_eps)^2 [m^2], per row (the form Table II's h_min fits)."""
    if not spec.obstacles:
        return None
    h = [(x - o.x) ** 2 + (y - o.y) ** 2 - (o.radius + o.buffer) ** 2 for o in spec.obstacles]
    return np.min(np.vstack(h), axis=0)


def reference_xy(spec: ScenarioSpec, traj: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """Reference point per row: ref_x/ref_y columns if present, else from the spec."""
    t = np.asarray(traj["t"], dtype=float)
    rx, ry = _col(traj, "ref_x"), _col(traj, "ref_y")
    if rx is not None and ry is not None:
        return rx.astype(float), ry.astype(float)
    if spec.reference is not None:
        r = spec.reference
        return r.x0 + r.vx * t, r.y0 + r.vy * t
    assert spec.goal is not None
    return np.full_like(t, spec.goal.x), np.full_like(t, spec.goal.y)


def _event_kinds(events: Iterable[Any]) -> set[str]:
    kinds = set()
    for ev in events:
        kind = ev.get("kind") if isinstance(ev, Mapping) else getattr(ev, "kind", None)
        if kind:
            kinds.add(str(kind))
    return kinds


def arrival(
    spec: ScenarioSpec, t: np.ndarray, x: np.ndarray, y: np.ndarray, two_wheel: np.ndarray | None = None
) -> tuple[float | None, float | None, float | None]:
    """(arrival_s, straight_line_s, arrival_ratio) of a goal scenario.

    arrival_s [s]: the time ``t`` of the first row with C2 within ``goal.tolerance_m`` of
    the goal (the run starts at t = 0), on two wheels if the scenario has an initiation (a
    stunt's goal counts on two wheels; ``two_wheel`` per row), None if never. straight_line_s [s]:
    |goal - start| / vehicle.speed_mps, the time of a straight drive at the cruise speed.
    arrival_ratio: arrival_s / straight_line_s (None unless reached, or for a goal on the
    start). All three None without a goal (line or free references).
    """
    if spec.goal is None:
        return None, None, None
    g = spec.goal
    straight_s = math.hypot(g.x - spec.start.x, g.y - spec.start.y) / spec.vehicle.speed_mps
    at_goal = np.hypot(x - g.x, y - g.y) <= g.tolerance_m
    if spec.initiation.kind != "none" and two_wheel is not None and two_wheel.shape == at_goal.shape:
        at_goal &= two_wheel.astype(bool)
    inside = np.flatnonzero(at_goal) if t.size else []
    if len(inside) == 0:
        return None, straight_s, None
    arrival_s = float(t[inside[0]])
    ratio = arrival_s / straight_s if straight_s > 0.0 else None
    return arrival_s, straight_s, ratio


def failure_reason(
    *,
    n_cycles: int,
    collided: bool,
    rolled_over: bool,
    interrupted: bool,
    error: str | None,
    reached_goal: bool | None,
    tracked_reference: bool | None,
    two_wheel_ok: bool,
    success: bool,
    initiation_timed_out: bool = False,
) -> str | None:
    """The first of :data:`FAILURE_REASONS` that applies; None for a successful run.

    "diverged" is told from other errors by the runner's message ("... diverged ...")."""
    if success:
        return None
    checks = (
        ("collision", collided),
        ("rollover", rolled_over),
        ("diverged", error is not None and "diverged" in error.lower()),
        ("interrupted", interrupted),
        ("initiation-timeout", initiation_timed_out),
        ("error", error is not None),
        ("goal-not-reached", reached_goal is False),
        ("tracking-error", tracked_reference is False),
        ("not-on-two-wheels", not two_wheel_ok),
        ("no-data", n_cycles == 0),
    )
    return next((name for name, applies in checks if applies), "error")


def summarize(
    spec: ScenarioSpec,
    trajectory: Mapping[str, Any],
    events: Iterable[Any] = (),
    *,
    plant: str,
    seed: int,
    cbf: bool,
    gp: bool,
    wall_s: float,
    interrupted: bool = False,
    error: str | None = None,
) -> dict[str, Any]:
    """Every ``summary.json`` key (units in the key names; angles in degrees):

    scenario, plant, seed, horizon, speed_mps: what ran.
    success: the target met (reached_goal, tracked_reference, or nothing to meet for a
        "free" reference), at least success.min_two_wheel_s on two wheels (two_wheel_ok),
        not collided, not rolled_over, not interrupted, and no error.
    reached_goal: C2 came within goal.tolerance_m of the goal at some row (None for line
        references). tracked_reference: final |r - r_d| <= reference.tolerance_m (None
        for goals). final_distance_to_goal_m, tracking_rms_m, final_tracking_error_m.
    collided: any ``collided`` row, a "collision" event, or C2 inside an obstacle.
    rolled_over: any ``rolled_over`` row or a "rollover" event.
    min_clearance_m: min distance from C2 to any obstacle edge (R, not R + R_eps).
    min_h: min of the controller's h_obs_min column [m^2] (geometric if absent);
        min_h_geometric: min of |r - c|^2 - (R + R_eps)^2 [m^2]; min_h_roll, min_h_roll_rate.
    max_abs_roll_deg, max_roll_deg (signed, toward rollover): over the two-wheel rows in
        the balance phase (after an initiation's handover). max_abs_curvature [1/m]
        (|yaw_rate / speed|, speed >= 0.1 m/s): over the two-wheel phase.
        roll_max_exceeded: max_roll_deg > roll_max_deg + 0.5. roll_tracking_rms_deg: rms of
        the observed roll (the controller's frame, in which the BEM target is computed; the
        true roll for a trajectory without that column) against the BEM target over those
        rows from ROLL_TRACKING_SETTLE_S after the first of them (:func:`roll_tracking_rms_deg`).
    max_roll_rate_deg_s: max |roll_rate| over the whole run (a ramp's or a sharp turn's launch
        included); max_roll_rate_balance_deg_s: over the balance phase from its first row
        inside the roll-rate bound (:func:`_balance_roll_rate_max`); max_abs_steer_deg.
    two_wheel_s, training_wheel_s, sim_s [s]; first_two_wheel_s: first two-wheel row time.
    cycle_ms_median, cycle_ms_p95 [ms]; wall_s [s]; n_cycles.
    slack_cycles (rows with slack_sum > 1e-6), max_slack.
    filter_active_cycles, max_certified_gap (max |u_yaw_plan - u_yaw_applied| [rad/s]).
    cbf, gp, cbf_gains, roll_max_deg, roll_rate_max_deg_s: settings used.
    interrupted, error.
    arrival_s, straight_line_s, arrival_ratio: see :func:`arrival` (goal scenarios).
    failure_reason: None on success, else one of :data:`FAILURE_REASONS` (the first that
        applies, see :func:`failure_reason`).
    """
    t = np.asarray(trajectory.get("t", np.zeros(0)), dtype=float)
    n = t.size
    x = np.asarray(trajectory.get("x", np.zeros(n)), dtype=float)
    y = np.asarray(trajectory.get("y", np.zeros(n)), dtype=float)
    dur = row_durations(t)
    kinds = _event_kinds(events)

    two = _bool_col(trajectory, "two_wheel", n)
    if two is None:
        two = np.full(n, spec.start.mode == "two-wheel")
    tw = _bool_col(trajectory, "training_wheel", n)
    coll = _bool_col(trajectory, "collided", n)
    roll_over = _bool_col(trajectory, "rolled_over", n)
    collided = bool(coll is not None and coll.any()) or "collision" in kinds
    clearance = obstacle_clearance(spec, x, y) if n else None
    # C2 inside an obstacle is a collision on either plant (on the twin a wheel is there),
    # whatever the plant's flags say.
    collided = collided or bool(clearance is not None and np.nanmin(clearance) < 0.0)
    rolled_over = bool(roll_over is not None and roll_over.any()) or "rollover" in kinds

    # Goal / reference.
    reached_goal = tracked = None
    final_goal = tracking_rms = final_track = None
    if n and spec.goal is not None:
        dist = np.hypot(x - spec.goal.x, y - spec.goal.y)
        at_goal = dist <= spec.goal.tolerance_m
        if spec.initiation.kind != "none" and "two_wheel" in trajectory:
            at_goal &= trajectory["two_wheel"].astype(bool)  # a stunt's goal counts on two wheels
        reached_goal = bool(np.any(at_goal))
        final_goal = float(dist[-1])
    elif spec.goal is not None:
        reached_goal = False
    free = spec.reference is not None and spec.reference.kind == "free"
    if free:
        pass  # no planar target: tracked_reference stays None
    elif n and spec.reference is not None:
        rx, ry = reference_xy(spec, trajectory)
        err = np.hypot(x - rx, y - ry)
        tracking_rms = float(np.sqrt(np.nanmean(err**2)))
        final_track = float(err[-1])
        tracked = bool(final_track <= spec.reference.tolerance_m)
    elif spec.reference is not None:
        tracked = False

    two_wheel_s = float(dur[two].sum()) if n else 0.0
    two_wheel_ok = two_wheel_s >= spec.success.min_two_wheel_s - 1e-9
    success = (
        bool(reached_goal or tracked or (free and n > 0))
        and two_wheel_ok
        and not collided
        and not rolled_over
        and not interrupted
        and error is None
    )

    # Obstacles.
    h_geo = geometric_h(spec, x, y) if n else None
    h_ctrl = _col(trajectory, "h_obs_min")
    min_h = _fmin(h_ctrl) if spec.obstacles else None
    if min_h is None and h_geo is not None:
        min_h = _fmin(h_geo)

    # Roll and curvature over the two-wheel phase, after the balance law took over: during
    # an initiation the truck is on two wheels while its roll still rises from -phi_G.
    roll = _col(trajectory, "roll")
    max_abs_roll = max_roll = None
    balanced = _bool_col(trajectory, "phase_balance", n)
    up = two & balanced if balanced is not None else two
    if roll is not None and up.any():
        r2 = np.degrees(roll.astype(float)[up])
        max_abs_roll = _fmax(np.abs(r2))
        max_roll = _fmax(r2)
    # the target is computed in the controller's frame, from the observed roll: a plant whose
    # observation is offset from the truth (a phi_G calibration error) would otherwise show
    # that constant, which no controller can see, as tracking error
    roll_seen = _col(trajectory, "roll_observed")
    roll_tracking = roll_tracking_rms_deg(
        t, roll_seen if roll_seen is not None else roll, _col(trajectory, "roll_target"), up
    )
    yaw_rate, speed = _col(trajectory, "yaw_rate"), _col(trajectory, "speed")
    max_curv = None
    if yaw_rate is not None and speed is not None:
        sel = two & (np.abs(speed) >= MIN_CURVATURE_SPEED)
        if sel.any():
            max_curv = _fmax(np.abs(yaw_rate[sel] / speed[sel]))
    roll_rate = _col(trajectory, "roll_rate")
    rate_deg = np.degrees(np.abs(roll_rate.astype(float))) if roll_rate is not None else None
    steer = _col(trajectory, "steer")

    slack = _col(trajectory, "slack_sum")
    cycle = _col(trajectory, "cycle_ms")
    cyc = cycle[np.isfinite(cycle)] if cycle is not None else np.zeros(0)
    plan, applied = _col(trajectory, "u_yaw_plan"), _col(trajectory, "u_yaw_applied")
    gap = _fmax(np.abs(plan - applied)) if plan is not None and applied is not None else None
    filt = _bool_col(trajectory, "filter_active", n)

    first_two = float(t[np.argmax(two)]) if two.any() else None
    arrival_s, straight_s, arrival_ratio = arrival(spec, t, x, y, two)
    reason = failure_reason(
        n_cycles=n,
        collided=collided,
        rolled_over=rolled_over,
        interrupted=interrupted,
        error=error,
        reached_goal=reached_goal,
        tracked_reference=None if free else tracked,
        two_wheel_ok=two_wheel_ok,
        success=success,
        initiation_timed_out="initiation-timeout" in kinds,
    )
    cbf_gains = spec.controller.get("cbf_gains", BarrierConfig.cbf_gains)

    return {
        "scenario": spec.name,
        "plant": plant,
        "seed": int(seed),
        "horizon": spec.horizon,
        "speed_mps": spec.vehicle.speed_mps,
        "success": success,
        "reached_goal": reached_goal,
        "tracked_reference": tracked,
        "collided": collided,
        "rolled_over": rolled_over,
        "interrupted": bool(interrupted),
        "error": error,
        "failure_reason": reason,
        "arrival_s": arrival_s,
        "straight_line_s": straight_s,
        "arrival_ratio": arrival_ratio,
        "min_clearance_m": _fmin(clearance),
        "min_h": min_h,
        "min_h_geometric": _fmin(h_geo),
        "min_h_roll": _fmin(_col(trajectory, "h_roll")),
        "min_h_roll_rate": _fmin(_col(trajectory, "h_roll_rate")),
        "max_abs_roll_deg": max_abs_roll,
        "max_roll_deg": max_roll,
        "roll_max_exceeded": bool(
            max_roll is not None and max_roll > spec.safety.roll_max_deg + ROLL_BOUND_TOL_DEG
        ),
        "max_abs_curvature": max_curv,
        "roll_tracking_rms_deg": roll_tracking,
        "max_roll_rate_deg_s": _fmax(rate_deg) if rate_deg is not None else None,
        "max_roll_rate_balance_deg_s": _balance_roll_rate_max(
            rate_deg, balanced, spec.safety.roll_rate_max_deg_s
        ),
        "max_abs_steer_deg": (
            _fmax(np.degrees(np.abs(steer.astype(float)))) if steer is not None else None
        ),
        "two_wheel_s": two_wheel_s,
        "min_two_wheel_s": spec.success.min_two_wheel_s,
        "two_wheel_ok": bool(two_wheel_ok),
        "training_wheel_s": float(dur[tw].sum()) if tw is not None and n else 0.0,
        "first_two_wheel_s": first_two,
        "sim_s": float(t[-1] - t[0] + dur[-1]) if n else 0.0,
        "wall_s": float(wall_s),
        "n_cycles": int(n),
        "cycle_ms_median": float(np.median(cyc)) if cyc.size else None,
        "cycle_ms_p95": float(np.percentile(cyc, 95)) if cyc.size else None,
        "slack_cycles": int(np.sum(slack > SLACK_EPS)) if slack is not None else 0,
        "max_slack": _fmax(slack) if slack is not None and slack.size else 0.0,
        "filter_active_cycles": int(filt.sum()) if filt is not None else 0,
        "max_certified_gap": gap,
        "tracking_rms_m": tracking_rms,
        "final_tracking_error_m": final_track,
        "final_distance_to_goal_m": final_goal,
        "cbf": bool(cbf),
        "gp": bool(gp),
        "cbf_gains": cbf_gains,
        "roll_max_deg": spec.safety.roll_max_deg,
        "roll_rate_max_deg_s": spec.safety.roll_rate_max_deg_s,
    }


def _balance_roll_rate_max(
    rate_deg: np.ndarray | None, balanced: np.ndarray | None, bound_deg_s: float
) -> float | None:
    """max of |roll rate| ``rate_deg`` [deg/s] over the balance phase's rows from the first
    of them inside ``bound_deg_s``: the roll-rate barrier keeps the roll rate in a set it has entered, and a
    launch (ramp, sharp turn) hands over at up to ~110 deg/s on the twin, which is the
    initiation's and the barrier then brings down. A later pass, a touch-down included,
    counts. None without balanced rows or without one inside the bound."""
    if rate_deg is None or balanced is None or not balanced.any():
        return None
    inside = np.flatnonzero(balanced & (rate_deg <= bound_deg_s))
    if inside.size == 0:
        return None
    return _fmax(rate_deg[inside[0]:][balanced[inside[0]:]])


# the handover's transient (roll rising from the lift or ramp) is over by then
ROLL_TRACKING_SETTLE_S = 3.0


def roll_tracking_rows(t: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The rows roll tracking is measured on: those of ``up`` (two wheels, balance phase) from
    ``ROLL_TRACKING_SETTLE_S`` after the first of them (all False if there is none)."""
    if not up.any():
        return np.zeros_like(up, dtype=bool)
    return up & (t >= t[np.argmax(up)] + ROLL_TRACKING_SETTLE_S)


def roll_tracking_rms_deg(
    t: np.ndarray, roll: np.ndarray | None, target: np.ndarray | None, up: np.ndarray
) -> float | None:
    """[deg] rms of roll - roll_target [rad columns] over the rows ``up`` (two wheels, balance
    phase) from ``ROLL_TRACKING_SETTLE_S`` after the first such row: how well the roll law
    holds the BEM's equilibrium, the quantity the GP's roll residual is there to improve.
    None without the columns or such rows."""
    if roll is None or target is None or not up.any():
        return None
    sel = roll_tracking_rows(t, up)
    err = (roll.astype(float) - target.astype(float))[sel]
    err = err[np.isfinite(err)]
    return float(np.degrees(np.sqrt(np.mean(err**2)))) if err.size else None


def is_finite_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
