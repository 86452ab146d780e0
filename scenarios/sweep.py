"""Sweeps: scenes x grid points x seeds, run anywhere, tabulated in one place.

A sweep is a list of cases (:func:`build_cases`): every scene (one scenario, or every
``*.toml`` of a folder, sorted), every point of the grid (the cross product of the axes:
``--horizons`` is the axis ``controller.horizon``, ``--speeds`` the axis
``vehicle.speed_mps``, which scales a line reference with the speed, and ``--grid KEY=V1,V2``
any key ``--set`` takes) and every seed. Each case has its own run folder, ``H<h>-v<v>[-<key>=
<value> ...]-s<seed>``, under ``<scene>/`` for a folder sweep.

The runs go to workers (:mod:`scenarios.workers`): this process with one job, a local
process pool with ``jobs > 1``, or a Dask cluster (:mod:`scenarios.cluster`). Workers hand
each run's files back; this process (the driver) writes them, ``summary.json`` last, and
then writes into the sweep folder:

* ``sweep.csv`` – one row per case: scene, case, the grid values, the run's results
  (``CSV_COLUMNS``). Only what the runs compute is in it, no timing or host, so two
  sweeps of the same cases give the same file wherever and in however many sittings
  they ran (a process pool, a cluster, a resumed sweep).
* ``sweep.json`` – every summary, timings and hosts included (``wall_s`` is the control
  loop, ``worker_s`` the whole case in its worker, first-case start-up included).
* ``sweep.md`` – one scene and one seed: a Table II-style table per run (paper-a: the
  paper's numbers beside ours); otherwise one row per scene and grid point (and for a
  folder one for all scenes): success count, collisions, rollovers, errors, the arrival
  ratio (arrival time / straight-line time at the cruise speed) median and 90th percentile
  over the successful runs, training-wheel time, clearance, slack; then every failure with
  its reason (``failure_reason`` of summary.json).
* ``compare-v<speed>.png`` / ``compare-H<h>.png`` – one scene's horizons or speeds
  overlaid (first seed), like the paper's Figs. 2 and 3.
* ``sweep.rrd`` – with ``--rerun save``: every run in one Rerun recording
  (``scenarios.recording.write_sweep_recording``).

``--resume`` keeps every case whose folder holds a complete record of the same case
(``summary.json`` is written last; it must carry this case's ``case_id``, the hash of the
resolved scenario, seed, settings and project version, and not be a record of an
interrupted run) and runs the rest; the table is then the one of a sweep that ran through.

Table II's h_min fits h = d^2 - (R + R_eps)^2 [m^2] (DESIGN 2c), so the table's h_min is
that geometric value (``min_h_geometric``); the controller's own barrier minimum (which
may include an uncertainty margin) is the ``h_min ctrl`` column.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import dataclasses
import io
import itertools
import json
import multiprocessing
import os
import re
import statistics
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scenarios import results
from scenarios.spec import ScenarioError, ScenarioSpec, speed_overrides, with_overrides
from scenarios.workers import (
    THREAD_VARS,
    Case,
    CaseResult,
    RunFn,
    RunSettings,
    bad_input_types,
    lost_result,
    pin_threads,
    project_version,
    run_case,
    store_result,
)

# Paper Table II (scenario A, i7-9700): H -> values.
PAPER_TABLE_II: dict[int, dict[str, float]] = {
    1: {"max_abs_roll_deg": 8.0, "max_abs_curvature": 0.23, "min_h": -0.27, "cycle_ms": 5.0},
    5: {"max_abs_roll_deg": 7.1, "max_abs_curvature": 0.21, "min_h": -0.17, "cycle_ms": 7.0},
    10: {"max_abs_roll_deg": 5.9, "max_abs_curvature": 0.17, "min_h": 0.0, "cycle_ms": 16.0},
    15: {"max_abs_roll_deg": 5.1, "max_abs_curvature": 0.15, "min_h": 0.92, "cycle_ms": 30.0},
}

HORIZON_KEY = "controller.horizon"
SPEED_KEY = "vehicle.speed_mps"

# sweep.csv after scene, case and the grid columns: results only (module docstring)
CSV_COLUMNS: tuple[str, ...] = (
    "horizon",
    "speed_mps",
    "seed",
    "success",
    "failure_reason",
    "reached_goal",
    "tracked_reference",
    "collided",
    "rolled_over",
    "arrival_s",
    "straight_line_s",
    "arrival_ratio",
    "max_abs_roll_deg",
    "max_abs_curvature",
    "min_h_geometric",
    "min_h",
    "min_clearance_m",
    "min_h_roll",
    "max_roll_rate_deg_s",
    "max_roll_rate_balance_deg_s",
    "roll_tracking_rms_deg",
    "two_wheel_s",
    "training_wheel_s",
    "slack_cycles",
    "max_slack",
    "sim_s",
    "error",
)


# --------------------------------------------------------------------------- the grid


@dataclass(frozen=True)
class GridAxis:
    """One axis of the grid: a ``--set`` key and its values (TOML literals as text).
    ``vehicle.speed_mps`` also scales a line reference (``spec.speed_overrides``)."""

    key: str
    values: tuple[str, ...]

    def overrides(self, spec: ScenarioSpec, value: str) -> list[str]:
        if self.key == SPEED_KEY:
            try:
                speed = float(value)
            except ValueError:
                raise ScenarioError(f"--grid {SPEED_KEY}: {value!r} is not a number") from None
            return speed_overrides(spec, speed)
        return [f"{self.key}={value}"]

    def label(self, value: str) -> str:
        """This value's part of a run folder name (characters safe in any file system)."""
        return re.sub(r"[^A-Za-z0-9_.=+-]", "_", f"{self.key}={value}".replace('"', ""))


