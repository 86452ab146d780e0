"""Open-loop estimate of what eq 21's target derivatives would take off a sweep's roll error:
the roll law's error dynamics e_dd + kd e_dot + kp e = forcing driven by each run's logged
BEM target, with the target's forcing as it is (-kd roll_e_dot - roll_e_dd), with the rate
fed forward (-roll_e_dd left) and with the acceleration alone (-kd roll_e_dot left) [deg,
mean over the runs of the rms on the tracked rows]. The targets are held as logged, so the
closed loop (which re-plans them) keeps less of the gain.

    python docs/history/scratch-session-13/target_rate_open_loop.py SWEEP_DIR [SWEEP_DIR ...]
"""

import glob
import sys

import numpy as np

from scenarios.metrics import roll_tracking_rows
from scenarios.roll_tracking import error_response

KP, KD = 35.0, 12.0  # the defaults of control.config.BalanceConfig
DT = 0.02



def rms_response(forcing: np.ndarray, i0: int, rows: np.ndarray) -> float:
    """rms [deg] on ``rows`` of the error's response to ``forcing`` from row ``i0``."""
    e = error_response(forcing[i0:], DT, KP, KD)
    return float(np.degrees(np.sqrt(np.mean(e[rows] ** 2))))


for d in sys.argv[1:]:
    out = []
    for f in sorted(glob.glob(d + "/*/trajectory.npz")):
        z = np.load(f)
        up = (z["two_wheel"] > 0) & (z["phase_balance"] > 0)
        sel = roll_tracking_rows(z["t"], up)
        i0 = int(np.argmax(up))
        rate = np.gradient(z["roll_target"], DT)
        accel = np.gradient(rate, DT)
        rows = sel[i0:]
        out.append(tuple(rms_response(f, i0, rows) for f in (-KD * rate - accel, -accel, -KD * rate)))
    m = np.mean(out, axis=0)
    print(f"{d}: target part as is {m[0]:.2f}, rate fed forward {m[1]:.2f}, acceleration fed forward {m[2]:.2f}")
