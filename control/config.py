"""Controller configuration: one frozen section per layer, SI units and radians inside.

    ControllerConfig
      safety      roll band and roll-rate bound, roll barriers on/off      ([safety] in a file)
      turns       what the truck can turn: plan roll rate, braking, speed range
      guidance    which nominal law, speed loop, line catch-up, the paper law's tie-break
      planner     the path planner: primitives, search budget, re-planning, path following
      initiation  four wheels -> two: sharp turn or ramp                  ([initiation])
      mpc         the CBF-MPC: horizon, weights, input bands, solver
      barriers    CBF gains, uncertainty margins, slack, body reach
      balance     BEM and roll law (eq 19-21), their integral terms
      steering    steer from yaw rate, its limits
      learning    how the GP residual enters

Every field is declared with :func:`param`: its default (the one default of that quantity),
its unit and its range live in the field's metadata, and ``scenarios.spec`` derives the
scenario-file schema from them (a field in ``rad`` is written ``<name>_deg`` in a file,
``rad/s`` ``<name>_deg_s``). Field names are unique across the ``[controller]`` sections
(tested), so ``--set controller.kd=20`` names one quantity. Defaults are the paper's
(Sec. IV-A) unless the field's doc says why not.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

CbfGains = Literal["poles", "paper"]
MarginKind = Literal["none", "paper", "sigma"]
BemMethod = Literal["newton", "gradient"]
GpSteerRate = Literal["zero", "measured", "input_gain"]
MpcBackend = Literal["clarabel", "cvxpy"]
GuidanceKind = Literal["planner", "paper"]
InitiationKind = Literal["none", "sharp-turn", "ramp"]

# units whose file keys carry a suffix and are given in degrees
ANGLE_UNITS: dict[str, tuple[str, float]] = {
    "rad": ("_deg", math.pi / 180.0),
    "rad/s": ("_deg_s", math.pi / 180.0),
}


def param(
    default: Any,
    unit: str = "",
    doc: str = "",
    *,
    gt: float | None = None,
    ge: float | None = None,
    le: float | None = None,
    lt: float | None = None,
) -> Any:
    """A config field: ``default``, ``unit`` ("" for none, "rad", "rad/s", "m", ...), a
    one-line ``doc``, and bounds checked when a scenario file sets it (for tuples, on every
    element)."""
    meta = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "le": le, "lt": lt}
    if isinstance(default, (list, dict)):
        raise TypeError("config defaults must be immutable")
    return field(default=default, metadata=meta)


def field_meta(f: dataclasses.Field) -> dict[str, Any]:  # type: ignore[type-arg]
    return dict(f.metadata) if f.metadata else {"unit": "", "doc": ""}


@dataclass(frozen=True)
class SafetyConfig:
    """The roll band the truck must stay in and the roll-rate bound (the paper's barriers).
    The band used in a run is this one intersected with what the plant allows
    (``Plant.roll_limits``) less ``stop_clearance``: ``control.turns.usable_roll_band``."""

    roll_max: float = param(math.radians(10.0), "rad", "upper roll bound (toward rollover)", gt=0.0, le=math.radians(45.0))
    roll_min: float = param(math.radians(-10.0), "rad", "lower roll bound on two wheels", ge=math.radians(-45.0), lt=0.0)
    roll_rate_max: float = param(math.radians(50.0), "rad/s", "|roll rate| bound", gt=0.0)
    roll_cbf: bool = param(True, "", "roll angle and roll-rate barriers on")
    stop_clearance: float = param(math.radians(1.5), "rad", "the band ends this far short of a physical stop (training wheel): the roll overshoots its target by ~1 deg in the twin's turns (sensor noise, servo delay), and a truck on its stop cannot lean into a turn", ge=0.0)


@dataclass(frozen=True)
class TurnConfig:
    """Limits of the turn set (``control.turns``) beyond the roll band."""

    plan_roll_rate_max: float = param(math.radians(30.0), "rad/s", "BEM roll rate the MPC's plan may ask", gt=0.0)
    path_roll_rate: float = param(math.radians(15.0), "rad/s", "how fast a planned path's lean may change: the roll follows its target through the MPC's plan-rate limit and the roll law's lag kd/kp, and on both plants a swing across the band takes ~1 s", gt=0.0)
    brake_max: float = param(1.5, "m/s^2", "how fast the speed command may fall: braking on two wheels rolls the truck through the tyre forces (4 m/s^2 at a sharp-turn handover doubled the roll rate)", gt=0.0)
    accel_max: float = param(1.5, "m/s^2", "acceleration a plan may ask of the drive", gt=0.0)
    min_speed_two_wheel: float = param(1.5, "m/s", "slowest speed a plan uses on two wheels: steering per unit roll acceleration grows as 1/v^2", gt=0.0)
    max_speed: float = param(4.5, "m/s", "fastest speed a plan uses", gt=0.0)
    steer_hold_fraction: float = param(0.5, "", "on two wheels a steady turn may use this fraction of the steering's range, the rest is the roll law's to correct with: below ~1.5 m/s that, not the band, bounds the lean (holding -10 deg at 0.9 m/s needs 41 deg of steer)", gt=0.0, le=1.0)
    four_wheel_lateral_fraction: float = param(0.5, "", "on four wheels, plans turn at most this fraction of the lateral acceleration that lifts the inner wheels, g tan(phi_G)", gt=0.0, le=1.0)


@dataclass(frozen=True)
class GuidanceConfig:
    """The nominal planar law (Algorithm 1 line 4) and the speed command."""

    guidance: GuidanceKind = param("planner", "", '"planner": plan a path and speed the truck can follow; "paper": head for the goal or line and let the barrier avoid')
    speed_gain: float = param(2.0, "1/s", "planar speed loop u_v = k (v_cmd - v) of the nominal law", gt=0.0)
    lookahead_s: float = param(2.0, "s", "look-ahead along a line reference, times the line's speed", gt=0.0)
    catch_up_factor: float = param(1.4, "", "on a line, speed up to this times the line's speed when behind", ge=1.0)
    catch_up_gain: float = param(0.5, "1/s", "on a line, speed = line speed + this x along-track error", ge=0.0)
    heading_gain: float = param(1.0, "", "paper law: gain on the pursuit curvature", gt=0.0)
    tie_break_width: float = param(0.15, "", "paper law: head-on if the obstacle centre lies within this x rho of the heading line (DESIGN 2 item 3)", ge=0.0)
    tie_break_fraction: float = param(1.0, "", "paper law: the head-on left bias, as a fraction of the left yaw-rate bound", ge=0.0)


@dataclass(frozen=True)
class PlannerConfig:
    """The guidance planner (``control.planner``) and its path follower (``control.follower``)."""

    primitive_s: float = param(0.5, "s", "duration of one motion primitive", gt=0.0)
    line_lookahead_s: float = param(6.0, "s", "a line's planning target lies this long (x the line's speed) past the truck's projection on it, and past any obstacle there: far enough that reaching it never needs a loop", gt=0.0)
    speed_step: float = param(0.5, "m/s", "speed grid of the search (a primitive changes speed by at most one step)", gt=0.0)
    clearance: float = param(0.5, "m", "plans keep this much more than the barrier's keep-out radius, for the tracking error", ge=0.0)
    horizon_s: float = param(8.0, "s", "a plan reaches its target or ends this far ahead, the distance round the obstacles standing in for the rest (it is re-made every replan_period_s)", gt=0.0)
    max_expansions: int = param(240, "", "search budget (nodes expanded) of one plan", ge=1)
    heuristic_weight: float = param(1.2, "", "weighted A*: f = g + w h", ge=1.0)
    replan_period_s: float = param(0.25, "s", "re-plan this often", gt=0.0)
    replan_offset: float = param(0.75, "m", "re-plan at once when the truck is this far from the plan", gt=0.0)
    replan_heading: float = param(math.radians(30.0), "rad", "... or its heading this far from the plan's", gt=0.0)
    keep_plan_margin: float = param(0.5, "s", "a new plan replaces the current one only if it is this much faster (a plan that flips between near-equal routes goes nowhere)", ge=0.0)
    follow_bandwidth: float = param(1.0, "1/s", "path following: natural frequency of the lateral error", gt=0.0)
    follow_damping: float = param(0.9, "", "path following: damping ratio", gt=0.0)
    follow_preview_s: float = param(0.6, "s", "curvature and speed are read this far ahead on the plan: the truck's turn follows a commanded curvature about that late (the roll law's ramp lag kd/kp = 0.34 s, plus the MPC's plan-rate limit and the lean's non-minimum-phase start)", ge=0.0)
    roll_margin: float = param(math.radians(0.5), "rad", "plans lean this much less than the band's edges: the roll tracks its target within it (the twin holds ~3.2 of 3.5 deg), and the follower keeps the rest to correct with", ge=0.0)


@dataclass(frozen=True)
class InitiationConfig:
    """Four wheels -> two. ``sharp-turn``: at a planned point, not before ``start_s``, steer
    to ``steer`` (left lifts the left wheels) and hand over to the balance law once the roll
    passes ``handover_roll`` (DESIGN 2b: holding the steer after lift-off rolls the truck
    over). ``ramp``: drive straight over the ramp at ``ramp_speed``."""

    kind: InitiationKind = param("none", "", "how a four-wheel start gets onto two wheels")
    start_s: float = param(0.0, "s", "the sharp turn begins at the planned point, not before this", ge=0.0)
    steer: float = param(math.radians(30.0), "rad", "sharp-turn steer, > 0 = left", gt=0.0, le=math.radians(45.0))
    handover_roll: float = param(math.radians(-25.0), "rad", "balance control takes over above this roll", gt=-math.pi / 2, le=0.0)
    speed_up_s: float = param(1.5, "s", "paper law: the truck speeds up to the lift speed this long before start_s", ge=0.0)
    timeout_s: float = param(4.0, "s", "a sharp turn or ramp that has not put the truck on two wheels this long after it began has failed", gt=0.0)
    lift_speed_margin: float = param(1.2, "", "enter the sharp turn at this times the model's lift speed sqrt(g tan(phi_G) l1 / tan(steer))", ge=1.0)
    lift_speed_ramp: float = param(1.0, "m/s^2", "while the turn has not lifted the wheels, the speed command rises this fast (the model's lift speed is a guess: tyre slip raises it, DESIGN 2b)", ge=0.0)
    max_lift_speed: float = param(5.5, "m/s", "... up to this", gt=0.0)
    lift_detect_roll: float = param(math.radians(3.0), "rad", "the wheels count as lifted this far above -phi_G", gt=0.0)
    ramp_speed: float = param(3.5, "m/s", "speed over a ramp (DESIGN 2b: a 0.15 m ramp lifts the truck at 3-4 m/s)", gt=0.0)


@dataclass(frozen=True)
class MpcConfig:
    """The CBF-MPC (eq 18, ``control.mpc``): horizon, weights, input bands, solver."""

    # at most 50: 1 s ahead at 20 ms, ~5x the roll's time constant (a longer plan changes
    # little), and the cycle grows ~linearly with H (median 2.7 / 6.1 / 9.8 ms at H = 15 /
    # 30 / 50 here), so H = 50 still fits the control period with room
    horizon: int = param(5, "", "MPC horizon H (1 s ahead at most)", ge=1, le=50)
    w_state: tuple[float, float, float, float, float, float] = param((20.0, 20.0, 20.0, 10.0, 10.0, 10.0), "", "W1 on e = chi_d - chi, chi = [x, y, roll, x_dot, y_dot, roll_dot] (paper)", ge=0.0)
    w_input: tuple[float, float] = param((5.0, 5.0), "", "W2 on u_s - u_nom (paper)", ge=0.0)
    speed_band: float = param(0.2, "m/s^2", "the MPC may change u_v this much from the speed loop's", ge=0.0)
    brake_band: float = param(1.3, "m/s^2", "... and brake this much more; that braking is applied to the speed command (0: the paper's constant speed)", ge=0.0)
    emergency_brake_band: float = param(2.5, "m/s^2", "... and this much more where the obstacle barriers' certificate needs it: the truck may drop onto four wheels, which is safe, where running on would not be (0: off)", ge=0.0)
    backend: MpcBackend = param("clarabel", "", '"clarabel": the condensed QP through Clarabel directly; "cvxpy": the same QP through cvxpy Parameters')


@dataclass(frozen=True)
class BarrierConfig:
    """CBF gains (DESIGN 2 item 2), the uncertainty margins (item 8), slack, body reach."""

    use_cbf: bool = param(True, "", "obstacle barriers (set by --no-cbf)")
    cbf_gains: CbfGains = param("poles", "", '"poles": real poles -p1, -p2, h_dd + (p1 + p2) h_d + p1 p2 h >= 0; "paper": gamma = [1, 1.5] (complex poles)')
    obstacle_poles: tuple[float, float] = param((1.0, 2.0), "1/s", "obstacle HOCBF poles", gt=0.0)
    roll_poles: tuple[float, float] = param((8.0, 8.0), "1/s", "roll-angle HOCBF poles", gt=0.0)
    roll_rate_pole: float = param(8.0, "1/s", "first-order CBF on the roll rate", gt=0.0)
    paper_gamma: tuple[float, float] = param((1.0, 1.5), "", "the paper's (gamma_0 on h, gamma_1 on h_dot)", ge=0.0)
    sampled_rate_margin: float = param(0.05, "", "the filter's roll-rate bound shrinks by this fraction: its CBF holds in continuous time, the input is held for dt (3 %: paper-c peaked at 50.3 deg/s; 5 %: 49.3)", ge=0.0, lt=1.0)
    margin: MarginKind = param("sigma", "", '"sigma": rho + z sigma T^2 / 2; "paper": sigma^2 off h; "none"')
    margin_probability: float = param(0.95, "", "eta of the sigma margin", gt=0.5, lt=1.0)
    margin_time: float = param(1.0, "s", "T of the obstacle sigma margin", gt=0.0)
    roll_margin_time: float = param(0.0, "s", "T of the roll bound's sigma margin; 0 = off (on the twin it took 1-2 deg of the +3.5 deg band and, moving with sigma, threw a truck near the edge off two wheels)", ge=0.0)
    slack_weight: float = param(1.0e4, "", "L1 weight per barrier per step", gt=0.0)
    footprint_radius: float = param(0.0, "m", "how far the body reaches beyond C2 in the plane; added to every obstacle's buffer (the twin reports its own)", ge=0.0)


@dataclass(frozen=True)
class BalanceConfig:
    """BEM (eq 19-20) and roll law (eq 21), with two integral terms the paper does not have."""

    integral: bool = param(True, "", "the integral and adaptive terms the paper does not have (roll_ki, bem_yaw_ki, guidance's lean-offset estimate); false: the paper's controller, the GP its only correction. A scenario that does not set it gets true without the GP and false with it (scenarios.spec.controller_config): the terms stand in for a learnt model of the error")
    kp: float = param(35.0, "1/s^2", "roll law P gain (paper)", ge=0.0)
    kd: float = param(12.0, "1/s", "roll law D gain: 12 ~ 2 sqrt(kp) is critically damped; the paper's 20 is overdamped (the roll trails the BEM by ~0.5 s)", ge=0.0)
    gain_schedule_speed: float = param(0.0, "m/s", "> 0 scales kp, kd by (v / this)^2 below it", ge=0.0)
    roll_ki: float = param(20.0, "1/s^3", "integral of roll - roll_e: the nominal model's drift error leaves a steady offset (0 = off)", ge=0.0)
    roll_ki_limit: float = param(3.0, "rad/s^2", "bound of the roll integral's contribution", ge=0.0)
    roll_ki_band: float = param(math.radians(1.0), "rad", "integrate only while |roll - roll_e| < this (conditional anti-windup)", gt=0.0)
    roll_ki_leak_s: float = param(0.5, "s", "outside that band the integral decays with this time constant (a held one can park the roll outside the band)", gt=0.0)
    bem_yaw_ki: float = param(0.5, "1/s", "yaw-rate integral on the BEM target: d delta/dt = ki (v/g) (r - u_yaw,plan); the truck turns at the planned rate where the BEM's map is off (0 = off)", ge=0.0)
    bem_yaw_limit: float = param(math.radians(3.0), "rad", "bound of that correction", ge=0.0)
    bem_rate_time_constant: float = param(0.0, "s", "> 0: eq 21's target rate, the BEM target's change over a period low-passed with this time constant, enters the law's e_dot (the roll follows a moving target instead of trailing it by kd / kp; the MPC still predicts the loop without it); 0: the rate taken as 0. The target's acceleration stays out: a second difference of the re-planned target is mostly its cycle-to-cycle jitter", ge=0.0)
    bem_method: BemMethod = param("newton", "", '"newton" from the closed form, or the paper\'s "gradient" descent (corrected, in degrees)')
    bem_alpha: float = param(0.05, "", "gradient step of the paper's method", gt=0.0)
    bem_eps: float = param(0.005, "", "its stopping threshold on F^2", gt=0.0)


@dataclass(frozen=True)
class SteeringConfig:
    """Steer from yaw rate, tan(steer) = u_yaw l1 cos(roll + phi_G) / v, bounded (DESIGN 2 item 10)."""

    steer_max: float = param(math.radians(30.0), "rad", "steer angle bound", gt=0.0, le=math.radians(60.0))
    steer_rate_max: float = param(math.radians(400.0), "rad/s", "steer rate bound", gt=0.0)
    min_speed: float = param(0.5, "m/s", "speed floor of steer-from-yaw-rate (singular at v = 0)", gt=0.0)
    servo_time_constant: float = param(0.02, "s", "first-order lag of the steering servo as the controller models it (the twin's kv / kp); 0 = ideal", ge=0.0)


@dataclass(frozen=True)
class LearningConfig:
    """How the GP residual enters the controller."""

    use_gp: bool = param(True, "", "use the residual model (set by --no-gp)")
    gp_in_roll_law: bool = param(True, "", "the GP roll mean in the roll law and the roll filter")
    gp_input_iterations: int = param(0, "", "fixed-point steps for the GP term's steer dependence in the roll law", ge=0)
    gp_steer_rate: GpSteerRate = param("zero", "", '"zero": the quasi-steady residual mu(x, steer, 0); "measured": (steer - steer_prev) / dt; "input_gain": the roll law and filter take the learned d mu / d steer_rate as a change of their input gain (control.balance)')
    gp_planar: bool = param(True, "", "the GP's lateral planar mean in the prediction and the nominal law")
    online: bool = param(True, "", "learn the truck's own roll residual while it drives: a small GP on what the fleet GP misses, from the run's measured roll accelerations (control.adaptation); only with the GP")
    online_samples: int = param(100, "", "the samples the online GP holds (the newest)", ge=1)
    online_every: int = param(2, "", "one sample every this many balanced cycles", ge=1)
    online_bias_sd: float = param(0.5, "rad/s^2", "prior sd of the truck's constant roll offset from the fleet GP (on the twin's fleet, +-1 cm CoM draw, the steady error's sd between trucks is ~0.25)", gt=0.0)
    online_local_sd: float = param(0.3, "rad/s^2", "prior sd of the online GP's local (squared-exponential) part", ge=0.0)
    online_roll_scale: float = param(math.radians(5.0), "rad", "the local part's roll length scale", gt=0.0)
    online_steer_scale: float = param(math.radians(5.0), "rad", "the local part's steer length scale", gt=0.0)
    online_speed_scale: float = param(0.5, "m/s", "the local part's speed length scale", gt=0.0)
    online_noise_sd: float = param(0.5, "rad/s^2", "noise sd of one measured roll residual (the twin's roll-rate noise, differenced over 2 dt, gives ~0.35)", gt=0.0)
    online_settle_s: float = param(0.5, "s", "nothing is learnt this long after the truck comes onto two wheels or back into the band (contact transients)", ge=0.0)
    online_gate: float = param(4.0, "", "a sample further than this many predictive sds from the online GP's mean is dropped", gt=0.0)
    gp_steer_time_constant: float = param(0.15, "s", "the GP is asked at the state with the measured steer low-passed over this (0, or an ideal steering, steering.servo_time_constant = 0: the measured steer): its steer slope was learnt in balanced turns, where the steer moves with the roll, and fed back at the servo's own pace it closed an ~8 Hz loop through the steering at the band's edge (docs/learning.md)", ge=0.0)


PresetName = Literal["project", "paper"]

# A preset is a set of defaults a scenario's own [controller] keys override. "paper": the
# controller of Sec. IV-A as printed: gamma = [1, 1.5] (complex poles), kd = 20, the variance
# margin sigma^2 off h, no integral terms, the BEM by gradient descent (alpha = 0.05,
# eps = 0.005, the fields' defaults).
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "project": {},
    "paper": {
        "barriers": {"cbf_gains": "paper", "margin": "paper"},
        "balance": {"kd": 20.0, "integral": False, "bem_method": "gradient"},
    },
}


SECTIONS: tuple[str, ...] = (
    "turns",
    "guidance",
    "planner",
    "mpc",
    "barriers",
    "balance",
    "steering",
    "learning",
)  # the [controller] table of a scenario file; safety and initiation have their own


@dataclass(frozen=True)
class ControllerConfig:
    """All of the controller's settings, one section per layer (module docstring)."""

    dt: float = param(0.02, "s", "control period", gt=0.0)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    turns: TurnConfig = field(default_factory=TurnConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    initiation: InitiationConfig = field(default_factory=InitiationConfig)
    mpc: MpcConfig = field(default_factory=MpcConfig)
    barriers: BarrierConfig = field(default_factory=BarrierConfig)
    balance: BalanceConfig = field(default_factory=BalanceConfig)
    steering: SteeringConfig = field(default_factory=SteeringConfig)
    learning: LearningConfig = field(default_factory=LearningConfig)

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise ValueError(f"controller.dt must be > 0, got {self.dt}")
        if self.safety.roll_min >= self.safety.roll_max:
            raise ValueError("safety.roll_min_deg must be below safety.roll_max_deg")

    @property
    def horizon(self) -> int:
        return self.mpc.horizon

    @staticmethod
    def preset(name: str) -> ControllerConfig:
        """The defaults of preset ``name`` (``PRESETS``)."""
        if name not in PRESETS:
            raise ValueError(f"unknown controller preset {name!r}: expected one of {', '.join(PRESETS)}")
        base = ControllerConfig()
        return base.replace(
            **{sec: dataclasses.replace(getattr(base, sec), **kw) for sec, kw in PRESETS[name].items()}
        )

    def replace(self, **sections: Any) -> ControllerConfig:
        """A copy with whole sections or ``dt`` replaced."""
        return dataclasses.replace(self, **sections)

    def with_fields(self, section: str, **changes: Any) -> ControllerConfig:
        """A copy with fields of one section changed: ``cfg.with_fields("balance", kd=20.0)``."""
        return dataclasses.replace(
            self, **{section: dataclasses.replace(getattr(self, section), **changes)}
        )