def split_values(text: str) -> list[str]:
    """``"1, [2, 3], 'a,b'"`` -> ``["1", "[2, 3]", "'a,b'"]``: commas inside brackets,
    braces or quotes do not split."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_grid(text: str) -> GridAxis:
    """``KEY=V1,V2,...`` -> GridAxis (ScenarioError for a malformed one)."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    values = split_values(rest) if sep else []
    if not key or not values or any(not v for v in values):
        raise ScenarioError(f"--grid {text!r}: expected KEY=V1,V2,..., e.g. controller.kp=20,35")
    if len(set(values)) != len(values):
        raise ScenarioError(f"--grid {text!r}: a value is given twice")
    return GridAxis(key, tuple(values))


def grid_axes(
    horizons: Sequence[int] | None, speeds: Sequence[float] | None, grid: Sequence[GridAxis]
) -> list[GridAxis]:
    """The axes in run-folder order: horizon, speed, then ``--grid`` as given. ``--horizons``
    and ``--speeds`` are these axes too; a key given twice is an error."""
    axes = list(grid)
    if speeds:
        axes.insert(0, GridAxis(SPEED_KEY, tuple(repr(float(v)) for v in speeds)))
    if horizons:
        axes.insert(0, GridAxis(HORIZON_KEY, tuple(str(int(h)) for h in horizons)))
    keys = [a.key for a in axes]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise ScenarioError(f"--grid {twice[0]}: given twice (--horizons/--speeds count)")
    order = {HORIZON_KEY: 0, SPEED_KEY: 1}
    return sorted(axes, key=lambda a: order.get(a.key, 2))  # stable: --grid order kept


def run_dir_name(horizon: int, speed: float, seed: int, labels: Sequence[str] = ()) -> str:
    """``H<h>-v<speed>[-<label>...]-s<seed>``."""
    extra = "".join(f"-{x}" for x in labels)
    return f"H{horizon}-v{speed:g}{extra}-s{seed}"


