"""The paper's simulation plant (Sec. IV-A), behind the same interface as the MuJoCo twin.

True dynamics = nominal model with the TRUE roll inertia (Table I, J_t = 1.35 kg m^2)
plus the paper's "unmodeled" terms (DESIGN 2, item 6 fixes the f_u typo):

    f_ux = 0.5 v cos^2(yaw) sin(yaw),  f_uy = 0.5 v cos(yaw) sin(yaw)          [m/s^2]
    f_uroll = 0.25 v^2 sin(roll) - 0.25 roll_rate                              [rad/s^2]

    [x_dd, y_dd] = g_r(v, yaw) [u_v, u_yaw] + [f_ux, f_uy]
    roll_dd      = (m g l_G sin(roll) + m v l_G cos(roll) u_yaw) / J_true + f_uroll
    u_yaw        = v tan(steer) / (l1 cos(roll + phi_G))                       (eq 3)

while the controller's nominal model uses J_t = 1 (``TruckParams.paper_nominal()``).
The plant state is chi = [x, y, x_dot, y_dot, roll, roll_rate]; heading and speed are
those of the velocity (no-slip at C2: the truck points where it goes).

Drive: a speed loop u_v = k_v (v_cmd - v), clipped to +-accel_max, stands in for the
truck's ESC (the paper keeps v "constant", which f_u's tangential part would otherwise
change by up to ~0.9 m/s^2, DESIGN 2c). Steering: the commanded angle is applied through
an optional rate limit (the MPC has none, DESIGN 2 item 10).

Contacts (unilateral, inelastic): the ground holds the truck at roll = -phi_G (four wheels)
until the steering torque lifts it; the training wheel (optional: the paper's simulation
shows roll peaks of 15 deg, so it had none) stops the roll at +5 deg. Without a training
wheel, roll beyond ``rollover_roll`` is a rollover and ends the run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from control.nominal import yaw_rate_from_steer
from control.params import TruckParams
from control.types import RollBand
from twin.interface import (
    Command,
    Obstacle,
    PlantConfigError,
    PlantDivergedError,
    PlantEvent,
    PlantFlags,
    StartPose,
    TruckState,
    TrueAccelerations,
)

if TYPE_CHECKING:  # MuJoCo only when poses are asked for
    from twin.poses import BodyPoses, KinematicTruck


@dataclass(frozen=True)
class AnalyticPlantConfig:
    """Settings of the analytic plant (SI units, radians)."""

    params: TruckParams = field(default_factory=TruckParams.paper_table1)  # TRUE (J_t = 1.35)
    unmodeled: bool = True  # add the paper's f_u terms
    substep: float = 0.001  # RK4 step [s]
    speed_gain: float = 8.0  # drive speed loop [1/s]
    accel_max: float = 4.0  # [m/s^2]
    steer_max: float = math.radians(35.0)  # mechanical steering stop [rad]
    steer_rate_max: float = math.inf  # servo slew limit [rad/s]; inf = ideal (the paper)
    training_wheel: bool = False  # the paper's plant has none (its roll peaks at 15 deg)
    training_wheel_roll: float = math.radians(5.0)
    rollover_roll: float = math.radians(30.0)  # without training wheel: lost beyond this
    lift_threshold: float = math.radians(1.0)  # roll above -phi_G + this counts as lifted


def unmodeled_accelerations(speed: float, yaw: float, roll: float, roll_rate: float) -> np.ndarray:
    """The paper's f_u = [f_ux, f_uy, f_uroll] (with the f_uy typo fixed), shape (3,)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            0.5 * speed * c * c * s,
            0.5 * speed * c * s,
            0.25 * speed * speed * math.sin(roll) - 0.25 * roll_rate,
        ]
    )


