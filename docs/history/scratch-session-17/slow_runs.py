"""Runs of a sweep whose truck falls below 1 m/s on two wheels, and what the obstacle barrier
did before (scratch, not part of the package).

    python docs/history/scratch-session-17/slow_runs.py SWEEP_DIR [SWEEP_DIR ...]

Per such run: the scene, when the speed first fell below 1 m/s [s], how long before that
the obstacle HOCBF's psi had turned negative (the start of the negative stretch) [s], and,
at that start, h [m^2], the speed [m/s], the yaw rate [deg/s] and whether the BEM target
was within 0.6 deg of the band's weak (upper) edge.
"""

import glob
import json
import sys

import numpy as np

for root in sys.argv[1:]:
    print(root)
    for f in sorted(glob.glob(root + "/scene-*/*/trajectory.npz")):
        d = np.load(f)
        s = json.load(open(f.replace("trajectory.npz", "summary.json")))
        up = (d["two_wheel"] > 0) & (d["phase_balance"] > 0)
        slow = np.flatnonzero(up & (d["speed"] < 1.0))
        if slow.size == 0:
            continue
        i = slow[0]
        k = i - 1
        while k > 0 and d["psi_obs_min"][k] < 0:
            k -= 1
        j = k + 1
        weak = d["roll_target"][j] > np.radians(s["roll_band_deg"][1] - 0.6)
        print(f"  {f.split('/')[-3]}: below 1 m/s at {d['t'][i]:.1f} s, psi < 0 from {d['t'][i] - d['t'][j]:.2f} s before,"
              f" h {d['h_obs_min'][j]:.1f} m^2, v {d['speed'][j]:.2f} m/s, yaw rate {np.degrees(d['yaw_rate'][j]):.0f} deg/s,"
              f" target at the weak edge: {bool(weak)}")
