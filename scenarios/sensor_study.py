"""Which filter for the sensor targets: their gap to the true-state targets, measured.

    python -m scenarios.sensor_study [--episodes N] [--seed S] [--noise X[,X...]]

For each sensor-noise level (``TwinConfig.sensor_noise``) it runs N randomised excitation
episodes on the twin, logging the raw sensors once (``scenarios.excitation
.log_sensor_episode``), and for every candidate in ``CANDIDATES`` (the planar source, the
Savitzky-Golay window and degree of the IMU filter) prints the rms gap between
its residual targets and the true-state ones of the same instants, per output, with the
true residual's rms for scale. Every candidate is scored on the same samples (the widest
window sets the margin); training-wheel samples are left out. ``docs/learning.md`` has a
run of it and the choice it made (``learning.sensors.SensorFilterConfig``'s defaults).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np

from control.params import TruckParams
from learning.residuals import TARGET_NAMES, residual_targets
from learning.samples import Samples
from learning.sensors import SavGol, SensorFilterConfig
from scenarios.excitation import (
    ExcitationConfig,
    log_sensor_episode,
    make_collect_plant,
    nominal_params_for,
    physics_timestep,
    sensor_episode_rows,
    sensor_margin,
)

_ACC = "accelerometer"
# the IMU filter for both planar sources; the encoder's filter only smooths the kinematic
# source's speed (its d v / dt is the nominal model's u_v too and cancels in the residual)
CANDIDATES: tuple[SensorFilterConfig, ...] = tuple(
    SensorFilterConfig(imu=SavGol(w, p), planar=planar)  # type: ignore[arg-type]
    for planar, filters in (
        (_ACC, ((0.02, 2), (0.03, 2), (0.04, 3), (0.06, 3), (0.08, 3), (0.10, 3))),
        ("kinematic", ((0.03, 2), (0.06, 3))),
    )
    for w, p in filters
)


def study(noise: float, episodes: int, seed: int, per_episode: int = 100) -> list[str]:
    """Markdown table lines for one noise level (module docstring)."""
    cfg = ExcitationConfig()
    plant = make_collect_plant("twin", randomize=True, sensor_noise=noise)
    dt = physics_timestep(plant)
    margin = max(sensor_margin(cfg, f, dt) for f in CANDIDATES)
    params: TruckParams = nominal_params_for("twin")
    root = np.random.SeedSequence(seed)
    seeds = [int(root.spawn(1)[0].generate_state(1)[0]) for _ in range(episodes)]
    logs = [log_sensor_episode(plant, cfg, s, margin, per_episode) for s in seeds]
    lines = [
        f"sensor noise {noise:g}, {episodes} episodes (seed {seed}): rms gap of the residual "
        "targets to the true-state ones [m/s^2, m/s^2, rad/s^2]",
        "",
        "| planar | IMU filter window, degree | x_dd | y_dd | roll_dd |",
        "|---|---|---:|---:|---:|",
    ]
    true_rms = None
    for filt in CANDIDATES:
        sens, true, flags = [], [], []
        for ep in logs:
            r, t, f, _ = sensor_episode_rows(ep, cfg, filt, margin, per_episode)
            sens += r
            true += t
            flags += f
        ok = ~np.array(flags, dtype=bool)
        rs = residual_targets(params, Samples(np.array(sens), np.array(flags, dtype=bool)))[ok]
        rt = residual_targets(params, Samples(np.array(true), np.array(flags, dtype=bool)))[ok]
        gap = np.sqrt(np.mean((rs - rt) ** 2, axis=0))
        true_rms = np.sqrt(np.mean(rt**2, axis=0))
        lines.append(
            f"| {filt.planar} | {filt.imu.window_s:g} s, {filt.imu.polyorder} | "
            + " | ".join(f"{g:.3f}" for g in gap)
            + " |"
        )
    assert true_rms is not None
    lines += ["", f"{int(ok.sum())} samples; rms of the true residual: "
              + ", ".join(f"{n} {v:.3f}" for n, v in zip(TARGET_NAMES, true_rms, strict=True))]  # fmt: skip
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scenarios.sensor_study", description=__doc__)
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--noise", default="0,1", metavar="X[,X...]")
    args = ap.parse_args(argv)
    try:
        levels = [float(x) for x in args.noise.split(",") if x.strip()]
    except ValueError:
        print(
            f"{ap.prog}: error: --noise {args.noise}: numbers separated by commas", file=sys.stderr
        )
        return 2
    if args.episodes < 1 or not levels or any(not (x >= 0) for x in levels):
        print(f"{ap.prog}: error: --episodes >= 1 and --noise levels >= 0", file=sys.stderr)
        return 2
    for noise in levels:
        print("\n".join(study(noise, args.episodes, args.seed)) + "\n", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
