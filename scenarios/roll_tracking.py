"""Where a sweep's roll-tracking error comes from.

    python -m scenarios.roll_tracking SWEEP_DIR [--json]

For every run under ``SWEEP_DIR`` (a ``trajectory.npz`` with the columns ``t``,
``roll_observed``, ``roll_target``, ``two_wheel``, ``phase_balance``), the error e = observed
roll - BEM target [deg] on the rows of ``summary.json``'s ``roll_tracking_rms_deg``
(``scenarios.metrics.roll_tracking_rows``), split two ways:

* slow and fast: the slow part is e's centred moving average over ``SLOW_WINDOW_S`` (ends
  held), the fast
  part the rest. A model error the GP could remove shows as a slow error at a steady state;
  the roll law's own transients and limit cycles as a fast one;
* moving target or not: the rows where the target moves faster than ``MOVING_TARGET_DEG_S``
  (the roll law trails a moving target by about kd / kp whatever the model) and the others;
* by cause (``cause_split``; needs the observed roll and rate, the GP's roll mean, the
  law's and the made yaw rates, and ``summary.json``'s kp, kd): the roll law (eq 21 without
  the target's acceleration) makes e = roll - roll_e obey

      e_dd + kd e_dot + kp e = d_model + d_steer + d_target,
      d_model  = roll_dd - f_roll - g_roll r - mu - dg u_a (what a better model would remove),
      d_steer  = g_roll (r - u_law) + dg (u_a - u_law)     (the yaw rate the truck made against
                                                            the law's: filter, servo, tyres),
      d_target = -kd (roll_e_dot - q) - roll_e_dd          (the target's own motion; q the
                                                            rate the law fed forward, the
                                                            column roll_target_rate, 0 by
                                                            default),

  with mu, dg the law's own roll term and input-gain change (columns roll_mu_law,
  roll_gain_change: the GP's term with its steer-rate part, and the roll integral; older
  records without them take mu = gp_mean_roll, dg = 0) and u_a the applied yaw rate,
  in the law's frame: the observed roll and its rate (the metric's roll, and the law's),
  roll_dd their change, r the yaw rate the truck made and f_roll, g_roll the controller's
  nominal model at the observed roll (a calibration error or a sensor delay lands in
  d_model: a model could learn it). The error is linear in the three, so each one's share is the
  rms of its own response (from zero at the first balanced row; the response to the error
  there is a fourth part, "start"), and what the sum leaves of e is reported beside them. Only ``d_model`` is
  error a model correction can take off: e less its response is the floor a perfect model
  would reach on the same run ("without model").

Per case (the run folder's name less its ``-sN`` seed): runs, and the means over them of the
rms of e, of its slow and fast parts, the share of moving-target rows, and the rms of e in
them and in the others.

And per truck (``truck_split``): d_model's mean over a run's steady tracked rows (|roll
rate| < ``STEADY_ROLL_RATE_DEG_S``) is that truck's steady model error [rad/s^2]. Per case:
its mean over the runs, its spread between the runs (sd), the mean spread within a run, and,
where summary.json records the twin's draw (``plant_randomization``), its correlation with
the truck's CoM-height offset ``com_dz``. A model of the state alone (a fleet's GP) cannot
remove the part that differs from truck to truck at the same states; a steady error
within-run spread far above the no-GP run's is a correction that oscillates.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.signal import cont2discrete

from control.nominal import roll_drift, roll_gain
from control.params import TruckParams
from scenarios import results
from scenarios.folder_tool import fmt, folder_tool_main, print_table
from scenarios.metrics import roll_tracking_rows
from scenarios.runner import nominal_params

STEADY_ROLL_RATE_DEG_S = 3.0  # [deg/s] a tracked row rolling slower than this is steady
SLOW_WINDOW_S = 1.0  # [s] the slow part's averaging window (the law's settling is ~0.5 s)
MOVING_TARGET_DEG_S = 5.0  # [deg/s] a target moving faster than this is "moving"


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def run_split(trajectory: dict[str, np.ndarray]) -> dict[str, float] | None:
    """The module docstring's figures for one run [deg, share], None without tracked rows."""
    t = trajectory["t"].astype(float)
    up = trajectory["two_wheel"].astype(bool) & trajectory["phase_balance"].astype(bool)
    sel = roll_tracking_rows(t, up)
    if sel.sum() < 2:
        return None
    target = np.degrees(trajectory["roll_target"].astype(float))
    e = (np.degrees(trajectory["roll_observed"].astype(float)) - target)[sel]
    dt = float(np.median(np.diff(t)))
    k = max(1, round(SLOW_WINDOW_S / dt))
    slow = uniform_filter1d(e, size=k, mode="nearest")
    moving = (np.abs(np.gradient(target, t)) > MOVING_TARGET_DEG_S)[sel]
    return {
        "rms": _rms(e), "slow_rms": _rms(slow), "fast_rms": _rms(e - slow),
        "moving_share": float(moving.mean()), "moving_rms": _rms(e[moving]), "steady_rms": _rms(e[~moving]),
    }  # fmt: skip


