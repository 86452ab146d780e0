"""``skistunt bench``: time the whole control cycle per horizon and QP path, the planner's
guidance, and the twin.

Per horizon H and path (``clarabel`` = the hand-assembled QP through Clarabel's
``update()``; ``cvxpy`` = the same QP through cvxpy Parameters (DPP) and Clarabel), the
controller drives scenario A on the analytic plant (restarted whenever it finishes) with
the default GP, and the wall time of ``SkiStuntController.step`` (GP mean and variance,
MPC, BEM, roll law, filter) is recorded for ``cycles`` cycles after a warm-up. BLAS is
pinned to one thread (DESIGN 2c: two threads on a contended 2-core machine cost 20x).
Reported as median, p95 and min in ms (the machine is shared: the min shows the cost
without preemption), the median solve time (QP check, assembly, update and Clarabel), the
mean interior-point iteration count, and the ratio of the paths, all from one run.
``planner``: the whole cycle with the planner's guidance on ``PLANNER_SCENARIO`` at H = 5
and 15: over all cycles, over those that did not plan, over those that re-planned, and the
planning time alone (median and maximum). ``twin_rtf``: simulated seconds per wall second (and per CPU second) of the MuJoCo twin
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

from scenarios.runner import RunOptions, build_controller, load_residual, make_plant
from scenarios.spec import controller_config, controller_reference, load_scenario, start_pose

DEFAULT_HORIZONS = (1, 5, 10, 15)
PLANNER_SCENARIO = "offset-pair"  # the planner's guidance past two offset obstacles
PLANNER_HORIZONS = (5, 15)


def _cycles(name: str, overrides: list[str], cycles: int, warmup: int = 50, repeats: int = 3) -> dict[str, np.ndarray]:
    """Per-cycle diagnostics of the controller on ``name`` (analytic plant, default GP).

    Closed loop first (the plant restarted whenever the run ends): ``closed`` holds each
    cycle's time with the simulation interleaved, which evicts the controller's working set
    from the caches between cycles. Then the recorded observations are fed again, in order,
    to ``repeats`` fresh controllers: ``cycle`` is each cycle's fastest replay, the cost of
    the controller alone (what a controller on its own computer pays; the repeats take out
    preemption by the shared machine). ``solve``, ``iters``, ``replanned``, ``plan`` come from
    the closed loop."""
    spec = load_scenario(name, overrides)
    opts = RunOptions(plant="analytic", seed=0, out_dir=None, use_gp=True)  # type: ignore[arg-type]
    residual = load_residual("analytic", opts)
    cfg = controller_config(spec, use_cbf=True, use_gp=True)
    ref = controller_reference(spec)
    rows: dict[str, list[float]] = {"closed": [], "solve": [], "iters": [], "replanned": [], "plan": []}
    episodes: list[list[Any]] = []
    while len(rows["closed"]) < cycles + warmup:
        plant = make_plant(spec, "analytic")
        state = plant.reset(start_pose(spec))
        ctl, _ = build_controller(spec, "analytic", plant, cfg, residual)
        ctl.reset(state, ref)
        seen = [state]
        for _ in range(round(spec.duration_s / cfg.dt)):
            cmd, diag = ctl.step(state, ref)
            for k, v in (("closed", diag.cycle_ms), ("solve", diag.solve_ms), ("iters", diag.solver_iterations),
                         ("replanned", diag.replanned), ("plan", diag.plan_ms)):  # fmt: skip
                rows[k].append(float(v))
            plant.apply(cmd)
            state = plant.advance(cfg.dt)
            seen.append(state)
            if spec.goal is not None and math.hypot(state.x - spec.goal.x, state.y - spec.goal.y) < spec.goal.tolerance_m:
                break
            if len(rows["closed"]) >= cycles + warmup:
                break
        episodes.append(seen[:-1])
    best = np.full(len(rows["closed"]), np.inf)
    for _ in range(repeats):
        k = 0
        for seen in episodes:
            ctl, _ = build_controller(spec, "analytic", make_plant(spec, "analytic"), cfg, residual)
            ctl.reset(seen[0], ref)
            for obs in seen:
                _, diag = ctl.step(obs, ref)
                best[k] = min(best[k], diag.cycle_ms)
                k += 1
    out = {k: np.array(v[warmup:]) for k, v in rows.items()}
    out["cycle"] = best[warmup:]
    return out


def time_controller(horizon: int, backend: str, cycles: int, warmup: int = 50) -> dict[str, float]:
    """The whole cycle on the paper's scenario A (the paper's guidance), median / p95 / min [ms]."""
    r = _cycles("paper-a", [f"controller.horizon={horizon}", f'controller.backend="{backend}"'], cycles, warmup)
    t = r["cycle"]
    return {
        "median": float(np.median(t)),
        "p95": float(np.percentile(t, 95)),
        "min": float(np.min(t)),
        "closed_loop_median": float(np.median(r["closed"])),
        "solve_median": float(np.median(r["solve"])),
        "iterations_mean": float(np.mean(r["iters"])),
        "cycles": int(t.size),
    }


def time_planner(horizon: int, cycles: int) -> dict[str, float]:
    """The whole cycle with the planner's guidance (``PLANNER_SCENARIO``): median over all
    cycles, over those that did not plan and those that did, and the planning time itself."""
    r = _cycles(PLANNER_SCENARIO, [f"controller.horizon={horizon}"], cycles)
    t, re = r["cycle"], r["replanned"] > 0
    out = {"median": float(np.median(t)), "p95": float(np.percentile(t, 95)), "cycles": int(t.size),
           "closed_loop_median": float(np.median(r["closed"]))}  # fmt: skip
    out["median_without_plan"] = float(np.median(t[~re])) if np.any(~re) else math.nan
    if np.any(re):
        out.update(
            replanning_cycles=int(re.sum()), replan_cycle_median=float(np.median(t[re])),
            replan_cycle_max=float(np.max(t[re])), plan_ms_median=float(np.median(r["plan"][re])),
            plan_ms_max=float(np.max(r["plan"][re])),
        )  # fmt: skip
    return out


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
                    f"H = {h:2d}  fast path median {c['median']:6.2f} ms  p95 {c['p95']:6.2f} (closed loop "
                    f"{c['closed_loop_median']:5.2f})   cvxpy median {x['median']:6.2f} ms  p95 {x['p95']:6.2f}   "
                    f"ratio {row['cvxpy_over_clarabel']:4.1f}",
                    file=sys.stderr,
                )
        out["planner"] = {"scenario": PLANNER_SCENARIO}
        for h in PLANNER_HORIZONS:
            row = time_planner(h, cycles)
            out["planner"][f"H{h}"] = row
            if not args.json:
                print(
                    f"planner H = {h:2d}  cycle median {row['median']:5.2f} ms (without a plan "
                    f"{row['median_without_plan']:5.2f}, closed loop {row['closed_loop_median']:5.2f})  re-planning cycle median "
                    f"{row.get('replan_cycle_median', math.nan):5.2f} max {row.get('replan_cycle_max', math.nan):5.2f}  "
                    f"plan median {row.get('plan_ms_median', math.nan):5.2f} max {row.get('plan_ms_max', math.nan):5.2f}",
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
