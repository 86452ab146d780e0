"""Circle radius of each twin-circle run in a sweep folder (scratch, not part of the package).

    python docs/history/scratch-session-17/circle_radius.py SWEEP_DIR [SWEEP_DIR ...]

A least-squares circle through the positions of the roll-tracking rows
(``scenarios.metrics.roll_tracking_rows``); a run whose rms distance from its circle is over
0.5 m counts as not circling (it straightened out).
"""

import glob
import sys

import numpy as np
from scipy.optimize import least_squares

from scenarios.metrics import roll_tracking_rows


def radius(d: dict) -> float:
    up = (d["two_wheel"] > 0) & (d["phase_balance"] > 0)
    rows = roll_tracking_rows(d["t"], up)
    x, y = d["x"][rows], d["y"][rows]
    if len(x) < 50:
        return float("nan")
    fit = least_squares(lambda p: np.hypot(x - p[0], y - p[1]) - p[2], [x.mean(), y.mean(), np.std(x) + np.std(y)])
    return abs(fit.x[2]) if np.sqrt(np.mean(fit.fun**2)) < 0.5 else float("inf")


for root in sys.argv[1:]:
    r = np.array([radius(np.load(f)) for f in sorted(glob.glob(root + "/*/trajectory.npz"))])
    fin = r[np.isfinite(r)]
    print(f"{root}: circling {len(fin)} of {len(r)}, radius {fin.min():.2f}-{fin.max():.2f} m")
