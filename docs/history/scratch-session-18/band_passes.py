"""Runs of a sweep whose roll passed the band (h_roll < 0 on two wheels), and the state at
the worst row (scratch, not part of the package).

    python docs/history/scratch-session-18/band_passes.py SWEEP_DIR [SWEEP_DIR ...]
"""

import glob
import sys

import numpy as np

for root in sys.argv[1:]:
    print(root)
    for f in sorted(glob.glob(root + "/**/trajectory.npz", recursive=True)):
        d = np.load(f)
        h = d["h_roll"]
        neg = np.flatnonzero((h < 0) & (d["two_wheel"] > 0))
        if neg.size == 0:
            continue
        i = neg[np.argmin(h[neg])]
        w = slice(max(i - 25, 0), i + 1)
        deg = np.degrees
        print(
            f"  {f.split('/')[-2]}: rows {neg.size}, first t {d['t'][neg[0]]:.2f}, worst t {d['t'][i]:.2f}:"
            f" h {h[i]:.4f}, roll {deg(d['roll'][i]):.2f}, target {deg(d['roll_target'][i]):.2f} deg,"
            f" rate {deg(d['roll_rate'][i]):+.1f} deg/s, v {d['speed'][i]:.2f} m/s,"
            f" filter active {d['filter_active'][w].mean():.2f} of the last 0.5 s,"
            f" GP mean {d['gp_mean_roll'][i]:+.2f} sigma {d['gp_sigma_roll'][i]:.2f},"
            f" steer {deg(d['steer'][i]):+.1f} command {deg(d['cmd_steer'][i]):+.1f} deg"
        )
