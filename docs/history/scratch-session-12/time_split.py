"""Where a twin sweep's time goes: per successful run of a random-scene sweep, the time lost
before the truck is on two wheels (time to the first two-wheel row less the progress made
toward the goal by then at the cruise speed) and after it (the rest of the arrival time less
the remaining distance, to the tolerance circle, at the cruise speed); medians and means per
initiation kind [s].

    python docs/history/scratch-session-12/time_split.py SWEEP_DIR
"""

import glob
import json
import sys
import tomllib

import numpy as np

rows = []
for f in sorted(glob.glob(sys.argv[1] + "/scene-*/*/summary.json")):
    s = json.load(open(f))
    if not s["success"]:
        continue
    sc = tomllib.load(open(f.replace("summary.json", "scenario.toml"), "rb"))
    d = np.load(f.replace("summary.json", "trajectory.npz"))
    v, (gx, gy) = sc["vehicle"]["speed_mps"], (sc["goal"]["x"], sc["goal"]["y"])
    t_lift = s["first_two_wheel_s"]
    k = int(np.searchsorted(d["t"], t_lift))
    d0 = np.hypot(gx - d["x"][0], gy - d["y"][0])
    d_lift = np.hypot(gx - d["x"][k], gy - d["y"][k])
    before = t_lift - (d0 - d_lift) / v
    after = (s["arrival_s"] - t_lift) - max(d_lift - sc["goal"]["tolerance_m"], 0.0) / v
    rows.append((sc["initiation"]["kind"], s["arrival_ratio"], before, after))
for kind in sorted({r[0] for r in rows}):
    a = np.array([r[1:] for r in rows if r[0] == kind])
    print(f"{kind}: {len(a)} runs; ratio median {np.median(a[:, 0]):.2f}; lost before the lift median "
          f"{np.median(a[:, 1]):.2f} s (mean {a[:, 1].mean():.2f}), after it median {np.median(a[:, 2]):.2f} s "
          f"(mean {a[:, 2].mean():.2f})")
