"""The paper's Algorithm 1 as one object: planar CBF-MPC -> BEM -> roll law -> safety
filter -> steering. It never logs: every cycle returns a ``Diagnostics`` value.

Phases (``Diagnostics.phase``):
* "four-wheel": before the initiation on a four-wheel start. The MPC plans the planar
  motion; its yaw rate is bounded to half of what would lift the inner wheels
  (|u_yaw| <= 0.5 g tan(phi_G) / v) and converted to steering at roll = -phi_G.
* "initiate": from ``initiation.start_s`` a sharp turn (steer = initiation.steer) lifts the
  truck; the roll barriers filter it like any other input.
* "balance": once roll >= ``initiation.handover_roll`` (about -25 deg, DESIGN 2b: holding
  the steer after lift-off rolls the truck over), or from the start on a two-wheel start.

Head-on tie-break (DESIGN 2 item 3): when an obstacle that matters lies within
``tie_break_width`` x rho of the heading line, the nominal yaw rate gets a bias to the LEFT
(u_yaw > 0). Left is the safer side for a truck on its right wheels: a left turn is balanced
by leaning toward the lifted side (roll < 0), away from the rollover side.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from control.barriers import (
    HocbfGains,
    head_on_alignment,
    obstacle_barrier,
    roll_barrier,
    roll_input_interval,
    roll_rate_barrier,
    sigma_margin,
)
from control.bem import bem_gradient, bem_newton
from control.config import ControllerConfig
from control.mpc import (
    MpcObstacle,
    MpcProblem,
    RollLoopModel,
    build_mpc_qp,
    kinematic_turn_model,
    mpc_shape,
)
from control.nominal import balance_roll_closed_form, roll_drift, roll_gain
from control.params import TruckParams
from control.pursuit import (
    goal_is_inside_turn,
    left_pass_is_easier,
    shorter_turn_side,
    turn_miss_distance,
)
from control.qp import SOLUTION_STATUSES, make_qp_solver
from control.residual import ResidualModel, ResidualQuery, ZeroResidual
from control.roll_law import SteerCommand, roll_law_yaw_rate, scheduled_gains, steer_for_yaw_rate
from twin.interface import Command, Obstacle, TruckState

Phase = Literal["four-wheel", "initiate", "balance"]

# [m] ties between the left and right goal approach go left (the larger roll margin).
GOAL_SIDE_LEFT_BIAS_M = 0.5
# [m] the other side's approach must be this much shorter before the choice flips: near a
# tie the two costs cross back and forth as the truck moves, and a plan that alternates
# between a left loop and "straight, then right" never gets anywhere.
GOAL_SIDE_HYSTERESIS_M = 2.0
# A limit turn that passes the goal within this fraction of its tolerance counts as
# reaching it (the other half is for the roll loop's lag behind the plan).
GOAL_BRUSH_FRACTION = 0.5
# A line's pursuit point that was ahead counts as ahead until it is this far past abeam
# [rad]: coming out of a hard left dodge the roll law's own recovery (it steers further
# left to raise the roll) swings a slow truck 40-50 deg past the plan, the point slips just
# behind it, and the U-turn rule then looped round the obstacle (twin-slalom at 1.5 m/s).
LINE_AHEAD_HYSTERESIS = math.radians(25.0)


@dataclass(frozen=True)
class Reference:
    """Goal point, a straight line r_d(t) = r0 + v_d t, or "free" (no planar target: drive
    straight, balanced; obstacles still count). ``speed`` [m/s] is the cruise speed (for a
    line: |v_d|)."""

    kind: Literal["goal", "line", "free"]
    speed: float
    goal: tuple[float, float] = (0.0, 0.0)
    origin: tuple[float, float] = (0.0, 0.0)
    velocity: tuple[float, float] = (0.0, 0.0)

    def point(self, t: float) -> np.ndarray:
        if self.kind == "goal":
            return np.array(self.goal)
        if self.kind == "free":
            return np.array((math.nan, math.nan))
        return np.array(self.origin) + t * np.array(self.velocity)


@dataclass(frozen=True)
class InitiationPlan:
    kind: Literal["none", "sharp-turn", "ramp"] = "none"
    start_s: float = 0.0
    steer: float = math.radians(30.0)  # [rad], > 0 = left (lifts the left wheels)
    handover_roll: float = math.radians(-25.0)  # [rad]
    speed_up_s: float = 1.5  # [s] before start_s the truck speeds up to the lift speed
    lift_speed_margin: float = 1.2  # times the speed at which the turn just lifts
    # Closed loop on the lift: the model's lift speed is a guess (tyre slip, Ackermann and
    # the CoM's own path raise it on the twin, DESIGN 2b), so while the turn has not lifted
    # the wheels by ``lift_detect_roll`` the speed command rises at ``lift_speed_ramp``
    # [m/s^2], up to ``max_lift_speed`` [m/s]; once they lift it holds.
    lift_speed_ramp: float = 1.0
    max_lift_speed: float = 5.5
    lift_detect_roll: float = math.radians(3.0)  # [rad] above -phi_G
    # [s] on four wheels the truck holds its heading until then: a ramp lies on the straight
    # path from the start (scenarios.spec.ramp), and a turn toward a goal would miss it
    straight_until_s: float = 0.0
    # [rad] Aim the sharp turn. The lift and the roll's recovery after the handover turn the
    # truck by ~150-200 deg toward the steer (twin-slalom, 20 seeds: 88-130 deg by the
    # handover, 1.4 s later 132-168; a slow lift, 189 and 217). With a line or goal straight
    # ahead it then faces away from it and turns back in a loop (twin-slalom: ~5 s, 20 m
    # behind the line at 2.26 m/s, 30 m at 2.8). So in the last ``pre_turn_window_s`` before
    # start_s the truck, still on four wheels, turns to the target's heading minus this
    # (away from the steer side), at ``pre_turn_gain`` [1/s] on the heading error, at most
    # the four-wheel band's yaw rate. 0: no pre-turn.
    pre_turn: float = 0.0
    pre_turn_window_s: float = 2.0
    pre_turn_gain: float = 2.5


@dataclass(frozen=True)
class Diagnostics:
    """One control cycle, for telemetry. Angles in radians, times in ms."""

    phase: Phase
    u_plan: tuple[float, float]  # MPC-certified [u_v, u_yaw] at step 0
    u_yaw_roll_law: float  # roll law output before the filter [rad/s]
    u_yaw_applied: float  # after the roll-barrier filter [rad/s]
    filter_active: bool
    filter_infeasible: bool
    roll_target: float  # BEM roll_e [rad]
    roll_target_rate: float
    bem_iterations: int
    h_obs: tuple[float, ...]  # obstacle barrier at the current state [m^2]
    h_roll: float
    h_roll_rate: float
    psi_obs_min: float  # smallest HOCBF value along the plan
    slack: float  # sum of slacks used
    slack_max: float
    gp_mean: tuple[float, float, float]
    gp_sigma: tuple[float, float, float]
    margin_m: float  # sigma margin added to rho [m] (0 for other margin kinds)
    solver_status: str
    solver_iterations: int
    solve_ms: float
    cycle_ms: float
    tie_break: bool
    steer_saturated: bool
    steer_rate_limited: bool
    plan: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 4)))


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def arc_to_target(px: float, py: float, yaw: float, tx: float, ty: float) -> tuple[float, float]:
    """(alpha, kappa) for the target (tx, ty) seen from (px, py) at heading ``yaw``: the
    bearing error alpha [rad] in [-pi, pi) and the curvature kappa = 2 sin(alpha) / L [1/m]
    of the arc tangent to the heading through it (L: the distance, at least 1e-6 m).
    Plain floats: the pursuit law runs it H times per cycle."""
    dx, dy = tx - px, ty - py
    alpha = wrap_angle(math.atan2(dy, dx) - yaw)
    return alpha, 2.0 * math.sin(alpha) / max(math.hypot(dx, dy), 1e-6)


class SkiStuntController:
    """Algorithm 1. Build once per scenario (the QP is built once per horizon and obstacle
    count); call ``reset`` then ``step`` every ``config.dt``."""

    def __init__(
        self,
        params: TruckParams,
        config: ControllerConfig,
        obstacles: tuple[Obstacle, ...] = (),
        residual: ResidualModel | None = None,
        initiation: InitiationPlan | None = None,
    ) -> None:
        self.p = params
        self.cfg = config
        # The barriers keep C2 (a point on the contact line) outside R + R_eps; the body
        # reaches ``footprint_radius`` beyond C2, so every obstacle grows by it.
        grown = tuple(replace(ob, buffer=ob.buffer + config.footprint_radius) for ob in obstacles)
        self.obstacles = grown if config.use_cbf else ()
        self.all_obstacles = grown
        self.residual: ResidualModel = (
            residual if (residual is not None and config.use_gp) else ZeroResidual()
        )
        self.initiation = initiation or InitiationPlan()
        # g tan(-roll_min) [m/s^2]: the lateral acceleration of the tightest left turn the
        # roll band allows (a left turn leans toward the lifted side: its limit is roll_min);
        # the left curvature limit is this / v^2, the yaw-rate limit this / v.
        self._g_tan_left = params.gravity * math.tan(-config.roll_min)
        if config.cbf_gains == "paper":
            self.obs_gains = HocbfGains.paper(*config.paper_gamma)
            self.roll_gains = HocbfGains.paper(*config.paper_gamma)
        else:
            self.obs_gains = HocbfGains.from_poles(*config.obstacle_poles)
            self.roll_gains = HocbfGains.from_poles(*config.roll_poles)
        self.shape = mpc_shape(config.horizon, len(self.obstacles))
        self.solver = make_qp_solver(config.backend, self.shape)
        self.reset(None)

    # ------------------------------------------------------------------ state
    def reset(self, state: TruckState | None) -> None:
        h = self.cfg.horizon
        self._plan = np.zeros((h, 2))
        self._have_plan = False
        self._steer_prev = state.steer if state is not None else 0.0
        self._steer_cmd_prev = self._steer_prev
        self._roll_e_prev = 0.0
        self._bem_offset = 0.0
        self._phase: Phase = "balance"
        self._speed_cmd_prev: float | None = None  # [m/s] for the braking limit
        self._speed_cmd_applied: float | None = None  # [m/s] after the barrier's braking
        # [m/s] the line loop's speed before the turn cap: sets the pursuit's look-ahead
        self._line_speed_uncapped: float | None = None
        self._roll_err_int = 0.0  # [rad s] integral of roll - roll_e in the balance phase
        self._bem_yaw_corr = 0.0  # [rad] the yaw-rate integral's BEM correction (bem_yaw_ki)
        self._chords: list[tuple[float, float]] = []  # obstacle chords along the line (cache)
        self._chords_key: tuple[float, float, float, float] | None = None
        self._goal_side = 0.0  # +1/-1: the side of the goal approach chosen last cycle
        self._line_point_ahead = False  # the line's pursuit point was ahead last cycle
        self._last_line_point_ahead = False
        self._last_goal_side = 0.0
        self._initiate_t0: float | None = None  # [s] when the sharp turn began
        self._lift_speed_held: float | None = None  # [m/s] speed command frozen at lift-off
        if state is not None and state.roll <= -self.p.phi_g + math.radians(2.0):
            self._phase = "four-wheel"

    @property
    def phase(self) -> Phase:
        return self._phase

    # ------------------------------------------------------------------ pieces
    def _update_phase(self, state: TruckState) -> None:
        if self._phase == "balance":
            return
        if state.roll >= self.initiation.handover_roll:
            self._phase = "balance"
        elif (
            self._phase == "four-wheel"
            and self.initiation.kind == "sharp-turn"
            and state.t >= self.initiation.start_s - 1e-9
        ):
            self._phase = "initiate"
            self._initiate_t0 = state.t

    def _nominal_yaw_rate(
        self,
        pos: np.ndarray,
        yaw: float,
        speed: float,
        t: float,
        ref: Reference,
        kappa_left: float,
        kappa_right: float,
    ) -> float:
        """Planar nominal yaw rate (Algorithm 1 line 4), u_yaw = v kappa.

        kappa_left, kappa_right (> 0): the tightest curvature each way that the roll band
        allows (it is asymmetric next to a training wheel).
        Goal (Dubins-like turn-then-straight): the tightest turns are R = 1 / (f kappa) per
        side, with margin f = ``goal_kappa_fraction`` for the roll loop's lag. If the goal is
        ahead and the arc through it, kappa_goal = 2 sin(alpha) / L (alpha: bearing error,
        L: distance), is within its side's limit, pursue it (times ``heading_gain``).
        Otherwise take the side whose "turn at the limit, then straight" path is shorter
        (``control.pursuit``; with an asymmetric band the far side's loop often is), and
        drive straight while the goal lies inside that side's circle.
        Line: pure pursuit of the point ``lookahead_s`` x v ahead of the truck's projection
        on the line (the time-parametrised reference point may be far ahead or behind),
        turning at the limit while that point is behind."""
        if ref.kind == "free" or (
            self._phase == "four-wheel" and t < self.initiation.straight_until_s
        ):
            return 0.0
        # plain floats: this runs H times per 20 ms cycle
        px, py = float(pos[0]), float(pos[1])
        ini = self.initiation
        if (
            self._phase == "four-wheel"
            and ini.kind == "sharp-turn"
            and ini.pre_turn > 0
            and t >= ini.start_s - ini.pre_turn_window_s
        ):
            if ref.kind == "goal":
                target_heading = math.atan2(ref.goal[1] - py, ref.goal[0] - px)
            else:
                target_heading = math.atan2(ref.velocity[1], ref.velocity[0])
            aim = target_heading - math.copysign(ini.pre_turn, ini.steer)
            kappa = ini.pre_turn_gain * wrap_angle(aim - yaw) / max(speed, 1e-6)
            return speed * min(max(kappa, -kappa_right), kappa_left)
        if ref.kind == "goal":
            tx, ty = ref.goal
        else:  # pure pursuit on the line itself; the speed loop handles the along-track error
            # look ahead as far as at the speed the line loop asks for before the turn cap: a
            # truck slowed for a turn (_turn_speed_cap) would otherwise find the point behind
            # it and loop round at the catch-up speed (twin-chicane seed 2, twin-slalom at
            # 1.5 m/s, where the shorter look-ahead also left the obstacle chord behind)
            lookahead_m = self.cfg.lookahead_s * max(speed, self._line_speed_uncapped or 0.0)
            tx, ty = self._line_pursuit_point(px, py, lookahead_m, ref)
        alpha, kappa_goal = arc_to_target(px, py, yaw, tx, ty)
        ahead = abs(alpha) <= (self._line_ahead_limit() if ref.kind == "line" else math.pi / 2)
        if ref.kind == "line":
            self._last_line_point_ahead = ahead  # the state's own, for the hysteresis
        # Target straight behind: turn LEFT, deliberately (the side with the larger roll
        # margin for a truck on its right wheels), not by the sign of a round-off.
        side = 1.0 if (alpha >= 0 or abs(abs(alpha) - math.pi) < 1e-3) else -1.0
        if ref.kind == "goal":
            frac = self.cfg.goal_kappa_fraction
            k_left, k_right = max(frac * kappa_left, 1e-6), max(frac * kappa_right, 1e-6)
            k_toward = k_left if side > 0 else k_right
            if ahead and abs(kappa_goal) <= k_toward:
                kappa = self.cfg.heading_gain * kappa_goal
            elif (
                ahead
                and turn_miss_distance(px, py, yaw, tx, ty, 1.0 / k_toward, side)
                <= GOAL_BRUSH_FRACTION * self.cfg.goal_tolerance
            ):
                # Just too tight for this side, but the limit turn passes within the goal's
                # tolerance: take it, rather than loop round on the other side.
                kappa = side * k_toward
            else:
                # The asymmetric band makes the far side's loop often the shorter path.
                side = self._approach_side(px, py, yaw, tx, ty, k_left, k_right)
                k_side = k_left if side > 0 else k_right
                if goal_is_inside_turn(px, py, yaw, tx, ty, 1.0 / k_side, side):
                    kappa = 0.0  # drive straight until the goal leaves the circle
                else:
                    kappa = side * k_side
        elif ahead:
            kappa = self.cfg.heading_gain * kappa_goal
        else:
            # Line point behind: turn back on the side with the shorter way round (with an
            # asymmetric band a tight left U-turn beats a wide right one).
            side = self._approach_side(px, py, yaw, tx, ty, kappa_left, kappa_right)
            kappa = side * max(kappa_left if side > 0 else kappa_right, 1e-6)
        self._last_goal_side = side  # the side chosen at this state, for the hysteresis
        return speed * min(max(kappa, -kappa_right), kappa_left)

    def _line_pursuit_point(
        self, px: float, py: float, lookahead_m: float, ref: Reference
    ) -> tuple[float, float]:
        """The point ``lookahead_m`` [m] ahead of (px, py)'s projection on the line, moved
        past any obstacle chord it falls in (``_past_obstacles``)."""
        vx, vy = ref.velocity
        norm = max(math.hypot(vx, vy), 1e-9)
        ux, uy = vx / norm, vy / norm
        ox, oy = ref.origin
        ahead_s = (px - ox) * ux + (py - oy) * uy + lookahead_m
        ahead_s = self._past_obstacles(ox, oy, ux, uy, ahead_s)
        return ox + ahead_s * ux, oy + ahead_s * uy

    def _turn_speed_cap(self, state: TruckState, ref: Reference) -> float:
        """Speed [m/s] at which the arc to a line's pursuit point ahead fits the roll band
        (``ControllerConfig.slow_for_turns``): sqrt(a_side / |kappa|), kappa = 2 sin(alpha) / L,
        a_side = g tan(-roll_min) for a left arc, g tan(roll_max) for a right one; at least
        ``turn_speed_min``. inf where it does not apply: off, not balancing, the point behind
        (a U-turn, which the pursuit law drives at the limit), or a goal. A goal approach
        already chooses between the direct arc, a limit turn and a loop at the speed it has;
        capped, it traded a loop for an arc that slowed as it fell short, and missed the goal
        (twin-obstacle-left seed 2)."""
        cfg = self.cfg
        if not cfg.slow_for_turns or self._phase != "balance" or ref.kind != "line":
            return math.inf
        px, py = float(state.x), float(state.y)
        uncapped = self._line_speed_uncapped or ref.speed
        tx, ty = self._line_pursuit_point(px, py, cfg.lookahead_s * uncapped, ref)
        alpha, kappa = arc_to_target(px, py, state.yaw, tx, ty)
        if abs(alpha) > self._line_ahead_limit() or kappa == 0.0:
            return math.inf
        roll_limit = -cfg.roll_min if kappa > 0 else cfg.roll_max
        a_side = self.p.gravity * math.tan(max(roll_limit, 0.0))
        return max(math.sqrt(a_side / abs(kappa)), cfg.turn_speed_min)

    def _line_ahead_limit(self) -> float:
        """|alpha| [rad] up to which a line's pursuit point counts as ahead: pi / 2, and
        ``LINE_AHEAD_HYSTERESIS`` more while it was ahead last cycle."""
        return math.pi / 2 + (LINE_AHEAD_HYSTERESIS if self._line_point_ahead else 0.0)

    def _past_obstacles(self, ox: float, oy: float, ux: float, uy: float, s: float) -> float:
        """The pursuit point's arc length ``s`` [m] along the line (origin o, unit direction
        u), moved past the far end of any obstacle chord it falls in: the chord of an
        obstacle of radius rho (+ buffer + footprint) whose centre is d_perp < rho off the
        line is s_c +- sqrt(rho^2 - d_perp^2). Aiming INTO an obstacle on the line made the
        truck circle it, the pursuit and the barrier taking turns (twin-slalom at 1.5 m/s).
        Only the barrier's obstacles count: without barriers the nominal law ignores them."""
        for lo, hi in self._line_chords_sorted(ox, oy, ux, uy):
            if lo < s < hi:
                s = hi
        return s

    def _line_chords_sorted(
        self, ox: float, oy: float, ux: float, uy: float
    ) -> list[tuple[float, float]]:
        key = (ox, oy, ux, uy)
        if self._chords_key != key:
            chords = []
            for ob in self.obstacles:
                rho = ob.radius + ob.buffer
                wx, wy = ob.x - ox, ob.y - oy
                along, perp = wx * ux + wy * uy, wx * uy - wy * ux
                if abs(perp) < rho:
                    half = math.sqrt(rho * rho - perp * perp)
                    chords.append((along - half, along + half))
            self._chords, self._chords_key = sorted(chords), key
        return self._chords

    def _approach_side(
        self, px: float, py: float, yaw: float, tx: float, ty: float, k_left: float, k_right: float
    ) -> float:
        """+1/-1: the side of the shorter "turn at curvature k_side [1/m], then straight" path
        to (tx, ty), with hysteresis on last cycle's choice (``control.pursuit``)."""
        k_left, k_right = max(k_left, 1e-6), max(k_right, 1e-6)
        bias = GOAL_SIDE_LEFT_BIAS_M + GOAL_SIDE_HYSTERESIS_M * self._goal_side
        return shorter_turn_side(px, py, yaw, tx, ty, 1.0 / k_left, 1.0 / k_right, bias)

    def _nominal_plan(
        self,
        state: TruckState,
        ref: Reference,
        speed_cmd: float,
        u_yaw_lo: float,
        u_yaw_hi: float,
        lateral_accel: float = 0.0,
        u_yaw_floor: float = -math.inf,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Roll the nominal law forward over the horizon: u_nom (H, 2) and the states it
        reaches, chi_d = [x, y, roll_e, x_dot, y_dot, 0] at steps 1..H (H, 6). The MPC tracks this
        plan and departs from it only where a barrier requires (a predictive safety filter
        around the paper's "nominal control considering only planar motion").

        ``lateral_accel`` [m/s^2]: the learned residual normal to the heading (left > 0). The
        nominal yaw rate cancels it, u_yaw = u_pursuit - lateral_accel / v, so the path it
        plans (chi_d, rolled out with the pursuit curvature) is the one the truck will drive:
        the paper's f_u pushes sideways by up to ~0.6 m/s^2, as much as a 10 deg lean turns."""
        h, dt, cfg = self.cfg.horizon, self.cfg.dt, self.cfg
        # plain floats, one array per output at the end: this loop runs H times per cycle
        # (np.clip and 2-vectors cost ~10 us a step); the arithmetic is the same, op for op
        px, py = float(state.x), float(state.y)
        yaw, v = state.yaw, max(state.speed, cfg.min_speed)
        # Curvature limits of the roll band. Not reduced by the learned drift that the command
        # cancels (which does use up part of the band on one side): that drift depends on the
        # heading (the paper's f_u acts in world axes) and changes sign over a loop, and limits
        # that include it flip the choice of side in control.pursuit every half turn.
        kappa_left, kappa_right = max(u_yaw_hi, 0.0) / v, max(-u_yaw_lo, 0.0) / v
        gravity = self.p.gravity
        u_rows: list[tuple[float, float]] = []
        chi_rows: list[tuple[float, float, float, float, float, float]] = []
        side_now, ahead_now = self._goal_side, self._line_point_ahead
        for k in range(h):
            u_v = cfg.speed_gain * (speed_cmd - v)
            u_pursuit = self._nominal_yaw_rate(
                np.array((px, py)), yaw, v, state.t + k * dt, ref, kappa_left, kappa_right
            )
            if k == 0:
                side_now = self._last_goal_side
                ahead_now = self._last_line_point_ahead and self._phase == "balance"
            u_cmd = min(max(u_pursuit - lateral_accel / v, u_yaw_lo, u_yaw_floor), u_yaw_hi)
            u_rows.append((u_v, u_cmd))
            u_yaw = u_cmd + lateral_accel / v  # the yaw rate the truck then has
            step = dt * (v + 0.5 * dt * u_v)
            px += step * math.cos(yaw + 0.5 * dt * u_yaw)
            py += step * math.sin(yaw + 0.5 * dt * u_yaw)
            yaw += dt * u_yaw
            v += dt * u_v
            roll_d = math.atan(-v * u_cmd / gravity)
            chi_rows.append((px, py, roll_d, v * math.cos(yaw), v * math.sin(yaw), 0.0))
        self._goal_side = side_now  # the choice at the current state, for the hysteresis
        self._line_point_ahead = ahead_now
        u_nom = np.array(u_rows, dtype=float).reshape(h, 2)
        return u_nom, np.array(chi_rows, dtype=float).reshape(h, 6)

    def lift_speed(self) -> float:
        """Speed [m/s] at which the sharp turn lifts the inner wheels, with margin: the
        steering torque must beat gravity at roll = -phi_G,
            v u_yaw > g tan(phi_G),  u_yaw = v tan(steer) / l1   =>   v^2 > g tan(phi_G) l1 / tan(steer)."""
        steer = max(abs(self.initiation.steer), math.radians(5.0))
        v = math.sqrt(self.p.gravity * math.tan(self.p.phi_g) * self.p.wheelbase / math.tan(steer))
        return self.initiation.lift_speed_margin * v

    def _speed_command(self, state: TruckState, ref: Reference) -> float:
        """Cruise speed; on a line the speed also closes the along-track error. Before and
        during a sharp-turn initiation the truck first speeds up to ``lift_speed`` (below it
        no steering lifts the truck, DESIGN 2b). Balancing, it slows for a turn the roll band
        cannot make at speed (``_turn_speed_cap``)."""
        if ref.kind != "line":
            v = ref.speed
        else:
            vel = np.array(ref.velocity)
            unit = vel / max(float(np.hypot(*vel)), 1e-9)
            along = float((ref.point(state.t) - np.array([state.x, state.y])) @ unit)
            v = float(
                np.clip(
                    ref.speed + 0.5 * along, 0.6 * ref.speed, self.cfg.catch_up_factor * ref.speed
                )
            )
            if self.cfg.slow_for_turns:
                self._line_speed_uncapped = v
        v = min(v, self._turn_speed_cap(state, ref))
        ini = self.initiation
        if (
            ini.kind == "sharp-turn"
            and self._phase != "balance"
            and state.t >= ini.start_s - ini.speed_up_s
        ):
            v = max(v, self.lift_speed())
            if self._phase == "initiate" and self._initiate_t0 is not None:
                if self._lift_speed_held is not None:
                    v = max(v, self._lift_speed_held)
                else:
                    ramped = v + ini.lift_speed_ramp * (state.t - self._initiate_t0)
                    v = min(max(v, ramped), max(ini.max_lift_speed, v))
                    if state.roll >= -self.p.phi_g + ini.lift_detect_roll:
                        self._lift_speed_held = v
        prev = self._speed_cmd_prev if self._speed_cmd_prev is not None else state.speed
        # Only braking is limited (the reason for the limit); a speed-up before a sharp turn
        # must not be, or the turn starts slower and the roll filter holds the lift at -35 deg.
        v = max(v, prev - self.cfg.speed_cmd_rate_max * self.cfg.dt)
        self._speed_cmd_prev = v
        return v

    def _tie_break(self, state: TruckState) -> tuple[float, dict[int, float]]:
        """The floor [rad/s] of the nominal yaw rate: a left bias when heading at an obstacle
        centre (module doc), -inf otherwise. Applied inside the nominal rollout, so the
        states the MPC tracks go left too (a bias on u_nom alone, with chi_d still heading
        at the obstacle, lost to the barrier's local push to the near side). Also returns,
        for each obstacle (index) that the truck is to pass on its left, the lateral offset
        [m] of its centre from the heading line (left > 0): see ``_committed_obstacle``."""
        cfg = self.cfg
        pos = np.array([state.x, state.y])
        heading = np.array([math.cos(state.yaw), math.sin(state.yaw)])
        hit = False
        left_pass: dict[int, float] = {}
        v = max(state.speed, cfg.min_speed)
        kappa_left = self._g_tan_left / v**2
        kappa_right = self.p.gravity * math.tan(cfg.roll_max) / v**2
        asymmetric = kappa_right < 0.9 * kappa_left
        for i, ob in enumerate(self.obstacles):
            c = np.array([ob.x, ob.y])
            rho = ob.radius + ob.buffer
            ahead = float((c - pos) @ heading)
            dist = float(np.hypot(*(c - pos)))
            if ahead <= 0 or dist > rho + max(4.0 * state.speed, 6.0):
                continue
            offset = head_on_alignment(pos, state.yaw, c, rho)
            if abs(offset) < cfg.tie_break_width:
                hit = True
                if asymmetric:  # the commitment is for the weak right side only
                    left_pass[i] = offset * rho
            # With an asymmetric band (a training wheel at roll_max) right turns are the
            # weak side. Whenever the heading line cuts the obstacle and passing it on the
            # left asks less of the turning ability, go left: the barrier alone picks the
            # near side late and locally, and the pursuit law may turn INTO the obstacle on
            # its way back to a line (twin-slalom: 6 of 20 randomised runs hit an obstacle
            # with the head-on rule alone).
            elif (
                asymmetric
                and abs(offset) < 1.0
                and left_pass_is_easier(offset * rho, ahead - rho, rho, kappa_left, kappa_right)
            ):
                hit = True
                left_pass[i] = offset * rho
        if not hit:
            return -math.inf, left_pass
        return cfg.tie_break_fraction * (self._g_tan_left / v), left_pass  # left yaw-rate bound

    def _committed_obstacle(
        self, state: TruckState, ob: Obstacle, rho: float, lateral: float | None
    ) -> tuple[float, float, float]:
        """(x, y, rho) of the disc the MPC's barrier keeps out of.

        Only with an asymmetric band (a training wheel; the analytic plant's band is
        symmetric and keeps the real disc). The barrier is local: with an obstacle centre
        LEFT of the heading line, its fastest
        way to raise h is a right turn, whatever side the pass rule chose, and next to a
        training wheel the right turn may be too weak to get round (two offset obstacles:
        the plan turned right into the first one, slack growing, then hit it). For an
        obstacle to be passed on its left (``lateral`` [m]: its centre's offset from the
        heading line, left > 0; None: no commitment) the barrier uses the disc moved right by
        delta = lateral + ``pass_side_clearance`` and grown by delta. It contains the real
        disc (|p - c| <= |p - c'| + delta), so keeping out of it keeps out of the obstacle,
        and its centre lies right of the heading line: the barrier then pushes left too.
        Used only while the limit left turn clears the larger disc."""
        if lateral is None:
            return ob.x, ob.y, rho
        delta = max(0.0, lateral + self.cfg.pass_side_clearance)
        nx, ny = -math.sin(state.yaw), math.cos(state.yaw)  # left normal of the heading
        cx, cy, r = ob.x - delta * nx, ob.y - delta * ny, rho + delta
        # Only if the left pass is still open: the limit left turn (radius v^2 / (g tan
        # |roll_min|)) must stay out of the larger disc. Otherwise the commitment would make
        # the barrier infeasible where the real one may not be (a slalom run that had looped
        # round one obstacle, heading at the next from 8 m: both sides closed).
        v = max(state.speed, self.cfg.min_speed)
        r_left = v * v / self._g_tan_left
        lx, ly = state.x + r_left * nx, state.y + r_left * ny
        if math.hypot(cx - lx, cy - ly) < r_left + r:
            return ob.x, ob.y, rho
        return cx, cy, r

    def _bem_yaw_correction(
        self,
        state: TruckState,
        roll_e: float,
        u_yaw_last: float | None,
        band: tuple[float, float],
        speed: float,
    ) -> float:
        """[rad] The yaw-rate integral's correction of the BEM target (``bem_yaw_ki``):
        d(delta)/dt = ki (v / g) (yaw_rate - u_yaw of last cycle's target), integrated while
        the roll is within ``roll_ki_band`` of that target, within +-``bem_yaw_limit``."""
        cfg = self.cfg
        if u_yaw_last is not None and abs(state.roll - self._roll_e_prev) < cfg.roll_ki_band:
            step = cfg.bem_yaw_ki * speed / self.p.gravity * (state.yaw_rate - u_yaw_last) * cfg.dt
            # anti-windup at the band's edge too: a target clipped there cannot lean further,
            # so the correction may not grow past it (it would linger, wrong, once the plan
            # leaves the edge)
            target = roll_e + self._bem_yaw_corr + step
            inward = step * (target - 0.5 * (band[0] + band[1])) < 0
            if band[0] <= target <= band[1] or inward:
                lim = cfg.bem_yaw_limit
                self._bem_yaw_corr = min(max(self._bem_yaw_corr + step, -lim), lim)
        return self._bem_yaw_corr

    def _roll_residual(self, state: TruckState, steer: float, around: float):
        """(roll) -> (GP roll mean, d mean / d roll) at the current planar state, steady
        (roll_rate = steer_rate = 0) at the planned steer: ONE GP query at ``around`` (the
        closed-form BEM seed) and its tangent. The GP term is smooth on the scale of a
        Newton step (its roll length scale is ~1 rad against steps of < 0.01 rad), and every
        further query would cost ~0.15 ms of the 20 ms cycle."""
        q = ResidualQuery.single(state.x_dot, state.y_dot, around, 0.0, steer, state.speed, 0.0)
        pred = self.residual.predict(q, variance=False)
        mu0, dmu0 = float(pred.mean[0, 2]), float(pred.dmean_droll[0, 2])
        # On two wheels the truck is an inverted pendulum: gravity's roll slope
        # m g l_G cos(roll) / J_t is positive. A learned slope that cancels it would make the
        # equilibrium jump (the root of F moves by mu0 / F', F' -> 0); the GP may take away
        # at most half of it.
        p = self.p
        slope = p.mass * p.gravity * p.l_g * math.cos(around) / p.roll_inertia
        dmu0 = max(dmu0, -0.5 * slope)

        def f(roll: float) -> tuple[float, float]:
            return mu0 + dmu0 * (roll - around), dmu0

        return f

    def _bem(self, state: TruckState, u_yaw: float, steer: float) -> tuple[float, int]:
        cfg = self.cfg
        speed = max(state.speed, cfg.min_speed)
        seed = balance_roll_closed_form(self.p, speed, u_yaw)
        res = (
            self._roll_residual(state, steer, seed)
            if not isinstance(self.residual, ZeroResidual)
            else None
        )
        if cfg.bem_method == "gradient":
            r = (
                bem_gradient(self.p, speed, u_yaw, res, alpha=cfg.bem_alpha, eps=cfg.bem_eps)
                if res
                else bem_gradient(self.p, speed, u_yaw, alpha=cfg.bem_alpha, eps=cfg.bem_eps)
            )
        else:
            r = bem_newton(self.p, speed, u_yaw, res) if res else bem_newton(self.p, speed, u_yaw)
        return r.roll_e, r.iterations

    def _roll_law(
        self,
        state: TruckState,
        roll_e: float,
        roll_e_dot: float,
        roll_e_dd: float,
        gains,
        mu_roll: float,
    ) -> float:  # type: ignore[no-untyped-def]
        # Integral action enters as a disturbance estimate beside the GP term:
        # ki * int(roll - roll_e) dt (0 unless controller.roll_ki > 0).
        mu_roll = mu_roll + self.cfg.roll_ki * self._roll_err_int
        return roll_law_yaw_rate(
            self.p,
            state.roll,
            state.roll_rate,
            state.speed,
            roll_e,
            roll_e_dot,
            roll_e_dd,
            gains,
            mu_roll,
            self.cfg.min_speed,
        )

    def _steer_command(
        self, state: TruckState, u_yaw: float, speed: float, rate_limited: bool = True
    ) -> SteerCommand:
        """Steering for a yaw rate with the configured angle limit and (unless
        ``rate_limited`` is False, e.g. for the BEM's planned steer) rate limit."""
        cfg = self.cfg
        return steer_for_yaw_rate(
            self.p,
            u_yaw,
            speed,
            state.roll,
            self._steer_cmd_prev,
            steer_max=cfg.steer_max,
            steer_rate_max=cfg.steer_rate_max if rate_limited else math.inf,
            dt=cfg.dt,
            min_speed=cfg.min_speed,
        )

    def _steer_of(self, state: TruckState, u_yaw: float, speed: float) -> float:
        return self._steer_command(state, u_yaw, speed).steer

    @staticmethod
    def _lateral_residual(state: TruckState, mu: np.ndarray) -> np.ndarray:
        """The planar GP mean as the MPC should see it: only its part normal to the heading.
        The drive's speed loop holds the set speed and so absorbs the tangential part (the
        MPC's u_v stays within ``speed_band`` of the speed loop's own value); fed in whole,
        the prediction drifts in speed and the plan steers against a speed error."""
        n = np.array([-math.sin(state.yaw), math.cos(state.yaw)])
        return float(mu[:2] @ n) * n

    # ------------------------------------------------------------------ step
    def step(self, state: TruckState, ref: Reference) -> tuple[Command, Diagnostics]:
        t0 = time.perf_counter()
        cfg, p = self.cfg, self.p
        h = cfg.horizon
        self._update_phase(state)
        speed_cmd = self._speed_command(state, ref)
        speed = max(state.speed, cfg.min_speed)

        # GP residual at the current state (mean used along the horizon, DESIGN: f_u is
        # position-invariant and changes little over H dt <= 0.3 s).
        steer_rate = (
            (state.steer - self._steer_prev) / cfg.dt if cfg.gp_steer_rate == "measured" else 0.0
        )
        q = ResidualQuery.single(
            state.x_dot,
            state.y_dot,
            state.roll,
            state.roll_rate,
            state.steer,
            state.speed,
            steer_rate,
        )
        pred = self.residual.predict(q, variance=True, roll_gradient=False)
        mu = pred.mean[0]
        sig = np.sqrt(np.maximum(pred.variance[0], 0.0))

        # Margins (DESIGN 2 item 8)
        margin_m, h_margin, roll_margin_h, roll_max_eff = 0.0, 0.0, 0.0, cfg.roll_max
        if cfg.margin == "sigma":
            margin_m = sigma_margin(
                float(np.hypot(sig[0], sig[1])), cfg.margin_probability, cfg.margin_time
            )
            if cfg.roll_margin_time > 0:
                roll_max_eff = cfg.roll_max - sigma_margin(
                    float(sig[2]), cfg.margin_probability, cfg.roll_margin_time
                )
        elif cfg.margin == "paper":
            h_margin = float(sig[0] ** 2 + sig[1] ** 2)
            roll_margin_h = float(sig[2] ** 2)

        # Planar plan (Algorithm 1 lines 4-5)
        if self._phase == "balance":
            band = (cfg.roll_min, cfg.roll_max)
        else:
            lim = math.atan(0.5 * math.tan(p.phi_g))
            band = (-lim, lim)
        # BEM band: roll_min <= atan(-v u / g) <= roll_max
        u_lo, u_hi = -p.gravity * math.tan(band[1]) / speed, -p.gravity * math.tan(band[0]) / speed
        lateral = self._lateral_residual(state, mu) if cfg.gp_planar else np.zeros(2)
        n_vec = np.array([-math.sin(state.yaw), math.cos(state.yaw)])
        floor, left_pass = self._tie_break(state)
        tie = math.isfinite(floor)
        u_nom, chi_d = self._nominal_plan(
            state, ref, speed_cmd, u_lo, u_hi, float(lateral @ n_vec), u_yaw_floor=floor
        )
        if self._have_plan:
            u_bar = np.vstack([self._plan[1:], self._plan[-1:]])
            u_bar[:, 0] = u_nom[:, 0]
            u_bar[:, 1] = np.clip(u_bar[:, 1], u_lo, u_hi)
        else:
            u_bar = u_nom.copy()
        s0 = np.array([state.x, state.y, state.x_dot, state.y_dot, state.roll, state.roll_rate])
        if math.hypot(state.x_dot, state.y_dot) < 1e-3:
            s0[2:4] = speed * np.array([math.cos(state.yaw), math.sin(state.yaw)])
        balance = self._phase == "balance"
        gains_now = scheduled_gains(cfg.kp, cfg.kd, state.speed, cfg.gain_schedule_speed)
        k1 = p.mass * p.gravity * p.l_g / p.roll_inertia
        k2 = p.mass * p.l_g / p.roll_inertia
        roll_model = RollLoopModel(
            kp=gains_now.kp,
            kd=gains_now.kd,
            k_gravity=k1,
            k_steer=k2,
            gravity=p.gravity,
            roll_mu=float(mu[2]),
            roll_e_offset=self._bem_offset,
        )
        # The last plan's yaw rate. The plan-rate limit is taken about it clipped into this
        # cycle's band: a plan made under another band (four wheels, before the handover)
        # would otherwise make the limit and the band disjoint, and the QP infeasible from
        # then on (the shifted old plan kept).
        u_yaw_last_plan = float(self._plan[0, 1]) if self._have_plan else float(u_bar[0, 1])
        u_yaw_prev = min(max(u_yaw_last_plan, u_lo), u_hi)
        if not balance:  # four wheels: no roll loop; the truck turns at the planned yaw rate
            # (the earlier K1 = 0 form predicted no steady lateral acceleration at all, so
            # the plan on four wheels barely turned: session 5)
            s0[4], s0[5] = math.atan(-speed * u_yaw_last_plan / p.gravity), 0.0
            roll_model = kinematic_turn_model(p.gravity)
        mpc_obs = tuple(
            MpcObstacle(
                *self._committed_obstacle(
                    state, ob, ob.radius + ob.buffer + margin_m, left_pass.get(i)
                ),
                h_margin,
            )
            for i, ob in enumerate(self.obstacles)
        )
        problem = MpcProblem(
            dt=cfg.dt,
            s0=s0,
            u_bar=u_bar,
            u_nom=u_nom,
            ref=chi_d,
            accel_offset=np.tile(lateral, (h, 1)),
            roll_model=roll_model,
            obstacles=mpc_obs,
            gains=self.obs_gains,
            w_state=np.array(cfg.w_state),
            w_input=np.array(cfg.w_input),
            slack_weight=cfg.slack_weight,
            roll_band=band,
            speed_band=cfg.speed_band,
            brake_band=cfg.brake_band,
            u_yaw_prev=u_yaw_prev,
            u_yaw_step_max=p.gravity * cfg.plan_roll_rate_max * cfg.dt / speed,
        )
        # the yaw rate the target of the last cycle was computed for (bem_yaw_ki)
        u_yaw_last = problem.u_yaw_prev if self._have_plan else None
        data, lin = build_mpc_qp(problem)
        result = self.solver.solve(data)
        n_u = 2 * h
        if result.status in SOLUTION_STATUSES:
            plan = result.z[:n_u].reshape(h, 2)
            slacks = result.z[n_u:]
            self._plan, self._have_plan = plan.copy(), True
        else:  # keep the shifted previous plan; the filter below still guards the roll
            plan = u_bar
            slacks = np.zeros(len(self.obstacles) * h)
        u_plan = plan[0]
        if cfg.brake_band > 0 and result.status in SOLUTION_STATUSES:
            # the barrier's braking, through the speed servo (v_cmd = v + u_v / speed_gain),
            # within the braking limit of the speed command
            brake = min(float(u_plan[0] - u_nom[0, 0]), 0.0) / cfg.speed_gain
            if brake < 0:
                prev = self._speed_cmd_applied if self._speed_cmd_applied is not None else speed_cmd
                speed_cmd = max(speed_cmd + brake, prev - cfg.speed_cmd_rate_max * cfg.dt)
        self._speed_cmd_applied = speed_cmd

        # BEM from the plan (line 6) and its rates along the plan
        steer_plan = self._steer_command(state, float(u_plan[1]), speed, rate_limited=False).steer
        roll_e, bem_it = self._bem(state, float(u_plan[1]), steer_plan)
        if self._phase == "balance":
            if cfg.bem_yaw_ki > 0:
                roll_e += self._bem_yaw_correction(state, roll_e, u_yaw_last, band, speed)
            # The plan's yaw rate keeps the nominal BEM inside the band; the GP's term can push
            # the equilibrium past its edge. Never aim the roll law outside the safe set.
            roll_e = min(max(roll_e, band[0]), band[1])
        offset = roll_e - math.atan(-speed * u_plan[1] / p.gravity)
        self._bem_offset = offset
        bem_plan = [math.atan(-speed * u[1] / p.gravity) + offset for u in plan]
        # BEM rate feed-forward from the plan (off by default: the MPC predicts the roll loop
        # WITHOUT it, so with it the law no longer does what the plan assumed, and the
        # plan's kinks where u_yaw meets its band give second differences of ~20 rad/s^2).
        roll_e_dot = roll_e_dd = 0.0
        if cfg.bem_feedforward:
            roll_e_dot = (bem_plan[1] - bem_plan[0]) / cfg.dt if h >= 2 else 0.0
            roll_e_dd = (bem_plan[2] - 2 * bem_plan[1] + bem_plan[0]) / cfg.dt**2 if h >= 3 else 0.0
            roll_e_dot = float(np.clip(roll_e_dot, -cfg.roll_rate_max, cfg.roll_rate_max))
            roll_e_dd = float(np.clip(roll_e_dd, -cfg.bem_accel_max, cfg.bem_accel_max))

        # Roll law (line 7), or the planar plan / sharp turn before the balance phase
        gains = scheduled_gains(cfg.kp, cfg.kd, state.speed, cfg.gain_schedule_speed)
        mu_roll = float(mu[2]) if cfg.gp_in_roll_law else 0.0
        if self._phase == "balance":
            err = state.roll - roll_e
            if cfg.roll_ki > 0 and abs(err) < cfg.roll_ki_band:
                # anti-windup: integrate only near the target (the steady offset is what it
                # is for; a transient's error is the PD law's), the term within roll_ki_limit
                lim = cfg.roll_ki_limit / cfg.roll_ki
                self._roll_err_int = min(max(self._roll_err_int + err * cfg.dt, -lim), lim)
            elif cfg.roll_ki > 0:  # and away from it, let go (roll_ki_leak_s)
                self._roll_err_int *= math.exp(-cfg.dt / cfg.roll_ki_leak_s)
            u_roll = self._roll_law(state, roll_e, roll_e_dot, roll_e_dd, gains, mu_roll)
            # The residual depends on the steering this very law chooses (the paper's plant:
            # the true roll gain is J_nom / J_true of the nominal one), so the GP term taken
            # at the last steer feeds the steer back one cycle late and oscillates. Evaluate
            # it at the steer the law asks for: a fixed point u = law(mu(steer(u))), a
            # contraction while the learned gain error is below the nominal gain.
            if cfg.gp_in_roll_law and not isinstance(self.residual, ZeroResidual):
                for _ in range(cfg.gp_input_iterations):
                    st = self._steer_of(state, u_roll, speed)
                    qq = ResidualQuery.single(
                        state.x_dot,
                        state.y_dot,
                        state.roll,
                        state.roll_rate,
                        st,
                        state.speed,
                        (st - state.steer) / cfg.dt if cfg.gp_steer_rate == "measured" else 0.0,
                    )
                    mu_roll = float(
                        self.residual.predict(qq, variance=False, roll_gradient=False).mean[0, 2]
                    )
                    u_roll = self._roll_law(state, roll_e, roll_e_dot, roll_e_dd, gains, mu_roll)
        elif self._phase == "initiate":
            u_roll = (
                speed
                * math.tan(self.initiation.steer)
                / (p.wheelbase * math.cos(state.roll + p.phi_g))
            )
        else:
            u_roll = float(u_plan[1])

        # Final check of the roll barriers on the input actually applied (DESIGN 2 item 9)
        filter_active, infeasible = False, False
        u_applied = u_roll
        if cfg.use_roll_cbf and self._phase != "four-wheel":
            drift = roll_drift(p, state.roll) + mu_roll
            gain = roll_gain(p, state.roll, speed)
            iv = roll_input_interval(
                state.roll,
                state.roll_rate,
                drift,
                gain,
                roll_max=roll_max_eff,
                # sampled-data margin: the CBF holds in continuous time, the input is held dt
                roll_rate_max=cfg.roll_rate_max * (1.0 - cfg.sampled_rate_margin),
                phi_g=p.phi_g,
                gains=self.roll_gains,
                rate_pole=cfg.roll_rate_pole,
                roll_margin=roll_margin_h,
            )
            if iv.feasible:
                u_applied = min(max(u_roll, iv.lo), iv.hi)
            else:  # the roll-angle barrier wins: it is the one that prevents the rollover
                infeasible = True
                u_applied = iv.hi if iv.hi_by == "roll" else 0.5 * (iv.lo + iv.hi)
            filter_active = u_applied != u_roll

        steer = self._steer_command(state, u_applied, speed)
        self._steer_prev = state.steer
        self._steer_cmd_prev = steer.steer
        self._roll_e_prev = bem_plan[0] if self._phase == "balance" else 0.0

        pos = np.array([state.x, state.y])
        h_obs = tuple(
            obstacle_barrier(pos, np.array([o.x, o.y]), o.radius + o.buffer)
            for o in self.all_obstacles
        )
        diag = Diagnostics(
            phase=self._phase,
            u_plan=(float(u_plan[0]), float(u_plan[1])),
            u_yaw_roll_law=float(u_roll),
            u_yaw_applied=float(u_applied),
            filter_active=bool(filter_active),
            filter_infeasible=infeasible,
            roll_target=float(roll_e),
            roll_target_rate=roll_e_dot,
            bem_iterations=bem_it,
            h_obs=h_obs,
            h_roll=roll_barrier(state.roll, cfg.roll_max, p.phi_g),
            h_roll_rate=roll_rate_barrier(state.roll_rate, cfg.roll_rate_max),
            psi_obs_min=float(lin.psi_bar.min()) if lin.psi_bar.size else math.inf,
            slack=float(np.sum(slacks)),
            slack_max=float(np.max(slacks)) if slacks.size else 0.0,
            gp_mean=(float(mu[0]), float(mu[1]), float(mu[2])),
            gp_sigma=(float(sig[0]), float(sig[1]), float(sig[2])),
            margin_m=margin_m,
            solver_status=result.status,
            solver_iterations=int(result.iterations),
            solve_ms=float(result.solve_ms),
            cycle_ms=(time.perf_counter() - t0) * 1e3,
            tie_break=tie,
            steer_saturated=steer.saturated,
            steer_rate_limited=steer.rate_limited,
            plan=lin.s_bar,
        )
        return Command(speed=speed_cmd, steer=steer.steer), diag
