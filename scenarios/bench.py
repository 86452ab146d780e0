"""``skistunt bench``: time the whole control cycle per horizon and QP path, and the twin.

Per horizon H and path (``clarabel`` = the hand-assembled QP through Clarabel's
``update()``; ``cvxpy`` = the same QP through cvxpy Parameters (DPP) and Clarabel), the
controller drives scenario A on the analytic plant (restarted whenever it finishes) with
the default GP, and the wall time of ``SkiStuntController.step`` (GP mean and variance,
MPC, BEM, roll law, filter) is recorded for ``cycles`` cycles after a warm-up. BLAS is
pinned to one thread (DESIGN 2c: two threads on a contended 2-core machine cost 20x).
Reported as median, p95 and min in ms (the machine is shared: the min shows the cost
without preemption), the median solve time (QP check, assembly, update and Clarabel), the
mean interior-point iteration count, and the ratio of the paths, all from one run.
``twin_rtf``: simulated seconds per wall second (and per CPU second) of the MuJoCo twin
with a 20 ms control loop on one core.

``--json`` prints one JSON object on the last line.
"""

from __future__ import annotations

import json
import math
import sys
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from control.controller import SkiStuntController
from scenarios.runner import RunOptions, load_residual, make_plant, nominal_params
from scenarios.spec import (
    controller_config,
    controller_reference,
    initiation_plan,
    load_scenario,
    obstacles,
    start_pose,
)

DEFAULT_HORIZONS = (1, 5, 10, 15)


def time_controller(horizon: int, backend: str, cycles: int, warmup: int = 50) -> dict[str, float]:
    spec = load_scenario(
        "paper-a", [f"controller.horizon={horizon}", f'controller.backend="{backend}"']
    )
    opts = RunOptions(plant="analytic", seed=0, out_dir=None, use_gp=True)  # type: ignore[arg-type]
    residual = load_residual("analytic", opts)
    cfg = controller_config(spec, use_cbf=True, use_gp=True)
    ctl = SkiStuntController(
        nominal_params("analytic"), cfg, obstacles(spec), residual, initiation_plan(spec)
    )
    ref = controller_reference(spec)
    times: list[float] = []
    solve: list[float] = []
    iters: list[int] = []
    while len(times) < cycles + warmup:
        plant = make_plant(spec, "analytic")
        state = plant.reset(start_pose(spec))
        ctl.reset(state)
        for _ in range(round(spec.duration_s / cfg.dt)):
            cmd, diag = ctl.step(state, ref)
            times.append(diag.cycle_ms)
            solve.append(diag.solve_ms)
            iters.append(diag.solver_iterations)
            plant.apply(cmd)
            state = plant.advance(cfg.dt)
            if math.hypot(state.x - spec.goal.x, state.y - spec.goal.y) < spec.goal.tolerance_m:
                break
            if len(times) >= cycles + warmup:
                break
    t = np.array(times[warmup:])
    s = np.array(solve[warmup:])
    it = np.array(iters[warmup:])
    return {
        "median": float(np.median(t)),
        "p95": float(np.percentile(t, 95)),
        "min": float(np.min(t)),
        "solve_median": float(np.median(s)),
        "iterations_mean": float(np.mean(it)),
        "cycles": int(t.size),
    }


def main(args: Any) -> int:
    cycles = int(args.cycles or 500)
    horizons = DEFAULT_HORIZONS
    if getattr(args, "horizons", None):
        horizons = tuple(int(h) for h in str(args.horizons).split(","))
    out: dict[str, Any] = {"cycle_ms": {}, "units": "ms", "cycles": cycles}
    with threadpool_limits(limits=1):
        for h in horizons:
            row: dict[str, Any] = {}
            for backend in ("clarabel", "cvxpy"):
                row[backend] = time_controller(h, backend, cycles)
            row["cvxpy_over_clarabel"] = row["cvxpy"]["median"] / row["clarabel"]["median"]
            out["cycle_ms"][f"H{h}"] = row
            if not args.json:
                c, x = row["clarabel"], row["cvxpy"]
                print(
                    f"H = {h:2d}  fast path median {c['median']:6.2f} ms  p95 {c['p95']:6.2f}   "
                    f"cvxpy median {x['median']:6.2f} ms  p95 {x['p95']:6.2f}   ratio {row['cvxpy_over_clarabel']:4.1f}",
                    file=sys.stderr,
                )
        from twin.bench import real_time_factor

        out["twin_rtf"] = real_time_factor()
        out["twin_rtf_cpu"] = real_time_factor(clock="cpu")
        if not args.json:
            print(
                f"twin real-time factor (wall) {out['twin_rtf']:.1f}, (cpu) {out['twin_rtf_cpu']:.1f}",
                file=sys.stderr,
            )
    print(json.dumps(out))
    return 0