def build_cases(
    scenes: Sequence[tuple[str, ScenarioSpec]],
    axes: Sequence[GridAxis],
    seeds: Sequence[int],
    *,
    folder: bool,
    plant: str | None = None,
) -> list[Case]:
    """Every (scene, grid point, seed), validated before any run starts (bad input: one
    ScenarioError naming the scene and key). ``scenes``: (label, spec); ``folder``: the
    run folders go under ``<label>/``; ``plant`` overrides every scene's."""
    bad = [s for s in seeds if int(s) < 0]
    if bad:
        raise ScenarioError(f"--seed: seeds must be >= 0, got {bad[0]}")
    cases: list[Case] = []
    for label, spec in scenes:
        for point in itertools.product(*(a.values for a in axes)):
            overrides = [o for a, v in zip(axes, point, strict=True) for o in a.overrides(spec, v)]
            if plant:
                overrides.append(f"plant={plant}")
            sp = with_overrides(spec, overrides) if overrides else spec
            others = [
                (a, v)
                for a, v in zip(axes, point, strict=True)
                if a.key not in (HORIZON_KEY, SPEED_KEY)
            ]
            labels = [a.label(v) for a, v in others]
            for s in seeds:
                name = run_dir_name(sp.horizon, sp.vehicle.speed_mps, int(s), labels)
                cases.append(
                    Case(
                        key=f"{label}/{name}" if folder else name,
                        scene=label,
                        spec=sp,
                        seed=int(s),
                        grid=tuple((a.key, v) for a, v in others),
                        index=len(cases),
                    )
                )
    keys = [c.key for c in cases]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise ScenarioError(f"two cases would share the run folder {dup}: change the grid values")
    return cases


# --------------------------------------------------------------------------- running


@dataclass(frozen=True)
class SweepResult:
    """The rows (summaries in case order), the written files and this sitting's figures:
    runs run (``n_run``) and kept by ``--resume`` (``n_kept``), wall time [s]."""

    rows: list[dict[str, Any]]
    csv_path: Path
    md_path: Path
    json_path: Path
    plots: list[Path] = field(default_factory=list)
    markdown: str = ""
    n_cases: int = 0
    n_run: int = 0
    n_kept: int = 0
    elapsed_s: float = 0.0
    recording: Path | None = None

    @property
    def all_succeeded(self) -> bool:
        return (
            bool(self.rows)
            and len(self.rows) == self.n_cases
            and all(r.get("success") for r in self.rows)
        )

    def throughput_line(self) -> str:
        """Runs per minute and the start-up per run of this sitting, in one line."""
        new = [r for r in self.rows if r.get("_new")]
        over = [
            r["worker_s"] - r["wall_s"]
            for r in new
            if isinstance(r.get("worker_s"), float) and isinstance(r.get("wall_s"), float)
        ]
        rate = 60.0 * self.n_run / self.elapsed_s if self.elapsed_s > 0 else 0.0
        text = f"{self.n_run} runs in {self.elapsed_s:.1f} s ({rate:.1f} runs/min)"
        if self.n_kept:
            text += f", {self.n_kept} kept from before (--resume)"
        if over:
            text += (
                f"; start-up per run (worker time outside the control loop) median "
                f"{statistics.median(over):.2f} s, mean {statistics.fmean(over):.2f} s"
            )
        return text


def _normal(summary: dict[str, Any]) -> dict[str, Any]:
    """A summary as it reads back from summary.json (NaN/inf as None, tuples as lists), so
    that a row kept by --resume and a row just run tabulate alike."""
    return json.loads(results.dumps_json(summary))


def complete_record(folder: Path, case_id: str) -> dict[str, Any] | None:
    """The summary in ``folder`` if it is a complete record of the case ``case_id``."""
    try:
        summary = results.read_summary(folder / results.SUMMARY)
    except (OSError, ValueError):
        return None
    if summary.get("case_id") != case_id or summary.get("interrupted"):
        return None
    return summary


