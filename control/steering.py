"""Steering, the last layer: the yaw rate to apply turned into a steer command,
tan(steer) = u_yaw l1 cos(roll + phi_G) / v (eq 3 inverted), within the angle and rate
bounds (DESIGN 2 item 10; ``control.roll_law.steer_for_yaw_rate``)."""

from __future__ import annotations

from dataclasses import dataclass

from control.config import ControllerConfig
from control.params import TruckParams
from control.roll_law import SteerCommand, steer_for_yaw_rate
from control.types import TruckState


@dataclass(frozen=True)
class SteeringState:
    """Last cycle's steer command [rad] (the rate limit), the measured steer [rad] (the
    GP's "measured" steer rate) and the measured steer low-passed on two wheels [rad] (the
    steer the GP is asked at the state, ``slow_steer``)."""

    steer_cmd: float = 0.0
    steer_measured: float = 0.0
    steer_slow: float = 0.0


def slow_steer(previous: float, measured: float, time_constant: float, dt: float, continuing: bool) -> float:
    """The measured steer through a first-order low-pass of ``time_constant`` [s] (0 = the
    measured steer): s_k = s_{k-1} + dt / (tau + dt) (delta_k - s_{k-1}) [rad] while
    ``continuing`` (this cycle and the last both balanced), else restarted at the measured steer."""
    if time_constant <= 0 or not continuing:
        return measured
    return previous + dt / (time_constant + dt) * (measured - previous)


def steer_command(
    p: TruckParams,
    cfg: ControllerConfig,
    st: SteeringState,
    obs: TruckState,
    u_yaw: float,
    rate_limited: bool = True,
) -> SteerCommand:
    """The steer for ``u_yaw`` [rad/s] at the observed roll and speed; without the rate limit
    when ``rate_limited`` is False (the steer a plan implies, for the GP's BEM query)."""
    sc = cfg.steering
    return steer_for_yaw_rate(
        p,
        u_yaw,
        obs.speed,
        obs.roll,
        st.steer_cmd,
        steer_max=sc.steer_max,
        steer_rate_max=sc.steer_rate_max if rate_limited else float("inf"),
        dt=cfg.dt,
        min_speed=sc.min_speed,
    )
