"""Excitation runs on two wheels for residual learning (``skistunt collect``).

Lives in ``scenarios/`` because it joins a plant (``twin``) with a roll law; ``learning/``
stays array-only and ``twin/`` knows no controller (DESIGN 3).

One *episode* per plant reset. The truck starts balanced on two wheels at a random speed
and heading and is held there by the paper's roll law (eq 21, nominal Table I model,
``twin.roll_law.SimpleRollLaw`` with kd scheduled as v^2) tracking a roll reference that
jumps between random levels; on top of the roll law's steer come

* a steering *dither*: a Gaussian offset redrawn every ``dither_hold_s`` (excites steer,
  steer rate and the yaw-acceleration roll term, DESIGN 2b),
* *yaw kicks*: steer pulses of random sign, size and length at random intervals,
* speed set-points redrawn uniformly in ``speed_range`` and approached at a bounded rate
  (excites u_v = dv/dt and covers the whole speed range within an episode).

With ``randomize`` every episode uses a new randomised twin (``twin.randomize``: mass,
CoM height, tyre friction, servo delay, sensor noise), drawn from the episode's seed.

Samples. Every ``stride``-th control period one sample is taken from three *true* states
s(t - h), s(t), s(t + h), 2h = ``window_s`` (default: the whole control period), the window
ending with the period:

    state, input      = s(t)                                   (features, nominal model)
    x_dd, y_dd        = (v_xy(t + h) - v_xy(t - h)) / (2 h)     [m/s^2]
    roll_dd           = (roll_rate(t + h) - roll_rate(t - h)) / (2 h)   [rad/s^2]
    steer_rate, dv/dt = the same central differences of steer and speed

These are the mean accelerations over the window, centred on s(t) (so they differ from the
instantaneous ones by O(h^2), not O(h)); the twin's ``true_accelerations`` (the mean over
the last ``advance``) is the same mean but *lags* the state it would be paired with by half
an advance, which the GP would otherwise have to learn as a spurious roll-rate term.
Splitting the advance changes nothing else: the command is constant over the period.

A sample is flagged ``training_wheel`` when the outrigger touched at any physics step of
its window. An episode ends at the first rollover, touch-down (four wheels again) or
divergence; nothing from that control period on is used.

Sensor targets (``targets="sensor"``, the twin only). The data a real truck gives: the run
is stepped one physics step at a time and the twin's raw readings (``sensor_readings``:
IMU, rear encoder) are logged at every step, as a truck logs its IMU; after the episode the
log is filtered and differentiated offline (``learning.sensors``, zero-phase
Savitzky-Golay). Samples are taken at control instants t_k, every ``stride``-th after the
warm-up, from what the controller has there:

    state             = the observation at t_k (``plant.observe()``, noise and delay as
                        configured): the features and the nominal model's inputs
    steer_rate        = (steer_obs(t_k) - steer_obs(t_(k-1))) / ctrl_dt, the controller's own
                        "measured" steer rate (``learning.gp_steer_rate``)
    x_dd, y_dd, roll_dd, speed_rate = the filtered sensor accelerations at t_k
    cmd_speed, cmd_steer = the command sent at t_k (computed from that observation)

Beside each row the true-state row of the same instant is kept (the central differences
above, centred on t_k), so one run scores a model on both. A sample needs the filter's
whole window (+- ``SensorFilterConfig.half_width``) inside the episode's good part, and is
flagged when the outrigger touched anywhere in that window (its impulse is in every
filtered value whose window holds it). Stepping one physics step at a time refreshes the
drive's electronic differential every step instead of every 5: a sensor episode is its own
run, not the true-target episode of the same seed.
"""

from __future__ import annotations

import hashlib
import math
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from control.params import TruckParams
from learning.dataset import TargetSource
from learning.samples import RAW_COLUMNS, Samples
from learning.sensors import SensorFilterConfig, SensorLog, sensor_accelerations
from scenarios.spec import TwinSpec
from twin.interface import Command, Plant, PlantDivergedError, StartPose, TruckState

PlantName = Literal["twin", "analytic"]
STEER_MAX = math.radians(30.0)  # the twin's servo range [rad]