@contextlib.contextmanager
def single_thread_env() -> Iterator[None]:
    """One BLAS thread in child processes: they inherit the environment at start, before
    they import numpy."""
    saved = {v: os.environ.get(v) for v in THREAD_VARS}
    try:
        for v in THREAD_VARS:
            os.environ[v] = "1"
        yield
    finally:
        for v, old in saved.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def pool_results(
    cases: Sequence[Case], settings: RunSettings, jobs: int, run_fn: RunFn | None
) -> Iterator[CaseResult]:
    """Run the cases here (one job) or in a local pool of ``jobs`` spawned processes that
    each start once (``scenarios.workers.warm_up`` at their first case) and run many."""
    if jobs == 1 or len(cases) <= 1:  # none left (a resumed sweep that is done): no pool
        for case in cases:
            yield run_case(case, settings, run_fn)
        return
    ctx = multiprocessing.get_context("spawn")
    with single_thread_env():
        pool = cf.ProcessPoolExecutor(
            max_workers=min(jobs, len(cases)), mp_context=ctx, initializer=pin_threads
        )
    try:
        futures = {pool.submit(run_case, c, settings, run_fn): c for c in cases}
        for fut in cf.as_completed(futures):
            try:
                yield fut.result()
            except bad_input_types():
                raise
            except Exception as exc:  # the process died (BrokenProcessPool, ...)
                yield lost_result(futures[fut], settings, "worker lost", exc)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def run_sweep(
    cases: Sequence[Case],
    out_dir: str | Path,
    settings: RunSettings | None = None,
    *,
    jobs: int = 1,
    cluster: str | None = None,
    resume: bool = False,
    progress: bool = False,
    overlay_plots: bool = True,
    rerun: str = "off",
    title: str = "",
    compare_paper: bool = False,
    run_fn: RunFn | None = None,
) -> SweepResult:
    """Run the cases (module docstring) and write the tables; returns them.

    ``cluster``: None for the local pool, ``"local"`` or ``"tcp://HOST:PORT"`` for Dask.
    ``run_fn(spec, options) -> summary`` replaces the runner (tests; top level, so that it
    pickles). Bad input aborts the sweep (raised); a run that fails or crashes is a row.
    The tables are written also when the sweep is cut short (Ctrl-C)."""
    if jobs < 1:
        raise ScenarioError(f"--jobs must be >= 1, got {jobs}")
    settings = settings or RunSettings()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    version = project_version()
    ids = {c.key: c.case_id(settings, version) for c in cases}
    rows: dict[str, dict[str, Any]] = {}
    if resume:
        for c in cases:
            kept = complete_record(out / c.key, ids[c.key])
            if kept is not None:
                rows[c.key] = kept
    n_kept = len(rows)
    todo = [c for c in cases if c.key not in rows]
    t0 = time.perf_counter()
    bar = _progress_bar(len(cases), n_kept, progress)
    try:
        if cluster is None:
            stream = pool_results(todo, settings, jobs, run_fn)
        else:
            from scenarios.cluster import dask_results

            stream = dask_results(todo, settings, cluster, jobs=jobs, run_fn=run_fn)
        for res in stream:
            if res.complete:
                row = store_result(out, res, ids[res.key])  # as --resume will read it
            else:
                row = {**res.summary, "host": res.host, "case": res.key, "worker_s": res.worker_s}
            rows[res.key] = {**_normal(row), "_new": True}
            if bar is not None:
                bar.update(1)
                failed = sum(not r.get("success") for r in rows.values())
                bar.set_postfix_str(f"{failed} failed" if failed else "", refresh=False)
    finally:
        if bar is not None:
            bar.close()
        # also on Ctrl-C or abort: the table of what finished
        ordered = [rows[c.key] for c in cases if c.key in rows]
        md, paths = _write_tables(cases, ordered, out, settings, title, compare_paper)
    result = SweepResult(
        rows=ordered,
        csv_path=paths[0],
        md_path=paths[2],
        json_path=paths[1],
        markdown=md,
        n_cases=len(cases),
        n_run=len(ordered) - n_kept,
        n_kept=n_kept,
        elapsed_s=time.perf_counter() - t0,
    )
    plots = _overlay_plots(cases, out) if overlay_plots else []
    recording = _sweep_recording(cases, out, rerun)
    return dataclasses.replace(result, plots=plots, recording=recording)