CAUSE_COLUMNS = ("roll_observed", "roll_rate_observed", "speed", "yaw_rate", "gp_mean_roll", "u_yaw_roll_law")
# the law's own roll model (``Diagnostics.roll_mu_law``, ``roll_gain_change``): with them the
# model part is the law's error, without them (older records) the GP mean's at the state
LAW_MODEL_COLUMNS = frozenset({"roll_mu_law", "roll_gain_change", "u_yaw_applied"})


def error_response(forcing: np.ndarray, dt: float, kp: float, kd: float,
                   e0: float = 0.0, e0_dot: float = 0.0) -> np.ndarray:  # fmt: skip
    """e (n,) of e_dd + kd e_dot + kp e = forcing (n,) [rad/s^2] sampled every ``dt`` [s],
    from (e0, e0_dot): the exact discretisation of the linear ODE with the forcing held over
    each period (a zero-order hold, as the controller holds its command)."""
    a = np.array([[0.0, 1.0], [-kp, -kd]])
    ad, bd, _, _, _ = cont2discrete((a, np.array([[0.0], [1.0]]), np.eye(2), np.zeros((2, 1))), dt)
    x = np.array([e0, e0_dot])
    out = np.empty(forcing.size)
    for i, f in enumerate(forcing):
        out[i] = x[0]
        x = ad @ x + bd[:, 0] * f
    return out


def law_forcing(trajectory: dict[str, np.ndarray], params: TruckParams, kd: float) -> dict[str, np.ndarray]:
    """The three forcings of the module docstring's error equation per row [rad/s^2]:
    ``model``, ``steer`` and ``target`` (n,), in the law's frame. Needs CAUSE_COLUMNS."""
    t = trajectory["t"].astype(float)
    dt = float(np.median(np.diff(t)))
    # the law's frame: the roll and rate it saw (a calibration error or a delay is the plant's
    # business, and so lands in d_model), as the metric measures the observed roll
    roll, rate = trajectory["roll_observed"].astype(float), trajectory["roll_rate_observed"].astype(float)
    speed, yaw_rate = trajectory["speed"].astype(float), trajectory["yaw_rate"].astype(float)
    drift = np.array([roll_drift(params, r) for r in roll])
    gain = np.array([roll_gain(params, r, v) for r, v in zip(roll, speed, strict=True)])
    # the forcing over period i moves the state from row i to row i + 1: forward differences
    roll_dd = np.append(np.diff(rate) / dt, 0.0)
    target_dot = np.gradient(trajectory["roll_target"].astype(float), dt)
    # the target rate the law fed to its e_dot (balance.bem_rate_time_constant; 0 without it)
    law_rate = trajectory.get("roll_target_rate", np.zeros(t.size)).astype(float)
    u_law = trajectory["u_yaw_roll_law"].astype(float)
    if LAW_MODEL_COLUMNS <= trajectory.keys():
        # the law's own model, roll_dd = f + mu_law + (g + dg) u at the applied u: exact split
        # of roll_dd - f - mu_law - (g + dg) u_law into the model's part and the steer's
        mu = trajectory["roll_mu_law"].astype(float)
        dg = trajectory["roll_gain_change"].astype(float)
        u_applied = trajectory["u_yaw_applied"].astype(float)
        model = roll_dd - drift - gain * yaw_rate - mu - dg * u_applied
        steer = gain * (yaw_rate - u_law) + dg * (u_applied - u_law)
    else:  # older records: the GP's mean at the state, the nominal input gain
        model = roll_dd - drift - gain * yaw_rate - trajectory["gp_mean_roll"].astype(float)
        steer = gain * (yaw_rate - u_law)
    return {"model": model, "steer": steer, "target": -kd * (target_dot - law_rate) - np.gradient(target_dot, dt)}


