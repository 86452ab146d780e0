"""The safe planner, the second layer: the CBF-MPC (eq 18) that tracks guidance's nominal plan
and departs from it only where an obstacle barrier requires (``control.mpc`` builds the QP,
``control.qp`` solves it; built once per horizon and obstacle count, warm-started from the
previous plan shifted by one step).

The barriers see every obstacle grown by the body's reach (``footprint_radius``) and by the
GP's uncertainty margin (DESIGN 2 item 8). A ramp initiation's ramp (``Ramp.keep_out``) is
one more obstacle from the first cycle on two wheels that the truck is clear of it: until
then the truck is on it or has just left it (inside its disc, where no barrier can hold),
and once its barrier holds it holds for good (forward invariance). Its row joins the QP then,
a second solver built for the one more obstacle. The planned u_v may fall up to ``brake_band``
below the speed loop's (below holding the speed, where that loop speeds up:
``control.mpc.speed_input_floor``), and ``emergency_brake_band`` further where the barriers'
certificate needs it; that braking is applied to the speed command (v_cmd + (u_v - u_v,nom) /
speed_gain), within the braking limit (raised by the emergency band when it is used), so a
barrier can slow the truck where no turn clears.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from control.barriers import HocbfGains
from control.config import ControllerConfig
from control.guidance import GuidanceOutput
from control.mpc import (
    MpcLinearization,
    MpcObstacle,
    MpcProblem,
    RollLoopModel,
    build_mpc_qp,
    kinematic_turn_model,
    mpc_shape,
    speed_input_floor,
)
from control.params import TruckParams
from control.qp import SOLUTION_STATUSES, QPSolver, make_qp_solver
from control.roll_law import scheduled_gains
from control.types import Obstacle, TruckState


@dataclass(frozen=True)
class SafePlannerState:
    """The last certified plan (H, 2) = [u_v, u_yaw] per step, the states it predicted
    (H + 1, 6) = [x, y, x_dot, y_dot, roll, roll_rate] (None before the first plan), and the
    speed command applied last cycle [m/s] (the braking limit)."""

    plan: np.ndarray
    have_plan: bool = False
    speed_cmd: float | None = None
    predicted: np.ndarray | None = None
    ramp_armed: bool = False  # the ramp's barrier row is in the QP


@dataclass(frozen=True)
class SafePlan:
    """This cycle's certified plan (H, 2), the speed command after the barrier's braking
    [m/s], the yaw rate the last plan asked at this step (for the BEM's yaw-rate integral),
    the QP's outcome and its linearisation (predicted states, barrier values)."""

    plan: np.ndarray
    speed_cmd: float
    u_yaw_last_plan: float | None
    solved: bool
    status: str
    iterations: int
    solve_ms: float
    slacks: np.ndarray
    linearization: MpcLinearization


class SafePlanner:
    """Build once per scenario (the QP's shape is fixed by the horizon and obstacle count)."""

    def __init__(
        self, params: TruckParams, cfg: ControllerConfig, obstacles: tuple[Obstacle, ...],
        ramp: Obstacle | None = None,
    ) -> None:  # fmt: skip
        """``obstacles`` and ``ramp`` (the ramp's keep-out disc) grown by the body's reach."""
        self.p = params
        self.cfg = cfg
        b = cfg.barriers
        self.obstacles = obstacles if b.use_cbf else ()
        self.ramp = ramp if b.use_cbf else None
        self._ramp_solver: QPSolver | None = None
        self.gains = (
            HocbfGains.paper(*b.paper_gamma) if b.cbf_gains == "paper" else HocbfGains.from_poles(*b.obstacle_poles)
        )
        self.solver = make_qp_solver(cfg.mpc.backend, mpc_shape(cfg.mpc.horizon, len(self.obstacles)))
        # the cycle's constants: the weights and the roll loop's gravity and steer stiffness
        self.w_state = np.array(cfg.mpc.w_state, dtype=float)
        self.w_input = np.array(cfg.mpc.w_input, dtype=float)
        for arr in (self.w_state, self.w_input):
            arr.setflags(write=False)
        self.k_gravity = params.mass * params.gravity * params.l_g / params.roll_inertia  # K1 [1/s^2]
        self.k_steer = params.mass * params.l_g / params.roll_inertia  # K2 [1/m]

    def reset(self) -> SafePlannerState:
        return SafePlannerState(plan=np.zeros((self.cfg.mpc.horizon, 2)))

    def _ramp_clear(self, st: SafePlannerState, obs: TruckState, phase: str, margin_m: float) -> bool:
        """Is the ramp's row in this cycle's QP: armed before, or on two wheels now and outside
        its keep-out disc (h > 0)?"""
        if self.ramp is None:
            return False
        if st.ramp_armed:
            return True
        r = self.ramp
        rho = r.radius + r.buffer + margin_m
        return phase == "balance" and (obs.x - r.x) ** 2 + (obs.y - r.y) ** 2 > rho * rho

    def _solver(self, with_ramp: bool) -> QPSolver:
        """The QP solver for the obstacles, and the ramp's row when it is armed."""
        if not with_ramp:
            return self.solver
        if self._ramp_solver is None:
            shape = mpc_shape(self.cfg.mpc.horizon, len(self.obstacles) + 1)
            self._ramp_solver = make_qp_solver(self.cfg.mpc.backend, shape)
        return self._ramp_solver

    def step(
        self,
        st: SafePlannerState,
        obs: TruckState,
        g: GuidanceOutput,
        residual: np.ndarray,
        roll_e_offset: float,
        margin_m: float,
        h_margin: float,
    ) -> tuple[SafePlan, SafePlannerState]:
        """One QP. ``residual`` (H, 3): the GP's mean at the states the plan passes, step k
        at row k: its planar part normal to the heading [m/s^2] and its roll part [rad/s^2];
        ``roll_e_offset`` the BEM's shift from the nominal closed form last cycle [rad];
        ``margin_m`` the sigma margin on rho [m], ``h_margin`` the paper's variance margin on
        h [m^2]."""
        cfg, p = self.cfg, self.p
        mc = cfg.mpc
        h = mc.horizon
        band = g.band
        speed = max(obs.speed, cfg.steering.min_speed)
        # BEM band: band.lo <= atan(-v u / g) <= band.hi
        u_lo, u_hi = -p.gravity * math.tan(band.hi) / speed, -p.gravity * math.tan(band.lo) / speed
        u_nom = g.u_nom
        if st.have_plan:  # the last plan shifted by a step, its last input held
            u_bar = np.empty_like(st.plan)
            u_bar[:, 0] = u_nom[:, 0]
            u_bar[:-1, 1] = st.plan[1:, 1]
            u_bar[-1, 1] = st.plan[-1, 1]
            np.minimum(np.maximum(u_bar[:, 1], u_lo), u_hi, out=u_bar[:, 1])  # clip into the band
        else:
            u_bar = u_nom.copy()
        s0 = np.array([obs.x, obs.y, obs.x_dot, obs.y_dot, obs.roll, obs.roll_rate])
        if math.hypot(obs.x_dot, obs.y_dot) < 1e-3:
            s0[2:4] = speed * np.array([math.cos(obs.yaw), math.sin(obs.yaw)])
        gains = scheduled_gains(cfg.balance.kp, cfg.balance.kd, obs.speed, cfg.balance.gain_schedule_speed)
        roll_model = RollLoopModel(
            kp=gains.kp, kd=gains.kd, k_gravity=self.k_gravity, k_steer=self.k_steer, gravity=p.gravity,
            roll_mu=float(residual[0, 2]),
            roll_e_offset=roll_e_offset,
        )  # fmt: skip
        # The plan-rate limit is taken about the last plan's yaw rate clipped into this cycle's
        # band: a plan made under another band (four wheels, before the handover) would make
        # the limit and the band disjoint, and the QP infeasible from then on.
        u_yaw_last = float(st.plan[0, 1]) if st.have_plan else float(u_bar[0, 1])
        u_yaw_prev = min(max(u_yaw_last, u_lo), u_hi)
        if g.phase != "balance":  # four wheels: no roll loop; the truck turns at the planned rate
            s0[4], s0[5] = math.atan(-speed * u_yaw_last / p.gravity), 0.0
            roll_model = kinematic_turn_model(p.gravity)
        ramp_armed = self._ramp_clear(st, obs, g.phase, margin_m)
        barrier_obstacles = self.obstacles + ((self.ramp,) if ramp_armed and self.ramp is not None else ())
        mpc_obs = tuple(
            MpcObstacle(o.x, o.y, o.radius + o.buffer + margin_m, h_margin) for o in barrier_obstacles
        )
        problem = MpcProblem(
            dt=cfg.dt, s0=s0, u_bar=u_bar, u_nom=u_nom, ref=g.chi_d,
            accel_offset=residual, roll_model=roll_model, obstacles=mpc_obs,
            gains=self.gains, w_state=self.w_state, w_input=self.w_input,
            slack_weight=cfg.barriers.slack_weight, roll_band=(band.lo, band.hi),
            speed_band=mc.speed_band, brake_band=mc.brake_band + mc.emergency_brake_band, u_yaw_prev=u_yaw_prev,
            u_yaw_step_max=p.gravity * cfg.turns.plan_roll_rate_max * cfg.dt / speed,
        )  # fmt: skip
        data, lin = build_mpc_qp(problem)
        result = self._solver(ramp_armed).solve(data)
        n_u = 2 * h
        solved = result.status in SOLUTION_STATUSES
        if solved:
            plan = result.z[:n_u].reshape(h, 2)
            slacks = result.z[n_u:]
        else:  # keep the shifted previous plan; the roll filter still guards the roll
            plan = u_bar
            slacks = np.zeros(len(barrier_obstacles) * h)
        speed_cmd = g.speed_cmd
        if mc.brake_band + mc.emergency_brake_band > 0 and solved:
            n_rows = len(barrier_obstacles) * h
            # Braking is graded by need. Within brake_band it is the MPC's to choose; past it,
            # and below the two-wheel speeds (the truck drops onto four wheels: safe, but the
            # stunt is lost), only where the barriers' certificate needs it (a turn the band
            # cannot make at speed is the cost's preference, not a need).
            emergency = mc.emergency_brake_band > 0 and barriers_need_braking(
                data.G, data.h, plan, slacks, u_nom, mc.speed_band + mc.brake_band, n_rows
            )  # fmt: skip
            room = mc.speed_band + mc.brake_band + (mc.emergency_brake_band if emergency else 0.0)
            u_v_floor = float(speed_input_floor(float(u_nom[0, 0]), room))  # the MPC's own bound
            brake = min(max(float(plan[0, 0]), u_v_floor) - float(u_nom[0, 0]), 0.0) / cfg.guidance.speed_gain
            if brake < 0:
                prev = st.speed_cmd if st.speed_cmd is not None else speed_cmd
                limit = cfg.turns.brake_max + (mc.emergency_brake_band if emergency else 0.0)
                speed_cmd = max(speed_cmd + brake, prev - limit * cfg.dt)
                floor = min(cfg.turns.min_speed_two_wheel, g.speed_cmd)
                if g.phase == "balance" and speed_cmd < floor and not barriers_need_braking(
                    data.G, data.h, plan, slacks, u_nom, mc.speed_band, n_rows
                ):  # fmt: skip
                    speed_cmd = max(speed_cmd, min(floor, prev))
        out = SafePlan(
            plan=plan, speed_cmd=speed_cmd, u_yaw_last_plan=u_yaw_prev if st.have_plan else None,
            solved=solved, status=result.status, iterations=int(result.iterations),
            solve_ms=float(result.solve_ms), slacks=slacks, linearization=lin,
        )  # fmt: skip
        new_state = SafePlannerState(
            plan=plan.copy() if solved else st.plan, have_plan=st.have_plan or solved, speed_cmd=speed_cmd,
            predicted=lin.s_bar,  # the rollout of the plan kept, solved or not
            ramp_armed=ramp_armed,
        )  # fmt: skip
        return out, new_state


def barriers_need_braking(
    G: np.ndarray, hv: np.ndarray, plan: np.ndarray, slacks: np.ndarray, u_nom: np.ndarray,
    speed_band: float, n_rows: int,
) -> bool:  # fmt: skip
    """Does the barriers' certificate need the plan's braking beyond ``speed_band`` [m/s^2]
    below u_v,nom? The obstacle rows are linear in the inputs (G z <= h, the first ``n_rows``
    rows): with u_v raised back to u_v,nom - speed_band and the same slacks, is any row
    violated?"""
    if n_rows == 0:
        return False
    unbraked = plan.copy()
    unbraked[:, 0] = np.maximum(plan[:, 0], u_nom[:, 0] - speed_band)
    z = np.concatenate([unbraked.reshape(-1), slacks])
    return bool(np.any(G[:n_rows] @ z > hv[:n_rows] + 1e-9))
