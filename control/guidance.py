"""Guidance, the first layer of the controller: the phase, the speed command and the
nominal planar plan (Algorithm 1 line 4) that the CBF-MPC tracks.

Phases: "four-wheel" before the initiation of a four-wheel start; "initiate" during a sharp
turn (the steer is the initiation's, the roll barriers filter it); "balance" once the roll
passes ``initiation.handover_roll`` (or from the start on two wheels).

Two kinds (``guidance.guidance``):

* ``planner`` (default): a path and speed profile the truck can follow, from the lattice
  planner (``control.planner``) within the turn set (``control.turns``), re-planned every
  ``planner.replan_period_s`` and at once when the truck is off the plan; a new plan
  replaces the current one only if it is ``keep_plan_margin`` faster. The path follower
  (``control.follower``) gives the curvature and speed. On four wheels before a sharp turn,
  the approach (entry point and heading) is planned from the lift's model
  (``control.initiation``); over a ramp the truck drives straight at the ramp speed.
* ``paper``: the paper's law: pure pursuit of the goal or of a point ahead on the line
  (``control.pursuit``), the barrier doing the avoiding; the head-on singularity of
  DESIGN 2 item 3 is broken deliberately to the LEFT (the side with the larger roll margin
  of a truck on its right wheels); the sharp turn begins at ``initiation.start_s``.

Either way the nominal yaw rate cancels the learned lateral residual, u_yaw = v kappa -
a_lat / v, and the plan is the law rolled out over the horizon (u_nom, chi_d).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from control.barriers import HocbfGains, head_on_alignment
from control.config import ControllerConfig
from control.follower import follow_path
from control.initiation import LiftModel, lift_speed, nominal_lift_model, plan_sharp_turn_approach
from control.params import TruckParams
from control.paths import PlannedPath
from control.planner import Disc, LatticePlanner, PlanStart, PlanTarget, barrier_speed_coefficient
from control.pursuit import line_point_ahead, pursuit_curvature
from control.residual import ResidualModel, ResidualQuery, ZeroResidual
from control.turns import (
    MIN_SIDE_FRACTION,
    TurnSet,
    four_wheel_turns,
    lateral_accel_at_roll,
    two_wheel_turns,
)
from control.types import Obstacle, Ramp, Reference, RollBand, TruckState

Phase = Literal["four-wheel", "initiate", "balance"]

LINE_TARGET_TOLERANCE = 1.0  # [m] a line's planning target is only a point to pass
# the drift a turn set allows for is its mean over the headings a turn passes: the turns of
# plans between obstacles and onto a goal are mostly within a quarter turn
DRIFT_TURN = 0.5 * math.pi  # [rad]
DRIFT_HEADINGS = 5  # headings sampled from 0 to DRIFT_TURN, both ends included
GOAL_PLAN_FRACTION = 0.5  # a goal is planned to within this fraction of its tolerance
ROLLOUT_WINDOW = 8  # path samples searched per predicted step (0.05 s of plan each)
CHORD_CLEARANCE = 0.5  # [m] a line target past an obstacle's chord lies this much beyond it
FOUR_WHEEL_ROLL_MARGIN = math.radians(2.0)  # [rad] a roll within this of -phi_G is on four wheels
LEAN_OFFSET_TAU = 2.0  # [s] low-pass of the lean-offset estimate (a few turns' worth)
LEAN_OFFSET_STEADY_RATE = math.radians(5.0)  # [rad/s] estimated only while the roll is this steady
LEAN_OFFSET_MAX = math.radians(2.0)  # [rad] bound of the estimate
LEAN_OFFSET_STEP = math.radians(0.1)  # [rad] plans see it in these steps (their cache keys)
FOUR_WHEEL_SETTLED_RATE = math.radians(20.0)  # [rad/s] ... once its roll rate has settled below this


@dataclass(frozen=True)
class GuidanceState:
    """What guidance carries from one cycle to the next."""

    phase: Phase = "balance"
    path: PlannedPath | None = None  # the plan being followed (or the four-wheel approach)
    path_index: int = 0  # sample of the last projection onto it
    replan_at: float = -math.inf  # [s]
    initiate_t0: float | None = None  # [s] when the sharp turn began, or the ramp was reached
    lift_speed_held: float | None = None  # [m/s] speed command frozen at lift-off
    speed_cmd: float | None = None  # [m/s] last speed command (the braking limit)
    relift: bool = False  # back on four wheels after a fall: the next lift is a sharp turn
    lean_offset: float = 0.0  # [rad] the roll this truck needs beyond the model's for its turns


@dataclass(frozen=True)
class GuidanceOutput:
    """This cycle's guidance: the phase, the speed command [m/s], the nominal plan u_nom (H, 2)
    = [u_v, u_yaw] and the states it reaches chi_d (H, 6) = [x, y, roll_e, x_dot, y_dot, 0] at
    steps 1..H, the roll band [rad] the MPC plans in, and diagnostics."""

    phase: Phase
    speed_cmd: float
    u_nom: np.ndarray
    chi_d: np.ndarray
    band: RollBand
    tie_break: bool = False
    replanned: bool = False
    plan_ms: float = 0.0
    path: PlannedPath | None = None
    timed_out: bool = False


class Guidance:
    """Build once per scenario; ``reset`` gives the first state, ``step`` the next."""

    def __init__(
        self,
        params: TruckParams,
        cfg: ControllerConfig,
        band: RollBand,
        obstacles: tuple[Obstacle, ...],
        ramp: Ramp | None = None,
        residual: ResidualModel | None = None,
        lift: LiftModel | None = None,
    ) -> None:
        self.p = params
        self.cfg = cfg
        self.band = band
        self.obstacles = obstacles  # grown by the body's reach already
        self.ramp = ramp
        # past the lift the ramp is an obstacle like the others (``Ramp.keep_out``, grown by the
        # body's reach); the safe planner holds the truck off it with the same disc
        fp = cfg.barriers.footprint_radius
        self.ramp_obstacle = replace(ramp.keep_out(), buffer=fp) if ramp is not None else None
        self.residual: ResidualModel = residual or ZeroResidual()
        ini = cfg.initiation
        self.lift_entry_speed = lift_speed(params, ini.steer, ini.lift_speed_margin)
        self.lift = lift or nominal_lift_model(
            params, self.lift_entry_speed, ini.steer, ini.handover_roll, cfg.balance.kp,
            cfg.balance.kd, band.hi, cfg.safety.roll_rate_max, cfg.steering.steer_max,
        )  # fmt: skip
        lim = math.atan(cfg.turns.four_wheel_lateral_fraction * math.tan(params.phi_g))
        self.four_wheel_band = RollBand(-lim, lim)
        self.four_wheel_turns = four_wheel_turns(params, cfg.turns, cfg.steering)
        self.two_wheel_turns = two_wheel_turns(params, band, cfg.turns, cfg.steering)
        m = cfg.planner.roll_margin
        self.plan_band = RollBand(band.lo + m, band.hi - m) if band.hi - band.lo > 3 * m else band
        self.plan_turns = two_wheel_turns(params, self.plan_band, cfg.turns, cfg.steering)
        b = cfg.barriers
        self.safe_gains = (
            HocbfGains.paper(*b.paper_gamma) if b.cbf_gains == "paper" else HocbfGains.from_poles(*b.obstacle_poles)
        )
        self._disc_margin = 0.0
        self.discs = self._discs(0.0)
        self._planners: dict[tuple[float, float, float, bool], LatticePlanner] = {}
        self.preview_s = cfg.planner.follow_preview_s

    def _discs(self, margin_m: float) -> tuple[Disc, ...]:
        """Keep-out discs of a plan: the barrier's radius rho (R + R_eps + body reach + the GP's
        sigma margin ``margin_m`` [m]) grown with the passing speed as the barrier's own
        invariant set asks (``control.planner.barrier_speed_coefficient``), and
        ``planner.clearance`` more, so that a plan followed with its usual tracking error
        leaves the barrier inactive. Without barriers: rho and the clearance only."""
        b = self.cfg.barriers
        coef = barrier_speed_coefficient(self.safe_gains.k0, self.safe_gains.k1) if b.use_cbf else 0.0
        # the ramp's disc too: the approach to the ramp is its straight path, not a plan, so
        # it only shapes the plans from the handover on
        ramp = () if self.ramp_obstacle is None else (self.ramp_obstacle,)
        return tuple(
            Disc(o.x, o.y, o.radius + o.buffer + margin_m, coef, self.cfg.planner.clearance)
            for o in self.obstacles + ramp
        )

    # ------------------------------------------------------------------ state
    def reset(self, state: TruckState | None, ref: Reference | None = None) -> GuidanceState:
        """The first state. On a four-wheel start before a sharp turn toward a target (and
        ``ref`` given), the approach is planned here, its best candidates planned on from
        their exits: longer than a cycle, and done once."""
        four = state is not None and state.roll <= -self.p.phi_g + FOUR_WHEEL_ROLL_MARGIN
        gs = GuidanceState(phase="four-wheel" if four else "balance")
        ini = self.cfg.initiation
        if (
            four and state is not None and ref is not None and ref.kind != "free"
            and ini.kind == "sharp-turn" and self.cfg.guidance.guidance == "planner"
        ):  # fmt: skip
            gs, _, _ = self._maybe_plan_approach(gs, state, ref, refine=True)
        return gs

    def advance_phase(self, gs: GuidanceState, obs: TruckState) -> GuidanceState:
        """The phase for this observation: four wheels -> sharp turn at its planned point (not
        before ``start_s``) -> balance once the roll passes ``handover_roll``."""
        ini = self.cfg.initiation
        if gs.phase == "balance":
            settled = abs(obs.roll_rate) < FOUR_WHEEL_SETTLED_RATE  # not a bounce through it
            if obs.roll > -self.p.phi_g + FOUR_WHEEL_ROLL_MARGIN or not settled or self.cfg.guidance.guidance != "planner":
                return gs
            # fallen back onto four wheels (slowed too far, or pushed): get up again, by a sharp
            # turn whatever the first initiation was (there is one ramp, and it is behind)
            return GuidanceState(phase="four-wheel", speed_cmd=gs.speed_cmd, relift=True, lean_offset=gs.lean_offset)
        if obs.roll >= ini.handover_roll:
            return replace(gs, phase="balance", path=None, replan_at=-math.inf)
        kind = self._initiation_kind(gs)
        if gs.phase == "four-wheel" and kind == "sharp-turn" and (gs.relift or obs.t >= ini.start_s - 1e-9):
            ready = True
            if self.cfg.guidance.guidance == "planner":
                # the turn begins where its approach ends (a relift has none yet: plan it first)
                point = None if gs.path is None else gs.path.locate(obs.x, obs.y, obs.yaw, gs.path_index)
                ready = (
                    gs.path is not None and point is not None
                    and gs.path.remaining_time(point) <= self.cfg.dt
                    and obs.speed >= 0.95 * self.lift_entry_speed
                )  # fmt: skip
            if ready:
                return replace(gs, phase="initiate", initiate_t0=obs.t)
        return gs

    def _initiation_kind(self, gs: GuidanceState) -> str:
        return "sharp-turn" if gs.relift else self.cfg.initiation.kind

    # ------------------------------------------------------------------ speed
    def _lift_speed_command(self, gs: GuidanceState, obs: TruckState) -> tuple[float, GuidanceState]:
        """During the sharp turn: the entry speed, rising at ``lift_speed_ramp`` while the wheels
        have not lifted (the model's lift speed is a guess), held once they have."""
        ini = self.cfg.initiation
        v = self.lift_entry_speed
        if gs.lift_speed_held is not None:
            return max(v, gs.lift_speed_held), gs
        assert gs.initiate_t0 is not None
        v = min(v + ini.lift_speed_ramp * (obs.t - gs.initiate_t0), max(ini.max_lift_speed, v))
        if obs.roll >= -self.p.phi_g + ini.lift_detect_roll:
            gs = replace(gs, lift_speed_held=v)
        return v, gs

    def _line_speed(self, obs: TruckState, ref: Reference) -> float:
        """On a line: its speed plus ``catch_up_gain`` x the along-track error, within
        [0.6, catch_up_factor] x its speed."""
        g = self.cfg.guidance
        ux, uy = ref.line_direction()
        rx, ry = ref.point(obs.t)
        along = (rx - obs.x) * ux + (ry - obs.y) * uy
        return min(max(ref.speed + g.catch_up_gain * along, 0.6 * ref.speed), g.catch_up_factor * ref.speed)

    # ------------------------------------------------------------------ step
    def step(
        self, gs: GuidanceState, obs: TruckState, ref: Reference, lateral_accel: float = 0.0,
        margin_m: float = 0.0, roll_residual: float = 0.0,
    ) -> tuple[GuidanceOutput, GuidanceState]:
        """One cycle. ``lateral_accel`` [m/s^2]: the learned planar residual normal to the
        heading (left > 0), which the nominal yaw rate cancels; ``margin_m`` [m]: the barrier's
        sigma margin this cycle (plans keep clear of it too); ``roll_residual`` [rad/s^2]: the
        learned roll residual at the state (the lean-offset estimate's model)."""
        cfg = self.cfg
        gs = self.advance_phase(gs, obs)
        if gs.phase == "balance":
            gs = self._estimate_lean_offset(gs, obs, roll_residual)
        kind = self._initiation_kind(gs)
        margin_q = round(margin_m, 1)  # plans see the margin in 0.1 m steps (their cache keys)
        if margin_q != self._disc_margin:
            self.discs, self._disc_margin = self._discs(margin_q), margin_q
        phase = gs.phase
        ini = cfg.initiation
        planner_kind = cfg.guidance.guidance == "planner"
        turns = self.two_wheel_turns if phase == "balance" else self.four_wheel_turns
        band = self.band if phase == "balance" else self.four_wheel_band
        replanned, plan_ms = False, 0.0

        # the plan: (re)planned path, or the approach on four wheels
        if planner_kind and ref.kind != "free":
            if phase == "balance":
                gs, replanned, plan_ms = self._maybe_replan(gs, obs, ref)
            elif phase == "four-wheel" and kind == "sharp-turn":
                # a first approach (a relift's) ranks its best exits by planning from them
                gs, replanned, plan_ms = self._maybe_plan_approach(gs, obs, ref, refine=gs.path is None)
        if phase == "four-wheel" and kind == "ramp" and gs.path is None and self.ramp is not None:
            gs = replace(gs, path=self._ramp_path(obs))
        if phase == "four-wheel" and kind == "sharp-turn" and ref.kind == "free" and gs.path is None and planner_kind:
            gs, replanned, plan_ms = self._maybe_plan_approach(gs, obs, ref)

        # speed command
        if phase == "initiate":
            v_cmd, gs = self._lift_speed_command(gs, obs)
        elif gs.path is not None:
            point = gs.path.locate(obs.x, obs.y, obs.yaw, gs.path_index)
            gs = replace(gs, path_index=point.index)
            _, v_cmd = gs.path.ahead(point, self.preview_s)
            if phase == "balance" and ref.kind == "line":
                v_cmd = min(v_cmd, self._line_speed(obs, ref))
        elif ref.kind == "line":
            v_cmd = self._line_speed(obs, ref)
        else:
            v_cmd = ref.speed
        if phase == "four-wheel" and kind == "sharp-turn" and not planner_kind:
            if obs.t >= ini.start_s - ini.speed_up_s:
                v_cmd = max(v_cmd, self.lift_entry_speed)
        if phase == "four-wheel" and kind == "ramp":
            v_cmd = max(v_cmd, ini.ramp_speed)
        prev = gs.speed_cmd if gs.speed_cmd is not None else obs.speed
        # only braking is limited (the reason for the limit); a speed-up before a sharp turn
        # must not be, or the turn starts slower and the roll filter holds the lift at -35 deg
        v_cmd = max(v_cmd, prev - cfg.turns.brake_max * cfg.dt)
        gs = replace(gs, speed_cmd=v_cmd)

        if phase == "four-wheel" and kind == "ramp" and self.ramp is not None and gs.initiate_t0 is None:
            r = self.ramp
            if (obs.x - r.x) * math.cos(r.yaw) + (obs.y - r.y) * math.sin(r.yaw) >= 0.0:
                gs = replace(gs, initiate_t0=obs.t)  # the ramp's foot: the initiation begins
        timed_out = phase != "balance" and gs.initiate_t0 is not None and obs.t - gs.initiate_t0 > ini.timeout_s
        floor, tie = (-math.inf, False)
        if not planner_kind and phase == "balance":
            floor, tie = self._tie_break(obs)
        u_nom, chi_d = self._rollout(gs, obs, ref, v_cmd, band, turns, lateral_accel, floor)
        out = GuidanceOutput(
            phase=phase, speed_cmd=v_cmd, u_nom=u_nom, chi_d=chi_d, band=band, tie_break=tie,
            replanned=replanned, plan_ms=plan_ms, path=gs.path, timed_out=timed_out,
        )  # fmt: skip
        return out, gs

    # ------------------------------------------------------------------ nominal law
    def _kappa(
        self, gs: GuidanceState, x: float, y: float, yaw: float, v: float, t: float,
        ref: Reference, turns: TurnSet, hint: int, first: bool = True,
    ) -> tuple[float, int]:  # fmt: skip
        """Nominal curvature [1/m] at a (predicted) pose, and the path sample it is nearest."""
        if ref.kind == "free" and gs.path is None:
            return 0.0, hint
        if gs.path is not None:
            # along the horizon the truck moves a sample or two a step: a short search window
            window = 40 if first else ROLLOUT_WINDOW
            cmd = follow_path(gs.path, x, y, yaw, v, turns, self.cfg.planner, self.preview_s, hint, window)
            return cmd.kappa, cmd.point.index
        g = self.cfg.guidance
        if ref.kind == "goal":
            tx, ty = ref.goal
        else:
            tx, ty, _ = line_point_ahead(x, y, ref.origin, ref.line_direction(), g.lookahead_s * max(v, ref.speed))
        kl, kr = turns.kappa_limits(v)
        return pursuit_curvature(x, y, yaw, tx, ty, kl, kr, g.heading_gain, ref.kind == "goal"), hint

    def _rollout(
        self, gs: GuidanceState, obs: TruckState, ref: Reference, v_cmd: float, band: RollBand,
        turns: TurnSet, lateral_accel: float, u_yaw_floor: float,
    ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Roll the nominal law forward over the horizon: u_nom (H, 2) and the states it
        reaches, chi_d = [x, y, roll_e, x_dot, y_dot, 0] at steps 1..H (H, 6). The MPC tracks
        this plan and departs from it only where a barrier requires. The yaw rate is clipped
        to the band's BEM bound, g tan(band) / v, and floored at ``u_yaw_floor`` (the paper
        law's head-on bias)."""
        cfg = self.cfg
        h, dt = cfg.mpc.horizon, cfg.dt
        px, py, yaw = float(obs.x), float(obs.y), float(obs.yaw)
        v = max(obs.speed, cfg.steering.min_speed)
        gravity = self.p.gravity
        u_lo = -gravity * math.tan(band.hi) / v
        u_hi = -gravity * math.tan(band.lo) / v
        k_gain = cfg.guidance.speed_gain
        u_rows: list[tuple[float, float]] = []
        chi_rows: list[tuple[float, float, float, float, float, float]] = []
        hint = gs.path_index
        for k in range(h):
            u_v = k_gain * (v_cmd - v)
            kappa, hint = self._kappa(gs, px, py, yaw, v, obs.t + k * dt, ref, turns, hint, k == 0)
            u_cmd = min(max(v * kappa - lateral_accel / v, u_lo, u_yaw_floor), u_hi)
            u_rows.append((u_v, u_cmd))
            u_yaw = u_cmd + lateral_accel / v  # the yaw rate the truck then has
            step = dt * (v + 0.5 * dt * u_v)
            px += step * math.cos(yaw + 0.5 * dt * u_yaw)
            py += step * math.sin(yaw + 0.5 * dt * u_yaw)
            yaw += dt * u_yaw
            v += dt * u_v
            roll_d = math.atan(-v * u_cmd / gravity)
            chi_rows.append((px, py, roll_d, v * math.cos(yaw), v * math.sin(yaw), 0.0))
        return np.array(u_rows, dtype=float).reshape(h, 2), np.array(chi_rows, dtype=float).reshape(h, 6)

    def _tie_break(self, obs: TruckState) -> tuple[float, bool]:
        """Paper law: the floor [rad/s] of the nominal yaw rate, a left bias when heading at an
        obstacle centre (DESIGN 2 item 3), -inf otherwise. Applied inside the rollout, so the
        states the MPC tracks go left too (a bias on u_nom alone, with chi_d still heading at
        the obstacle, lost to the barrier's local push to the near side)."""
        g = self.cfg.guidance
        if not self.cfg.barriers.use_cbf:
            return -math.inf, False
        pos = np.array([obs.x, obs.y])
        heading = np.array([math.cos(obs.yaw), math.sin(obs.yaw)])
        v = max(obs.speed, self.cfg.steering.min_speed)
        for ob in self.obstacles:
            c = np.array([ob.x, ob.y])
            rho = ob.radius + ob.buffer
            ahead = float((c - pos) @ heading)
            if ahead <= 0 or float(np.hypot(*(c - pos))) > rho + max(4.0 * obs.speed, 6.0):
                continue
            if abs(head_on_alignment(pos, obs.yaw, c, rho)) < g.tie_break_width:
                return g.tie_break_fraction * self.p.gravity * math.tan(-self.band.lo) / v, True
        return -math.inf, False

    # ------------------------------------------------------------------ planning
    def _estimate_lean_offset(self, gs: GuidanceState, obs: TruckState, roll_residual: float) -> GuidanceState:
        """Low-pass estimate of delta = roll - roll_model(a): how much more roll this truck
        holds than the model (with the GP's roll residual) says its turn a = v r needs,
        roll_model = atan(-(a + mu / K2) / g) (``control.turns``, small-angle in the mu term).
        A randomised CoM or a phi_G error shifts the balance by a degree: against the twin's
        +3.5 deg right side that is a third of the turn. Estimated only while the roll is
        steady (the relation is the steady one) and the truck is at two-wheel speeds."""
        if not self.cfg.balance.integral:
            return gs
        if abs(obs.roll_rate) > LEAN_OFFSET_STEADY_RATE or obs.speed < 0.9 * self.cfg.turns.min_speed_two_wheel:
            return gs
        k2 = self.p.mass * self.p.l_g / self.p.roll_inertia
        a = obs.speed * obs.yaw_rate
        roll_model = math.atan(-(a + roll_residual / k2) / self.p.gravity)
        err = obs.roll - roll_model
        est = gs.lean_offset + self.cfg.dt / LEAN_OFFSET_TAU * (err - gs.lean_offset)
        return replace(gs, lean_offset=min(max(est, -LEAN_OFFSET_MAX), LEAN_OFFSET_MAX))

    def _planning_band(self, lean_offset: float) -> RollBand:
        """The plan band as the model sees this truck: at roll phi it turns like the model at
        phi - delta. Only narrowed (like the GP's correction, ``two_wheel_turns``): a wrong
        estimate may cost a plan time, never ask a turn the model says the truck cannot make.
        And, by the same rule (``control.turns.MIN_SIDE_FRACTION``), never below that share of
        a side's lean: a band edge shifted through zero lean would leave a side no turn at
        all, which no plan can use."""
        d = round(lean_offset / LEAN_OFFSET_STEP) * LEAN_OFFSET_STEP
        b = self.plan_band
        lo = min(b.lo - min(d, 0.0), MIN_SIDE_FRACTION * b.lo)
        hi = max(b.hi - max(d, 0.0), MIN_SIDE_FRACTION * b.hi)
        return RollBand(lo, hi)

    def _turns_now(self, obs: TruckState, lean_offset: float = 0.0) -> TurnSet:
        """The turn set plans use: on the band less ``planner.roll_margin`` each side, as this
        truck turns (``_planning_band``), with the learned roll residual and the planar drift
        normal to the velocity in turns balanced at its edges at this speed (``control.turns``;
        the nominal set without a GP): the roll residual at this heading, the drift averaged
        over the headings of a quarter turn each way (``DRIFT_TURN``), since a plant's drift
        may turn with the heading (the paper's f_u does) and the set holds for whole turns;
        re-planning keeps both current."""
        band = self._planning_band(lean_offset)
        if isinstance(self.residual, ZeroResidual):
            if band == self.plan_band:
                return self.plan_turns
            return two_wheel_turns(self.p, band, self.cfg.turns, self.cfg.steering)
        v = max(obs.speed, self.cfg.turns.min_speed_two_wheel)
        # each edge's balanced turn at the headings a turn that way passes through, from the
        # present one to a quarter turn on (left turns, band.lo, raise the heading); without
        # the planar mean only the present heading's roll residual is asked
        planar = self.cfg.learning.gp_planar
        n_h = DRIFT_HEADINGS if planar else 1
        turn = np.linspace(0.0, DRIFT_TURN, n_h)
        yaws = np.concatenate([obs.yaw + turn, obs.yaw - turn])
        edges = np.repeat([band.lo, band.hi], n_h)
        steer = np.arctan(
            -self.p.gravity * np.tan(edges) / (v * v) * self.p.wheelbase * np.cos(edges + self.p.phi_g)
        )
        c, s = np.cos(yaws), np.sin(yaws)
        n = 2 * n_h
        q = ResidualQuery(v * c, v * s, edges, np.zeros(n), steer, np.full(n, v), np.zeros(n))
        mean = self.residual.predict(q, variance=False, roll_gradient=False).mean  # (n, 3)
        mu = mean[[0, n_h], 2]  # the roll residual balanced at each edge, at this heading
        # the planar mean normal to the velocity: the rollout cancels it with a yaw rate the
        # band bounds (u = v kappa - a_n / v), so a path may ask only what is left
        a_n = (-s * mean[:, 0] + c * mean[:, 1]) if planar else np.zeros(n)
        return two_wheel_turns(
            self.p, band, self.cfg.turns, self.cfg.steering, (float(mu[0]), float(mu[1])),
            (float(a_n[:n_h].mean()), float(a_n[n_h:].mean())),
        )  # fmt: skip

    def _planner_for(self, turns: TurnSet, v_max: float) -> LatticePlanner:
        """A planner for ``turns`` and top speed ``v_max``, cached on the limits rounded to
        0.01 m/s^2 (the primitive table costs ~1 ms to build)."""
        key = (round(turns.a_left, 2), round(turns.a_right, 2), round(v_max, 1), turns.two_wheel)
        pl = self._planners.get(key)
        if pl is None:
            pl = LatticePlanner(turns, self.cfg.planner, v_max)
            if len(self._planners) > 32:
                self._planners.clear()
            self._planners[key] = pl
        return pl

    def _goal_target(self, ref: Reference) -> PlanTarget:
        """A goal's planning target: the goal within half its tolerance. The truck follows a
        plan within ``replan_offset`` of it, so a plan that only grazed the tolerance circle
        would miss it as often as not (and loop back)."""
        return PlanTarget(ref.goal[0], ref.goal[1], GOAL_PLAN_FRACTION * ref.tolerance)

    def _line_target(self, x: float, y: float, ref: Reference) -> tuple[PlanTarget, float]:
        """A line's planning target: the point ``planner.line_lookahead_s`` x its speed past the
        truck's projection, and past the keep-out discs' chords of the line: chords closer
        together than that look-ahead count as one stretch, so the target never lies in a gap
        between two obstacles that the truck could not turn into and out of, nor in the
        look-ahead before a stretch: a plan that ends there points the truck at the obstacle
        with the room to go round it spent, and the estimate of the rest from that end
        (``LatticePlanner.estimate_time``, blind to heading) does not see it. Returns the target
        and its arc length [m]."""
        u = ref.line_direction()
        lookahead = self.cfg.planner.line_lookahead_s * ref.speed
        _, _, s = line_point_ahead(x, y, ref.origin, u, lookahead)
        ahead = s + lookahead
        ox, oy = ref.origin
        chords = []
        for d in self.discs:
            wx, wy = d.x - ox, d.y - oy
            along, perp = wx * u[0] + wy * u[1], wx * u[1] - wy * u[0]
            r = float(d.radius(ref.speed))
            if abs(perp) < r:
                half = math.sqrt(r * r - perp * perp)
                chords.append([along - half, along + half])
        stretches: list[list[float]] = []
        for lo, hi in sorted(chords):
            if stretches and lo - stretches[-1][1] < lookahead:
                stretches[-1][1] = max(stretches[-1][1], hi)
            else:
                stretches.append([lo, hi])
        for lo, hi in stretches:
            if lo - lookahead < ahead < hi + CHORD_CLEARANCE:
                ahead = hi + CHORD_CLEARANCE
        return PlanTarget(ox + ahead * u[0], oy + ahead * u[1], LINE_TARGET_TOLERANCE), ahead

    def _maybe_replan(self, gs: GuidanceState, obs: TruckState, ref: Reference) -> tuple[GuidanceState, bool, float]:
        """Re-plan when due (module docstring); keep the current plan unless the new one is
        ``keep_plan_margin`` faster or the truck has left the current one."""
        pc = self.cfg.planner
        due = gs.path is None or obs.t >= gs.replan_at
        off = False
        point = None
        if gs.path is not None:
            point = gs.path.locate(obs.x, obs.y, obs.yaw, gs.path_index)
            # a truck further off its plan than a goal's tolerance cannot count on that plan to
            # reach the goal: the follower closes an offset in ~1 / follow_bandwidth, and a plan
            # made from where the truck is has none to close
            limit = min(pc.replan_offset, ref.tolerance) if ref.kind == "goal" else pc.replan_offset
            off = abs(point.offset) > limit or abs(point.yaw_error) > pc.replan_heading
        if not (due or off):
            return gs, False, 0.0
        turns = self._turns_now(obs, gs.lean_offset)
        v_max = ref.speed
        if ref.kind == "line":
            target, _ = self._line_target(obs.x, obs.y, ref)
            v_max = self._line_speed(obs, ref)
        else:
            target = self._goal_target(ref)
        planner = self._planner_for(turns, v_max)
        # the lean says where the turn is heading (the BEM): a truck recovering from a handover
        # at -25 deg keeps turning left while its roll comes up, whatever its yaw rate now
        start = PlanStart(obs.x, obs.y, obs.yaw, obs.speed, lateral_accel_at_roll(self.p, obs.roll))
        new = planner.plan(obs.t, start, target, self.discs)
        keep = False
        if gs.path is not None and point is not None and not off and new.reached:
            # the current plan's time to the NEW target: what is left of it, then the estimate
            # from its end (a line's target moves on; past its end a plan is spent)
            remaining = gs.path.remaining_time(point)
            if remaining > self.cfg.dt:
                ex, ey, eyaw = gs.path.end_pose()
                rest = planner.estimate_time(
                    np.array([ex]), np.array([ey]), np.array([eyaw]),
                    np.array([max(gs.path.v[-1], 0.5)]), target, self.discs,
                )[0]  # fmt: skip
                keep = gs.path.reached and new.cost + pc.keep_plan_margin >= remaining + rest
        elif gs.path is not None and point is not None and not off and not new.reached:
            # a search that ran out of budget does not replace a plan that still leads on
            keep = gs.path.reached and gs.path.remaining_time(point) > self.cfg.dt
        gs = replace(gs, replan_at=obs.t + pc.replan_period_s)
        if keep:
            return gs, True, new.plan_ms
        return replace(gs, path=new, path_index=0), True, new.plan_ms

    def _maybe_plan_approach(self, gs: GuidanceState, obs: TruckState, ref: Reference,
                             refine: bool = False) -> tuple[GuidanceState, bool, float]:  # fmt: skip
        """On four wheels before a sharp turn: plan the approach (``control.initiation``) if
        there is none or the truck has left it (a new one would only trade one estimate for
        another). With ``refine`` the best few candidates are planned on from their exit
        poses by the two-wheel planner (``reset`` does this, before the first cycle)."""
        import time

        pc = self.cfg.planner
        if gs.path is not None:
            point = gs.path.locate(obs.x, obs.y, obs.yaw, gs.path_index)
            if abs(point.offset) <= pc.replan_offset and abs(point.yaw_error) <= pc.replan_heading:
                return gs, False, 0.0
        t0 = time.perf_counter()
        estimate = refined = None
        if ref.kind != "free":
            planner = self._planner_for(self.plan_turns, ref.speed)
            if ref.kind == "line":
                target, _ = self._line_target(obs.x, obs.y, ref)
            else:
                target = self._goal_target(ref)

            def estimate(x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray) -> np.ndarray:
                return planner.estimate_time(x, y, yaw, v, target, self.discs)

            def planned(x: float, y: float, yaw: float, v: float) -> float:
                plan = planner.plan(0.0, PlanStart(x, y, yaw, v), target, self.discs)
                return plan.cost if plan.reached else math.inf

            refined = planned if refine else None

        appr = plan_sharp_turn_approach(
            obs.t, obs.x, obs.y, obs.yaw, obs.speed, obs.t if gs.relift else self.cfg.initiation.start_s,
            self.four_wheel_turns, self.lift, self.discs, estimate, refine=refined,
        )  # fmt: skip
        ms = (time.perf_counter() - t0) * 1e3
        path = replace(appr.path, cost=appr.estimate_s - appr.path.duration)
        return replace(gs, path=path, path_index=0), True, ms

    def _ramp_path(self, obs: TruckState) -> PlannedPath:
        """Straight over the ramp along its heading, from the truck's projection on the ramp's
        line to 3 m past its far end, at the ramp speed."""
        r = self.ramp
        assert r is not None
        c, s = math.cos(r.yaw), math.sin(r.yaw)
        along = (obs.x - r.x) * c + (obs.y - r.y) * s
        x0, y0 = r.x + along * c, r.y + along * s
        length = max(r.length + 3.0 - along, 1.0)
        return PlannedPath.straight(obs.t, x0, y0, r.yaw, self.cfg.initiation.ramp_speed, length)