def cause_split(trajectory: dict[str, np.ndarray], params: TruckParams, kp: float, kd: float,
                forcing: dict[str, np.ndarray] | None = None) -> dict[str, float] | None:  # fmt: skip
    """The module docstring's split by cause for one run [deg], None without tracked rows or
    the columns it needs; ``forcing``: the run's ``law_forcing`` where the caller has it."""
    if any(c not in trajectory for c in CAUSE_COLUMNS):
        return None
    t = trajectory["t"].astype(float)
    up = trajectory["two_wheel"].astype(bool) & trajectory["phase_balance"].astype(bool)
    sel = roll_tracking_rows(t, up)
    if sel.sum() < 2:
        return None
    dt = float(np.median(np.diff(t)))
    roll, rate = trajectory["roll_observed"].astype(float), trajectory["roll_rate_observed"].astype(float)
    target = trajectory["roll_target"].astype(float)
    target_dot = np.gradient(target, dt)
    forcing = forcing if forcing is not None else law_forcing(trajectory, params, kd)
    # every response starts at the first balanced row, so that the model's error before the
    # tracked rows begin is counted as the model's, not as the start's
    i0 = int(np.argmax(up))
    e = roll - target
    parts = {k: error_response(f[i0:], dt, kp, kd) for k, f in forcing.items()}
    parts["start"] = error_response(np.zeros(t.size - i0), dt, kp, kd, e[i0], rate[i0] - target_dot[i0])
    rows = sel[i0:]
    total = sum(parts.values())
    out = {f"{k}_rms": _rms(np.degrees(v[rows])) for k, v in parts.items()}
    out["rms"] = _rms(np.degrees(e[i0:][rows]))
    out["unexplained_rms"] = _rms(np.degrees((e[i0:] - total)[rows]))
    # the error with the model part taken out: what a perfect model would leave on this run
    out["without_model_rms"] = _rms(np.degrees((e[i0:] - parts["model"])[rows]))
    return out


def truck_split(trajectory: dict[str, np.ndarray], params: TruckParams, kd: float,
                randomization: dict[str, float] | None,
                forcing: dict[str, np.ndarray] | None = None) -> dict[str, float] | None:  # fmt: skip
    """One run's steady model error (module docstring): its mean and sd [rad/s^2] over the
    steady tracked rows, and the truck's ``com_dz`` [m] (NaN where not recorded). None without
    the columns or with fewer than 10 steady rows; ``forcing`` as in ``cause_split``."""
    if any(c not in trajectory for c in CAUSE_COLUMNS):
        return None
    t = trajectory["t"].astype(float)
    up = trajectory["two_wheel"].astype(bool) & trajectory["phase_balance"].astype(bool)
    steady = roll_tracking_rows(t, up) & (
        np.abs(np.degrees(trajectory["roll_rate_observed"].astype(float))) < STEADY_ROLL_RATE_DEG_S
    )
    steady[-1] = False  # the last row has no forward difference
    if steady.sum() < 10:
        return None
    model = (forcing if forcing is not None else law_forcing(trajectory, params, kd))["model"][steady]
    com = float(randomization["com_dz"]) if randomization and "com_dz" in randomization else math.nan
    return {"bias": float(model.mean()), "sd": float(model.std()), "com_dz": com}


def truck_rows(runs: dict[str, list[dict[str, float]]]) -> list[dict[str, Any]]:
    """Per case: runs, the steady model error's mean, sd between runs and mean sd within one
    [rad/s^2], and its correlation with com_dz (None unless every run has it and it varies)."""
    out = []
    for case, rs in sorted(runs.items()):
        bias = np.array([r["bias"] for r in rs])
        com = np.array([r["com_dz"] for r in rs])
        corr = None
        if bias.size >= 3 and np.isfinite(com).all() and com.std() > 0 and bias.std() > 0:
            corr = float(np.corrcoef(bias, com)[0, 1])
        out.append({
            "case": case, "runs": len(rs), "bias_mean": float(bias.mean()), "bias_between_sd": float(bias.std()),
            "within_sd": float(np.mean([r["sd"] for r in rs])), "corr_com_dz": corr,
        })  # fmt: skip
    return out