class AnalyticPlant:
    """The paper's plant; see the module docstring. Deterministic (no noise, seed unused)."""

    name = "analytic"

    def __init__(
        self, config: AnalyticPlantConfig | None = None, obstacles: tuple[Obstacle, ...] = ()
    ) -> None:
        self.config = config or AnalyticPlantConfig()
        self.obstacles = tuple(obstacles)
        self._chi = np.zeros(6)
        self._t = 0.0
        self._steer = 0.0
        self._cmd = Command(0.0, 0.0)
        self._acc = np.zeros(3)
        self._flags = PlantFlags(False, False, False, False)
        self._events: list[PlantEvent] = []
        self._history: list[TruckState] = []
        self._kinematic: KinematicTruck | None = None

    # ----------------------------------------------------------------- interface
    def reset(self, start: StartPose, seed: int = 0) -> TruckState:
        p = self.config.params
        for ob in self.obstacles:
            if math.hypot(start.x - ob.x, start.y - ob.y) <= ob.radius:
                raise PlantConfigError(
                    f"start ({start.x:g}, {start.y:g}) is inside the obstacle at "
                    f"({ob.x:g}, {ob.y:g}) of radius {ob.radius:g} m"
                )
        roll = -p.phi_g if start.mode == "four-wheel" else start.roll
        roll_rate = 0.0 if start.mode == "four-wheel" else start.roll_rate
        v = start.speed
        self._chi = np.array(
            [start.x, start.y, v * math.cos(start.yaw), v * math.sin(start.yaw), roll, roll_rate]
        )
        self._yaw_at_rest = start.yaw
        self._t = 0.0
        self._steer = start.steer
        self._cmd = Command(v, start.steer)
        self._acc = np.zeros(3)
        self._events = []
        self._history = []
        self._flags = self._contact_flags()
        return self.observe()

    def apply(self, command: Command) -> None:
        if not (math.isfinite(command.speed) and math.isfinite(command.steer)):
            raise PlantDivergedError(f"non-finite command {command}", self._history[-50:])
        self._cmd = command

    def advance(self, dt: float) -> TruckState:
        cfg = self.config
        n = max(1, round(dt / cfg.substep))
        h = dt / n
        target = float(np.clip(self._cmd.steer, -cfg.steer_max, cfg.steer_max))
        acc_sum = np.zeros(3)
        for _ in range(n):
            max_step = cfg.steer_rate_max * h
            self._steer += float(np.clip(target - self._steer, -max_step, max_step))
            self._chi = self._rk4(self._chi, h)
            self._apply_contacts()
            acc_sum += self._last_acc
            if self._flags.rolled_over:
                break
        self._acc = acc_sum / n
        self._t += dt
        if not np.all(np.isfinite(self._chi)):
            raise PlantDivergedError(
                f"analytic plant state not finite at t={self._t:.3f}", self._history[-50:]
            )
        self._update_flags()
        state = self.observe()
        self._history.append(state)
        return state

    def observe(self) -> TruckState:
        return self.true_state()

    def true_state(self) -> TruckState:
        x, y, vx, vy, roll, roll_rate = self._chi
        v = math.hypot(vx, vy)
        yaw = math.atan2(vy, vx) if v > 1e-9 else self._yaw_at_rest
        return TruckState(
            t=self._t,
            x=float(x),
            y=float(y),
            yaw=yaw,
            roll=float(roll),
            roll_rate=float(roll_rate),
            speed=v,
            steer=self._steer,
            yaw_rate=yaw_rate_from_steer(self.config.params, v, self._steer, float(roll)),
            x_dot=float(vx),
            y_dot=float(vy),
        )

    def true_accelerations(self) -> TrueAccelerations:
        return TrueAccelerations(float(self._acc[0]), float(self._acc[1]), float(self._acc[2]))

    def steering_time_constant(self) -> float:
        """[s] 0: the steer is the command (within ``steer_rate_max``, a slew limit, not a lag)."""
        return 0.0

    def roll_limits(self) -> RollBand:
        """[rad] The roll this plant physically allows: from four wheels down (-phi_G) to the
        training wheel's stop, or without one to the angle past which the run is lost."""
        cfg = self.config
        top = cfg.training_wheel_roll if cfg.training_wheel else cfg.rollover_roll
        return RollBand(-cfg.params.phi_g, top)

    def flags(self) -> PlantFlags:
        return self._flags

    def drain_events(self) -> list[PlantEvent]:
        events, self._events = self._events, []
        return events

    def body_poses(self) -> BodyPoses:
        """World poses of the truck model's bodies at the true state, placed kinematically
        (twin.poses.KinematicTruck, tilt = roll + phi_G): for visualisation only. The
        model is compiled on the first call, so runs without a recording never need MuJoCo."""
        if self._kinematic is None:
            from twin.poses import KinematicTruck

            self._kinematic = KinematicTruck()
        s = self.true_state()
        return self._kinematic.poses(s.x, s.y, s.yaw, s.roll + self.config.params.phi_g, s.steer)

    # ----------------------------------------------------------------- dynamics
    def derivative(self, chi: np.ndarray) -> np.ndarray:
        """d chi / dt for chi = [x, y, x_dot, y_dot, roll, roll_rate] at the held inputs."""
        p = self.config.params
        _, _, vx, vy, roll, roll_rate = chi
        v = math.hypot(vx, vy)
        yaw = math.atan2(vy, vx) if v > 1e-9 else self._yaw_at_rest
        u_v = float(
            np.clip(
                self.config.speed_gain * (self._cmd.speed - v),
                -self.config.accel_max,
                self.config.accel_max,
            )
        )
        u_yaw = yaw_rate_from_steer(p, v, self._steer, roll)
        c, s = math.cos(yaw), math.sin(yaw)
        ax = c * u_v - v * s * u_yaw
        ay = s * u_v + v * c * u_yaw
        roll_dd = (
            p.mass * p.gravity * p.l_g * math.sin(roll)
            + p.mass * v * p.l_g * math.cos(roll) * u_yaw
        ) / p.roll_inertia
        if self.config.unmodeled:
            fu = unmodeled_accelerations(v, yaw, roll, roll_rate)
            ax, ay, roll_dd = ax + fu[0], ay + fu[1], roll_dd + fu[2]
        # Unilateral ground contact: on four wheels the ground pushes back while the
        # steering torque cannot lift the truck.
        if roll <= -p.phi_g and roll_rate <= 0.0 and roll_dd < 0.0:
            roll_dd = 0.0
        if (
            self.config.training_wheel
            and roll >= self.config.training_wheel_roll
            and roll_rate >= 0
            and roll_dd > 0
        ):
            roll_dd = 0.0
        return np.array([vx, vy, ax, ay, roll_rate, roll_dd])

    def _rk4(self, chi: np.ndarray, h: float) -> np.ndarray:
        k1 = self.derivative(chi)
        k2 = self.derivative(chi + 0.5 * h * k1)
        k3 = self.derivative(chi + 0.5 * h * k2)
        k4 = self.derivative(chi + h * k3)
        self._last_acc = (
            np.array(
                [
                    k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2],
                    k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3],
                    k1[5] + 2 * k2[5] + 2 * k3[5] + k4[5],
                ]
            )
            / 6.0
        )
        return chi + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)

    def _apply_contacts(self) -> None:
        """Inelastic stops: ground at -phi_G, training wheel at +5 deg."""
        p, cfg = self.config.params, self.config
        if self._chi[4] < -p.phi_g:
            self._chi[4] = -p.phi_g
            self._chi[5] = max(self._chi[5], 0.0)
        if cfg.training_wheel and self._chi[4] > cfg.training_wheel_roll:
            self._chi[4] = cfg.training_wheel_roll
            self._chi[5] = min(self._chi[5], 0.0)

    def _contact_flags(self) -> PlantFlags:
        p, cfg = self.config.params, self.config
        roll = self._chi[4]
        two_wheel = roll > -p.phi_g + cfg.lift_threshold
        tw = cfg.training_wheel and roll >= cfg.training_wheel_roll - 1e-9
        rolled = (not cfg.training_wheel) and roll > cfg.rollover_roll
        collided = any(
            math.hypot(self._chi[0] - ob.x, self._chi[1] - ob.y) < ob.radius
            for ob in self.obstacles
        )
        return PlantFlags(
            two_wheel=bool(two_wheel),
            training_wheel=bool(tw),
            rolled_over=bool(rolled),
            collided=bool(collided),
        )

    def _update_flags(self) -> None:
        old, new = self._flags, self._contact_flags()
        pairs = [
            ("two_wheel", "lift-off", "touch-down"),
            ("training_wheel", "training-wheel-on", "training-wheel-off"),
            ("rolled_over", "rollover", ""),
            ("collided", "collision", ""),
        ]
        for attr, on, off in pairs:
            was, now = getattr(old, attr), getattr(new, attr)
            if now and not was:
                self._events.append(PlantEvent(self._t, on))
            elif was and not now and off:
                self._events.append(PlantEvent(self._t, off))
        self._flags = new
