"""The online GP's target along a run, from its telemetry (run it with
``--set controller.online=false`` so that ``gp_mean_roll`` is the fleet GP's alone):
mean, sd and autocorrelation after the first second, and the first 0.3 s.

    python docs/history/scratch-session-19/residual_stats.py RUN_DIR [RUN_DIR ...]

Uses the true steer and speed for the nominal part (the observed ones are not logged; their
noise is 0.002 rad and 0.01 m/s) and the observed roll and roll rate."""

import sys

import numpy as np

from control.nominal import roll_drift, roll_gain, yaw_rate_from_steer
from scenarios.runner import nominal_params

P = nominal_params("twin")
DT = 0.02

for run in sys.argv[1:]:
    a = np.load(run + "/trajectory.npz")
    rr, bal = a["roll_rate_observed"], a["phase_balance"].astype(bool)
    rows = []
    for k in range(1, len(rr) - 1):
        if not (bal[k - 1] and bal[k] and bal[k + 1]):
            continue
        roll, v = a["roll_observed"][k], max(a["speed"][k], 0.5)
        nominal = roll_drift(P, roll) + roll_gain(P, roll, v) * yaw_rate_from_steer(P, v, a["steer"][k], roll)
        rows.append(((rr[k + 1] - rr[k - 1]) / (2 * DT) - nominal - a["gp_mean_roll"][k], a["t"][k]))
    y = np.array(rows)
    late = y[y[:, 1] > 1.0, 0]
    ac = [np.corrcoef(late[:-lag], late[lag:])[0, 1] for lag in (1, 2, 5, 10, 25)]
    print(f"{run}: n {len(late)} mean {late.mean():.3f} sd {late.std():.3f} "
          f"autocorrelation at 1, 2, 5, 10, 25 cycles {np.round(ac, 2)}; first 0.3 s {y[y[:, 1] < 0.3, 0].round(2)}")