def _progress_bar(total: int, done: int, on: bool) -> Any:
    """A tqdm bar on stderr (rate and time left), or None."""
    if not on or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="run", file=sys.stderr, dynamic_ncols=True,
                smoothing=0.1, desc="sweep")  # fmt: skip


def _sweep_recording(cases: Sequence[Case], out: Path, rerun: str) -> Path | None:
    """``sweep.rrd`` of every run with a record (``--rerun save|spawn``), or None."""
    from scenarios import recording

    mode, note = recording.resolve_mode(rerun)
    if note:
        print(f"rerun: {note}", file=sys.stderr)
    if mode == "off":
        return None
    runs = [(c.key, c.spec, out / c.key) for c in cases]
    path = recording.write_sweep_recording(out / recording.SWEEP_RECORDING, runs)
    if path is not None and mode == "spawn":
        recording.open_viewer(path)
    return path


# --------------------------------------------------------------------------- the one-scene API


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
    grid: Sequence[GridAxis] = (),
    resume: bool = False,
    cluster: str | None = None,
) -> SweepResult:
    """One scenario over horizons, speeds, ``grid`` and seeds (see :func:`run_sweep`).
    ``plots`` False: neither the runs' plots nor the overlays."""
    axes = grid_axes(horizons, speeds, grid)
    cases = build_cases([(spec.name, spec)], axes, list(seeds) or [0], folder=False, plant=plant)
    settings = RunSettings(
        plant=plant, use_cbf=use_cbf, use_gp=use_gp, gp_path=gp_path, plots=plots
    )
    return run_sweep(
        cases,
        out_dir,
        settings,
        jobs=jobs,
        cluster=cluster,
        resume=resume,
        progress=progress,
        overlay_plots=plots,
        rerun=rerun,
        title=spec.name,
        compare_paper=spec.name == "paper-a" if compare_paper is None else compare_paper,
        run_fn=run_fn,
    )


# --------------------------------------------------------------------------- tables


def _write_tables(
    cases: Sequence[Case],
    rows: list[dict[str, Any]],
    out: Path,
    settings: RunSettings,
    title: str,
    compare_paper: bool,
) -> tuple[str, tuple[Path, Path, Path]]:
    grid_keys = list(dict.fromkeys(k for c in cases for k, _ in c.grid))
    by_key = {c.key: c for c in cases}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scene", "case", *grid_keys, *CSV_COLUMNS])
    for r in rows:
        case = by_key[r["case"]]
        grid = dict(case.grid)
        w.writerow(
            [case.scene, case.key, *(grid.get(k, "") for k in grid_keys)]
            + ["" if r.get(k) is None else _csv_value(r.get(k)) for k in CSV_COLUMNS]
        )
    csv_path = results.atomic_write_text(out / "sweep.csv", buf.getvalue())
    public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    json_path = results.atomic_write_text(out / "sweep.json", results.dumps_json(public))
    md = sweep_markdown(cases, rows, settings, title=title, compare_paper=compare_paper)
    md_path = results.atomic_write_text(out / "sweep.md", md)
    return md, (csv_path, json_path, md_path)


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


def arrival_stats(rows: Sequence[dict[str, Any]]) -> tuple[float | None, float | None]:
    """(median, 90th percentile) of ``arrival_ratio`` over the successful runs (numpy's
    linear interpolation between order statistics); None where there is none."""
    vals = [
        r["arrival_ratio"]
        for r in rows
        if r.get("success") and isinstance(r.get("arrival_ratio"), int | float)
    ]
    if not vals:
        return None, None
    return float(np.median(vals)), float(np.percentile(vals, 90))