@dataclass(frozen=True)
class ExcitationConfig:
    """Excitation settings (SI units; angles in degrees where the name says ``_deg``)."""

    ctrl_dt: float = 0.02  # control period [s], as the controller's
    episode_s: float = 8.0  # longest episode [s] (short: more randomised twins per data set)
    warmup_s: float = 0.3  # no samples before this (start transient of the reset) [s]
    stride: int = 4  # one sample every ``stride`` control periods (decorrelates them)
    # Central-difference window 2h [s]: one control period, centred on the sample (so the
    # targets are the period-mean accelerations the 20 ms controller acts on; a 4 ms window
    # picks up the rigid twin's contact chatter: roll_dd noise 0.59 vs 0.49 rad/s^2, and a
    # smaller GP error on another seed, measured at N = 500).
    window_s: float = 0.02
    speed_range: tuple[float, float] = (1.2, 5.0)  # [m/s]
    speed_hold_s: tuple[float, float] = (2.0, 5.0)  # a set-point is held this long [s]
    speed_rate_max: float = 1.0  # set-point slew [m/s^2]
    roll_ref_deg: tuple[float, float] = (
        -8.0,
        2.0,
    )  # roll reference levels [deg] (training wheel at +5)
    roll_ref_hold_s: tuple[float, float] = (0.3, 1.5)  # [s]
    dither_std_deg: float = 1.5  # steer dither standard deviation [deg]
    dither_hold_s: float = 0.1  # [s]
    kick_interval_s: tuple[float, float] = (0.8, 2.5)  # time between yaw kicks [s]
    kick_length_s: tuple[float, float] = (0.04, 0.2)  # [s]
    kick_steer_deg: tuple[float, float] = (3.0, 10.0)  # |steer offset| of a kick [deg]
    start_roll_deg: float = 2.0  # |initial roll| <= this [deg]
    # Roll law (eq 21 on the nominal Table I model, kd scheduled with v^2, DESIGN 2b)
    kp: float = 35.0
    kd_ref: float = 20.0
    kd_min: float = 3.0
    v_ref: float = 3.0

    def __post_init__(self) -> None:
        def pair(name: str, lo_min: float = 0.0) -> None:
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo_min <= lo <= hi):
                raise ValueError(
                    f"ExcitationConfig.{name} must be finite with {lo_min} <= lo <= hi"
                )

        for name in ("speed_hold_s", "roll_ref_hold_s", "kick_interval_s", "kick_length_s"):
            pair(name)
        pair("kick_steer_deg")
        pair("speed_range", 0.1)
        lo, hi = self.roll_ref_deg
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError("ExcitationConfig.roll_ref_deg must be finite with lo <= hi")
        for name in ("ctrl_dt", "episode_s", "speed_rate_max", "dither_hold_s", "kp"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"ExcitationConfig.{name} must be finite and > 0")
        if self.stride < 1:
            raise ValueError("ExcitationConfig.stride must be >= 1")
        if not (math.isfinite(self.window_s) and 0 < self.window_s <= self.ctrl_dt):
            raise ValueError("ExcitationConfig.window_s must be in (0, ctrl_dt]")


@dataclass
class EpisodeLog:
    """What one episode gave (JSON-serialisable via ``asdict``)."""

    seed: int
    samples: int
    duration_s: float
    end: str  # "time", "rollover", "touch-down" or "diverged: ..."
    training_wheel_samples: int
    randomization: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class ExcitationResult:
    samples: Samples
    episodes: tuple[EpisodeLog, ...]
    episode_seeds: tuple[int, ...]
    model_hash: str
    nominal_params: TruckParams
    plant_params: TruckParams | None  # measured from the twin's model file (None: analytic)
    targets: TargetSource = "true"
    true_samples: Samples | None = None  # sensor targets: the same rows from the true state


def model_file_hash(path: Path | None = None) -> str:
    """``sha256:<hex>`` of the truck's MJCF file (the default model unless ``path``)."""
    from twin.scene import DEFAULT_MODEL_PATH

    return "sha256:" + hashlib.sha256(Path(path or DEFAULT_MODEL_PATH).read_bytes()).hexdigest()


def nominal_params_for(plant: PlantName) -> TruckParams:
    """The nominal model the residual is taken against: the controller's own (the
    runner's ``nominal_params``): the paper's J_t = 1 model for the analytic plant, Table I
    (J_t = 1.35) for the twin, so the GP learns exactly what the controller lacks (DESIGN 2
    item 7). The twin's measured parameters are recorded beside it, not used."""
    return TruckParams.paper_nominal() if plant == "analytic" else TruckParams.paper_table1()


