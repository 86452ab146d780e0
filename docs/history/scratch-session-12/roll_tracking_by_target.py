"""Roll tracking split by where the roll target is: for each sweep folder, the error
roll - roll_target [deg] over the rows ``scenarios.metrics.roll_tracking_rows`` measures,
binned by the target, with its mean (a model bias shows as a mean) and rms.

    python docs/history/scratch-session-12/roll_tracking_by_target.py SWEEP_DIR [SWEEP_DIR ...]
"""

import glob
import sys

import numpy as np

from scenarios.metrics import roll_tracking_rows

BINS = [(-20, -9), (-9, -3), (-3, 1.5), (1.5, 2.8), (2.8, 20)]  # [deg] of the target
for d in sys.argv[1:]:
    acc: dict[tuple[int, float], list[np.ndarray]] = {b: [] for b in BINS}
    for f in sorted(glob.glob(d + "/*/trajectory.npz")):
        z = np.load(f)
        up = (z["two_wheel"] > 0) & (z["phase_balance"] > 0)
        rows = roll_tracking_rows(z["t"], up)
        err = np.degrees(z["roll"] - z["roll_target"])
        tgt = np.degrees(z["roll_target"])
        for b in BINS:
            acc[b].append(err[rows & (tgt >= b[0]) & (tgt < b[1])])
    print(d)
    for b in BINS:
        e = np.concatenate(acc[b])
        if e.size:
            print(f"  target in [{b[0]}, {b[1]}) deg: {e.size} rows, mean {e.mean():+.2f}, rms {np.sqrt(np.mean(e**2)):.2f}")
