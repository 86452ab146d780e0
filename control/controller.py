"""The paper's Algorithm 1, in layers. It never logs: every cycle returns ``Diagnostics``.

    observe -> residual (one batched GP query: at the state, and along the last plan)
            -> guidance        phase, speed, nominal plan (u_nom, chi_d)      control.guidance
            -> safe planner    CBF-MPC: certified plan u_s, braking           control.safe_planner
            -> balance         BEM roll_e from the plan, roll law             control.balance
            -> roll filter     the applied yaw rate re-checked on the barriers control.roll_filter
            -> steering        steer from yaw rate, bounded                   control.steering

Each layer is a small unit with its own config section (``control.config``) and an explicit
state value (``ControllerState``) carried from cycle to cycle; ``step`` is the composition.
The roll band the layers use is the scenario's intersected with what the plant physically
allows (``band``), passed in by whoever builds the controller.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from control.adaptation import OnlinePosterior, OnlineRollResidual, OnlineSample, online_sample
from control.balance import Balance, BalanceState
from control.barriers import (
    margin_horizon,
    obstacle_barrier,
    roll_barrier,
    roll_rate_barrier,
    sigma_margin,
)
from control.config import ControllerConfig
from control.guidance import Guidance, GuidanceState, Phase
from control.initiation import LiftModel
from control.params import TruckParams
from control.paths import PlannedPath
from control.residual import ResidualModel, ResidualQuery, ZeroResidual
from control.roll_filter import filter_yaw_rate, roll_barrier_gains
from control.safe_planner import SafePlanner, SafePlannerState
from control.steering import SteeringState, slow_steer, steer_command
from control.types import Command, Obstacle, Ramp, Reference, RollBand, TruckState


@dataclass(frozen=True)
class ControllerState:
    """Every layer's state, replaced as a whole each cycle."""

    guidance: GuidanceState
    safe_planner: SafePlannerState
    balance: BalanceState
    steering: SteeringState
    online: OnlinePosterior = field(default_factory=OnlinePosterior)  # the truck's own roll residual


@dataclass(frozen=True)
class Diagnostics:
    """One control cycle, for telemetry. Angles in radians, times in ms."""

    phase: Phase
    u_nom: tuple[float, float]  # guidance's nominal [u_v, u_yaw] at step 0
    u_plan: tuple[float, float]  # MPC-certified [u_v, u_yaw] at step 0
    u_yaw_roll_law: float  # roll law output before the filter [rad/s]
    u_yaw_applied: float  # after the roll-barrier filter [rad/s]
    filter_active: bool
    filter_infeasible: bool
    roll_target: float  # BEM roll_e [rad]
    roll_target_rate: float
    # the roll law's own model beside the nominal one: roll_dd = f + mu_law + (g + dg) u
    roll_mu_law: float  # mu_law [rad/s^2]: GP term (with its steer-rate offset) + roll integral
    roll_gain_change: float  # dg [rad/s^2 per rad/s]: the GP steer-rate term's input gain
    online_roll: float  # the online GP's roll correction at the state [rad/s^2] (in gp_mean; 0 off two wheels)
    online_samples: int  # the samples it holds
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
    replanned: bool = False  # guidance made a plan this cycle
    plan_ms: float = 0.0  # and how long it took [ms]
    initiation_timed_out: bool = False
    plan: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 4)))
    path: PlannedPath | None = field(repr=False, default=None)


