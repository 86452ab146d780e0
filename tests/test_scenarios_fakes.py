"""A stand-in for ``scenarios.runner`` (written by the lead) so the CLI and sweep tests
run without plants or controller (no tests in this file; it is named test_* only to
stay within the scenario layer's files): it "drives" a straight line and uses the real
metrics, results and (optionally) plots."""

from __future__ import annotations

import math
import time
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scenarios import metrics, results
from scenarios.spec import ScenarioSpec, spec_to_toml


@dataclass(frozen=True)
class RunOptions:
    plant: str
    seed: int
    out_dir: Path
    rerun: str
    use_cbf: bool
    use_gp: bool
    gp_path: Path | None
    progress: bool
    plots: bool = True
    gp_posterior: str | None = None


@dataclass(frozen=True)
class RunRecord:
    summary: dict[str, Any]
    out_dir: Path
    success: bool


def fake_trajectory(spec: ScenarioSpec, n: int = 60) -> dict[str, np.ndarray]:
    """A drive toward the goal (at most 30 m of it; around the first obstacle via a
    waypoint beside it) or along the reference line (through any obstacles)."""
    t = np.arange(n) * 0.02
    if spec.goal is not None:
        dx, dy = spec.goal.x - spec.start.x, spec.goal.y - spec.start.y
        frac = min(1.0, 30.0 / max(math.hypot(dx, dy), 1e-9))
        ex, ey = spec.start.x + frac * dx, spec.start.y + frac * dy
        pts = [(spec.start.x, spec.start.y), (ex, ey)]
        if spec.obstacles:
            o = spec.obstacles[0]
            norm = math.hypot(dx, dy)
            side = o.radius + o.buffer + 1.0
            pts.insert(1, (o.x - dy / norm * side, o.y + dx / norm * side))
        s = np.linspace(0.0, len(pts) - 1.0, n)
        x = np.interp(s, np.arange(len(pts)), [p[0] for p in pts])
        y = np.interp(s, np.arange(len(pts)), [p[1] for p in pts])
        rx, ry = np.full(n, spec.goal.x), np.full(n, spec.goal.y)
    else:
        r = spec.reference
        x, y = r.x0 + r.vx * t, r.y0 + r.vy * t
        rx, ry = x.copy(), y.copy()
    h = [(x - o.x) ** 2 + (y - o.y) ** 2 - (o.radius + o.buffer) ** 2 for o in spec.obstacles]
    tr = {
        "t": t,
        "x": x,
        "y": y,
        "yaw": np.full(n, math.radians(spec.start.yaw_deg)),
        "roll": 0.05 * np.sin(t * 3),
        "roll_rate": 0.15 * np.cos(t * 3),
        "speed": np.full(n, spec.vehicle.speed_mps),
        "steer": 0.1 * np.sin(t),
        "yaw_rate": 0.1 * np.sin(t),
        "cmd_steer": 0.1 * np.sin(t),
        "roll_target": 0.05 * np.sin(t * 3 + 0.1),
        "h_roll": np.ones(n),
        "h_roll_rate": np.ones(n),
        "slack_sum": np.zeros(n),
        "cycle_ms": np.full(n, 1.0 + spec.horizon),
        "two_wheel": np.ones(n, bool),
        "training_wheel": np.zeros(n, bool),
        "collided": np.zeros(n, bool),
        "rolled_over": np.zeros(n, bool),
        "ref_x": rx,
        "ref_y": ry,
    }
    for i, hi in enumerate(h):
        tr[f"h_obs_{i}"] = hi
    if h:
        tr["h_obs_min"] = np.min(np.vstack(h), axis=0)
    return tr


def make_runner(*, plots: bool = False, interrupt: bool = False) -> types.ModuleType:
    mod = types.ModuleType("scenarios.runner")
    mod.RunOptions = RunOptions  # type: ignore[attr-defined]
    mod.RunRecord = RunRecord  # type: ignore[attr-defined]
    mod.calls = []  # type: ignore[attr-defined]

    def run_scenario(spec: ScenarioSpec, options: RunOptions) -> RunRecord:
        mod.calls.append((spec, options))  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        tr = fake_trajectory(spec)
        summary = metrics.summarize(
            spec,
            tr,
            [],
            plant=options.plant,
            seed=options.seed,
            cbf=options.use_cbf,
            gp=options.use_gp,
            wall_s=time.perf_counter() - t0,
            interrupted=interrupt,
            error=None,
        )
        results.write_run(options.out_dir, summary, tr, [], spec_to_toml(spec))
        if plots:
            from scenarios.plots import plot_run

            plot_run(options.out_dir, spec, tr)
        if interrupt:
            raise KeyboardInterrupt
        return RunRecord(summary=summary, out_dir=options.out_dir, success=summary["success"])

    mod.run_scenario = run_scenario  # type: ignore[attr-defined]
    return mod


def fake_run_fn(spec: ScenarioSpec, options: dict[str, Any]) -> dict[str, Any]:
    """Top-level (picklable) run function for parallel sweep tests."""
    rec = make_runner().run_scenario(spec, RunOptions(**options))
    return rec.summary


def truncating_run_fn(spec: ScenarioSpec, options: dict[str, Any]) -> dict[str, Any]:
    """Like fake_run_fn, but odd seeds stop half-way (goal not reached): a sweep with
    failures. Top level (picklable)."""
    tr = fake_trajectory(spec)
    if options["seed"] % 2:
        tr = {k: v[: len(v) // 2] for k, v in tr.items()}
    summary = metrics.summarize(
        spec, tr, [], plant=options["plant"], seed=options["seed"], cbf=options["use_cbf"],
        gp=options["use_gp"], wall_s=0.01,
    )  # fmt: skip
    results.write_run(options["out_dir"], summary, tr, [], spec_to_toml(spec))
    return summary


CRASH_MARKER_ENV = "SKISTUNT_TEST_CRASH_DIR"


def crash_once_run_fn(spec: ScenarioSpec, options: dict[str, Any]) -> dict[str, Any]:
    """fake_run_fn, but the first attempt at seed 1 kills its worker process (a marker file
    in $SKISTUNT_TEST_CRASH_DIR remembers it across processes)."""
    import os

    marker = Path(os.environ[CRASH_MARKER_ENV]) / f"seed-{options['seed']}"
    if options["seed"] == 1 and not marker.exists():
        marker.write_text("crashed once\n")
        os._exit(3)
    return fake_run_fn(spec, options)
