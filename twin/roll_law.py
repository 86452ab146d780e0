"""A simple roll controller for tests and the benchmark only: the paper's roll law (eq 21)
on the nominal model with Table I parameters, without the MPC/BEM machinery of
``control.controller`` (twin/ knows no controller; it shares only the pure physics of
``control.nominal``, as the analytic plant does):

    u_yaw = (-f_roll - kp e - kd e_dot) / g_roll,   e = roll - roll_ref,
    steer = atan(u_yaw l1 cos(roll + phi_G) / v),   clipped to +-30 deg.

The steering needed scales as 1 / v^2, so kd is scheduled with speed:
kd = kd_ref (v / v_ref)^2, clipped to [kd_min, kd_ref] (DESIGN 2b: kd = 20 at 1.2 m/s
limit-cycles the steering; the paper's experiment used kd = 2 there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from control.nominal import roll_drift, roll_gain, steer_from_yaw_rate
from control.params import TruckParams
from twin.interface import Command, TruckState

STEER_MAX = math.radians(30.0)


@dataclass(frozen=True)
class SimpleRollLaw:
    # Table I with J_t = 1.35 (the nominal model's value, not the twin's ~2.0)
    params: TruckParams = field(default_factory=TruckParams.paper_table1)
    kp: float = 35.0
    kd_ref: float = 20.0
    v_ref: float = 3.0
    kd_min: float = 3.0
    v_min: float = 0.5

    def kd(self, speed: float) -> float:
        return min(self.kd_ref, max(self.kd_min, self.kd_ref * (speed / self.v_ref) ** 2))

    def u_yaw(self, s: TruckState, roll_ref: float = 0.0) -> float:
        v = max(self.v_min, s.speed)
        f = roll_drift(self.params, s.roll)
        g = roll_gain(self.params, s.roll, v)
        e, e_dot = s.roll - roll_ref, s.roll_rate
        return (-f - self.kp * e - self.kd(v) * e_dot) / g

    def steer(self, s: TruckState, roll_ref: float = 0.0) -> float:
        v = max(self.v_min, s.speed)
        delta = steer_from_yaw_rate(self.params, v, self.u_yaw(s, roll_ref), s.roll)
        return max(-STEER_MAX, min(STEER_MAX, delta))

    def command(self, s: TruckState, speed: float, roll_ref: float = 0.0) -> Command:
        return Command(speed=speed, steer=self.steer(s, roll_ref))