def make_collect_plant(
    plant: PlantName, randomize: bool, sensor_noise: float = 0.0, twin: TwinSpec | None = None
) -> Plant:
    """A plant without obstacles: the twin (``TwinConfig(randomize=..., sensor_noise=...)``,
    and the mismatch keys of ``twin``: its mass, CoM height, friction, servo delay, phi_G
    error) or the analytic plant with its training wheel and the paper's unmodeled terms."""
    if plant == "analytic":
        if sensor_noise or twin is not None:
            raise ValueError("the analytic plant has no sensor noise or twin keys")
        from twin.analytic import AnalyticPlant, AnalyticPlantConfig

        return AnalyticPlant(AnalyticPlantConfig())
    from twin.mujoco_twin import TruckTwin, TwinConfig

    kwargs = {} if twin is None else twin.twin_config_kwargs()
    kwargs.update(randomize=randomize, sensor_noise=sensor_noise)
    return TruckTwin(TwinConfig(**kwargs))


class _Excitation:
    """The per-episode command generator (roll law + dither + kicks + speed profile)."""

    def __init__(self, cfg: ExcitationConfig, rng: np.random.Generator, speed0: float) -> None:
        from twin.roll_law import SimpleRollLaw

        self.cfg, self.rng = cfg, rng
        self.law = SimpleRollLaw(kp=cfg.kp, kd_ref=cfg.kd_ref, kd_min=cfg.kd_min, v_ref=cfg.v_ref)
        self.speed_sp = self.speed_target = speed0
        self.t_speed = self._draw(cfg.speed_hold_s)
        self.roll_ref = 0.0
        self.t_roll = self._draw(cfg.roll_ref_hold_s)
        self.dither = 0.0
        self.t_dither = 0.0
        self.kick = 0.0
        self.kick_end = 0.0
        self.t_kick = self._draw(cfg.kick_interval_s)

    def _draw(self, bounds: tuple[float, float]) -> float:
        return float(self.rng.uniform(bounds[0], bounds[1]))

    def command(self, t: float, obs: TruckState) -> Command:
        c = self.cfg
        if t >= self.t_speed:
            self.speed_target = self._draw(c.speed_range)
            self.t_speed = t + self._draw(c.speed_hold_s)
        step = c.speed_rate_max * c.ctrl_dt
        self.speed_sp += float(np.clip(self.speed_target - self.speed_sp, -step, step))
        if t >= self.t_roll:
            self.roll_ref = math.radians(self._draw(c.roll_ref_deg))
            self.t_roll = t + self._draw(c.roll_ref_hold_s)
        if t >= self.t_dither:
            self.dither = math.radians(c.dither_std_deg) * float(self.rng.standard_normal())
            self.t_dither = t + c.dither_hold_s
        if t >= self.t_kick:
            sign = 1.0 if self.rng.random() < 0.5 else -1.0
            self.kick = sign * math.radians(self._draw(c.kick_steer_deg))
            self.kick_end = t + self._draw(c.kick_length_s)
            self.t_kick = t + self._draw(c.kick_interval_s)
        kick = self.kick if t < self.kick_end else 0.0
        steer = self.law.steer(obs, self.roll_ref) + self.dither + kick
        return Command(speed=self.speed_sp, steer=float(np.clip(steer, -STEER_MAX, STEER_MAX)))


def physics_timestep(plant: Plant) -> float:
    """[s] The plant's physics step (MuJoCo's timestep, the analytic plant's substep)."""
    model = getattr(plant, "model", None)
    if model is not None:
        return float(model.opt.timestep)
    return float(plant.config.substep)  # type: ignore[attr-defined]


def sample_row(sa: TruckState, sc: TruckState, sb: TruckState, cmd: Command) -> list[float]:
    """One ``RAW_COLUMNS`` row: the state ``sc`` in the middle of the window from ``sa`` to
    ``sb``, central differences over the window for the rates and accelerations (module
    docstring), the command held over it."""
    span = sb.t - sa.t

    def rate(name: str) -> float:
        return (getattr(sb, name) - getattr(sa, name)) / span

    values = {
        **{k: float(getattr(sc, k)) for k in TruckState.field_names()},
        "steer_rate": rate("steer"),
        "speed_rate": rate("speed"),
        "x_dd": rate("x_dot"),
        "y_dd": rate("y_dot"),
        "roll_dd": rate("roll_rate"),
        "cmd_speed": cmd.speed,
        "cmd_steer": cmd.steer,
    }
    return [values[c] for c in RAW_COLUMNS]