def _runs(sweep_dir: Path) -> Iterator[tuple[str, dict[str, np.ndarray], dict[str, Any]]]:
    """(case, trajectory, summary) of every run under ``sweep_dir``, one run in memory at a
    time; the case is the run folder's name less its ``-sN`` seed."""
    for path in sorted(sweep_dir.rglob(results.TRAJECTORY_NPZ)):
        summary_path = path.parent / results.SUMMARY
        summary = results.read_summary(summary_path) if summary_path.exists() else {}
        yield re.sub(r"-s\d+$", "", path.parent.name), results.read_trajectory(path), summary


def _mean_rows(groups: dict[str, list[dict[str, float]]]) -> list[dict[str, Any]]:
    rows = []
    for case, runs in sorted(groups.items()):
        row: dict[str, Any] = {"case": case, "runs": len(runs)}
        for key in runs[0]:
            vals = [r[key] for r in runs if np.isfinite(r[key])]
            row[key] = float(np.mean(vals)) if vals else None
        rows.append(row)
    return rows


def split_by_case(sweep_dir: Path) -> list[dict[str, Any]]:
    """One row per case under ``sweep_dir``: the means over its runs of ``run_split`` and,
    where the run has the columns and summary.json's kp, kd and plant, of ``cause_split``
    (``cause_runs`` counts those)."""
    groups: dict[str, list[dict[str, float]]] = {}
    causes: dict[str, list[dict[str, float]]] = {}
    trucks: dict[str, list[dict[str, float]]] = {}
    for case, traj, summary in _runs(sweep_dir):
        got = run_split(traj)
        if got is None:
            continue
        groups.setdefault(case, []).append(got)
        if {"kp", "kd", "plant"} <= summary.keys() and all(c in traj for c in CAUSE_COLUMNS):
            params, kd = nominal_params(str(summary["plant"])), float(summary["kd"])
            forcing = law_forcing(traj, params, kd)  # once for both splits
            cause = cause_split(traj, params, float(summary["kp"]), kd, forcing)
            if cause is not None:
                causes.setdefault(case, []).append(cause)
            truck = truck_split(traj, params, kd, summary.get("plant_randomization"), forcing)
            if truck is not None:
                trucks.setdefault(case, []).append(truck)
    rows = _mean_rows(groups)
    by_cause = {r["case"]: r for r in _mean_rows(causes)}
    by_truck = {r["case"]: r for r in truck_rows(trucks)}
    for row in rows:
        c = by_cause.get(row["case"], {"runs": 0})
        row["cause_runs"] = c.pop("runs")
        row.update({f"cause_{k}": v for k, v in c.items() if k != "case"})
        k = by_truck.get(row["case"], {"runs": 0})
        row["truck_runs"] = k.pop("runs")
        row.update({f"truck_{key}": v for key, v in k.items() if key != "case"})
    return rows


def print_split(rows: list[dict[str, Any]]) -> None:
    header = ("case", "runs", "rms [deg]", "slow", "fast", "moving-target share", "rms moving", "rms steady")
    keys = ("rms", "slow_rms", "fast_rms", "moving_share", "moving_rms", "steady_rms")
    print_table(header, [(r["case"], str(r["runs"]), *(fmt(r[k]) for k in keys)) for r in rows])
    with_cause = [r for r in rows if r["cause_runs"]]
    if with_cause:
        print()
        header = ("case", "runs", "rms [deg]", "model", "steer", "target motion", "start", "unexplained", "without model")
        keys = ("rms", "model_rms", "steer_rms", "target_rms", "start_rms", "unexplained_rms", "without_model_rms")
        print_table(header, [(r["case"], str(r["cause_runs"]), *(fmt(r[f"cause_{k}"]) for k in keys)) for r in with_cause])
    with_truck = [r for r in rows if r["truck_runs"]]
    if with_truck:
        print()
        header = ("case", "runs", "steady model error [rad/s^2]", "sd between trucks", "sd within a run",
                  "correlation with the CoM offset")  # fmt: skip
        keys = ("bias_mean", "bias_between_sd", "within_sd", "corr_com_dz")
        print_table(header, [(r["case"], str(r["truck_runs"]), *(fmt(r[f"truck_{k}"]) for k in keys)) for r in with_truck])


def main(argv: list[str] | None = None) -> int:
    return folder_tool_main("roll_tracking", __doc__ or "", argv, split_by_case, print_split)


if __name__ == "__main__":
    sys.exit(main())
