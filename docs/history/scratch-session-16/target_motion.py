"""How fast a run's BEM target moves, and how much of the roll law's lag behind it is the
target's slow motion and how much its fast teeth (a scratch tool, not part of the package).

    python docs/history/scratch-session-16/target_motion.py RUN_DIR [RUN_DIR ...]

For each run (a folder with ``trajectory.npz``), over the roll-tracking rows
(``scenarios.metrics.roll_tracking_rows``):

* roll tracking rms [deg] (as ``summary.json`` has it);
* the target's rate rms [deg/s], and that of the target smoothed by a Savitzky-Golay filter
  (cubic, 25 samples = 0.5 s at 50 Hz);
* the open-loop lag: the response of e'' + kd e' + kp e = -(kd r' + r''), i.e. the roll law
  of eq 21 without the target's derivatives on a perfect model, to the logged target r and to
  its smoothing; the difference is the teeth's part. Gains from ``control.config``.
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.signal import lsim, savgol_filter

from control.config import BalanceConfig
from scenarios.metrics import roll_tracking_rows

SMOOTH_SAMPLES = 25


def _lag(target: np.ndarray, t: np.ndarray, kp: float, kd: float) -> np.ndarray:
    """roll - target [deg] for roll'' = kp (target - roll) - kd roll' from rest at 0."""
    _, roll, _ = lsim(([kp], [1.0, kd, kp]), target, t)
    return roll - target


def _rms(e: np.ndarray, rows: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e[rows] ** 2)))


def main(dirs: list[str]) -> None:
    kp, kd = BalanceConfig().kp, BalanceConfig().kd
    print("| run | roll tracking [deg] | target rate rms [deg/s] | smoothed [deg/s] | lag: all | slow | teeth |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for d in dirs:
        z = np.load(f"{d}/trajectory.npz")
        t = z["t"]
        up = (z["two_wheel"] > 0) & (z["phase_balance"] > 0)
        rows = roll_tracking_rows(t, up)
        if not rows.any():
            print(f"| {d} | no two-wheel rows |")
            continue
        i0 = int(np.argmax(up))
        target = np.degrees(z["roll_target"])
        smooth = savgol_filter(target, SMOOTH_SAMPLES, 3)
        dt = float(t[1] - t[0])
        track = np.sqrt(np.mean((np.degrees(z["roll"]) - target)[rows] ** 2))
        rate = np.sqrt(np.mean((np.diff(target) / dt)[rows[1:]] ** 2))
        rate_s = np.sqrt(np.mean((np.diff(smooth) / dt)[rows[1:]] ** 2))
        tt = t[i0:] - t[i0]
        e_all, e_slow = _lag(target[i0:], tt, kp, kd), _lag(smooth[i0:], tt, kp, kd)
        sel = rows[i0:]
        print(f"| {d} | {track:.3f} | {rate:.2f} | {rate_s:.2f} | {_rms(e_all, sel):.3f} | {_rms(e_slow, sel):.3f} | {_rms(e_all - e_slow, sel):.3f} |")


if __name__ == "__main__":
    main(sys.argv[1:])