def run_episode(
    plant: Plant,
    cfg: ExcitationConfig,
    seed: int,
    max_samples: int,
    on_sample: Callable[[], None] | None = None,
) -> tuple[list[list[float]], list[bool], EpisodeLog]:
    """One episode on ``plant`` (reset with ``seed``): rows of ``RAW_COLUMNS`` values, their
    training-wheel flags and the log. Stops after ``max_samples`` samples."""
    obs, exc = _start_episode(plant, cfg, seed)
    dt_phys = physics_timestep(plant)
    half_steps = max(1, round(0.5 * cfg.window_s / dt_phys))
    h = half_steps * dt_phys
    if 2 * h > cfg.ctrl_dt + 1e-12:
        raise ValueError("ExcitationConfig.window_s too large for the control period")
    rows: list[list[float]] = []
    flags: list[bool] = []
    end = "time"
    n_periods = round(cfg.episode_s / cfg.ctrl_dt)
    k_warm = math.ceil(cfg.warmup_s / cfg.ctrl_dt)
    t = 0.0
    for k in range(n_periods):
        t = k * cfg.ctrl_dt
        cmd = exc.command(t, obs)
        plant.apply(cmd)
        record = k >= k_warm and (k - k_warm) % cfg.stride == 0
        try:
            if record:
                if cfg.ctrl_dt - 2 * h > 1e-9:
                    plant.advance(cfg.ctrl_dt - 2 * h)
                # step by step through the window: an outrigger impact between the three
                # states would otherwise go unflagged (and its impulse is in no model)
                sa, touched = plant.true_state(), plant.flags().training_wheel
                for i in range(2 * half_steps):
                    obs = plant.advance(dt_phys)
                    touched = touched or plant.flags().training_wheel
                    if i == half_steps - 1:
                        sc = plant.true_state()
                sb = plant.true_state()
            else:
                obs = plant.advance(cfg.ctrl_dt)
        except PlantDivergedError as exc_div:
            end = f"diverged: {exc_div}"
            break
        f = plant.flags()
        if f.rolled_over:
            end = "rollover"
            break
        if not f.two_wheel:
            end = "touch-down"
            break
        if record:
            row = sample_row(sa, sc, sb, cmd)
            if not all(math.isfinite(v) for v in row):
                end = "diverged: non-finite sample"
                break
            rows.append(row)
            flags.append(bool(touched))
            if on_sample is not None:
                on_sample()
            if len(rows) >= max_samples:
                break
    return rows, flags, _episode_log(plant, seed, len(rows), t + cfg.ctrl_dt, end, flags)


