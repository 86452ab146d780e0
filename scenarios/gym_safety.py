"""A safety filter on the action of :class:`scenarios.gym_env.SkiStuntEnv`: the project's
roll and obstacle barriers (``control.barriers``) applied to a speed and steer set-point.

Not the controller (no MPC, no BEM, no roll law): the smallest change of the agent's action
that keeps the barriers' conditions at the current observed state, as the controller's own
final filter does for its applied input (DESIGN 2 item 9). With the nominal model (the
controller's TruckParams for the plant, no GP) and u = (u_v, u_yaw):

* yaw rate from steer (eq 3):  u_yaw = v tan(steer) / (l1 cos(roll + phi_G)),
  v = max(speed, min_speed), and back (``control.nominal.steer_from_yaw_rate``);
* roll (``roll_input_interval``): the roll-angle HOCBF on h = (roll_max + phi_G)^2 -
  (roll + phi_G)^2 and the roll-rate CBF on roll_rate_max^2 - roll_rate^2 give an interval
  lo <= u_yaw <= hi for roll_dd = f_roll + g_roll u_yaw;
* obstacles (``obstacle_hocbf``): psi_i = h_dd + k1 h_d + k0 h >= 0 for h_i = |r - c_i|^2 -
  rho_i^2, rho_i = R_i + R_eps,i + footprint (the truck's reach beyond C2, as the runner
  grows the controller's obstacles), is affine in u: psi_i(u) = psi_i(u_v, 0) + 2 (-dx v_y +
  dy v_x) u_yaw, a half-line of u_yaw at the acceleration u_v = clip(k_v (v_cmd - v), +-a_max)
  that the drive's speed loop gives the speed set-point (k_v, a_max: :class:`SafetyFilterConfig`).

The filter keeps the steer if its u_yaw lies in the intersection of the roll interval and the
obstacle half-lines, else moves it to the nearest end. Where the intersection is empty at the
commanded speed (a head-on approach: the steering term vanishes when the truck points at the
centre, DESIGN 2 item 3) it brakes (speed set-point v - a_b / k_v, i.e. u_v = -a_b, not below a floor
speed) and tries again; still empty, the roll barriers win, as in the controller: they are what prevents
the rollover, and u_yaw goes to the end of the roll interval nearest the obstacles' demand.
The speed set-point is otherwise left alone.

A one-step filter does not plan: to turn left on the right wheels the truck must first lean
left, i.e. steer right (the roll is non-minimum-phase for the yaw), which no instantaneous
condition asks for. A policy that holds the truck at the top of its roll band can therefore
still be unable to clear an obstacle; the controller's MPC plans for that.

The guarantee is the CBFs' own: continuous time, the nominal model, the true state. On the
plants the model errs (the twin's roll inertia ~2.0 against Table I's 1.35), the input is
held for dt, the servo slews and lags, and the state is observed with noise; the roll-rate
bound is shrunk by ``controller.sampled_rate_margin`` as in the controller. A test checks
the roll barrier stays non-negative on the twin where the raw action breaks it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from control.barriers import HocbfGains, obstacle_hocbf, roll_input_interval
from control.config import ControllerConfig
from control.nominal import roll_drift, roll_gain, steer_from_yaw_rate, yaw_rate_from_steer
from control.params import TruckParams
from twin.interface import TruckState


@dataclass(frozen=True)
class SafetyFilterConfig:
    """``roll``, ``obstacles``: which barriers act; ``speed_gain`` k_v [1/s] and
    ``accel_max`` a_max [m/s^2]: the speed loop u_v = clip(k_v (v_cmd - v), +-a_max) the
    filter assumes (the analytic plant's drive); ``brake`` [m/s^2] the deceleration it asks
    for when no steering clears an obstacle, never below ``brake_floor`` [m/s]: on two
    wheels harder braking rolls the truck (DESIGN 2e: 4 m/s^2 doubled the roll rate, hence
    the controller's 1.5), and the steering's roll authority goes with the speed (g_roll is
    proportional to v), so braking to a stop trades the obstacle for a rollover.
    ``roll_margin`` [rad]: the filter's roll bound is the scenario's roll_max less this, for
    what the model leaves out (the servo needs 0.15 s to swing 60 deg at 400 deg/s, plus up to
    20 ms of delay on a randomised twin: a hard-left policy at the bound overshot it by
    0.3-0.5 deg without a margin)."""

    roll: bool = True
    obstacles: bool = True
    speed_gain: float = 8.0
    accel_max: float = 4.0
    brake: float = 1.5
    brake_floor: float = 1.5
    roll_margin: float = math.radians(1.0)


@dataclass(frozen=True)
class SafetyLimits:
    """The barriers' parameters, SI and radians: roll band top, roll-rate bound (already
    shrunk for the sampled input), HOCBF gains, obstacle centres (n, 2) and radii rho (n,)
    (R + R_eps + footprint), steer and speed bounds, and the speed floor of eq 3."""

    params: TruckParams
    roll_max: float
    roll_rate_max: float
    roll_gains: HocbfGains
    rate_pole: float
    obstacle_gains: HocbfGains
    centers: np.ndarray
    rho: np.ndarray
    steer_max: float
    speed_max: float
    min_speed: float

    @staticmethod
    def from_config(
        cfg: ControllerConfig,
        params: TruckParams,
        obstacles: Sequence[tuple[float, float, float]],
        speed_max: float,
        footprint: float = 0.0,
        roll_max: float | None = None,
    ) -> SafetyLimits:
        """From the scenario's ControllerConfig (poles, the paper's gains if ``cbf_gains =
        "paper"``), obstacles as (x, y, R + R_eps), the footprint [m] and the upper roll bound
        [rad] of the run (default: the config's; a plant's training wheel lowers it)."""
        b = cfg.barriers
        if b.cbf_gains == "paper":
            roll_gains = obs_gains = HocbfGains.paper(*b.paper_gamma)
        else:
            roll_gains = HocbfGains.from_poles(*b.roll_poles)
            obs_gains = HocbfGains.from_poles(*b.obstacle_poles)
        ob = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        return SafetyLimits(
            params=params,
            roll_max=cfg.safety.roll_max if roll_max is None else roll_max,
            roll_rate_max=cfg.safety.roll_rate_max * (1.0 - b.sampled_rate_margin),
            roll_gains=roll_gains,
            rate_pole=b.roll_rate_pole,
            obstacle_gains=obs_gains,
            centers=ob[:, :2].copy(),
            rho=ob[:, 2] + footprint,
            steer_max=cfg.steering.steer_max,
            speed_max=speed_max,
            min_speed=cfg.steering.min_speed,
        )


@dataclass(frozen=True)
class FilteredAction:
    """The filter's answer: set-points ``speed`` [m/s], ``steer`` [rad]; the yaw rates
    [rad/s] asked (``u_yaw_raw``) and let through (``u_yaw``); the admissible interval
    [``lo``, ``hi``] of u_yaw (at the speed finally used); whether it changed the action
    (``active``), braked, or found no input that satisfies every barrier (``infeasible``)."""

    speed: float
    steer: float
    u_yaw_raw: float
    u_yaw: float
    lo: float
    hi: float
    active: bool
    braked: bool
    infeasible: bool


def _obstacle_interval(
    state: TruckState, u_v: float, lim: SafetyLimits
) -> tuple[float, float, bool]:
    """The u_yaw interval [lo, hi] where every obstacle's psi_i >= 0 at acceleration u_v
    [m/s^2]; the flag is False when an obstacle's psi < 0 for every u_yaw (its steering
    term is zero: head-on)."""
    p = np.array([state.x, state.y, state.x_dot, state.y_dot])
    lo, hi, ok = -math.inf, math.inf, True
    for c, rho in zip(lim.centers, lim.rho, strict=True):
        b = obstacle_hocbf(p, np.array([u_v, 0.0]), np.zeros(2), c, float(rho), lim.obstacle_gains)
        slope = float(b.d_u[1])  # d psi / d u_yaw
        if slope > 1e-9:
            lo = max(lo, -b.value / slope)
        elif slope < -1e-9:
            hi = min(hi, -b.value / slope)
        elif b.value < 0:
            ok = False
    return lo, hi, ok


def _accel(cfg: SafetyFilterConfig, speed_cmd: float, speed: float) -> float:
    """u_v [m/s^2] the speed loop gives a set-point: clip(k_v (v_cmd - v), +-a_max)."""
    return float(np.clip(cfg.speed_gain * (speed_cmd - speed), -cfg.accel_max, cfg.accel_max))


def filter_action(
    state: TruckState,
    speed_cmd: float,
    steer_cmd: float,
    lim: SafetyLimits,
    cfg: SafetyFilterConfig = SafetyFilterConfig(),
) -> FilteredAction:
    """The module docstring's filter at the observed ``state`` for the set-points
    ``speed_cmd`` [m/s], ``steer_cmd`` [rad]."""
    p = lim.params
    v = max(state.speed, lim.min_speed)
    if math.cos(state.roll + p.phi_g) < 1e-3:  # tilted past 90 deg: eq 3 means nothing
        return FilteredAction(
            speed_cmd, steer_cmd, 0.0, 0.0, -math.inf, math.inf, False, False, True
        )
    u_raw = yaw_rate_from_steer(p, v, steer_cmd, state.roll)
    lo_r, hi_r = -math.inf, math.inf
    roll_by = ""
    if cfg.roll:
        iv = roll_input_interval(
            state.roll,
            state.roll_rate,
            roll_drift(p, state.roll),
            roll_gain(p, state.roll, v),
            roll_max=lim.roll_max - cfg.roll_margin,
            roll_rate_max=lim.roll_rate_max,
            phi_g=p.phi_g,
            gains=lim.roll_gains,
            rate_pole=lim.rate_pole,
        )
        lo_r, hi_r, roll_by = iv.lo, iv.hi, iv.hi_by
    speed, braked, infeasible = speed_cmd, False, False
    lo, hi = lo_r, hi_r
    if cfg.obstacles and lim.centers.size:
        lo_o, hi_o, ok = _obstacle_interval(state, _accel(cfg, speed_cmd, state.speed), lim)
        if not (ok and max(lo_r, lo_o) <= min(hi_r, hi_o)):
            braked = True
            speed = min(speed_cmd, max(cfg.brake_floor, state.speed - cfg.brake / cfg.speed_gain))
            lo_o, hi_o, ok = _obstacle_interval(state, _accel(cfg, speed, state.speed), lim)
        lo, hi = max(lo_r, lo_o), min(hi_r, hi_o)
        if not (ok and lo <= hi):
            # the roll barriers win; within them, as far toward clearing as they allow
            infeasible, lo, hi = True, lo_r, hi_r
            if ok and lo_o <= hi_o and lo_r <= hi_r:
                lo = hi = hi_r if lo_o > hi_r else lo_r
    if lo <= hi:
        u = min(max(u_raw, lo), hi)
    else:  # the roll barriers disagree: the roll angle's bound prevents the rollover
        infeasible = True
        u = hi if roll_by == "roll" else 0.5 * (lo + hi)
    steer = steer_cmd
    if u != u_raw:
        steer = steer_from_yaw_rate(p, v, u, state.roll)
        steer = min(max(steer, -lim.steer_max), lim.steer_max)
    return FilteredAction(
        speed=speed,
        steer=steer,
        u_yaw_raw=u_raw,
        u_yaw=u,
        lo=lo,
        hi=hi,
        active=bool(braked or u != u_raw),
        braked=braked,
        infeasible=infeasible,
    )


class SafetyFilterWrapper(gym.Wrapper):
    """Passes each action of a :class:`scenarios.gym_env.SkiStuntEnv` through
    :func:`filter_action` at the environment's last observed state; ``info["safety"]``
    reports the filter (:class:`FilteredAction` as a dict) and ``info["action_applied"]``
    the set-points sent. The spaces are the environment's."""

    def __init__(self, env: gym.Env, config: SafetyFilterConfig = SafetyFilterConfig()) -> None:
        super().__init__(env)
        self.filter_config = config
        self.limits: SafetyLimits | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        base = self.env.unwrapped
        # the truck's reach beyond C2 in its start pose, as the runner measures it
        reach = getattr(base.plant, "footprint_radius", None)
        sc = base.scenario
        self.limits = SafetyLimits.from_config(
            base.controller_config,
            base.params,
            [(o.x, o.y, o.radius + o.buffer) for o in sc.obstacles],
            speed_max=float(base.action_space.high[0]),
            footprint=float(reach()) if reach is not None else 0.0,
            roll_max=base.roll_band.hi,
        )
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        base = self.env.unwrapped
        if self.limits is None or base.state is None:
            raise RuntimeError("call reset() first")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), base.action_space.low,
                    base.action_space.high)  # fmt: skip
        f = filter_action(base.state, float(a[0]), float(a[1]), self.limits, self.filter_config)
        applied = np.array([f.speed, f.steer], dtype=np.float32)
        obs, reward, terminated, truncated, info = self.env.step(applied)
        info["safety"] = {k: getattr(f, k) for k in f.__dataclass_fields__}
        info["action_applied"] = applied
        return obs, reward, terminated, truncated, info
