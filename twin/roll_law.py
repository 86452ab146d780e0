"""A simple roll controller for tests and the benchmark only (twin/ must not import the
project's controller in ``control/``; the nominal model is re-derived here on purpose).

The paper's roll law (eq 21) on the nominal model with Table I parameters:

    f_roll = m g l_G sin(roll) / J_t,   g_roll = m v l_G cos(roll) / J_t,
    u_yaw  = (-f_roll - kp e - kd e_dot) / g_roll,   e = roll - roll_ref,
    steer  = atan(u_yaw l1 cos(roll + phi_G) / v),   clipped to +-30 deg.

The steering needed scales as 1 / v^2, so kd is scheduled with speed:
kd = kd_ref (v / v_ref)^2, clipped to [kd_min, kd_ref] (DESIGN 2b: kd = 20 at 1.2 m/s
limit-cycles the steering; the paper's experiment used kd = 2 there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from twin.interface import Command, TruckState

STEER_MAX = math.radians(30.0)


@dataclass(frozen=True)
class SimpleRollLaw:
    mass: float = 11.4
    roll_inertia: float = 1.35  # Table I J_t (the nominal model's value, not the twin's)
    wheelbase: float = 0.48
    y_g: float = 0.25
    z_g: float = 0.29
    gravity: float = 9.81
    kp: float = 35.0
    kd_ref: float = 20.0
    v_ref: float = 3.0
    kd_min: float = 3.0
    v_min: float = 0.5

    @property
    def l_g(self) -> float:
        return math.hypot(self.y_g, self.z_g)

    @property
    def phi_g(self) -> float:
        return math.pi / 2 - math.atan(self.z_g / self.y_g)

    def kd(self, speed: float) -> float:
        return min(self.kd_ref, max(self.kd_min, self.kd_ref * (speed / self.v_ref) ** 2))

    def u_yaw(self, s: TruckState, roll_ref: float = 0.0) -> float:
        v = max(self.v_min, s.speed)
        k = self.mass * self.l_g / self.roll_inertia
        f = k * self.gravity * math.sin(s.roll)
        g = k * v * math.cos(s.roll)
        e, e_dot = s.roll - roll_ref, s.roll_rate
        return (-f - self.kp * e - self.kd(v) * e_dot) / g

    def steer(self, s: TruckState, roll_ref: float = 0.0) -> float:
        v = max(self.v_min, s.speed)
        delta = math.atan(
            self.u_yaw(s, roll_ref) * self.wheelbase * math.cos(s.roll + self.phi_g) / v
        )
        return max(-STEER_MAX, min(STEER_MAX, delta))

    def command(self, s: TruckState, speed: float, roll_ref: float = 0.0) -> Command:
        return Command(speed=speed, steer=self.steer(s, roll_ref))
