"""The twin GP's roll mean along a stretch of a logged run, asked at the logged state and with
single features changed (scratch, not part of the package).

    python docs/history/scratch-session-18/gp_probe.py TRAJECTORY_NPZ T0 T1

Columns: the logged mean (the controller's, one row later), the mean at the logged state
(steer rate 0), at the measured steer rate, with the roll rate 0, and with the roll rate 0
and the stretch's median steer. The velocity is taken along the heading (no slip).
"""

import sys

import numpy as np

from control.residual import ResidualQuery
from scenarios.gp_adapter import residual_for_plant

res = residual_for_plant("twin", None, None)
d = np.load(sys.argv[1])
t = d["t"]
idx = np.flatnonzero((t >= float(sys.argv[2])) & (t < float(sys.argv[3])))
v, yaw = d["speed"][idx], d["yaw"][idx]
base = {
    "x_dot": v * np.cos(yaw), "y_dot": v * np.sin(yaw), "roll": d["roll_observed"][idx],
    "roll_rate": d["roll_rate_observed"][idx], "steer": d["steer"][idx], "speed": v,
    "steer_rate": np.zeros(idx.size),
}  # fmt: skip
steer_rate = np.gradient(d["steer"], t)[idx]
zero = np.zeros(idx.size)


def mean(**changed: np.ndarray) -> np.ndarray:
    return res.predict_roll(ResidualQuery(**(base | changed)))[0]


cols = (
    mean(),
    mean(steer_rate=steer_rate),
    mean(roll_rate=zero),
    mean(roll_rate=zero, steer=np.full(idx.size, np.median(base["steer"]))),
)
for j, k in enumerate(idx):
    print(
        f"{t[k]:.2f} roll rate {np.degrees(base['roll_rate'][j]):+6.1f} steer {np.degrees(base['steer'][j]):+6.1f}"
        f" steer rate {np.degrees(steer_rate[j]):+7.1f} | logged {d['gp_mean_roll'][k]:+5.2f}"
        + "".join(f" {c[j]:+5.2f}" for c in cols)
    )
