"""Balance, the third layer: the BEM target from the certified plan (Algorithm 1 line 6) and
the roll law that tracks it (line 7); before the handover, the sharp turn's or the plan's own
yaw rate instead.

BEM (``control.bem``): the roll roll_e at which the roll acceleration vanishes for the
planned yaw rate, with the GP's term (one query and its tangent at the closed-form seed).
Two integral terms the paper does not have (``BalanceConfig``):

* roll integral: ki int (roll - roll_e) dt enters the law beside the GP term, integrated only
  within ``roll_ki_band`` of the target and decaying (``roll_ki_leak_s``) away from it: the
  nominal model's drift error leaves a steady roll offset, and a held integral could park the
  roll outside the band for good;
* yaw-rate integral on the BEM target: d delta / dt = ki (v / g) (r - u_yaw,plan) within
  ``bem_yaw_limit``, only near the target and never past the band's edge: where the BEM's map
  from planned yaw rate to roll is wrong, the truck otherwise holds the target and turns at
  another rate.

The target is clipped to the roll band: the GP's term can push the equilibrium past it.

The GP's steer-rate dependence (``learning.gp_steer_rate = "input_gain"``). The residual was
learnt as mu(x, steer, steer_rate), with the steer rate over the control period the
acceleration is averaged over; on the twin its slope m = d mu / d steer_rate is the yaw
acceleration the nominal model drops (~2.5 rad/s^2 per rad/s). The rate over the coming
period is the one this cycle's command makes: with a first-order servo of time constant tau,
steer_rate = beta (steer(u) - steer_prev) / dt, beta = 1 - exp(-dt / tau), from the change
of the servo's set point (last cycle's command steer_prev, not the observed steer: a loaded
servo's steady error would read as a rate, ~75 rad/s^2 per rad of it). Linearised about the
quasi-steady law's answer u0, steer(u) ~ delta0 + kappa (u - u0), the residual is affine in u,

    mu(u) = mu0 + dg (u - u0) + m (beta / dt) (delta0 - steer_prev),   dg = m beta kappa / dt,

so the law and the roll filter see the roll dynamics roll_dd = f + r + (g_roll + dg) u, a
change of the input gain, and solve for u at once (the fixed point u = law(mu(u)) diverges
when dg > g_roll, as it is on the twin). A learnt slope may take away at most half of
g_roll (as in the BEM). The steer itself stays where the quasi-steady law asks, at the
observed one: the GP's slope in the steer at a fixed roll is off its data (in a balanced
turn the steer follows the roll), and taken as an input gain too it undid the GP's gain on
twin-circle (4.16 against 2.75 deg of roll tracking, docs/learning.md). The steady states
are unchanged (rate 0 there): the BEM and the MPC use mu(x, steer, 0).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from control.bem import bem_gradient, bem_newton
from control.config import ControllerConfig
from control.nominal import balance_roll_closed_form, roll_gain
from control.params import TruckParams
from control.residual import ResidualModel, ResidualQuery, ZeroResidual
from control.roll_law import RollLawGains, roll_law_yaw_rate, scheduled_gains
from control.turns import TurnSet
from control.types import RollBand, TruckState

Phase = str

STEER_RATE_STEP = 0.2  # [rad/s] finite-difference step of d mu / d steer_rate (GP length scales ~1 rad/s)
YAW_RATE_STEP = 1e-3  # [rad/s] finite-difference step of d steer / d u_yaw


@dataclass(frozen=True)
class BalanceState:
    """The integrals [rad s] and [rad], the BEM's offset from its closed form last cycle
    [rad] (the MPC predicts the roll loop with it), last cycle's target [rad] and its
    low-passed rate [rad/s], and whether last cycle balanced (the rate needs two targets)."""

    roll_err_int: float = 0.0
    bem_yaw_corr: float = 0.0
    bem_offset: float = 0.0
    roll_e_prev: float = 0.0
    roll_e_rate: float = 0.0
    balanced_last: bool = False


@dataclass(frozen=True)
class BalanceOutput:
    """The yaw rate to apply before the roll filter [rad/s], the BEM target and its rate
    [rad, rad/s], Newton's iterations, and the roll term the law used beside the nominal model
    [rad/s^2]: the GP's (with the steer-rate term: its offset r, and its input gain change)
    plus the roll integral's estimate, so that the roll filter checks the law's input on the
    law's own model."""

    u_yaw: float
    roll_target: float
    roll_target_rate: float
    bem_iterations: int
    roll_mu: float
    roll_gain_change: float = 0.0  # dg [rad/s^2 per rad/s] of the steer-rate term (module docstring)


