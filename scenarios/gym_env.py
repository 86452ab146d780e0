"""Gymnasium environment: the ski-stunt truck of a scenario, driven by speed and steer set-points.

``SkiStuntEnv(scenario="twin-obstacle", plant="twin")`` builds the plant of a scenario file or
built-in name (``scenarios.spec.load_scenario``, ``scenarios.runner.make_plant``): the MuJoCo
twin by default, the paper's analytic plant with ``plant="analytic"``. One step is one
control period dt of the scenario (``controller.dt``, 20 ms): the action is applied with
``plant.apply`` and the plant advanced by dt. Registered as ``skistunt/SkiStunt-v0``
(:mod:`scenarios.gym_register`; the keyword arguments of ``gymnasium.make`` go to the
constructor). Design notes and the start-up figures: ``docs/gym.md``.

Action, ``Box(2,)`` float32, clipped to its bounds:

====  ===============  ======  =============================================
 i    name             unit    bounds
====  ===============  ======  =============================================
 0    speed set-point  m/s     [0, ``EnvConfig.speed_max``] (drive speed loop)
 1    steer set-point  rad     [-steer_max, +steer_max] (``controller.steer_max``,
                               30 deg; + = left; the servo's rate limit applies)
====  ===============  ======  =============================================

Observation, ``Box(16 + 3 K,)`` float32 (K = ``EnvConfig.n_obstacles``), from the plant's
*observed* state (sensor noise, delay and calibration error on the twin), targets and
obstacles in the truck frame (x forward along the heading, y to the left):

=======  ====================  =======  ==================================================
 i       name                  unit     meaning
=======  ====================  =======  ==================================================
 0, 1    x, y                  m        position of the rear contact point C2
 2       yaw                   rad      heading, in [-pi, pi]
 3       roll                  rad      from the balanced two-wheel pose (0 balanced,
                                        -phi_G ~ -0.71 on four wheels, > 0 toward rollover)
 4       roll_rate             rad/s
 5       speed                 m/s      along the heading
 6       steer                 rad      steering angle (+ = left)
 7       yaw_rate              rad/s
 8, 9    x_dot, y_dot          m/s      velocity of C2
 10, 11  target_dx, target_dy  m        target in the truck frame: the goal, or the line's
                                        reference point r_d(t) = r_0 + v_d t; 0 with none
 12      target_distance       m        |target - C2| (0 with no target)
 13      target_bearing        rad      atan2(target_dy, target_dx), in [-pi, pi]
 14      line_offset           m        signed distance of C2 from the reference line
                                        (+ = left of it); 0 without a line
 15      time_left             s        scenario duration - t
 16+3k   obstacle k dx, dy     m        centre of the k-th nearest obstacle (by clearance)
 18+3k   obstacle k clearance  m        |C2 - centre| - R - R_eps; padding: 0, 0, 100
=======  ====================  =======  ==================================================

Reward per step (from the plant's TRUE state p = C2, the same for both plants):

    r = w_p progress - w_lat |e_lat| dt + w_up dt [two wheels]
        + bonus [goal reached] - penalty [rollover or collision or divergence]

with progress = d_{k-1} - d_k toward a goal (d = |goal - p|, so the progress of an episode
sums to d_0 - d_end), u . (p_k - p_{k-1}) along a line (u = v_d / |v_d|, e_lat = n . (p_k -
r_0), n the left normal), 0 for a ``free`` reference (only the two-wheel term counts);
weights in :class:`RewardConfig`.

Episode end: ``terminated`` on a rollover, a collision, a diverged simulation
(``PlantDivergedError``: the plant is then unusable until ``reset``) or the goal reached
(within ``goal.tolerance_m``); ``truncated`` after round(duration_s / dt) steps.

``reset(seed=s)`` draws the plant's seed from the environment's generator: a new randomised
twin per episode (mass, CoM, friction, servo delay, sensor noise, ``twin.randomize``), and
the same seed gives the same episode bit for bit for the same actions. ``render_mode =
"rgb_array"``: MuJoCo's offscreen renderer (:mod:`scenarios.gym_render`).
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from control.barriers import roll_barrier
from control.turns import usable_roll_band
from scenarios.gym_register import register_envs
from scenarios.runner import make_plant, nominal_params
from scenarios.spec import (
    ScenarioSpec,
    controller_config,
    load_scenario,
    obstacles,
    ramp,
    start_pose,
)
from twin.interface import Command, PlantDivergedError, PlantFlags, TruckState

PlantChoice = Literal["twin", "analytic"]

STATE_FIELDS = TruckState.field_names()[1:]  # all but t
TARGET_FIELDS = (
    "target_dx",
    "target_dy",
    "target_distance",
    "target_bearing",
    "line_offset",
    "time_left",
)
OBSTACLE_FIELDS = ("dx", "dy", "clearance")
PAD_CLEARANCE = 100.0  # [m] clearance of a padding slot (fewer obstacles than K)


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward (module docstring). ``progress`` [1/m], ``lateral`` [1/(m s)],
    ``two_wheel`` [1/s], ``goal_bonus`` and ``crash_penalty`` once at the end."""

    progress: float = 1.0
    lateral: float = 0.5
    two_wheel: float = 0.1
    goal_bonus: float = 10.0
    crash_penalty: float = 10.0