def _start_episode(
    plant: Plant, cfg: ExcitationConfig, seed: int
) -> tuple[TruckState, _Excitation]:
    """Reset ``plant`` for episode ``seed``: a random speed, heading and roll on two wheels,
    and the command generator drawing from the same stream (the draws' order is fixed)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    speed0 = float(rng.uniform(*cfg.speed_range))
    start = StartPose(
        yaw=float(rng.uniform(-math.pi, math.pi)),
        speed=speed0,
        mode="two-wheel",
        roll=math.radians(cfg.start_roll_deg) * float(rng.uniform(-1.0, 1.0)),
    )
    obs = plant.reset(start, seed=seed)
    return obs, _Excitation(cfg, rng, speed0)


def _episode_log(
    plant: Plant, seed: int, n: int, duration: float, end: str, flags: list[bool]
) -> EpisodeLog:
    drawn = getattr(plant, "random_sample", None)
    return EpisodeLog(
        seed=int(seed),
        samples=n,
        duration_s=round(duration, 6),
        end=end,
        training_wheel_samples=int(sum(flags)),
        randomization={} if drawn is None else drawn.as_record(),
    )


def _sensor_log(plant: Plant, rows: list[np.ndarray]) -> SensorLog:
    """The logged ``twin.sensors.SensorReadings.as_array`` rows as a ``SensorLog``."""
    from twin.sensors import SENSOR_FIELDS

    a = np.array(rows)
    col = {name: i for i, name in enumerate(SENSOR_FIELDS)}
    return SensorLog(
        t=a[:, col["t"]],
        quat=a[:, col["qw"] : col["qz"] + 1],
        gyro=a[:, col["gyro_x"] : col["gyro_z"] + 1],
        accel=a[:, col["accel_x"] : col["accel_z"] + 1],
        wheel_speed=a[:, col["wheel_speed"]],
        imu_to_c2=plant.imu_to_c2(),  # type: ignore[attr-defined]
        gravity=plant.gravity(),  # type: ignore[attr-defined]
    )


def sensor_row(
    obs: TruckState, obs_prev: TruckState, ctrl_dt: float, acc: Any, i: int, cmd: Command
) -> list[float]:
    """One ``RAW_COLUMNS`` row of sensor targets (module docstring): the observation ``obs``
    at a control instant, the steer rate against the previous one, the filtered sensor
    accelerations ``acc`` (``learning.sensors.SensorAccelerations``) at log sample ``i``."""
    values = {
        **{k: float(getattr(obs, k)) for k in TruckState.field_names()},
        "steer_rate": (obs.steer - obs_prev.steer) / ctrl_dt,
        "speed_rate": float(acc.speed_rate[i]),
        "x_dd": float(acc.x_dd[i]),
        "y_dd": float(acc.y_dd[i]),
        "roll_dd": float(acc.roll_dd[i]),
        "cmd_speed": cmd.speed,
        "cmd_steer": cmd.steer,
    }
    return [values[c] for c in RAW_COLUMNS]


@dataclass(frozen=True, eq=False)
class SensorEpisode:
    """What one sensor episode logged. Per physics step i (0 = the reset, ``steps`` per
    control period): ``log`` the raw readings, ``states`` the true states, ``touched``
    whether the outrigger touched. Per control instant k: ``observed[k]`` the observation at
    t_k = k ctrl_dt and ``commands[k]`` the command sent then. Only whole periods before the
    episode's end are kept; ``end`` and ``duration_s`` as in ``EpisodeLog``."""

    log: SensorLog
    states: list[TruckState]
    touched: np.ndarray
    observed: list[TruckState]
    commands: list[Command]
    steps: int
    end: str
    duration_s: float

    def first_instant(self, cfg: ExcitationConfig, margin: int) -> int:
        """The first control instant sampled: after the warm-up, with ``margin`` log samples
        before it and an observation before it (the steer rate)."""
        return max(1, math.ceil(cfg.warmup_s / cfg.ctrl_dt), math.ceil(margin / self.steps))


def _complete_samples(n_states: int, steps: int, k_first: int, stride: int, margin: int) -> int:
    """How many sample instants k_first, k_first + stride, ... have ``margin`` logged steps
    after them when ``n_states`` steps are logged."""
    k_last = (n_states - 1 - margin) // steps
    return 0 if k_last < k_first else (k_last - k_first) // stride + 1


def log_sensor_episode(
    plant: Plant, cfg: ExcitationConfig, seed: int, margin: int, max_samples: int
) -> SensorEpisode:
    """Run one excitation episode (the twin ``plant``, reset with ``seed``) one physics step
    at a time, logging its raw sensors, true states and outrigger contacts (module
    docstring). Stops once ``max_samples`` sample instants have ``margin`` steps after them."""
    obs, exc = _start_episode(plant, cfg, seed)
    dt_phys = physics_timestep(plant)
    steps = round(cfg.ctrl_dt / dt_phys)
    if steps < 1 or abs(steps * dt_phys - cfg.ctrl_dt) > 1e-9:
        raise ValueError("the control period must be a whole number of physics steps")
    k_first = max(1, math.ceil(cfg.warmup_s / cfg.ctrl_dt), math.ceil(margin / steps))
    readings = [plant.sensor_readings().as_array()]  # type: ignore[attr-defined]
    states, touched = [plant.true_state()], [plant.flags().training_wheel]
    observed, commands = [obs], []
    end = "time"
    t = 0.0
    for k in range(round(cfg.episode_s / cfg.ctrl_dt)):
        t = k * cfg.ctrl_dt
        cmd = exc.command(t, obs)
        plant.apply(cmd)
        period: list[tuple[np.ndarray, TruckState, bool]] = []
        try:
            for _ in range(steps):
                obs = plant.advance(dt_phys)
                period.append((plant.sensor_readings().as_array(), plant.true_state(),  # type: ignore[attr-defined]
                               plant.flags().training_wheel))  # fmt: skip
        except PlantDivergedError as exc_div:
            end = f"diverged: {exc_div}"
            break
        f = plant.flags()
        if f.rolled_over or not f.two_wheel:
            end = "rollover" if f.rolled_over else "touch-down"
            break
        commands.append(cmd)
        observed.append(obs)
        for r, st, tw in period:
            readings.append(r)
            states.append(st)
            touched.append(tw)
        if _complete_samples(len(states), steps, k_first, cfg.stride, margin) >= max_samples:
            break
    return SensorEpisode(
        log=_sensor_log(plant, readings), states=states, touched=np.array(touched, dtype=bool),
        observed=observed, commands=commands, steps=steps, end=end,
        duration_s=t + cfg.ctrl_dt,
    )  # fmt: skip