class SkiStuntController:
    """Algorithm 1. Build once per scenario; call ``reset`` then ``step`` every ``config.dt``.

    ``band``: the roll band to plan and filter in (default: the config's safety band);
    ``obstacles`` are grown by ``barriers.footprint_radius``; ``ramp`` is where a ramp
    initiation's ramp lies (an obstacle too, once the truck is clear of it); ``lift``: the
    plant's characterised sharp-turn lift (default: the nominal model's)."""

    def __init__(
        self,
        params: TruckParams,
        config: ControllerConfig,
        obstacles: tuple[Obstacle, ...] = (),
        residual: ResidualModel | None = None,
        *,
        band: RollBand | None = None,
        ramp: Ramp | None = None,
        lift: LiftModel | None = None,
    ) -> None:
        self.p = params
        self.cfg = config
        s = config.safety
        self.band = band or RollBand(s.roll_min, s.roll_max)
        fp = config.barriers.footprint_radius
        self.obstacles = tuple(replace(o, buffer=o.buffer + fp) for o in obstacles)
        use_gp = residual is not None and config.learning.use_gp
        self.residual: ResidualModel = residual if use_gp else ZeroResidual()  # type: ignore[assignment]
        # the truck's own roll residual, learnt on top of the GP from this run's data
        self.online = OnlineRollResidual(self.residual, config.learning, config.dt) if use_gp and config.learning.online else None
        if self.online is not None:
            self.residual = self.online
        self.guidance = Guidance(params, config, self.band, self.obstacles, ramp, self.residual, lift)
        self.safe_planner = SafePlanner(params, config, self.obstacles, self.guidance.ramp_obstacle)
        self.balance = Balance(params, config, self.residual, self.guidance.two_wheel_turns)
        self.roll_gains = roll_barrier_gains(config)
        # the GP's steer slope closes a loop through the servo's lag; an ideal steering has none
        lc = config.learning
        self._gp_steer_tau = lc.gp_steer_time_constant if config.steering.servo_time_constant > 0 else 0.0
        # the diagnostics' obstacle barriers: each centre [m] and keep-out radius [m], once
        self._obs_discs = tuple((np.array([o.x, o.y]), o.radius + o.buffer) for o in self.obstacles)
        self.obs_gains = self.safe_planner.gains
        self.state = self.reset(None)

    def reset(self, obs: TruckState | None, ref: Reference | None = None) -> ControllerState:
        """The first state; with the reference, guidance plans a four-wheel start's approach
        here (longer than a cycle, once)."""
        steer = obs.steer if obs is not None else 0.0
        if self.online is not None:
            self.online.use(OnlinePosterior())
        self.state = ControllerState(
            guidance=self.guidance.reset(obs, ref),
            safe_planner=self.safe_planner.reset(),
            balance=BalanceState(),
            steering=SteeringState(steer_cmd=steer, steer_measured=steer, steer_slow=steer),
        )
        return self.state

    @property
    def phase(self) -> Phase:
        return self.state.guidance.phase

    # ------------------------------------------------------------------ step
    def step(self, obs: TruckState, ref: Reference) -> tuple[Command, Diagnostics]:
        t0 = time.perf_counter()
        cfg, p, st = self.cfg, self.p, self.state

        # the phase, then the learned residual at the state (Algorithm 1 line 3); the GP knows
        # the truck on two wheels only (its data): before the handover it has no say
        phase_state = self.guidance.advance_phase(st.guidance, obs)
        balancing = phase_state.phase == "balance"
        steer_gp = slow_steer(st.steering.steer_slow, obs.steer, self._gp_steer_tau, cfg.dt,
                              balancing and st.guidance.phase == "balance")  # fmt: skip
        online_roll, online = 0.0, st.online
        if self.online is not None:  # this run's data, before the residual is asked
            q = self._state_query(obs, st, steer_gp)
            sample = self._online_sample(obs, q) if balancing else None
            online = self.online.update(st.online, sample)
            self.online.use(online)
            online_roll = float(self.online.correction(q)[0][0]) if balancing else 0.0
        if balancing:
            mu, sig, along = self._residual_along(obs, st, steer_gp)
        else:
            mu, sig, along = np.zeros(3), np.zeros(3), np.zeros((cfg.mpc.horizon, 3))
        lateral = along[0, :2]
        n_vec = np.array([-math.sin(obs.yaw), math.cos(obs.yaw)])
        margin_m, h_margin, roll_margin_h, roll_max = self._margins(sig, obs.speed)

        # guidance: phase, speed, nominal plan (line 4)
        g, gs = self.guidance.step(phase_state, obs, ref, float(lateral @ n_vec), margin_m, float(mu[2]))
        # safe planner: the CBF-MPC (line 5)
        sp, sps = self.safe_planner.step(st.safe_planner, obs, g, along, st.balance.bem_offset, margin_m, h_margin)
        u_plan = sp.plan[0]
        # balance: BEM from the plan (line 6), roll law (line 7)
        planned_steer = steer_command(p, cfg, st.steering, obs, float(u_plan[1]), rate_limited=False).steer
        b, bs = self.balance.step(
            st.balance, obs, g.phase, sp.plan, sp.u_yaw_last_plan, g.band, planned_steer,
            float(mu[2]), lambda u: steer_command(p, cfg, st.steering, obs, u).steer, st.steering.steer_cmd,
        )  # fmt: skip
        # roll filter: the applied input re-checked on the roll barriers (DESIGN 2 item 9)
        u_applied, f_active, f_infeasible = b.u_yaw, False, False
        if cfg.barriers.use_cbf and cfg.safety.roll_cbf and g.phase != "four-wheel":
            f = filter_yaw_rate(
                p, cfg, self.roll_gains, obs, b.u_yaw, b.roll_mu, roll_max, roll_margin_h, b.roll_gain_change
            )  # fmt: skip
            u_applied, f_active, f_infeasible = f.u_yaw, f.active, f.infeasible
        # steering
        steer = steer_command(p, cfg, st.steering, obs, u_applied)
        self.state = ControllerState(gs, sps, bs, SteeringState(steer.steer, obs.steer, steer_gp), online)

        pos = np.array([obs.x, obs.y])
        lin = sp.linearization
        diag = Diagnostics(
            phase=g.phase,
            u_nom=(float(g.u_nom[0, 0]), float(g.u_nom[0, 1])),
            u_plan=(float(u_plan[0]), float(u_plan[1])),
            u_yaw_roll_law=float(b.u_yaw),
            u_yaw_applied=float(u_applied),
            filter_active=bool(f_active),
            filter_infeasible=f_infeasible,
            roll_target=float(b.roll_target),
            roll_target_rate=b.roll_target_rate,
            roll_mu_law=float(b.roll_mu),
            roll_gain_change=float(b.roll_gain_change),
            online_roll=online_roll,
            online_samples=online.samples,
            bem_iterations=b.bem_iterations,
            h_obs=tuple(obstacle_barrier(pos, c, rho) for c, rho in self._obs_discs),
            h_roll=roll_barrier(obs.roll, self.band.hi, p.phi_g),
            h_roll_rate=roll_rate_barrier(obs.roll_rate, cfg.safety.roll_rate_max),
            psi_obs_min=float(lin.psi_bar.min()) if lin.psi_bar.size else math.inf,
            slack=float(sp.slacks.sum()),
            slack_max=float(sp.slacks.max()) if sp.slacks.size else 0.0,
            gp_mean=(float(mu[0]), float(mu[1]), float(mu[2])),
            gp_sigma=(float(sig[0]), float(sig[1]), float(sig[2])),
            margin_m=margin_m,
            solver_status=sp.status,
            solver_iterations=sp.iterations,
            solve_ms=sp.solve_ms,
            cycle_ms=(time.perf_counter() - t0) * 1e3,
            tie_break=g.tie_break,
            steer_saturated=steer.saturated,
            steer_rate_limited=steer.rate_limited,
            replanned=g.replanned,
            plan_ms=g.plan_ms,
            initiation_timed_out=g.timed_out,
            plan=lin.s_bar,
            path=g.path,
        )
        return Command(speed=sp.speed_cmd, steer=steer.steer), diag

    # ------------------------------------------------------------------ pieces
    def _residual_along(
        self, obs: TruckState, st: ControllerState, steer: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The learned residual (Algorithm 1 line 3) in one query along the plan
        (``ResidualModel.predict_along``): at the observed state and at the states the last
        plan predicted for steps 1..H-1 of this one (its steps 2..H; the last repeated), those
        ahead weighted by the state's trust. Returns the mean (3,) and sigma (3,) at the state, and the
        MPC's residual along the plan (H, 3): the planar mean normal to each step's heading
        (zero unless ``learning.gp_planar``) and the roll mean. Only the normal part: the
        drive's speed loop holds the set speed and so absorbs the tangential part; fed in whole,
        the prediction drifts in speed and the plan steers against a speed error. Steer at a
        predicted step from its planned yaw rate (the kinematic map), steer rate 0; at the
        state ``steer`` [rad], the measured steer low-passed (``control.steering.slow_steer``)."""
        cfg, p = self.cfg, self.p
        lc = cfg.learning
        h = cfg.mpc.horizon
        # rows: the state, then the states ahead; columns [x, y, x_dot, y_dot, roll,
        # roll_rate, steer, speed] (one block, so that the query's fields are its columns)
        rows = np.empty((h, 8))
        rows[0] = (obs.x, obs.y, obs.x_dot, obs.y_dot, obs.roll, obs.roll_rate, steer, obs.speed)
        pred_s = st.safe_planner.predicted
        if pred_s is not None and h > 1:
            ahead = rows[1:, :6]  # (H - 1, 6): [x, y, x_dot, y_dot, roll, roll_rate]
            n_pred = min(len(pred_s) - 2, h - 1)
            ahead[:n_pred] = pred_s[2 : 2 + n_pred]
            ahead[n_pred:] = pred_s[-1]  # a plan shorter than the horizon: its last state held
            v = np.maximum(np.hypot(ahead[:, 2], ahead[:, 3]), cfg.steering.min_speed)
            plan_yaw = st.safe_planner.plan[:, 1]
            u_yaw = np.empty(h - 1)
            n_plan = min(len(plan_yaw) - 2, h - 1)
            u_yaw[:n_plan] = plan_yaw[2 : 2 + n_plan]
            u_yaw[n_plan:] = plan_yaw[-1]
            rows[1:, 6] = np.arctan(u_yaw * p.wheelbase * np.cos(ahead[:, 4] + p.phi_g) / v)
            np.clip(rows[1:, 6], -cfg.steering.steer_max, cfg.steering.steer_max, out=rows[1:, 6])
            rows[1:, 7] = v
        else:  # no plan yet: the state held over the horizon
            rows[1:] = rows[0]
        steers = rows[:, 6]
        if lc.gp_steer_rate == "measured":  # each predicted state at its planned steer's rate
            rates = np.empty(h)
            rates[0] = self._state_steer_rate(obs, st)
            rates[1:] = np.diff(steers) / cfg.dt
        else:
            rates = np.zeros(h)
        q = ResidualQuery(
            x_dot=rows[:, 2], y_dot=rows[:, 3], roll=rows[:, 4], roll_rate=rows[:, 5], steer=steers,
            speed=rows[:, 7], steer_rate=rates,
        )  # fmt: skip
        pred = self.residual.predict_along(q)
        mean = pred.mean  # (H, 3)
        sig = np.sqrt(np.maximum(pred.variance[0], 0.0))
        along = np.empty((h, 3))
        along[:, 2] = mean[:, 2]
        if lc.gp_planar:
            heading = np.arctan2(q.y_dot, q.x_dot)
            heading[0] = obs.yaw
            normal = np.empty((h, 2))
            normal[:, 0] = -np.sin(heading)
            normal[:, 1] = np.cos(heading)
            along[:, :2] = np.sum(mean[:, :2] * normal, axis=1)[:, None] * normal
        else:
            along[:, :2] = 0.0
        return mean[0], sig, along

    def _state_steer_rate(self, obs: TruckState, st: ControllerState) -> float:
        """The steer rate the GP is asked at, at the state [rad/s]: the measured steer's change
        over the period with ``gp_steer_rate = "measured"``, else 0 (quasi-steady)."""
        if self.cfg.learning.gp_steer_rate != "measured":
            return 0.0
        return (obs.steer - st.steering.steer_measured) / self.cfg.dt

    def _state_query(self, obs: TruckState, st: ControllerState, steer: float) -> ResidualQuery:
        """The residual query at the state, as row 0 of ``_residual_along``'s."""
        rate = self._state_steer_rate(obs, st)
        return ResidualQuery.single(obs.x_dot, obs.y_dot, obs.roll, obs.roll_rate, steer, obs.speed, rate)

    def _online_sample(self, obs: TruckState, q: ResidualQuery) -> OnlineSample | None:
        """This cycle's sample for the online GP (``control.adaptation``) at the state's query
        ``q``; None outside the roll band (past its upper edge lies the training wheel, whose
        push is no part of the truck's model)."""
        if not self.band.lo < obs.roll < self.band.hi:
            return None
        return online_sample(self.p, obs.roll, obs.roll_rate, obs.speed, obs.steer, q, self.cfg.steering.min_speed)

    def _margins(self, sig: np.ndarray, speed: float) -> tuple[float, float, float, float]:
        """(sigma margin on rho [m], the paper's margin on h [m^2], its margin on h_roll
        [rad^2], the roll bound in use [rad]) for the GP sigma (DESIGN 2 item 8) at the
        truck's ``speed`` [m/s].

        The sigma margin's horizon is ``margin_time`` capped at the time the truck takes to
        stop at the turn set's braking (``barriers.margin_horizon``): the GP's sigma rises
        off its data, below ~1.5 m/s on two wheels, and an uncapped margin grew as the
        barrier braked the truck, until it stood still on two wheels."""
        b = self.cfg.barriers
        roll_max = self.band.hi
        if b.margin == "sigma":
            horizon = margin_horizon(b.margin_time, speed, self.cfg.turns.brake_max)
            m = sigma_margin(float(np.hypot(sig[0], sig[1])), b.margin_probability, horizon)
            if b.roll_margin_time > 0:
                roll_max -= sigma_margin(float(sig[2]), b.margin_probability, b.roll_margin_time)
            return m, 0.0, 0.0, roll_max
        if b.margin == "paper":
            return 0.0, float(sig[0] ** 2 + sig[1] ** 2), float(sig[2] ** 2), roll_max
        return 0.0, 0.0, 0.0, roll_max
