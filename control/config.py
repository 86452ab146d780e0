"""Controller configuration: one frozen dataclass, SI units and radians.

Scenario files give angles in degrees; ``scenarios.spec`` converts them. Defaults are the
paper's (Sec. IV-A) unless DESIGN.md says why not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

CbfGains = Literal["poles", "paper"]
MarginKind = Literal["none", "paper", "sigma"]
BemMethod = Literal["newton", "gradient"]
GpSteerRate = Literal["zero", "measured"]
MpcBackend = Literal["clarabel", "cvxpy"]


@dataclass(frozen=True)
class ControllerConfig:
    """All knobs of ``control.controller.SkiStuntController``.

    CBF gains: ``cbf_gains = "poles"`` uses real negative poles -p1, -p2 for the
    high-order CBF  h_dd + (p1 + p2) h_d + p1 p2 h >= 0  (DESIGN 2, item 2);
    ``"paper"`` uses the paper's gamma = [1, 1.5]  (h_dd + 1.5 h_d + 1.0 h >= 0, complex
    poles: h may dip below zero even with a perfect model).
    """

    horizon: int = 5
    dt: float = 0.02  # control period [s]
    # MPC weights (paper: W1 = diag(20, 20, 20, 10, 10, 10), W2 = diag(5, 5)) on
    # e = chi_d - chi, chi = [x, y, roll, x_dot, y_dot, roll_dot], and e_u = u_s - u_nom.
    w_state: tuple[float, float, float, float, float, float] = (20.0, 20.0, 20.0, 10.0, 10.0, 10.0)
    w_input: tuple[float, float] = (5.0, 5.0)
    # Barriers
    use_cbf: bool = True  # obstacle barriers
    use_roll_cbf: bool = True  # roll angle and roll rate barriers
    cbf_gains: CbfGains = "poles"
    obstacle_poles: tuple[float, float] = (1.0, 2.0)  # [1/s]; psi(0) >= 0 head-on needs larger
    roll_poles: tuple[float, float] = (8.0, 8.0)  # [1/s]
    roll_rate_pole: float = 8.0  # [1/s] first-order CBF on roll rate
    # The filter's roll-rate bound is shrunk by this fraction: its CBF holds in continuous
    # time, but the input is held for dt = 20 ms. With 3 % paper-c's rate still overshot
    # 50 deg/s by 0.6 % (50.3 deg/s, `skistunt run paper-c`); with 5 % it peaks at 49.3.
    sampled_rate_margin: float = 0.05
    paper_gamma: tuple[float, float] = (1.0, 1.5)  # (gamma_0 on h, gamma_1 on h_dot)
    roll_max: float = math.radians(10.0)  # [rad] upper roll bound (toward rollover)
    roll_min: float = math.radians(-10.0)  # [rad] lower bound for the two-wheel plan
    roll_rate_max: float = math.radians(50.0)  # [rad/s]
    margin: MarginKind = "sigma"
    margin_probability: float = 0.95  # eta for the "sigma" margin
    margin_time: float = 1.0  # [s] T_m of the "sigma" margin, delta = z sigma T_m^2 / 2
    # [s] T_m of the roll bound's "sigma" margin, delta = z sigma_roll T_m^2 / 2 [rad]; 0 (the
    # default) turns it off, the obstacle margin stays. On the twin the GP's roll sigma at
    # the controller's states is 0.4-0.7 rad/s^2, chatter more than model error, and with
    # the roll loop's own time (T = sqrt(2 / kp) = 0.24 s, the steady error a / kp of a
    # constant acceleration error a) that is 1.1-1.9 deg of the +3.5 deg band. Worse, the
    # margin moves with sigma: a state near the band's edge is suddenly outside it and the
    # filter steers hard to get back (twin-circle seed 15, observed roll +2 deg from the
    # calibration error: thrown off two wheels within 2 s). T_m = 1 s took the whole band.
    roll_margin_time: float = 0.0
    slack_weight: float = 1.0e4  # L1 weight per barrier per step
    # [m] how far the vehicle's body reaches beyond C2 in the ground plane; added to every
    # obstacle's buffer. 0 for the paper's point model; ~0.66 m for the MuJoCo truck (C2 is
    # its rear-right contact point, the front-left chassis corner is 0.66 m away on two
    # wheels), or its geoms touch an obstacle while h >= 0.
    footprint_radius: float = 0.0
    # Roll law (eq 21) and speed scheduling of its gains
    # kd: the paper's kd = 20 with kp = 35 is overdamped (poles -1.9 and -18 1/s): the roll
    # trails the BEM target by ~0.5 s and the truck overshoots every turn. kd = 12 ~ 2 sqrt(kp)
    # is critically damped (double pole at -5.9 1/s). Set kd = 20 to run the paper's value.
    kp: float = 35.0  # [1/s^2]
    kd: float = 12.0  # [1/s]
    # Integral action on the roll error: the nominal model's drift error leaves a steady
    # roll offset (~0.25-1 deg short of the BEM in the twin's right turns, where the band is
    # only +3.5 deg, so turns come out weaker than planned and the goal approach loops).
    # Integrated only within roll_ki_band of the target (conditional anti-windup): with
    # integration everywhere, the sharp-turn handover and the slalom's swings wound it up
    # and twin-slalom fell to 16/20; within 1 deg, 20/20 (session 3). 0 turns it off.
    roll_ki: float = 20.0  # [1/s^3]
    roll_ki_limit: float = 3.0  # [rad/s^2] bound of the integral's contribution
    roll_ki_band: float = math.radians(1.0)  # [rad] integrate only while |roll - roll_e| < this
    # Outside the band the integral decays with this time constant instead of being held: a
    # held term of up to roll_ki_limit / kp (~5 deg) can park the roll outside the band for
    # good (the P term cancelled by the frozen integral, so neither moves; seen on twin-slalom
    # once the BEM target itself was corrected by bem_yaw_ki). math.inf holds it.
    roll_ki_leak_s: float = 0.5  # [s]
    # Integral action on the yaw rate, through the BEM target: the BEM maps the planned yaw
    # rate to a roll with the model (+ GP); where that map is wrong the roll law holds the
    # target and the truck turns at another rate (twin-obstacle at 1.5 m/s: ~1/3 of the
    # planned right turn, so the goal approach spirals out). The target is corrected by
    #   d(delta)/dt = bem_yaw_ki (v / g) (yaw_rate - u_yaw,plan),  |delta| <= bem_yaw_limit
    # (v / g = -d roll_e / d u_yaw of the nominal BEM near 0, so the yaw error decays at
    # ~bem_yaw_ki), integrated only while the roll is within roll_ki_band of its target
    # (the same conditional anti-windup: in a transient the yaw rate is the roll law's).
    # The corrected target is still clipped to the roll band. 0 turns it off.
    bem_yaw_ki: float = 0.5  # [1/s]
    bem_yaw_limit: float = math.radians(3.0)  # [rad]
    gain_schedule_speed: float = 0.0  # [m/s]; > 0 scales kp, kd by (v / this)^2 below it
    # Steering and speed
    steer_max: float = math.radians(30.0)  # [rad]
    steer_rate_max: float = math.radians(400.0)  # [rad/s]
    min_speed: float = 0.5  # [m/s] floor for steer-from-yaw-rate (singular at v = 0)
    speed_gain: float = 2.0  # [1/s] planar nominal speed loop
    heading_gain: float = 1.0  # gain on the pure-pursuit curvature of the nominal law
    # A goal that needs more than this fraction of the roll-limited curvature is driven away
    # from (straight) until it can be reached with margin: the roll loop lags the plan.
    goal_kappa_fraction: float = 1.0
    lookahead_s: float = 2.0  # [s] look-ahead along a line reference
    catch_up_factor: float = 1.4  # line tracking: speed up to this x the line's speed when behind
    # [m/s^2] how fast the speed command may fall: braking a truck on two wheels pitches and
    # rolls it through the tyre forces, which the roll model leaves out (a 4 m/s^2 brake at
    # the handover of a sharp turn took the twin's roll rate from 33 to 70 deg/s).
    speed_cmd_rate_max: float = 1.5
    goal_tolerance: float = 0.5  # [m]
    plan_roll_rate_max: float = math.radians(30.0)  # [rad/s] BEM roll rate the plan may ask
    speed_band: float = 0.2  # [m/s^2] MPC may change u_v this much from the speed loop
    # [m/s^2] and may brake this much more: the plan's u_v below the speed loop's is then
    # applied (speed command + (u_v - u_v,nom) / speed_gain, still within
    # speed_cmd_rate_max), so an obstacle barrier can slow the truck where no turn clears.
    # 1.3 + speed_band = speed_cmd_rate_max. 0: the planned u_v only shapes the MPC's own
    # prediction (the paper holds v constant).
    brake_band: float = 1.3
    # Slow for a turn the roll band cannot make at this speed (line references). In the
    # balance phase, with the line's pursuit point ahead at bearing alpha and
    # distance L, the arc through it has curvature kappa = 2 sin(alpha) / L and needs the
    # lateral acceleration v^2 |kappa|; the band allows a_side = g tan(roll limit) on that
    # side (right: roll_max, 3.5 deg -> 0.6 m/s^2, a 26 m radius at 3.9 m/s; left: -roll_min).
    # Where v^2 |kappa| > a_side the speed command is capped at sqrt(a_side / |kappa|), not
    # below turn_speed_min (the braking itself within speed_cmd_rate_max). Without it a line
    # run catching up at 1.4 x 2.8 m/s could not turn right between twin-slalom's obstacles
    # and looped round them. L (here and in the pursuit law) is lookahead_s x the speed the
    # line loop asks for before the cap: at the truck's own speed it would shrink as the
    # truck slows, the cap would chase itself down, and the point could fall behind the
    # truck (a loop). False: the paper's constant speed and the truck's own look-ahead.
    slow_for_turns: bool = True
    turn_speed_min: float = 1.5  # [m/s]
    tie_break_width: float = 0.15  # head-on if the centre is within this x rho of the heading line
    tie_break_fraction: float = 1.0  # left bias, as a fraction of the BEM yaw-rate bound
    # [m] an obstacle to be passed on its left is seen by the barrier as a larger disc whose
    # centre lies this far right of the heading line (controller._committed_obstacle)
    pass_side_clearance: float = 0.3
    bem_feedforward: bool = False  # feed the plan's BEM rate and acceleration to the roll law
    bem_accel_max: float = 20.0  # [rad/s^2] clip on the plan's BEM acceleration feed-forward
    # Learning
    use_gp: bool = True
    gp_in_roll_law: bool = True  # use the GP roll mean in the roll law and the roll filter
    gp_input_iterations: int = 0  # fixed-point steps for the GP term's steer dependence (roll law)
    # The steer rate the GP is queried at. "zero": the quasi-steady residual mu(x, steer, 0).
    # The roll model (eq 7) has no steer-rate input, but the twin's roll does respond to it
    # (the yaw-acceleration term, DESIGN 2b, ~0.6 yaw_dd), and a GP that learned it, queried
    # at the rate the controller has just applied, closes a loop through the steering: a
    # 20 ms step of u_yaw moves the learned term ~5x as much as the nominal steer term, and
    # the law's cancellation oscillates (156 deg/s median steer rate on twin-obstacle).
    # "measured": (steer - steer_prev) / dt, the paper's literal reading.
    gp_steer_rate: GpSteerRate = "zero"
    # Use the GP's planar mean (its part normal to the heading) in the MPC prediction and the
    # nominal law; its sigma feeds the obstacle margin either way.
    gp_planar: bool = True
    # BEM (DESIGN 2, item 4)
    bem_method: BemMethod = "newton"
    bem_alpha: float = 0.05  # gradient step of the paper's method (in degrees, see bem.py)
    bem_eps: float = 0.005
    # Solver
    backend: MpcBackend = "clarabel"

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError(f"controller.horizon must be >= 1, got {self.horizon}")
        if not self.dt > 0:
            raise ValueError(f"controller.dt must be > 0, got {self.dt}")
        if not self.roll_ki_leak_s > 0:
            raise ValueError(f"controller.roll_ki_leak_s must be > 0, got {self.roll_ki_leak_s}")
        if not (self.bem_yaw_ki >= 0 and self.bem_yaw_limit >= 0):
            raise ValueError("controller.bem_yaw_ki and bem_yaw_limit must be >= 0")
        if not 0.5 < self.margin_probability < 1:
            raise ValueError("controller.margin_probability must lie in (0.5, 1)")