def sweep_markdown(
    cases: Sequence[Case],
    rows: list[dict[str, Any]],
    settings: RunSettings,
    *,
    title: str,
    compare_paper: bool,
) -> str:
    """The sweep table as Markdown (see the module docstring)."""
    scenes = list(dict.fromkeys(c.scene for c in cases))
    seeds = {c.seed for c in cases}
    gains = sorted({str(r.get("cbf_gains")) for r in rows if r.get("cbf_gains")})
    plants = sorted({str(r.get("plant")) for r in rows if r.get("plant")})
    lines = [
        f"# Sweep: {title or ', '.join(scenes[:3])}",
        "",
        f"{len(scenes)} scene{'s' if len(scenes) != 1 else ''}, plant "
        f"{', '.join(plants) or settings.plant or '—'}, CBF {'on' if settings.use_cbf else 'off'}, "
        f"GP {'on' if settings.use_gp else 'off'}, CBF gains {', '.join(gains) or '—'}, "
        f"{len(rows)} of {len(cases)} runs.",
        "",
    ]
    if len(scenes) == 1 and len(seeds) == 1:
        lines += _table_ii(rows, compare_paper)
    else:
        lines += _groups_table(cases, rows, folder=len(scenes) > 1)
    failed = [r for r in rows if not r.get("success")]
    if failed:
        lines += ["", f"Failures ({len(failed)}):"]
        for r in failed:
            reason = r.get("failure_reason") or ("error" if r.get("error") else "failed")
            detail = f" ({r['error']})" if r.get("error") else ""
            lines.append(f"- {r.get('case')}: {reason}{detail}")
    missing = len(cases) - len(rows)
    if missing:
        lines += ["", f"{missing} case{'s' if missing != 1 else ''} not run (cut short)."]
    return "\n".join(lines) + "\n"


def _table_ii(rows: list[dict[str, Any]], compare_paper: bool) -> list[str]:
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
        header += ["paper \\|roll\\|max", "paper \\|curv\\|max", "paper h_min", "paper cycle [ms]"]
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
    lines = _table(header, body)
    lines += [
        "",
        "h_min = min over the run of d² − (R + R_eps)² (the form Table II's values fit);"
        " h_min ctrl = the controller's barrier (with its margin).",
    ]
    if compare_paper:
        lines.append(
            "Paper: Table II of Han & Yi (AIM 2022), scenario A, cycle times on an i7-9700."
        )
    return lines


def _groups_table(cases: Sequence[Case], rows: list[dict[str, Any]], *, folder: bool) -> list[str]:
    """One row per (scene, grid point) over its seeds; for a folder also one for all."""
    grid_keys = list(dict.fromkeys(k for c in cases for k, _ in c.grid))
    by_key = {c.key: c for c in cases}
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        c = by_key[r["case"]]
        g = dict(c.grid)
        label = (
            c.scene,
            c.spec.horizon,
            c.spec.vehicle.speed_mps,
            *(g.get(k, "") for k in grid_keys),
        )
        groups.setdefault(label, []).append(r)
    header = (["scene"] if folder else []) + ["H", "v [m/s]", *grid_keys] + [
        "runs", "success", "collisions", "rollovers", "errors", "arrival ratio median",
        "arrival ratio p90", "training wheel [s] mean", "min clearance [m] worst",
        "min clearance [m] mean", "\\|roll\\|max [deg] worst", "roll tracking rms [deg] mean",
        "runs past the roll-rate bound in balance", "runs with slack", "slack cycles mean",
    ]  # fmt: skip
    body = []
    for (scene, h, v, *gv), rs in groups.items():
        body.append(([scene] if folder else []) + [_fmt(h, "d"), _fmt(v, "g"), *gv] + _stats(rs))
    if folder and rows:
        body.append(["**all**", "", "", *([""] * len(grid_keys)), *_stats(rows)])
    lines = _table(header, body)
    lines += [
        "",
        "arrival ratio = arrival time / straight-line time at the cruise speed, over the "
        "successful runs (p90: 90th percentile).",
    ]
    return lines