@dataclass(frozen=True)
class EnvConfig:
    """Settings of :class:`SkiStuntEnv` beyond the scenario: ``speed_max`` [m/s] the top of
    the speed set-point, ``n_obstacles`` K obstacle slots in the observation, the reward
    weights, and the frame size [px] of ``render_mode="rgb_array"``."""

    speed_max: float = 5.0
    n_obstacles: int = 2
    reward: RewardConfig = field(default_factory=RewardConfig)
    render_width: int = 480
    render_height: int = 360

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_max) and self.speed_max > 0):
            raise ValueError(f"EnvConfig.speed_max must be finite and > 0, got {self.speed_max!r}")
        if self.n_obstacles < 0:
            raise ValueError(f"EnvConfig.n_obstacles must be >= 0, got {self.n_obstacles!r}")


def observation_names(n_obstacles: int) -> tuple[str, ...]:
    """Names of the observation entries, in order (module docstring for units)."""
    obs = tuple(f"obstacle{k}_{f}" for k in range(n_obstacles) for f in OBSTACLE_FIELDS)
    return (*STATE_FIELDS, *TARGET_FIELDS, *obs)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _to_body(dx: float, dy: float, yaw: float) -> tuple[float, float]:
    """World offset (dx, dy) [m] in the truck frame (x along the heading, y to the left)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return c * dx + s * dy, -s * dx + c * dy


def target_point(spec: ScenarioSpec, t: float) -> tuple[float, float] | None:
    """The goal, the line's reference point at ``t`` [s], or None (free reference)."""
    if spec.goal is not None:
        return spec.goal.x, spec.goal.y
    r = spec.reference
    if r is not None and r.kind == "line":
        return r.point(t)
    return None


