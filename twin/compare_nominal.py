"""Compare the twin's two-wheel roll dynamics with the paper's nominal roll model.

Nominal (control/nominal.py, Table I, J_t = 1.35):
    roll_dd = f_roll + g_roll u_yaw,  f_roll = m g l_G sin(roll) / J_t  ("gravity"),
              g_roll u_yaw = m v l_G cos(roll) yaw_rate / J_t              ("steer torque"),
and the term the paper drops, m l_G x_G yaw_dd cos(roll) / J_t            ("yaw_accel").

The twin is balanced on two wheels by the simple roll law with a roll reference swept
as a sum of sines (excitation).  Targets are the period-mean roll accelerations of the
true state (``true_accelerations``); model terms are averaged over the same period
(trapezoid of start and end state).  Printed: rms of each term, rms of the residual of
the nominal and of the extended model, and the least-squares scale of each term (1 would
mean the twin matches the model exactly; J_t / J_twin = 1.35 / 2.0 = 0.675 expected).

    /work/venv/bin/python -m twin.compare_nominal
"""

from __future__ import annotations

import math

import numpy as np

from control import nominal
from control.params import TruckParams
from twin.interface import StartPose
from twin.mujoco_twin import TruckTwin, TwinConfig
from twin.roll_law import SimpleRollLaw


def roll_residuals(speed: float = 3.0, seconds: float = 10.0, seed: int = 0) -> dict[str, float]:
    p = TruckParams.paper_table1()
    twin = TruckTwin(TwinConfig())
    law = SimpleRollLaw()
    dt = 0.02
    s0 = twin.reset(StartPose(mode="two-wheel", speed=speed), seed=seed)
    rows = []
    for k in range(round(seconds / dt)):
        t = k * dt
        ref = math.radians(
            2.0 * math.sin(2 * math.pi * 0.4 * t) + 1.0 * math.sin(2 * math.pi * 1.3 * t)
        )
        twin.apply(law.command(s0, speed, roll_ref=ref))
        twin.advance(dt)
        s1 = twin.true_state()
        acc = twin.true_accelerations()
        terms = []
        for s in (s0, s1):
            terms.append(
                (
                    nominal.roll_drift(p, s.roll),
                    nominal.roll_gain(p, s.roll, s.speed) * s.yaw_rate,
                    nominal.yaw_accel_roll_term(p, s.roll, acc.extra["yaw_dd"]),
                )
            )
        if not twin.flags().two_wheel:
            raise RuntimeError(f"left two-wheel driving at t = {s1.t:.2f} s")
        if k >= 25:  # skip the first 0.5 s transient
            rows.append([acc.roll_dd, *np.mean(terms, axis=0)])
        s0 = twin.observe()
    a = np.array(rows)
    y, grav, steer, yawacc = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    coef = np.linalg.lstsq(np.stack([grav, steer, yawacc], axis=1), y, rcond=None)[0]
    return {
        "rms_roll_dd": rms(y),
        "rms_gravity": rms(grav),
        "rms_steer_torque": rms(steer),
        "rms_yaw_accel_term": rms(yawacc),
        "rms_residual_nominal": rms(y - grav - steer),
        "rms_residual_extended": rms(y - grav - steer - yawacc),
        "rms_residual_gravity_only": rms(y - grav),
        "scale_gravity": float(coef[0]),
        "scale_steer_torque": float(coef[1]),
        "scale_yaw_accel": float(coef[2]),
        "rms_residual_fitted": rms(y - np.stack([grav, steer, yawacc], axis=1) @ coef),
    }


if __name__ == "__main__":
    for v in (1.5, 3.0, 5.0):
        r = roll_residuals(speed=v)
        print(f"v = {v} m/s  (roll_dd in rad/s^2)")
        for key, val in r.items():
            print(f"  {key:28s} {val:9.4f}")
