"""Sweeps over MPC horizon, speed and seed, with a Table II-style summary.

``sweep`` runs every (horizon, speed, seed) combination of one scenario through
``scenarios.runner.run_scenario`` (one run directory each: ``H<h>-v<speed>-s<seed>``),
in parallel worker processes when ``jobs > 1`` (BLAS/OpenMP pinned to one thread per
worker: the control loop is latency-bound and threads oversubscribe the cores), then
writes into ``out_dir``:

* ``sweep.csv`` – one row per run (the key metrics, see ``CSV_COLUMNS``),
* ``sweep.json`` – the full summaries,
* ``sweep.md`` – with one seed: a Table II-style table per run, and for paper-a the
  paper's numbers beside ours; with several seeds: Monte-Carlo aggregates per
  (horizon, speed): success rate, collisions, rollovers, training-wheel time, clearance,
  slack use,
* ``compare-v<speed>.png`` (horizons overlaid, like the paper's Fig. 2) and
  ``compare-H<h>.png`` (speeds overlaid, like Fig. 3) for the first seed.

Table II's h_min fits h = d^2 - (R + R_eps)^2 [m^2] (DESIGN 2c), so the table's h_min is
that geometric value (``min_h_geometric``); the controller's own barrier minimum (which
may include an uncertainty margin) is the ``h_min ctrl`` column.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import importlib
import io
import multiprocessing
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scenarios import results
from scenarios.spec import ScenarioError, ScenarioSpec, speed_overrides, with_overrides

# Paper Table II (scenario A, i7-9700): H -> values.
PAPER_TABLE_II: dict[int, dict[str, float]] = {
    1: {"max_abs_roll_deg": 8.0, "max_abs_curvature": 0.23, "min_h": -0.27, "cycle_ms": 5.0},
    5: {"max_abs_roll_deg": 7.1, "max_abs_curvature": 0.21, "min_h": -0.17, "cycle_ms": 7.0},
    10: {"max_abs_roll_deg": 5.9, "max_abs_curvature": 0.17, "min_h": 0.0, "cycle_ms": 16.0},
    15: {"max_abs_roll_deg": 5.1, "max_abs_curvature": 0.15, "min_h": 0.92, "cycle_ms": 30.0},
}

CSV_COLUMNS: tuple[str, ...] = (
    "horizon",
    "speed_mps",
    "seed",
    "success",
    "reached_goal",
    "tracked_reference",
    "collided",
    "rolled_over",
    "max_abs_roll_deg",
    "max_abs_curvature",
    "min_h_geometric",
    "min_h",
    "min_clearance_m",
    "min_h_roll",
    "max_roll_rate_deg_s",
    "two_wheel_s",
    "training_wheel_s",
    "slack_cycles",
    "max_slack",
    "cycle_ms_median",
    "cycle_ms_p95",
    "sim_s",
    "wall_s",
    "error",
    "out_dir",
)

_THREAD_VARS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)

RunFn = Callable[[ScenarioSpec, dict[str, Any]], dict[str, Any]]


@dataclass(frozen=True)
class SweepResult:
    """Summaries of every run (sorted by horizon, speed, seed) and the written files."""

    rows: list[dict[str, Any]]
    csv_path: Path
    md_path: Path
    json_path: Path
    plots: list[Path] = field(default_factory=list)
    markdown: str = ""

    @property
    def all_succeeded(self) -> bool:
        return bool(self.rows) and all(r.get("success") for r in self.rows)


def _bad_input_types() -> tuple[type[BaseException], ...]:
    """Errors that mean bad input (abort the sweep) rather than a failed run."""
    types: list[type[BaseException]] = [ScenarioError, FileNotFoundError]
    with contextlib.suppress(Exception):
        from twin.interface import PlantConfigError

        types.append(PlantConfigError)
    with contextlib.suppress(Exception):
        from learning.io import LearningFileError  # type: ignore[import-not-found]

        types.append(LearningFileError)
    return tuple(types)


def run_with_runner(spec: ScenarioSpec, options: dict[str, Any]) -> dict[str, Any]:
    """Default run function: ``scenarios.runner.run_scenario`` -> its summary dict."""
    # Lazy (the runner imports the plants and the controller); via importlib so that a
    # module registered in sys.modules (tests) wins.
    runner = importlib.import_module("scenarios.runner")

    record = runner.run_scenario(spec, runner.RunOptions(**options))
    return dict(record.summary)


def _worker_init() -> None:
    for var in _THREAD_VARS:
        os.environ[var] = "1"
    with contextlib.suppress(Exception):
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)


def _run_job(run_fn: RunFn, spec: ScenarioSpec, options: dict[str, Any]) -> dict[str, Any]:
    """Run one combination; a failed run becomes a row with ``error`` set."""
    t0 = time.perf_counter()
    try:
        summary = dict(run_fn(spec, options))
    except _bad_input_types():
        raise
    except Exception as exc:  # a crashed run is a result of the sweep, not its end
        summary = {
            "scenario": spec.name,
            "plant": options.get("plant"),
            "seed": options.get("seed"),
            "horizon": spec.horizon,
            "speed_mps": spec.vehicle.speed_mps,
            "success": False,
            "error": f"{type(exc).__name__}: {exc}".splitlines()[0],
            "wall_s": time.perf_counter() - t0,
        }
    summary.setdefault("out_dir", str(options.get("out_dir", "")))
    return summary


@contextlib.contextmanager
def _single_thread_env() -> Iterator[None]:
    # Spawned workers inherit the environment at start, before they import numpy.
    saved = {v: os.environ.get(v) for v in _THREAD_VARS}
    try:
        for v in _THREAD_VARS:
            os.environ[v] = "1"
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def run_dir_name(horizon: int, speed: float, seed: int) -> str:
    return f"H{horizon}-v{speed:g}-s{seed}"


def sweep(
    spec: ScenarioSpec,
    horizons: Sequence[int] | None = None,
    speeds: Sequence[float] | None = None,
    seeds: Sequence[int] = (0,),
    plant: str | None = None,
    out_dir: str | Path = "runs/sweep",
    jobs: int = 1,
    *,
    use_cbf: bool = True,
    use_gp: bool = True,
    gp_path: Path | None = None,
    rerun: str = "off",
    compare_paper: bool | None = None,
    progress: bool = False,
    plots: bool = True,
    run_fn: RunFn | None = None,
) -> SweepResult:
    """Run every (horizon, speed, seed) combination and write the sweep tables.

    ``horizons``/``speeds`` default to the scenario's own; ``plant`` to ``spec.plant``.
    ``compare_paper`` (default: scenario paper-a) adds the paper's Table II values.
    ``run_fn(spec, options) -> summary`` replaces the runner (tests; must be a top-level
    function when ``jobs > 1``); ``options`` are the ``RunOptions`` keyword arguments.
    Bad input (ScenarioError, PlantConfigError, ...) aborts the sweep; any other run
    failure becomes a row with ``error`` and ``success = false``.
    """
    horizons = list(horizons) if horizons else [spec.horizon]
    speeds = list(speeds) if speeds else [spec.vehicle.speed_mps]
    seeds = list(seeds) if seeds else [0]
    plant = plant or spec.plant
    if jobs < 1:
        raise ScenarioError(f"--jobs must be >= 1, got {jobs}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run_fn = run_fn or run_with_runner
    if compare_paper is None:
        compare_paper = spec.name == "paper-a"

    jobs_list: list[tuple[ScenarioSpec, dict[str, Any]]] = []
    for h in horizons:
        for v in speeds:
            # Validate every combination before starting any run (fail fast, exit 2).
            spec_hv = with_overrides(
                spec,
                [f"controller.horizon={int(h)}", *speed_overrides(spec, v), f"plant={plant}"],
            )
            for s in seeds:
                options = {
                    "plant": plant,
                    "seed": int(s),
                    "out_dir": out / run_dir_name(int(h), float(v), int(s)),
                    "rerun": rerun,
                    "use_cbf": use_cbf,
                    "use_gp": use_gp,
                    "gp_path": gp_path,
                    "progress": False,
                }
                jobs_list.append((spec_hv, options))

    rows: list[dict[str, Any]] = []
    total = len(jobs_list)

    def report(row: dict[str, Any]) -> None:
        rows.append(row)
        if progress:
            status = "ok" if row.get("success") else ("ERROR" if row.get("error") else "failed")
            print(
                f"[{len(rows)}/{total}] H={row.get('horizon')} v={row.get('speed_mps')} "
                f"seed={row.get('seed')}: {status}",
                file=sys.stderr,
                flush=True,
            )

    try:
        if jobs == 1 or total == 1:
            for sp, opt in jobs_list:
                report(_run_job(run_fn, sp, opt))
        else:
            ctx = multiprocessing.get_context("spawn")
            with _single_thread_env():
                pool = cf.ProcessPoolExecutor(
                    max_workers=min(jobs, total), mp_context=ctx, initializer=_worker_init
                )
                try:
                    futures = [pool.submit(_run_job, run_fn, sp, opt) for sp, opt in jobs_list]
                    for fut in cf.as_completed(futures):
                        report(fut.result())
                finally:
                    pool.shutdown(wait=True, cancel_futures=True)
    finally:
        # Also on Ctrl-C or abort: keep the table of what finished.
        result = _write_tables(spec, rows, out, plant, use_cbf, use_gp, compare_paper, seeds)
    if plots:
        result = _with_plots(result, spec, horizons, speeds, seeds, out)
    return result


def _sort_key(r: dict[str, Any]) -> tuple[float, float, float]:
    return (
        float(r.get("horizon") or 0),
        float(r.get("speed_mps") or 0),
        float(r.get("seed") or 0),
    )


def _write_tables(
    spec: ScenarioSpec,
    rows: list[dict[str, Any]],
    out: Path,
    plant: str,
    use_cbf: bool,
    use_gp: bool,
    compare_paper: bool,
    seeds: Sequence[int],
) -> SweepResult:
    rows = sorted(rows, key=_sort_key)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in rows:
        w.writerow(["" if r.get(k) is None else _csv_value(r.get(k)) for k in CSV_COLUMNS])
    csv_path = results.atomic_write_text(out / "sweep.csv", buf.getvalue())
    json_path = results.atomic_write_text(out / "sweep.json", results.dumps_json(rows))
    md = sweep_markdown(
        spec,
        rows,
        plant=plant,
        cbf=use_cbf,
        gp=use_gp,
        compare_paper=compare_paper,
        monte_carlo=len(seeds) > 1,
    )
    md_path = results.atomic_write_text(out / "sweep.md", md)
    return SweepResult(
        rows=rows, csv_path=csv_path, md_path=md_path, json_path=json_path, markdown=md
    )


def _csv_value(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.6g}"
    return v


def _fmt(v: Any, spec: str = ".2f") -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return format(v, spec)
    return str(v)


def _table(header: list[str], body: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return lines


def sweep_markdown(
    spec: ScenarioSpec,
    rows: list[dict[str, Any]],
    *,
    plant: str,
    cbf: bool,
    gp: bool,
    compare_paper: bool,
    monte_carlo: bool,
) -> str:
    """The sweep table as Markdown (see the module docstring)."""
    gains = sorted({str(r.get("cbf_gains")) for r in rows if r.get("cbf_gains")})
    lines = [
        f"# Sweep: {spec.name}",
        "",
        f"plant {plant}, CBF {'on' if cbf else 'off'}, GP {'on' if gp else 'off'}, "
        f"CBF gains {', '.join(gains) or '—'}, {len(rows)} runs.",
        "",
    ]
    if not monte_carlo:
        header = [
            "H",
            "v [m/s]",
            "\\|roll\\|max [deg]",
            "\\|curv\\|max [1/m]",
            "h_min [m²]",
            "h_min ctrl",
            "min clearance [m]",
            "cycle median [ms]",
            "success",
            "slack cycles",
        ]
        if compare_paper:
            header += [
                "paper \\|roll\\|max",
                "paper \\|curv\\|max",
                "paper h_min",
                "paper cycle [ms]",
            ]
        body = []
        for r in rows:
            row = [
                _fmt(r.get("horizon"), "d"),
                _fmt(r.get("speed_mps"), "g"),
                _fmt(r.get("max_abs_roll_deg"), ".1f"),
                _fmt(r.get("max_abs_curvature"), ".3f"),
                _fmt(r.get("min_h_geometric"), ".2f"),
                _fmt(r.get("min_h"), ".2f"),
                _fmt(r.get("min_clearance_m"), ".2f"),
                _fmt(r.get("cycle_ms_median"), ".1f"),
                "ERROR" if r.get("error") else _fmt(bool(r.get("success"))),
                _fmt(r.get("slack_cycles"), "d"),
            ]
            if compare_paper:
                p = PAPER_TABLE_II.get(int(r.get("horizon") or 0))
                row += (
                    [
                        _fmt(p["max_abs_roll_deg"], ".1f"),
                        _fmt(p["max_abs_curvature"], ".2f"),
                        _fmt(p["min_h"], ".2f"),
                        _fmt(p["cycle_ms"], ".0f"),
                    ]
                    if p
                    else ["—"] * 4
                )
            body.append(row)
        lines += _table(header, body)
        lines += [
            "",
            "h_min = min over the run of d² − (R + R_eps)² (the form Table II's values fit);"
            " h_min ctrl = the controller's barrier (with its margin).",
        ]
        if compare_paper:
            lines.append(
                "Paper: Table II of Han & Yi (AIM 2022), scenario A, cycle times on an i7-9700."
            )
    else:
        header = [
            "H",
            "v [m/s]",
            "runs",
            "success rate",
            "collisions",
            "rollovers",
            "errors",
            "training wheel [s] mean",
            "min clearance [m] worst",
            "min clearance [m] mean",
            "\\|roll\\|max [deg] worst",
            "runs with slack",
            "slack cycles mean",
        ]
        groups: dict[tuple[Any, Any], list[dict[str, Any]]] = {}
        for r in rows:
            groups.setdefault((r.get("horizon"), r.get("speed_mps")), []).append(r)
        body = []
        for (h, v), rs in groups.items():
            clear = [r["min_clearance_m"] for r in rs if r.get("min_clearance_m") is not None]
            rolls = [r["max_abs_roll_deg"] for r in rs if r.get("max_abs_roll_deg") is not None]
            tws = [r.get("training_wheel_s") or 0.0 for r in rs]
            slack = [r.get("slack_cycles") or 0 for r in rs]
            body.append(
                [
                    _fmt(h, "d"),
                    _fmt(v, "g"),
                    str(len(rs)),
                    f"{sum(bool(r.get('success')) for r in rs) / len(rs):.0%}",
                    str(sum(bool(r.get("collided")) for r in rs)),
                    str(sum(bool(r.get("rolled_over")) for r in rs)),
                    str(sum(bool(r.get("error")) for r in rs)),
                    _fmt(statistics.fmean(tws), ".2f"),
                    _fmt(min(clear) if clear else None, ".2f"),
                    _fmt(statistics.fmean(clear) if clear else None, ".2f"),
                    _fmt(max(rolls) if rolls else None, ".1f"),
                    str(sum(s > 0 for s in slack)),
                    _fmt(statistics.fmean(slack), ".1f"),
                ]
            )
        lines += _table(header, body)
    errors = [r for r in rows if r.get("error")]
    if errors:
        lines += ["", "Errors:"]
        lines += [
            f"- H={r.get('horizon')} v={r.get('speed_mps')} seed={r.get('seed')}: {r['error']}"
            for r in errors
        ]
    return "\n".join(lines) + "\n"


def _with_plots(
    result: SweepResult,
    spec: ScenarioSpec,
    horizons: Sequence[int],
    speeds: Sequence[float],
    seeds: Sequence[int],
    out: Path,
) -> SweepResult:
    from scenarios.plots import plot_comparison

    seed = seeds[0]

    def load(h: int, v: float) -> dict[str, Any] | None:
        path = out / run_dir_name(int(h), float(v), int(seed)) / results.TRAJECTORY_NPZ
        try:
            return results.read_trajectory(path)
        except (OSError, ValueError):
            return None

    paths: list[Path] = []
    if len(horizons) > 1:
        for v in speeds:
            runs = {f"H = {h}": tr for h in horizons if (tr := load(h, v)) is not None}
            if runs:
                spec_v = with_overrides(spec, speed_overrides(spec, v))
                paths.append(
                    plot_comparison(
                        out / f"compare-v{v:g}.png",
                        runs,
                        spec_v,
                        f"{spec.name}: horizons at {v:g} m/s",
                    )
                )
    if len(speeds) > 1:
        for h in horizons:
            runs = {f"v = {v:g} m/s": tr for v in speeds if (tr := load(h, v)) is not None}
            if runs:
                paths.append(
                    plot_comparison(
                        out / f"compare-H{h}.png", runs, spec, f"{spec.name}: speeds at H = {h}"
                    )
                )
    return SweepResult(
        rows=result.rows,
        csv_path=result.csv_path,
        md_path=result.md_path,
        json_path=result.json_path,
        plots=paths,
        markdown=result.markdown,
    )