class Balance:
    """Build once per scenario."""

    def __init__(self, params: TruckParams, cfg: ControllerConfig, residual: ResidualModel,
                 turns: TurnSet | None = None) -> None:  # fmt: skip
        """``turns``: the two-wheel turn set; its steering cap bounds the lean at low speed."""
        self.p = params
        self.cfg = cfg
        self.residual = residual
        self.turns = turns
        # the share of a set-point change the servo makes within one period, 1 - exp(-dt / tau)
        tau = cfg.steering.servo_time_constant
        self.servo_beta = 1.0 - math.exp(-cfg.dt / tau) if tau > 0 else 1.0

    def step(
        self,
        st: BalanceState,
        obs: TruckState,
        phase: Phase,
        plan: np.ndarray,
        u_yaw_last_plan: float | None,
        band: RollBand,
        planned_steer: float,
        roll_mu: float,
        steer_of: Callable[[float], float],
        steer_cmd_prev: float = 0.0,
    ) -> tuple[BalanceOutput, BalanceState]:
        """``plan`` (H, 2): the certified plan; ``planned_steer`` [rad]: the steer of its first
        yaw rate (where the GP is asked for the BEM); ``roll_mu``: the GP roll mean at the state;
        ``steer_of``: yaw rate -> steer command (for the GP term's fixed point);
        ``steer_cmd_prev`` [rad]: last cycle's steer command (the servo's set point)."""
        cfg, p = self.cfg, self.p
        bc = cfg.balance
        speed = max(obs.speed, cfg.steering.min_speed)
        u_plan = float(plan[0, 1])
        roll_e, iterations = self._bem(obs, u_plan, planned_steer, learned=phase == "balance")
        if phase == "balance":
            if self.turns is not None:
                # never aim at a lean the steering cannot hold at this speed (a truck the barrier
                # has slowed would fall onto four wheels): the band at speed
                lo, hi = self.turns.lean_limits(max(obs.speed, 0.1), p.gravity)
                band = RollBand(max(band.lo, min(lo, band.hi - 1e-6)), min(band.hi, max(hi, band.lo + 1e-6)))
            if bc.integral and bc.bem_yaw_ki > 0:
                st = self._yaw_integral(st, obs, roll_e, u_yaw_last_plan, band, speed)
                roll_e += st.bem_yaw_corr
            roll_e = band.clip(roll_e)
        offset = roll_e - math.atan(-speed * u_plan / p.gravity)
        roll_e_rate = self._target_rate(st, roll_e, phase)
        roll_e_dd = 0.0  # eq 21's target acceleration stays out (docs/design.md section 5)

        gains = scheduled_gains(bc.kp, bc.kd, obs.speed, bc.gain_schedule_speed)
        mu = roll_mu if cfg.learning.gp_in_roll_law else 0.0
        dg = 0.0
        if phase == "balance":
            st = self._roll_integral(st, obs.roll - roll_e)
            u = self._law(obs, roll_e, roll_e_rate, roll_e_dd, gains, mu, st)
            # The residual depends on the steering this very law chooses, so the GP term taken
            # at the last steer feeds the steer back one cycle late: optionally evaluate it at
            # the steer the law asks for, a fixed point u = law(mu(steer(u))).
            if cfg.learning.gp_in_roll_law and not isinstance(self.residual, ZeroResidual):
                if cfg.learning.gp_steer_rate == "input_gain":
                    g = roll_gain(p, obs.roll, max(obs.speed, cfg.steering.min_speed))
                    mu, dg = self._steer_rate_term(obs, u, steer_of, steer_cmd_prev, g)
                    u = g * self._law(obs, roll_e, roll_e_rate, roll_e_dd, gains, mu, st) / (g + dg)
                else:
                    for _ in range(cfg.learning.gp_input_iterations):
                        stv = steer_of(u)
                        rate = (stv - obs.steer) / cfg.dt if cfg.learning.gp_steer_rate == "measured" else 0.0
                        q = ResidualQuery.single(obs.x_dot, obs.y_dot, obs.roll, obs.roll_rate, stv, obs.speed, rate)
                        mu = float(self.residual.predict_roll(q)[0][0])
                        u = self._law(obs, roll_e, roll_e_rate, roll_e_dd, gains, mu, st)
        elif phase == "initiate":
            u = speed * math.tan(cfg.initiation.steer) / (p.wheelbase * math.cos(obs.roll + p.phi_g))
        else:
            u = u_plan
        # the roll filter checks the law's input on the law's own model: the GP term and the
        # roll integral's estimate of the rest (a filter without the estimate holds the roll
        # short of a target at the band's edge by estimate / (p1 p2), for as long as it stays)
        out = BalanceOutput(u, roll_e, roll_e_rate, iterations, self._disturbance(mu, st) if phase == "balance" else mu, dg)
        balancing = phase == "balance"
        st = replace(st, bem_offset=offset, roll_e_prev=roll_e if balancing else 0.0,
                     roll_e_rate=roll_e_rate if balancing else 0.0, balanced_last=balancing)  # fmt: skip
        return out, st

    # ------------------------------------------------------------------ pieces
    def _target_rate(self, st: BalanceState, roll_e: float, phase: Phase) -> float:
        """roll_e_dot [rad/s] for eq 21's e_dot = roll_rate - roll_e_dot: the target's change
        over the last period, (roll_e - roll_e_prev) / dt, through a first-order low-pass of
        time constant ``bem_rate_time_constant`` (BalanceConfig: 0 = the rate taken as 0),
        within +-roll_rate_max. Zero on the first balanced cycle (no previous target)."""
        tc = self.cfg.balance.bem_rate_time_constant
        if tc <= 0 or phase != "balance" or not st.balanced_last:
            return 0.0
        dt = self.cfg.dt
        raw = (roll_e - st.roll_e_prev) / dt
        rate = st.roll_e_rate + dt / (tc + dt) * (raw - st.roll_e_rate)
        rmax = self.cfg.safety.roll_rate_max
        return min(max(rate, -rmax), rmax)

    def _steer_rate_term(
        self, obs: TruckState, u0: float, steer_of: Callable[[float], float], steer_cmd_prev: float, g: float
    ) -> tuple[float, float]:
        """(r [rad/s^2], dg [rad/s^2 per rad/s]) of the steer-rate term (module docstring) for
        the input gain ``g`` = g_roll, linearised about the quasi-steady law's yaw rate
        ``u0``: one GP query of two rows, at
        steer rate 0 and ``STEER_RATE_STEP``, both at the observed steer (where the
        quasi-steady law asks). A saturated steer (kappa = 0) keeps only the rate the
        set-point change already made."""
        cfg = self.cfg
        delta0 = steer_of(u0)
        kappa = (steer_of(u0 + YAW_RATE_STEP) - delta0) / YAW_RATE_STEP
        q = ResidualQuery(
            np.full(2, obs.x_dot), np.full(2, obs.y_dot), np.full(2, obs.roll), np.full(2, obs.roll_rate),
            np.full(2, obs.steer), np.full(2, obs.speed), np.array([0.0, STEER_RATE_STEP]),
        )  # fmt: skip
        mean = self.residual.predict_roll(q)[0]
        mu0 = float(mean[0])
        per_rate = float(mean[1] - mean[0]) / STEER_RATE_STEP * self.servo_beta / cfg.dt
        dg = max(per_rate * kappa, -0.5 * g)
        return mu0 - dg * u0 + per_rate * (delta0 - steer_cmd_prev), dg

    def _law(self, obs: TruckState, roll_e: float, roll_e_dot: float, roll_e_dd: float,
             gains: RollLawGains, mu: float, st: BalanceState) -> float:  # fmt: skip
        """Eq 21 with the roll integral as a disturbance estimate beside the GP term."""
        return roll_law_yaw_rate(
            self.p, obs.roll, obs.roll_rate, obs.speed, roll_e, roll_e_dot, roll_e_dd, gains,
            self._disturbance(mu, st), self.cfg.steering.min_speed,
        )  # fmt: skip

    def _disturbance(self, mu: float, st: BalanceState) -> float:
        """The roll term [rad/s^2] the law adds to the nominal model: the GP's ``mu`` and the
        roll integral's estimate (the roll filter checks the law's input on the same)."""
        return mu + self.cfg.balance.roll_ki * st.roll_err_int

    def _roll_integral(self, st: BalanceState, err: float) -> BalanceState:
        bc = self.cfg.balance
        if not bc.integral or bc.roll_ki <= 0:
            return st
        if abs(err) < bc.roll_ki_band:
            lim = bc.roll_ki_limit / bc.roll_ki
            return replace(st, roll_err_int=min(max(st.roll_err_int + err * self.cfg.dt, -lim), lim))
        return replace(st, roll_err_int=st.roll_err_int * math.exp(-self.cfg.dt / bc.roll_ki_leak_s))

    def _yaw_integral(self, st: BalanceState, obs: TruckState, roll_e: float, u_yaw_last: float | None,
                      band: RollBand, speed: float) -> BalanceState:  # fmt: skip
        """d(delta)/dt = ki (v / g) (yaw_rate - u_yaw of last cycle's target), integrated while
        the roll is within ``roll_ki_band`` of that target, within +-``bem_yaw_limit``, and
        not growing past the band's edge (a target clipped there cannot lean further)."""
        bc = self.cfg.balance
        if u_yaw_last is None or abs(obs.roll - st.roll_e_prev) >= bc.roll_ki_band:
            return st
        step = bc.bem_yaw_ki * speed / self.p.gravity * (obs.yaw_rate - u_yaw_last) * self.cfg.dt
        target = roll_e + st.bem_yaw_corr + step
        inward = step * (target - 0.5 * (band.lo + band.hi)) < 0
        if band.lo <= target <= band.hi or inward:
            lim = bc.bem_yaw_limit
            return replace(st, bem_yaw_corr=min(max(st.bem_yaw_corr + step, -lim), lim))
        return st

    def _bem(self, obs: TruckState, u_yaw: float, steer: float, learned: bool = True) -> tuple[float, int]:
        """The BEM roll [rad] for the planned yaw rate, and the iterations it took; with the
        GP's term only when ``learned`` (on two wheels, where its data are)."""
        bc = self.cfg.balance
        speed = max(obs.speed, self.cfg.steering.min_speed)
        use = learned and not isinstance(self.residual, ZeroResidual)
        res = self._roll_residual(obs, steer, balance_roll_closed_form(self.p, speed, u_yaw)) if use else None
        if bc.bem_method == "gradient":
            kw = {"alpha": bc.bem_alpha, "eps": bc.bem_eps}
            r = bem_gradient(self.p, speed, u_yaw, res, **kw) if res else bem_gradient(self.p, speed, u_yaw, **kw)
        else:
            r = bem_newton(self.p, speed, u_yaw, res) if res else bem_newton(self.p, speed, u_yaw)
        return r.roll_e, r.iterations

    def _roll_residual(self, obs: TruckState, steer: float, around: float) -> Callable[[float], tuple[float, float]]:
        """(roll) -> (GP roll mean, d mean / d roll) at the current planar state, steady
        (roll_rate = steer_rate = 0) at the planned steer: ONE GP query at ``around`` (the
        closed-form seed) and its tangent (the GP term is smooth on the scale of a Newton
        step: its roll length scale is ~1 rad against steps of < 0.01 rad). On two wheels the
        truck is an inverted pendulum, gravity's roll slope m g l_G cos(roll) / J_t > 0; a
        learned slope may take away at most half of it, or the equilibrium would jump."""
        q = ResidualQuery.single(obs.x_dot, obs.y_dot, around, 0.0, steer, obs.speed, 0.0)
        mean, droll = self.residual.predict_roll(q)
        mu0, dmu0 = float(mean[0]), float(droll[0])
        p = self.p
        slope = p.mass * p.gravity * p.l_g * math.cos(around) / p.roll_inertia
        dmu0 = max(dmu0, -0.5 * slope)

        def f(roll: float) -> tuple[float, float]:
            return mu0 + dmu0 * (roll - around), dmu0

        return f