def sensor_episode_rows(
    ep: SensorEpisode,
    cfg: ExcitationConfig,
    filt: SensorFilterConfig,
    margin: int,
    max_samples: int,
) -> tuple[list[list[float]], list[list[float]], list[bool], str]:
    """The sensor rows of ``ep`` through ``filt``, the true-state rows of the same instants
    and their flags (the outrigger touched within +- ``margin`` steps, ``margin`` at least
    the filter's half window), at most ``max_samples``; and the episode's end (a non-finite
    row ends it as a divergence)."""
    h = max(1, round(0.5 * cfg.window_s / ep.log.dt))  # the true rows' central difference
    if margin < max(filt.half_width(ep.log.dt), h):
        raise ValueError("margin is narrower than the filter's or the difference's window")
    k_first = ep.first_instant(cfg, margin)
    n = min(_complete_samples(len(ep.states), ep.steps, k_first, cfg.stride, margin), max_samples)
    rows: list[list[float]] = []
    true_rows: list[list[float]] = []
    flags: list[bool] = []
    end = ep.end
    if n == 0:
        return rows, true_rows, flags, end
    acc = sensor_accelerations(ep.log, filt)
    st = ep.states
    for j in range(n):
        k = k_first + j * cfg.stride
        i = k * ep.steps
        row = sensor_row(ep.observed[k], ep.observed[k - 1], cfg.ctrl_dt, acc, i, ep.commands[k])
        true_row = sample_row(st[i - h], st[i], st[i + h], ep.commands[k])
        if not all(math.isfinite(v) for v in (*row, *true_row)):
            end = "diverged: non-finite sample"
            break
        rows.append(row)
        true_rows.append(true_row)
        flags.append(bool(ep.touched[i - margin : i + margin + 1].any()))
    return rows, true_rows, flags, end


def sensor_margin(cfg: ExcitationConfig, filt: SensorFilterConfig, dt_phys: float) -> int:
    """Log samples a sensor sample needs on either side: the filter's half window or the
    true rows' central difference, whichever is wider."""
    return max(filt.half_width(dt_phys), round(0.5 * cfg.window_s / dt_phys), 1)


def run_sensor_episode(
    plant: Plant,
    cfg: ExcitationConfig,
    filt: SensorFilterConfig,
    seed: int,
    max_samples: int,
    on_sample: Callable[[], None] | None = None,
) -> tuple[list[list[float]], list[list[float]], list[bool], EpisodeLog]:
    """One episode of sensor targets on the twin ``plant`` (module docstring): the sensor
    rows, the true-state rows of the same instants, their training-wheel flags, the log.
    Stops once ``max_samples`` samples have their whole filter window."""
    margin = sensor_margin(cfg, filt, physics_timestep(plant))
    ep = log_sensor_episode(plant, cfg, seed, margin, max_samples)
    rows, true_rows, flags, end = sensor_episode_rows(ep, cfg, filt, margin, max_samples)
    if on_sample is not None:
        for _ in rows:
            on_sample()
    return rows, true_rows, flags, _episode_log(plant, seed, len(rows), ep.duration_s, end, flags)


