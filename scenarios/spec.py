"""Scenario files: the TOML schema as frozen, typed dataclasses, loading and validation.

A scenario file is TOML in SI units with angles in degrees (the code uses radians; the
conversion happens here and nowhere else). Schema (``*`` = required)::

    name*        str    [A-Za-z0-9_.-]+, used in run directory names
    description  str    one line, shown by ``skistunt list``                 (default "")
    plant        str    "analytic" | "twin"; ``--plant`` overrides it        (default "analytic")
    duration_s*  float  simulated time [s], > 0

    [vehicle]    speed_mps*         float  cruise speed set-point [m/s], > 0; with a line
                                           reference it must equal |(vx, vy)|
    [start]      x, y               float  rear contact point C2 [m]                   (0, 0)
                 yaw_deg            float  heading [deg]                                (0)
                 mode               str    "two-wheel" | "four-wheel"          ("two-wheel")
                 roll_deg           float  roll from the balanced pose [deg], |.| <= 45;
                                           counts in two-wheel mode only            (0)
                 roll_rate_deg_s    float  [deg/s], two-wheel mode only             (0)
                 speed_mps          float  initial speed [m/s], >= 0       (vehicle.speed_mps)
    [goal]       x*, y*             float  goal point [m]
                 tolerance_m        float  reached when |r - goal| <= this [m], > 0    (0.5)
    [reference]  kind               str    "line": r_d(t) = (x0 + vx t, y0 + vy t);  ("line")
                                           "free": no planar target, the truck drives
                                           straight on two wheels (obstacles still count)
                 vx*, vy*           float  [m/s] (line only)
                 x0, y0             float  [m]                                          (0, 0)
                 tolerance_m        float  tracked when the final |r - r_d| <= this [m] (1.0)
    [[obstacles]] x*, y*            float  centre [m]
                 radius*            float  R [m], > 0
                 buffer             float  the paper's R_eps [m], >= 0                  (0)
    [controller] horizon            int    MPC horizon H, 1..50                           (5)
                 <field>            any field of a controller section of
                                    ``control.config`` (turns, guidance, planner, mpc,
                                    barriers, balance, steering, learning) by name, e.g.
                                    guidance = "paper", kd = 20, steer_max_deg = 25;
                                    type, unit and range from the field's metadata
                                    (radian fields are given in degrees, ``<name>_deg`` or
                                    ``<name>_deg_s``); ``skistunt keys`` lists them all
    [safety]     roll_max_deg       float  upper roll bound [deg], in (0, 45]            (10)
                 roll_min_deg       float  lower roll bound [deg], in [-45, roll_max)   (-10)
                 roll_rate_max_deg_s float |roll rate| bound [deg/s], > 0                (50)
                 roll_cbf           bool   roll and roll-rate barriers on             (true)
                                    (the run uses this band intersected with what the
                                    plant allows, e.g. the twin's training wheel)
    [initiation] kind               str    "none" | "sharp-turn" | "ramp"           ("none")
                 start_s            float  the sharp turn begins at its planned point,
                                           not before this [s], in [0, duration)       (0)
                 steer_deg          float  sharp-turn steer [deg], in (0, 45], left   (30)
                 handover_roll_deg  float  balance control takes over above this roll
                                           [deg], in (-90, 0]                          (-25)
                 timeout_s          float  a sharp turn not on two wheels after this
                                           has failed [s], > 0                           (4)
                 ramp_speed         float  speed over the ramp [m/s]                   (3.5)
                 <field>            any other ``control.config.InitiationConfig`` field
                 ramp_distance_m    float  ramp foot ahead of the start along yaw [m], >= 0
                                           (where C2 is at start_s: start speed x start_s)
                 ramp_length_m      float  > 0                                          (0.8)
                 ramp_width_m       float  > 0                                          (0.3)
                 ramp_height_m      float  > 0                                         (0.15)
                 ramp_lateral_offset_m float ramp centre left of C2's path [m]          (0.5)
    [success]    min_two_wheel_s    float  success also needs this long on two wheels [s],
                                           >= 0                                          (0)
    [analytic]   training_wheel     bool   the analytic plant's outrigger at +5 deg   (true)
                 unmodeled          bool   add the paper's f_u terms                   (true)
    [twin]       randomize          bool   domain randomisation per seed             (false)
                 friction           float  tyre friction coefficient, > 0   (model default)
                 mass_scale         float  chassis mass multiplier, > 0                  (1)
                 com_height_scale   float  CoM height multiplier, in [0.5, 1.5]          (1)
                 servo_delay_s      float  steering servo delay [s], >= 0   (model default)
                 sensor_noise       float  multiplier of the twin's sensor noise, >= 0
                                                                             (twin default)
                 phi_g_error_deg    float  balance-angle calibration error of the roll
                                           the controller sees [deg], |.| <= 10          (0)
                 randomize_com_height_m
                                    float  half-range of the CoM-height draw [m], in
                                           [0, 0.05]; 0 keeps every truck's CoM nominal
                                                                             (0.01)

Exactly one of ``[goal]`` and ``[reference]``. Every error is a :class:`ScenarioError` with
one line naming the key, e.g. ``scenario.toml: obstacles[0].radius must be > 0, got -1.0``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from control.config import (
    PRESETS,
    SECTIONS,
    ControllerConfig,
    InitiationConfig,
    MpcConfig,
    SafetyConfig,
)
from control.types import Obstacle, Ramp, Reference
from scenarios import schema
from twin.interface import StartPose

PlantName = Literal["analytic", "twin"]
StartModeName = Literal["two-wheel", "four-wheel"]
InitiationKind = Literal["none", "sharp-turn", "ramp"]

PLANTS: tuple[str, ...] = ("analytic", "twin")
START_MODES: tuple[str, ...] = ("two-wheel", "four-wheel")
INITIATION_KINDS: tuple[str, ...] = ("none", "sharp-turn", "ramp")
REFERENCE_KINDS: tuple[str, ...] = ("line", "free")

# [controller] keys set elsewhere (one place per setting)
_RESERVED_CONTROLLER: dict[str, str] = {
    "use_cbf": "use the --no-cbf flag",
    "use_gp": "use the --no-gp flag",
}


def _controller_file_fields() -> dict[str, tuple[str, schema.FileField]]:
    """[controller] file key -> (config section, field) over ``control.config.SECTIONS``
    (plus ``dt``); field names are unique across them (tested)."""
    out: dict[str, tuple[str, schema.FileField]] = {}
    for section in SECTIONS:
        cls = type(getattr(ControllerConfig(), section))
        for ff in schema.file_fields(cls):
            out[ff.key] = (section, ff)
    for ff in schema.file_fields(ControllerConfig):
        if ff.hint is float:
            out[ff.key] = ("", ff)
    return out


CONTROLLER_KEYS = _controller_file_fields()
# [controller] preset = "paper" | "project": the defaults the other keys override
PRESET_KEY = "preset"
# the MPC horizon's bound, from its field (control.config.MpcConfig.horizon)
MAX_HORIZON = int(CONTROLLER_KEYS["horizon"][1].bounds["le"])
SAFETY_FIELDS = schema.file_fields(SafetyConfig)
INITIATION_FIELDS = schema.file_fields(InitiationConfig)
_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


# a line scenario's vehicle.speed_mps may differ from |(vx, vy)| by this fraction (round-off
# of a speed written out by hand, e.g. 2.2627417 for 1.6 sqrt 2)
LINE_SPEED_RTOL = 1e-3


class ScenarioError(ValueError):
    """Bad scenario input. The message is one line and names the offending key."""


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class VehicleSpec:
    """``speed_mps``: cruise speed set-point [m/s]."""

    speed_mps: float


@dataclass(frozen=True)
class StartSpec:
    """Initial pose. Position [m] of C2, ``yaw_deg`` [deg], ``roll_deg`` [deg] from the
    balanced pose and ``roll_rate_deg_s`` [deg/s] (both ignored in four-wheel mode, where
    the truck rests at roll = -phi_G), ``speed_mps`` [m/s] (None = vehicle.speed_mps)."""

    x: float = 0.0
    y: float = 0.0
    yaw_deg: float = 0.0
    mode: StartModeName = "two-wheel"
    roll_deg: float = 0.0
    roll_rate_deg_s: float = 0.0
    speed_mps: float | None = None


@dataclass(frozen=True)
class GoalSpec:
    """Goal point [m]; reached when the distance from C2 is <= ``tolerance_m`` [m]."""

    x: float
    y: float
    tolerance_m: float = 0.5


@dataclass(frozen=True)
class ReferenceSpec:
    """Line reference r_d(t) = (x0 + vx t, y0 + vy t) [m]; the run "tracked" it when the
    final distance |r - r_d| is <= ``tolerance_m`` [m]. ``kind = "free"``: no planar target
    (vx = vy = 0): the truck drives straight, and success is staying up (see SuccessSpec)."""

    vx: float
    vy: float
    kind: Literal["line", "free"] = "line"
    x0: float = 0.0
    y0: float = 0.0
    tolerance_m: float = 1.0

    def point(self, t: float) -> tuple[float, float]:
        """Reference position [m] at time ``t`` [s]."""
        return (self.x0 + self.vx * t, self.y0 + self.vy * t)


@dataclass(frozen=True)
class ObstacleSpec:
    """Circular obstacle: centre [m], ``radius`` R [m], ``buffer`` R_eps [m]."""

    x: float
    y: float
    radius: float
    buffer: float = 0.0


SafetySpec = schema.file_view(
    SafetyConfig,
    "SafetySpec",
    doc="[safety]: ``control.config.SafetyConfig`` in file units (roll_max_deg, roll_min_deg, "
    "roll_rate_max_deg_s, roll_cbf).",
)

InitiationSpec = schema.file_view(
    InitiationConfig,
    "InitiationSpec",
    extra=(
        ("ramp_distance_m", float | None, None),  # None: start speed x start_s
        ("ramp_length_m", float, 0.8),
        ("ramp_width_m", float, 0.3),
        ("ramp_height_m", float, 0.15),
        ("ramp_lateral_offset_m", float, 0.5),
    ),
    doc="[initiation]: ``control.config.InitiationConfig`` in file units, and where the ramp "
    "of a ramp initiation lies (``ramp``).",
)


@dataclass(frozen=True)
class TwinSpec:
    """MuJoCo twin options; ``None`` keeps the model's own value."""

    randomize: bool = False
    friction: float | None = None
    mass_scale: float = 1.0
    com_height_scale: float = 1.0
    servo_delay_s: float | None = None
    sensor_noise: float | None = None
    phi_g_error_deg: float = 0.0
    randomize_com_height_m: float | None = None

    def twin_config_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``twin.mujoco_twin.TwinConfig`` (radians for the phi_G
        error; keys left at ``None`` keep the twin's own values)."""
        kwargs: dict[str, Any] = {
            "randomize": self.randomize,
            "mass_scale": self.mass_scale,
            "com_height_scale": self.com_height_scale,
            "phi_g_error": math.radians(self.phi_g_error_deg),
        }
        for key in ("friction", "servo_delay_s", "sensor_noise"):
            if getattr(self, key) is not None:
                kwargs[key] = getattr(self, key)
        if self.randomize_com_height_m is not None:
            from twin.randomize import RandomizationRanges

            kwargs["ranges"] = RandomizationRanges(com_height_m=self.randomize_com_height_m)
        return kwargs


@dataclass(frozen=True)
class SuccessSpec:
    """Extra success criteria: ``min_two_wheel_s`` [s] on two wheels (issue 5: >= 5 s)."""

    min_two_wheel_s: float = 0.0


@dataclass(frozen=True)
class AnalyticSpec:
    """Options of the paper's analytic plant. The paper's simulation shows roll peaks of
    15 deg, so it had no training wheel: the paper scenarios switch it off."""

    training_wheel: bool = True
    unmodeled: bool = True  # the paper's f_u terms


@dataclass(frozen=True)
class ScenarioSpec:
    """A validated scenario (file units: SI, degrees). ``controller`` holds the
    ``[controller]`` overrides exactly as given (keys as in the file, e.g.
    ``steer_max_deg``); :func:`controller_config` turns them into a ControllerConfig.
    ``source`` is where the spec came from (not part of equality)."""

    name: str
    duration_s: float
    vehicle: VehicleSpec
    start: StartSpec = field(default_factory=StartSpec)
    description: str = ""
    plant: PlantName = "analytic"
    goal: GoalSpec | None = None
    reference: ReferenceSpec | None = None
    obstacles: tuple[ObstacleSpec, ...] = ()
    controller: dict[str, Any] = field(default_factory=dict)
    safety: SafetySpec = field(default_factory=SafetySpec)
    initiation: InitiationSpec = field(default_factory=InitiationSpec)
    twin: TwinSpec = field(default_factory=TwinSpec)
    success: SuccessSpec = field(default_factory=SuccessSpec)
    analytic: AnalyticSpec = field(default_factory=AnalyticSpec)
    source: str = field(default="", compare=False)

    @property
    def horizon(self) -> int:
        """MPC horizon H (``controller.horizon``, default ControllerConfig's)."""
        return int(self.controller.get("horizon", MpcConfig.horizon))

    @property
    def start_speed_mps(self) -> float:
        """Initial speed [m/s]."""
        s = self.start.speed_mps
        return self.vehicle.speed_mps if s is None else s


# --------------------------------------------------------------------------- reading


_REQUIRED: Any = object()


class _Table:
    """Typed access to one TOML table; remembers which keys were read so the rest are
    reported as unknown."""

    def __init__(self, data: Any, path: str, ctx: _Ctx) -> None:
        if not isinstance(data, dict):
            ctx.fail(path, f"must be a table, got {_show(data)}")
        self.data: dict[str, Any] = data
        self.path = path
        self.ctx = ctx
        self.seen: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def raw(self, k: str, default: Any = _REQUIRED) -> Any:
        self.seen.add(k)
        if k not in self.data:
            if default is _REQUIRED:
                self.ctx.fail_missing(self.key(k))
            return default
        return self.data[k]

    def float(
        self,
        k: str,
        default: Any = _REQUIRED,
        *,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
        lt: float | None = None,
    ) -> Any:
        v = self.raw(k, default)
        if v is default and k not in self.data:
            return v
        return self.ctx.check_float(self.key(k), v, gt=gt, ge=ge, le=le, lt=lt)

    def int(self, k: str, default: Any = _REQUIRED, *, ge: int | None = None) -> Any:
        v = self.raw(k, default)
        if v is default and k not in self.data:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            self.ctx.fail(self.key(k), f"must be an integer, got {_show(v)}")
        if ge is not None and v < ge:
            self.ctx.fail(self.key(k), f"must be >= {ge}, got {v}")
        return v

    def bool(self, k: str, default: Any = _REQUIRED) -> Any:
        v = self.raw(k, default)
        if not isinstance(v, bool):
            self.ctx.fail(self.key(k), f"must be true or false, got {_show(v)}")
        return v

    def str(self, k: str, default: Any = _REQUIRED, *, choices: tuple[str, ...] = ()) -> Any:
        v = self.raw(k, default)
        if not isinstance(v, str):
            self.ctx.fail(self.key(k), f"must be a string, got {_show(v)}")
        if choices and v not in choices:
            opts = ", ".join(f'"{c}"' for c in choices)
            self.ctx.fail(self.key(k), f"must be one of {opts}, got {_show(v)}")
        return v

    def done(self) -> None:
        for k in self.data:
            if k not in self.seen:
                self.ctx.fail_unknown(self.key(k))


@dataclass
class _Ctx:
    where: str
    override_keys: frozenset[str] = frozenset()

    def fail(self, key: str, message: str) -> typing.NoReturn:
        raise ScenarioError(_one_line(f"{self.where}: {key} {message}"))

    def fail_missing(self, key: str) -> typing.NoReturn:
        raise ScenarioError(f"{self.where}: missing required key {key}")

    def fail_unknown(self, key: str) -> typing.NoReturn:
        origin = " (from --set)" if _plain(key) in self.override_keys else ""
        raise ScenarioError(f"{self.where}: unknown key {key}{origin}")

    def check_float(
        self,
        key: str,
        v: Any,
        *,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
        lt: float | None = None,
    ) -> float:
        # bool is an int subclass in Python: never accept it as a number.
        if isinstance(v, bool) or not isinstance(v, int | float):
            self.fail(key, f"must be a number, got {_show(v)}")
        v = float(v)
        if not math.isfinite(v):
            self.fail(key, f"must be finite, got {v}")
        if gt is not None and not v > gt:
            self.fail(key, f"must be > {gt:g}, got {v}")
        if ge is not None and not v >= ge:
            self.fail(key, f"must be >= {ge:g}, got {v}")
        if le is not None and not v <= le:
            self.fail(key, f"must be <= {le:g}, got {v}")
        if lt is not None and not v < lt:
            self.fail(key, f"must be < {lt:g}, got {v}")
        return v


def _plain(key: str) -> str:
    """``obstacles[0].radius`` -> ``obstacles.0.radius`` (how overrides are recorded)."""
    return re.sub(r"\[(\d+)\]", r".\1", key)


_show = schema.show_value


def _one_line(s: str) -> str:
    return " ".join(s.split())


def _twin_spec(tt: _Table) -> TwinSpec:
    """The ``[twin]`` table, validated."""
    twin = TwinSpec(
        randomize=tt.bool("randomize", False),
        friction=tt.float("friction", None, gt=0.0),
        mass_scale=tt.float("mass_scale", 1.0, gt=0.0),
        com_height_scale=tt.float("com_height_scale", 1.0, ge=0.5, le=1.5),
        servo_delay_s=tt.float("servo_delay_s", None, ge=0.0),
        sensor_noise=tt.float("sensor_noise", None, ge=0.0),
        phi_g_error_deg=tt.float("phi_g_error_deg", 0.0, ge=-10.0, le=10.0),
        randomize_com_height_m=tt.float("randomize_com_height_m", None, ge=0.0, le=0.05),
    )
    tt.done()
    return twin


def twin_spec_from_overrides(overrides: typing.Iterable[str], where: str = "--set") -> TwinSpec:
    """A :class:`TwinSpec` from ``twin.KEY=VALUE`` strings alone (runs without a scenario:
    excitation); any other key raises ``ScenarioError`` naming it."""
    items = list(overrides)
    for item in items:
        key = item.partition("=")[0].strip()
        if not key.startswith("twin."):
            raise ScenarioError(f"{where} {item!r}: only twin.* keys apply here (no scenario)")
    data: dict[str, Any] = {"twin": {}}
    touched = apply_overrides(data, items)
    return _twin_spec(_Table(data["twin"], "twin", _Ctx(where, touched)))


def parse_scenario(
    data: dict[str, Any], where: str = "scenario", *, override_keys: frozenset[str] = frozenset()
) -> ScenarioSpec:
    """Validate a parsed TOML document and build the :class:`ScenarioSpec`.

    ``where`` prefixes every error message (usually the file name); keys listed in
    ``override_keys`` (dotted, list indices as ``.0``) are reported as coming from --set.
    """
    ctx = _Ctx(where, override_keys)
    top = _Table(data, "", ctx)
    name = top.str("name")
    if not _NAME_RE.match(name):
        ctx.fail("name", f"must match [A-Za-z0-9_.-]+ (it names run directories), got {name!r}")
    description = top.str("description", "")
    plant = top.str("plant", "analytic", choices=PLANTS)
    duration = top.float("duration_s", gt=0.0)

    vt = _Table(top.raw("vehicle"), "vehicle", ctx)
    vehicle = VehicleSpec(speed_mps=vt.float("speed_mps", gt=0.0))
    vt.done()

    st = _Table(top.raw("start", {}), "start", ctx)
    start = StartSpec(
        x=st.float("x", 0.0),
        y=st.float("y", 0.0),
        yaw_deg=st.float("yaw_deg", 0.0),
        mode=st.str("mode", "two-wheel", choices=START_MODES),
        roll_deg=st.float("roll_deg", 0.0, ge=-45.0, le=45.0),
        roll_rate_deg_s=st.float("roll_rate_deg_s", 0.0),
        speed_mps=st.float("speed_mps", None, ge=0.0),
    )
    st.done()

    goal = None
    if "goal" in data:
        gt = _Table(top.raw("goal"), "goal", ctx)
        goal = GoalSpec(
            x=gt.float("x"), y=gt.float("y"), tolerance_m=gt.float("tolerance_m", 0.5, gt=0.0)
        )
        gt.done()
    reference = None
    if "reference" in data:
        rt = _Table(top.raw("reference"), "reference", ctx)
        kind = rt.str("kind", "line", choices=REFERENCE_KINDS)
        line = kind == "line"
        reference = ReferenceSpec(
            kind=kind,
            vx=rt.float("vx") if line else 0.0,
            vy=rt.float("vy") if line else 0.0,
            x0=rt.float("x0", 0.0) if line else 0.0,
            y0=rt.float("y0", 0.0) if line else 0.0,
            tolerance_m=rt.float("tolerance_m", 1.0, gt=0.0) if line else 1.0,
        )
        rt.done()
        if line and reference.vx == 0.0 and reference.vy == 0.0:
            ctx.fail("reference.vx", "and reference.vy must not both be 0")
    if (goal is None) == (reference is None):
        got = "both" if goal is not None else "neither"
        raise ScenarioError(f"{where}: give exactly one of [goal] and [reference], got {got}")
    if reference is not None and reference.kind == "line":
        # The truck tracks the line, so it moves at the line's speed; a different cruise
        # speed would only leave a steady along-track error (the speed loop's
        # v = |v_d| + k e_along settles where k e_along = v - |v_d|).
        line_speed = math.hypot(reference.vx, reference.vy)
        if abs(vehicle.speed_mps - line_speed) > LINE_SPEED_RTOL * line_speed:
            raise ScenarioError(
                f"{where}: vehicle.speed_mps {vehicle.speed_mps:g} must equal the line's "
                f"speed |(reference.vx, reference.vy)| = {line_speed:.4g} m/s; to drive the "
                f"line at V, set reference.vx and reference.vy to V times its direction"
            )

    raw_obs = top.raw("obstacles", [])
    if not isinstance(raw_obs, list):
        ctx.fail("obstacles", f"must be an array of tables ([[obstacles]]), got {_show(raw_obs)}")
    obstacles = []
    for i, item in enumerate(raw_obs):
        ot = _Table(item, f"obstacles[{i}]", ctx)
        obstacles.append(
            ObstacleSpec(
                x=ot.float("x"),
                y=ot.float("y"),
                radius=ot.float("radius", gt=0.0),
                buffer=ot.float("buffer", 0.0, ge=0.0),
            )
        )
        ot.done()

    ct = top.raw("controller", {})
    if not isinstance(ct, dict):
        ctx.fail("controller", f"must be a table, got {_show(ct)}")
    controller = dict(ct)
    _controller_kwargs(controller, ctx)  # validates names, types and ranges

    sft = _Table(top.raw("safety", {}), "safety", ctx)
    safety = SafetySpec(**_read_fields(sft, SAFETY_FIELDS, ctx))
    sft.done()
    if not safety.roll_min_deg < safety.roll_max_deg:
        ctx.fail("safety.roll_min_deg", f"must be < safety.roll_max_deg = {safety.roll_max_deg:g}, got {safety.roll_min_deg:g}")

    it = _Table(top.raw("initiation", {}), "initiation", ctx)
    initiation = InitiationSpec(
        **_read_fields(it, INITIATION_FIELDS, ctx),
        ramp_distance_m=it.float("ramp_distance_m", None, ge=0.0),
        ramp_length_m=it.float("ramp_length_m", 0.8, gt=0.0),
        ramp_width_m=it.float("ramp_width_m", 0.3, gt=0.0),
        ramp_height_m=it.float("ramp_height_m", 0.15, gt=0.0),
        ramp_lateral_offset_m=it.float("ramp_lateral_offset_m", 0.5),
    )
    it.done()
    if initiation.start_s >= duration:
        ctx.fail("initiation.start_s", f"must be < duration_s = {duration:g}, got {initiation.start_s:g}")
    if initiation.kind != "none" and start.mode != "four-wheel":
        ctx.fail(
            "initiation.kind",
            f'= "{initiation.kind}" needs start.mode = "four-wheel", got "{start.mode}"',
        )

    twin = _twin_spec(_Table(top.raw("twin", {}), "twin", ctx))
    st = _Table(top.raw("success", {}), "success", ctx)
    success = SuccessSpec(min_two_wheel_s=st.float("min_two_wheel_s", 0.0, ge=0.0))
    st.done()
    ta = _Table(top.raw("analytic", {}), "analytic", ctx)
    analytic = AnalyticSpec(
        training_wheel=ta.bool("training_wheel", True), unmodeled=ta.bool("unmodeled", True)
    )
    ta.done()
    top.done()

    # Geometry: the start and the goal must lie outside every obstacle's buffer zone.
    for i, ob in enumerate(obstacles):
        reach = ob.radius + ob.buffer
        for label, px, py in (("start", start.x, start.y),) + (
            (("goal", goal.x, goal.y),) if goal is not None else ()
        ):
            d = math.hypot(px - ob.x, py - ob.y)
            if d < reach:
                raise ScenarioError(
                    f"{where}: {label}.x/{label}.y = ({px:g}, {py:g}) lies inside obstacles[{i}]"
                    f" (distance {d:.3g} m < radius + buffer = {reach:.3g} m)"
                )

    return ScenarioSpec(
        name=name,
        description=description,
        plant=plant,
        duration_s=duration,
        vehicle=vehicle,
        start=start,
        goal=goal,
        reference=reference,
        obstacles=tuple(obstacles),
        controller=controller,
        safety=safety,
        initiation=initiation,
        twin=twin,
        success=success,
        analytic=analytic,
        source=where,
    )


# --------------------------------------------------------------------------- controller


def _read_fields(table: _Table, fields: tuple[schema.FileField, ...], ctx: _Ctx) -> dict[str, Any]:
    """The file values of ``fields`` present in ``table``, checked (file units); absent keys
    keep the view's defaults."""
    out: dict[str, Any] = {}
    for ff in fields:
        if ff.key in table.data:
            out[ff.key] = schema.check_value(ff, table.key(ff.key), table.raw(ff.key), ctx.fail, ctx.check_float)
        else:
            table.seen.add(ff.key)
            if ff.name in table.data and ff.key != ff.name:
                ctx.fail(table.key(ff.name), f"is in {ff.unit} in a file: give {table.key(ff.key)}")
    return out


def _controller_kwargs(controller: dict[str, Any], ctx: _Ctx) -> dict[str, dict[str, Any]]:
    """``[controller]`` keys (file units) -> config keyword arguments per section (radians):
    {"": {dt}, "mpc": {...}, "balance": {...}, ...}. Unknown keys, a radian field given
    without its unit suffix, and keys set elsewhere are errors that name the key."""
    out: dict[str, dict[str, Any]] = {}
    names = {ff.name: (sec, ff) for sec, ff in CONTROLLER_KEYS.values()}
    for key, value in controller.items():
        full = f"controller.{key}"
        if key == PRESET_KEY:
            continue
        base = key.removesuffix("_deg_s").removesuffix("_deg")
        hint_text = _RESERVED_CONTROLLER.get(key) or _RESERVED_CONTROLLER.get(base)
        if hint_text:
            ctx.fail(full, f"is not set here: {hint_text}")
        if key not in CONTROLLER_KEYS:
            if key in names and names[key][1].key != key:
                ctx.fail(full, f"is in {names[key][1].unit} in a file: give controller.{names[key][1].key}")
            if key in {ff.key for ff in SAFETY_FIELDS}:
                ctx.fail(full, f"is not set here: set safety.{key}")
            ctx.fail_unknown(full)
        section, ff = CONTROLLER_KEYS[key]
        checked = schema.check_value(ff, full, value, ctx.fail, ctx.check_float)
        out.setdefault(section, {}).update(schema.to_config_kwargs((ff,), {key: checked}))
    return out


def controller_preset(controller: dict[str, Any], ctx: _Ctx) -> str:
    """``[controller] preset`` (``control.config.PRESETS``; default "project"), checked."""
    name = controller.get(PRESET_KEY, "project")
    if not isinstance(name, str) or name not in PRESETS:
        ctx.fail(f"controller.{PRESET_KEY}", f"must be one of {', '.join(repr(k) for k in PRESETS)}, got {name!r}")
    return name


def controller_config(spec: ScenarioSpec, *, use_cbf: bool, use_gp: bool) -> ControllerConfig:
    """The ControllerConfig for ``spec`` (radians inside): ``[controller]`` keys by name into
    their sections, ``[safety]`` and ``[initiation]`` into theirs; ``use_cbf = False``
    (``--no-cbf``) turns off every barrier, obstacle and roll; ``use_gp`` the residual.

    The integral terms (``controller.integral``), where the spec does not set them and the
    preset has them, are on only without the GP: they estimate the steady model error that
    the GP's mean models, so with both in the loop the error is corrected twice, and the roll
    filter takes the roll integral's estimate as known model (``control.balance``) and lets
    the roll past the band. Measured on fresh random scenes and the built-in ones,
    docs/design.md section 5."""
    ctx = _Ctx(_where(spec))
    per_section = _controller_kwargs(spec.controller, ctx)
    base = ControllerConfig.preset(controller_preset(spec.controller, ctx))
    sections: dict[str, Any] = {}
    for section in SECTIONS:
        kw = per_section.get(section, {})
        if section == "barriers":
            kw = {**kw, "use_cbf": use_cbf}
        if section == "learning":
            kw = {**kw, "use_gp": use_gp}
        if section == "balance" and "integral" not in kw and base.balance.integral:
            kw = {**kw, "integral": not use_gp}
        sections[section] = dataclasses.replace(getattr(base, section), **kw)
    safety_values = {ff.key: getattr(spec.safety, ff.key) for ff in SAFETY_FIELDS}
    init_values = {ff.key: getattr(spec.initiation, ff.key) for ff in INITIATION_FIELDS}
    try:
        return ControllerConfig(
            **per_section.get("", {}),
            safety=SafetyConfig(**schema.to_config_kwargs(SAFETY_FIELDS, safety_values)),
            initiation=InitiationConfig(**schema.to_config_kwargs(INITIATION_FIELDS, init_values)),
            **sections,
        )
    except ValueError as exc:
        raise ScenarioError(_one_line(f"{ctx.where}: {exc}")) from None


def _where(spec: ScenarioSpec) -> str:
    return Path(spec.source).name if spec.source else spec.name


def start_pose(spec: ScenarioSpec) -> StartPose:
    """The plant's StartPose (radians). Roll and roll rate are passed as given; plants
    ignore them in four-wheel mode."""
    s = spec.start
    return StartPose(
        x=s.x,
        y=s.y,
        yaw=math.radians(s.yaw_deg),
        speed=spec.start_speed_mps,
        mode=s.mode,
        roll=math.radians(s.roll_deg),
        roll_rate=math.radians(s.roll_rate_deg_s),
        steer=0.0,
    )


def obstacles(spec: ScenarioSpec) -> tuple[Obstacle, ...]:
    """The plant's obstacles."""
    return tuple(Obstacle(x=o.x, y=o.y, radius=o.radius, buffer=o.buffer) for o in spec.obstacles)


def ramp(spec: ScenarioSpec) -> Ramp | None:
    """The ramp of a ``ramp`` initiation (``ramp_distance_m`` ahead of the start along its
    heading, centred ``ramp_lateral_offset_m`` left of C2's path), else None."""
    ini = spec.initiation
    if ini.kind != "ramp":
        return None
    yaw = math.radians(spec.start.yaw_deg)
    # The truck drives straight at its start speed until the initiation: at start_s C2 is here.
    dist = (
        ini.ramp_distance_m
        if ini.ramp_distance_m is not None
        else spec.start_speed_mps * ini.start_s
    )
    return Ramp(
        x=spec.start.x + dist * math.cos(yaw),
        y=spec.start.y + dist * math.sin(yaw),
        yaw=yaw,
        length=ini.ramp_length_m,
        width=ini.ramp_width_m,
        height=ini.ramp_height_m,
        lateral_offset=ini.ramp_lateral_offset_m,
    )


# --------------------------------------------------------------------------- overrides


def _parse_value(text: str) -> Any:
    """A --set value as a TOML literal (``3``, ``2.5``, ``true``, ``[1, 2]``,
    ``{x = 1}``, ``"s"``), falling back to the raw string (``twin``, ``paper``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _split_key(key: str) -> list[str | int]:
    parts: list[str | int] = []
    for piece in key.split("."):
        m = re.fullmatch(r"([A-Za-z0-9_-]+)((?:\[\d+\])*)", piece)
        if not m:
            raise ScenarioError(f"--set {key}: bad key (use section.key or obstacles[0].radius)")
        name = m.group(1)
        parts.append(int(name) if name.isdigit() else name)
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    if isinstance(parts[0], int):
        raise ScenarioError(f"--set {key}: bad key (use section.key or obstacles[0].radius)")
    return parts


def apply_overrides(data: dict[str, Any], overrides: typing.Iterable[str]) -> frozenset[str]:
    """Apply ``KEY=VALUE`` strings to the parsed TOML ``data`` in place.

    Keys are ``name`` (top level), ``section.key`` or ``obstacles[0].radius``
    (``obstacles.0.radius`` also works). Returns the set of overridden keys (dotted,
    indices as ``.0``) so validation can say which errors came from --set.
    """
    touched: set[str] = set()
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(f"--set {item!r}: expected KEY=VALUE, e.g. controller.horizon=10")
        parts = _split_key(key)
        node: Any = data
        for depth, part in enumerate(parts[:-1]):
            here = ".".join(str(p) for p in parts[: depth + 1])
            if isinstance(part, int):
                if not isinstance(node, list) or part >= len(node):
                    n = len(node) if isinstance(node, list) else 0
                    raise ScenarioError(f"--set {key}: index {part} out of range ({n} entries)")
                node = node[part]
            else:
                if not isinstance(node, dict):
                    raise ScenarioError(f"--set {key}: {here} is not a table")
                if part not in node:
                    nxt = parts[depth + 1]
                    node[part] = [] if isinstance(nxt, int) else {}
                node = node[part]
        last = parts[-1]
        if isinstance(last, int):
            if not isinstance(node, list) or last >= len(node):
                raise ScenarioError(f"--set {key}: index {last} out of range")
            node[last] = _parse_value(text.strip())
        else:
            if not isinstance(node, dict):
                raise ScenarioError(f"--set {key}: the parent of {last} is not a table")
            node[last] = _parse_value(text.strip())
        touched.add(".".join(str(p) for p in parts))
    return frozenset(touched)


# --------------------------------------------------------------------------- loading


def resolve_path(name_or_path: str | Path) -> Path:
    """A built-in scenario name or a path to a .toml file."""
    from scenarios.registry import BUILTIN

    text = str(name_or_path)
    if text in BUILTIN:
        return BUILTIN[text]
    path = Path(text)
    if path.suffix == ".toml" or path.exists() or "/" in text:
        return path
    names = ", ".join(sorted(BUILTIN))
    raise ScenarioError(f"unknown scenario {text!r}: not a built-in ({names}) nor a .toml file")


def load_scenario(name_or_path: str | Path, overrides: typing.Iterable[str] = ()) -> ScenarioSpec:
    """Load a built-in scenario by name or a .toml file, apply ``--set`` overrides, validate.

    Raises ScenarioError (one line naming the key) for a missing file, a TOML syntax error
    or any schema violation.
    """
    path = resolve_path(name_or_path)
    where = path.name
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: is a directory, not a scenario file") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(f"{where}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(_one_line(f"{where}: TOML syntax error: {exc}")) from None
    touched = apply_overrides(data, overrides)
    spec = parse_scenario(data, where, override_keys=touched)
    return dataclasses.replace(spec, source=str(path))


def loads_scenario(text: str, where: str = "scenario.toml") -> ScenarioSpec:
    """Parse and validate scenario TOML text (no overrides)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(_one_line(f"{where}: TOML syntax error: {exc}")) from None
    return parse_scenario(data, where)


def with_overrides(spec: ScenarioSpec, overrides: typing.Iterable[str]) -> ScenarioSpec:
    """A copy of ``spec`` with ``--set``-style overrides applied and re-validated (used
    by sweeps: ``with_overrides(spec, ["controller.horizon=10", "vehicle.speed_mps=4"])``)."""
    data = spec_to_dict(spec)
    touched = apply_overrides(data, overrides)
    new = parse_scenario(data, _where(spec), override_keys=touched)
    return dataclasses.replace(new, source=spec.source)


def speed_overrides(spec: ScenarioSpec, speed_mps: float) -> list[str]:
    """``--set`` overrides that run ``spec`` at ``speed_mps`` [m/s]: the cruise speed, and
    for a line reference its velocity scaled to that speed along the same direction (the
    truck tracks the line, so the two must agree). At the spec's own speed the line is left
    exactly as it is (a rescale by 1 + 1e-9 would make a sweep's run differ from
    ``skistunt run``'s: the closed loop is chaotic)."""
    out = [f"vehicle.speed_mps={float(speed_mps)!r}"]
    r = spec.reference
    if r is not None and r.kind == "line" and float(speed_mps) != spec.vehicle.speed_mps:
        scale = float(speed_mps) / math.hypot(r.vx, r.vy)
        out += [f"reference.vx={r.vx * scale!r}", f"reference.vy={r.vy * scale!r}"]
    return out


# --------------------------------------------------------------------------- writing


def spec_to_dict(spec: ScenarioSpec) -> dict[str, Any]:
    """The resolved spec as a TOML-shaped dict (every default filled in, None left out)."""

    def clean(obj: Any) -> dict[str, Any]:
        return {k: v for k, v in dataclasses.asdict(obj).items() if v is not None}

    out: dict[str, Any] = {
        "name": spec.name,
        "description": spec.description,
        "plant": spec.plant,
        "duration_s": spec.duration_s,
        "vehicle": clean(spec.vehicle),
        "start": clean(spec.start),
    }
    if spec.goal is not None:
        out["goal"] = clean(spec.goal)
    if spec.reference is not None:
        ref = clean(spec.reference)
        out["reference"] = ref if spec.reference.kind == "line" else {"kind": ref["kind"]}
    if spec.obstacles:
        out["obstacles"] = [clean(o) for o in spec.obstacles]
    out["controller"] = {"horizon": spec.horizon, **spec.controller}
    out["safety"] = clean(spec.safety)
    out["initiation"] = clean(spec.initiation)
    out["twin"] = clean(spec.twin)
    out["success"] = clean(spec.success)
    out["analytic"] = clean(spec.analytic)
    return out


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write non-finite float {v} to TOML")
        return repr(v)
    if isinstance(v, str):
        # JSON string escapes are valid TOML basic-string escapes for this use.
        import json

        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(data: dict[str, Any]) -> str:
    """Minimal TOML writer for the scenario schema: top-level scalars, then one level of
    tables, then arrays of tables (tomli-w is not a dependency)."""
    lines: list[str] = []
    scalars = {k: v for k, v in data.items() if not isinstance(v, dict | list) or _is_array(v)}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in data.items() if isinstance(v, list) and not _is_array(v)}
    for k, v in scalars.items():
        lines.append(f"{k} = {_toml_value(v)}")
    for k, table in tables.items():
        lines += ["", f"[{k}]"]
        lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in table.items()]
    for k, items in arrays.items():
        for table in items:
            lines += ["", f"[[{k}]]"]
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in table.items()]
    return "\n".join(lines) + "\n"


def _is_array(v: Any) -> bool:
    """A list of scalars (a TOML array), as opposed to an array of tables."""
    return isinstance(v, list | tuple) and not any(isinstance(x, dict) for x in v)


def spec_to_toml(spec: ScenarioSpec) -> str:
    """The resolved spec as TOML text; ``loads_scenario`` of it gives back ``spec``."""
    return dumps_toml(spec_to_dict(spec))


# --------------------------------------------------------------------------- controller inputs


def controller_reference(spec: ScenarioSpec) -> Reference:
    """``control.types.Reference`` for the spec (goal point or line); ``speed`` is
    ``vehicle.speed_mps`` (for a line it equals |v_d|)."""
    if spec.goal is not None:
        return Reference(
            kind="goal", speed=spec.vehicle.speed_mps, goal=(spec.goal.x, spec.goal.y),
            tolerance=spec.goal.tolerance_m,
        )  # fmt: skip
    r = spec.reference
    assert r is not None
    return Reference(kind=r.kind, speed=spec.vehicle.speed_mps, origin=(r.x0, r.y0), velocity=(r.vx, r.vy))