def _stats(rs: list[dict[str, Any]]) -> list[str]:
    clear = [r["min_clearance_m"] for r in rs if r.get("min_clearance_m") is not None]
    rolls = [r["max_abs_roll_deg"] for r in rs if r.get("max_abs_roll_deg") is not None]
    tws = [r.get("training_wheel_s") or 0.0 for r in rs]
    slack = [r.get("slack_cycles") or 0 for r in rs]
    track = [r["roll_tracking_rms_deg"] for r in rs if r.get("roll_tracking_rms_deg") is not None]
    # the barrier's domain: a ramp's or a sharp turn's launch is the initiation's, not a pass
    past_rate = sum(
        r.get("max_roll_rate_balance_deg_s") is not None
        and r.get("roll_rate_max_deg_s") is not None
        and r["max_roll_rate_balance_deg_s"] > r["roll_rate_max_deg_s"]
        for r in rs
    )
    med, p90 = arrival_stats(rs)
    return [
        str(len(rs)),
        f"{sum(bool(r.get('success')) for r in rs)}/{len(rs)}",
        str(sum(bool(r.get("collided")) for r in rs)),
        str(sum(bool(r.get("rolled_over")) for r in rs)),
        str(sum(bool(r.get("error")) for r in rs)),
        _fmt(med, ".2f"),
        _fmt(p90, ".2f"),
        _fmt(statistics.fmean(tws), ".2f"),
        _fmt(min(clear) if clear else None, ".2f"),
        _fmt(statistics.fmean(clear) if clear else None, ".2f"),
        _fmt(max(rolls) if rolls else None, ".1f"),
        _fmt(statistics.fmean(track) if track else None, ".2f"),
        str(past_rate),
        str(sum(s > 0 for s in slack)),
        _fmt(statistics.fmean(slack), ".1f"),
    ]


# --------------------------------------------------------------------------- overlays


def _overlay_plots(cases: Sequence[Case], out: Path) -> list[Path]:
    """For one scene without other grid keys: its horizons overlaid per speed
    (``compare-v<v>.png``) and its speeds per horizon (``compare-H<h>.png``), first seed."""
    scenes = {c.scene for c in cases}
    if len(scenes) != 1 or any(c.grid for c in cases) or not cases:
        return []
    from scenarios.plots import plot_comparison

    seed = min(c.seed for c in cases)
    first = [c for c in cases if c.seed == seed]
    horizons = sorted({c.spec.horizon for c in first})
    speeds = sorted({c.spec.vehicle.speed_mps for c in first})
    name = first[0].spec.name

    def load(c: Case) -> dict[str, Any] | None:
        try:
            return results.read_trajectory(out / c.key / results.TRAJECTORY_NPZ)
        except (OSError, ValueError):
            return None

    paths: list[Path] = []
    if len(horizons) > 1:
        for v in speeds:
            sel = [c for c in first if c.spec.vehicle.speed_mps == v]
            runs = {f"H = {c.spec.horizon}": tr for c in sel if (tr := load(c)) is not None}
            if runs:
                title = f"{name}: horizons at {v:g} m/s"
                paths.append(plot_comparison(out / f"compare-v{v:g}.png", runs, sel[0].spec, title))
    if len(speeds) > 1:
        for h in horizons:
            sel = [c for c in first if c.spec.horizon == h]
            runs = {
                f"v = {c.spec.vehicle.speed_mps:g} m/s": tr
                for c in sel
                if (tr := load(c)) is not None
            }
            if runs:
                title = f"{name}: speeds at H = {h}"
                paths.append(plot_comparison(out / f"compare-H{h}.png", runs, sel[0].spec, title))
    return paths