class Progress:
    """A plain-text progress bar on stderr: redrawn in place on a terminal, else one line
    per 10 %."""

    def __init__(self, total: int, label: str, enabled: bool = True) -> None:
        self.total, self.label, self.enabled = max(1, total), label, enabled
        self.n = 0
        self.tty = sys.stderr.isatty()
        self._last_decile = -1
        self.note = ""

    def update(self, k: int = 1) -> None:
        self.n += k
        if not self.enabled:
            return
        frac = min(1.0, self.n / self.total)
        if self.tty:
            bar = "#" * int(30 * frac)
            print(
                f"\r{self.label} [{bar:<30s}] {self.n}/{self.total} {self.note}",
                end="",
                file=sys.stderr,
                flush=True,
            )
        elif int(10 * frac) > self._last_decile:
            self._last_decile = int(10 * frac)
            print(f"{self.label}: {self.n}/{self.total} {self.note}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.enabled and self.tty:
            print(file=sys.stderr, flush=True)


def collect_excitation(
    plant_name: PlantName,
    n_samples: int,
    seed: int,
    *,
    randomize: bool = False,
    config: ExcitationConfig | None = None,
    progress: bool = True,
    max_episodes: int | None = None,
    targets: TargetSource = "true",
    sensor_filter: SensorFilterConfig | None = None,
    sensor_noise: float = 0.0,
    twin: TwinSpec | None = None,
) -> ExcitationResult:
    """Run episodes until ``n_samples`` samples (see the module docstring).

    Episode seeds are ``SeedSequence(seed).spawn(...)`` children, so a seed reproduces the
    data exactly. Raises ``RuntimeError`` if ``max_episodes`` (default: 20 + n / 10) pass
    without enough samples (every episode rolling over at once means a broken setup).
    ``targets="sensor"`` (the twin only) takes sensor targets through ``sensor_filter``
    and keeps the true rows beside them (``ExcitationResult.true_samples``);
    ``sensor_noise`` scales the twin's sensor noise (``TwinConfig.sensor_noise``); ``twin``
    (the ``--set twin.KEY=VALUE`` keys) mismatches the twin (``make_collect_plant``).
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    if targets == "sensor" and plant_name != "twin":
        raise ValueError("sensor targets need the twin (the analytic plant has no sensors)")
    cfg = config or ExcitationConfig()
    filt = sensor_filter or SensorFilterConfig()
    plant = make_collect_plant(plant_name, randomize, sensor_noise, twin)
    limit = max_episodes if max_episodes is not None else 20 + n_samples // 10
    root = np.random.SeedSequence(seed)
    rows: list[list[float]] = []
    true_rows: list[list[float]] = []
    flags: list[bool] = []
    logs: list[EpisodeLog] = []
    bar = Progress(n_samples, f"collect {plant_name}", enabled=progress)
    try:
        while len(rows) < n_samples:
            if len(logs) >= limit:
                raise RuntimeError(
                    f"only {len(rows)} of {n_samples} samples after {len(logs)} episodes "
                    f"(ends: {sorted({lg.end.split(':')[0] for lg in logs})})"
                )
            ep_seed = int(root.spawn(1)[0].generate_state(1)[0])
            bar.note = f"episode {len(logs) + 1}"
            if targets == "sensor":
                r, rt, f, log = run_sensor_episode(
                    plant, cfg, filt, ep_seed, n_samples - len(rows), bar.update
                )
                true_rows += rt
            else:
                r, f, log = run_episode(plant, cfg, ep_seed, n_samples - len(rows), bar.update)
            rows += r
            flags += f
            logs.append(log)
    finally:
        bar.close()
    tw = np.array(flags, dtype=bool)
    samples = Samples(np.array(rows, dtype=np.float64).reshape(-1, len(RAW_COLUMNS)), tw)
    true_samples = None
    if targets == "sensor":
        true_samples = Samples(
            np.array(true_rows, dtype=np.float64).reshape(-1, len(RAW_COLUMNS)), tw
        )
    if plant_name == "analytic":
        model_hash, measured = "analytic-paper", None
    else:
        model_hash, measured = model_file_hash(), plant.params  # type: ignore[attr-defined]
    return ExcitationResult(
        samples=samples,
        episodes=tuple(logs),
        episode_seeds=tuple(lg.seed for lg in logs),
        model_hash=model_hash,
        nominal_params=nominal_params_for(plant_name),
        plant_params=measured,
        targets=targets,
        true_samples=true_samples,
    )


def excitation_info(result: ExcitationResult, cfg: ExcitationConfig, **extra: Any) -> dict:
    """JSON-ready provenance for the data file."""
    ends: dict[str, int] = {}
    for lg in result.episodes:
        key = lg.end.split(":")[0]
        ends[key] = ends.get(key, 0) + 1
    return {
        **extra,
        "excitation": asdict(cfg),
        "episodes": [asdict(lg) for lg in result.episodes],
        "episode_ends": ends,
        "plant_params_measured": None
        if result.plant_params is None
        else asdict(result.plant_params),
    }