def line_frame(spec: ScenarioSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(origin r_0, unit direction u, left normal n) of a line reference, else None."""
    r = spec.reference
    if spec.goal is not None or r is None or r.kind != "line" or math.hypot(r.vx, r.vy) <= 0:
        return None
    u = np.array([r.vx, r.vy]) / math.hypot(r.vx, r.vy)
    return np.array([r.x0, r.y0]), u, np.array([-u[1], u[0]])


def observe(spec: ScenarioSpec, s: TruckState, n_obstacles: int) -> np.ndarray:
    """The observation vector (module docstring) of the observed state ``s``, float32."""
    out = list(s.as_array()[1:])  # STATE_FIELDS
    out[2] = _wrap(out[2])  # yaw
    target = target_point(spec, s.t)
    if target is None:
        out += [0.0, 0.0, 0.0, 0.0]
    else:
        dx, dy = _to_body(target[0] - s.x, target[1] - s.y, s.yaw)
        out += [dx, dy, math.hypot(dx, dy), math.atan2(dy, dx)]
    line = line_frame(spec)
    out.append(0.0 if line is None else float(line[2] @ (np.array([s.x, s.y]) - line[0])))
    out.append(max(spec.duration_s - s.t, 0.0))
    slots = []
    for o in spec.obstacles:
        dx, dy = _to_body(o.x - s.x, o.y - s.y, s.yaw)
        slots.append((math.hypot(dx, dy) - o.radius - o.buffer, dx, dy))
    slots.sort()
    for k in range(n_obstacles):
        clearance, dx, dy = slots[k] if k < len(slots) else (PAD_CLEARANCE, 0.0, 0.0)
        out += [dx, dy, clearance]
    return np.asarray(out, dtype=np.float32)


def observation_space(n_obstacles: int) -> spaces.Box:
    """Bounds: angles of the heading and bearing in [-pi, pi], distances and time >= 0,
    everything else unbounded."""
    names = observation_names(n_obstacles)
    low = np.full(len(names), -np.inf, dtype=np.float32)
    high = np.full(len(names), np.inf, dtype=np.float32)
    for i, name in enumerate(names):
        if name in ("yaw", "target_bearing"):
            low[i], high[i] = -np.float32(np.pi), np.float32(np.pi)
        elif name in ("target_distance", "time_left"):
            low[i] = 0.0
    return spaces.Box(low, high, dtype=np.float32)


@dataclass(frozen=True)
class StepOutcome:
    """What one step's reward and end are computed from (true state, SI units)."""

    progress: float  # [m]
    line_offset: float  # [m], 0 without a line
    two_wheel: bool
    goal_reached: bool
    crashed: bool  # rollover, collision or divergence


def reward(w: RewardConfig, outcome: StepOutcome, dt: float) -> float:
    """The module docstring's formula for one step of ``dt`` [s]."""
    return (
        w.progress * outcome.progress
        - w.lateral * abs(outcome.line_offset) * dt
        + (w.two_wheel * dt if outcome.two_wheel else 0.0)
        + (w.goal_bonus if outcome.goal_reached else 0.0)
        - (w.crash_penalty if outcome.crashed else 0.0)
    )


def progress(spec: ScenarioSpec, before: TruckState, after: TruckState) -> tuple[float, float]:
    """(progress [m], line offset [m]) of a step from the true states ``before``, ``after``."""
    if spec.goal is not None:
        g = spec.goal
        return math.hypot(g.x - before.x, g.y - before.y) - math.hypot(
            g.x - after.x, g.y - after.y
        ), 0.0
    line = line_frame(spec)
    if line is None:
        return 0.0, 0.0
    r0, u, n = line
    step = np.array([after.x - before.x, after.y - before.y])
    return float(u @ step), float(n @ (np.array([after.x, after.y]) - r0))


class SkiStuntEnv(gym.Env[np.ndarray, np.ndarray]):
    """The truck of a scenario as a Gymnasium environment (module docstring: spaces, reward,
    episode end, seeding, rendering).

    ``scenario``: a built-in name (``skistunt list``) or a TOML file; ``plant``: ``"twin"``
    (default) or ``"analytic"``; ``overrides``: ``--set``-style ``"section.key=value"``
    strings; ``randomize``: force ``twin.randomize`` on or off (None: the scenario's);
    ``config``: :class:`EnvConfig`.

    Attributes for wrappers and analysis: ``scenario`` (the resolved ScenarioSpec; ``spec``
    is gymnasium's EnvSpec), ``plant``, ``dt`` [s], ``controller_config`` (the scenario's
    ControllerConfig: bands, poles, steer limit), ``params`` (the controller's nominal
    TruckParams for this plant), ``state`` (the last observed TruckState), ``true_state``,
    ``flags``.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 50}  # noqa: RUF012

    def __init__(
        self,
        scenario: str | Path = "twin-obstacle",
        plant: PlantChoice = "twin",
        *,
        overrides: tuple[str, ...] | list[str] = (),
        randomize: bool | None = None,
        render_mode: str | None = None,
        config: EnvConfig | None = None,
    ) -> None:
        if plant not in ("twin", "analytic"):
            raise ValueError(f"plant must be 'twin' or 'analytic', got {plant!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        _prefer_egl()  # before the plant imports mujoco, for this or a later rendering env
        self.config = config or EnvConfig()
        extra = [] if randomize is None else [f"twin.randomize={'true' if randomize else 'false'}"]
        self.scenario = load_scenario(scenario, [*overrides, *extra])
        self.plant_name: PlantChoice = plant
        self.controller_config = controller_config(self.scenario, use_cbf=True, use_gp=False)
        self.dt = float(self.controller_config.dt)
        self.params = nominal_params(plant)
        self.plant = make_plant(self.scenario, plant)
        # the roll band of a run: the scenario's inside what the plant allows (training wheel)
        self.roll_band = usable_roll_band(self.controller_config.safety, self.plant.roll_limits())
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.dt)}
        steer_max = float(self.controller_config.steering.steer_max)
        self.action_space = spaces.Box(
            low=np.array([0.0, -steer_max], dtype=np.float32),
            high=np.array([self.config.speed_max, steer_max], dtype=np.float32),
            dtype=np.float32,
        )
        self.observation_space = observation_space(self.config.n_obstacles)
        self.n_steps = round(self.scenario.duration_s / self.dt)
        self._renderer: Any = None
        self._kinematic: Any = None
        self._steps = 0
        self._plant_seed = 0
        self._broken = True  # no usable plant state: before the first reset, after divergence
        self.state: TruckState | None = None
        self.true_state: TruckState | None = None
        self.flags: PlantFlags | None = None

    # ------------------------------------------------------------------- gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        # the plant's seed from the environment's generator: reset(seed=s) replays, reset()
        # draws a new randomised twin
        self._plant_seed = int(self.np_random.integers(0, 2**31 - 1))
        self.state = self.plant.reset(start_pose(self.scenario), seed=self._plant_seed)
        self.plant.drain_events()
        self.true_state = self.plant.true_state()
        self.flags = self.plant.flags()
        self._steps = 0
        self._broken = False
        return self._observation(), self._info(goal_reached=False, diverged=None)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._broken or self.state is None or self.true_state is None:
            raise RuntimeError("call reset() first (never reset, or the simulation diverged)")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), self.action_space.low,
                    self.action_space.high)  # fmt: skip
        before = self.true_state
        diverged = None
        try:
            self.plant.apply(Command(speed=float(a[0]), steer=float(a[1])))
            self.state = self.plant.advance(self.dt)
            self.true_state = self.plant.true_state()
            self.flags = self.plant.flags()
            self.plant.drain_events()
        except PlantDivergedError as exc:
            diverged = " ".join(str(exc).split())
            self._broken = True
        self._steps += 1
        after = self.true_state
        assert self.flags is not None and after is not None
        goal = self.scenario.goal
        goal_reached = (
            diverged is None
            and goal is not None
            and (math.hypot(after.x - goal.x, after.y - goal.y) <= goal.tolerance_m)
        )
        crashed = diverged is not None or self.flags.rolled_over or self.flags.collided
        prog, offset = (
            (0.0, 0.0) if diverged is not None else progress(self.scenario, before, after)
        )
        outcome = StepOutcome(prog, offset, self.flags.two_wheel and diverged is None,
                              goal_reached, crashed)  # fmt: skip
        terminated = bool(crashed or goal_reached)
        truncated = bool(not terminated and self._steps >= self.n_steps)
        r = reward(self.config.reward, outcome, self.dt)
        return (
            self._observation(),
            float(r),
            terminated,
            truncated,
            self._info(goal_reached, diverged),
        )

    def render(self) -> np.ndarray | None:
        """(render_height, render_width, 3) uint8 frame of the truck in its scene, or None
        without ``render_mode="rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from scenarios.gym_render import SceneRenderer

            r = ramp(self.scenario)
            self._renderer = SceneRenderer(obstacles(self.scenario), [r] if r else [],
                                           width=self.config.render_width,
                                           height=self.config.render_height)  # fmt: skip
        return self._renderer.frame(self._qpos())

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------------ helpers
    def _observation(self) -> np.ndarray:
        assert self.state is not None
        return observe(self.scenario, self.state, self.config.n_obstacles)

    def _info(self, goal_reached: bool, diverged: str | None) -> dict[str, Any]:
        """Per-step facts from the true state (never wall time: equal seeds, equal infos)."""
        s, f = self.true_state, self.flags
        assert s is not None and f is not None
        info: dict[str, Any] = {
            "t": s.t,
            "true_state": s.as_array(),
            "plant_seed": self._plant_seed,
            "two_wheel": f.two_wheel,
            "training_wheel": f.training_wheel,
            "rolled_over": f.rolled_over,
            "collided": f.collided,
            "goal_reached": goal_reached,
            # the roll barrier of the run's band at the true roll (>= 0: inside it)
            "h_roll": roll_barrier(s.roll, self.roll_band.hi, self.params.phi_g),
        }
        if diverged is not None:
            info["diverged"] = diverged
        return info

    def _qpos(self) -> np.ndarray:
        """Joint positions of the scene for a frame: the twin's own, or the truck placed
        kinematically at the analytic plant's true state."""
        data = getattr(self.plant, "data", None)
        if data is not None:
            return np.array(data.qpos)
        if self._kinematic is None:
            from twin.poses import KinematicTruck

            self._kinematic = KinematicTruck()
        s = self.true_state
        assert s is not None
        self._kinematic.set_pose(s.x, s.y, s.yaw, s.roll + self.params.phi_g, s.steer)
        return np.array(self._kinematic.data.qpos)


def _prefer_egl() -> None:
    """Headless and mujoco not imported yet: ask for EGL (MuJoCo picks its GL backend at
    import, and GLFW needs a display). Also without ``render_mode``: a rendering environment
    made later in the same process (an evaluation env, gymnasium's checker) needs it too, and
    the physics never uses GL. A ``MUJOCO_GL`` already set is left alone."""
    headless = sys.platform not in ("darwin", "win32") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )
    if headless and "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", "egl")


register_envs()
