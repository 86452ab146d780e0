"""The worker side of a sweep: run one case, hand its files back; start once per process.

A worker (a process of the local pool, a Dask worker, or the driver itself with one job)
runs a :class:`Case` with :func:`run_case`: ``scenarios.runner.run_scenario`` writes the run
into a temporary folder of the worker's own, and the worker returns every file of it as
bytes in a :class:`CaseResult`. The driver writes them into the sweep folder
(:func:`store_result`, ``summary.json`` last), so workers need no shared file system and
the driver alone decides what is on disk.

Start-up is paid once per process, not per run (:func:`warm_up`): the runner and its
imports, and the GP (``scenarios.gp_adapter.residual_for_plant``, the same file and
options give the same object: the residual model is read-only once built). The MuJoCo
model is compiled per run: each case has its own obstacles, ramp and randomised twin.

A worker refuses to run for a driver whose environment differs (:func:`fingerprint`: the
project's version and a hash of its source files, and the hash of every GP file the
sweep uses), so that a table never mixes code or models.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import importlib.metadata
import os
import socket
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scenarios import results
from scenarios.spec import ScenarioError, ScenarioSpec

RunFn = Callable[[ScenarioSpec, dict[str, Any]], dict[str, Any]]

PACKAGES = ("twin", "control", "learning", "scenarios")
THREAD_VARS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)


class WorkerMismatch(RuntimeError):
    """This worker's project version or GP files differ from the driver's."""


@dataclass(frozen=True)
class RunSettings:
    """What every run of a sweep shares: the plant (None: each scene's own), the barriers,
    the GP (``gp_path`` None: the plant's default; ``gp_posterior`` None: its default
    posterior), and the per-run plots."""

    plant: str | None = None
    use_cbf: bool = True
    use_gp: bool = True
    gp_path: Path | None = None
    plots: bool = True
    gp_posterior: str | None = None


@dataclass(frozen=True)
class Case:
    """One run of a sweep. ``key`` is its folder under the sweep folder (``scene/H5-v3-s2``
    for a folder sweep, ``H5-v3-s2`` for one scenario); ``grid`` the (key, value) pairs of
    its grid point, as given; ``index`` its place in the table."""

    key: str
    scene: str
    spec: ScenarioSpec
    seed: int
    grid: tuple[tuple[str, str], ...] = ()
    index: int = 0

    def options(self, settings: RunSettings, out_dir: Path) -> dict[str, Any]:
        """``scenarios.runner.RunOptions`` keyword arguments for this case."""
        return {
            "plant": settings.plant or self.spec.plant,
            "seed": self.seed,
            "out_dir": out_dir,
            "rerun": "off",  # a sweep records all its runs in one file (scenarios.recording)
            "use_cbf": settings.use_cbf,
            "use_gp": settings.use_gp,
            "gp_path": settings.gp_path,
            "gp_posterior": settings.gp_posterior,
            "progress": False,
            "plots": settings.plots,
        }

    def case_id(self, settings: RunSettings, version: str) -> str:
        """Hash of everything that decides this run's result: the resolved scenario, the
        seed and settings, and the project's version (a resumed sweep reruns a case
        whose record came from other code or options). Plots are left out: they change
        no result."""
        from scenarios.spec import spec_to_toml

        opts = self.options(settings, Path("."))
        for key in ("out_dir", "plots"):
            opts.pop(key)
        text = "\n".join([spec_to_toml(self.spec), repr(sorted(opts.items())), version])
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


@dataclass(frozen=True)
class CaseResult:
    """A finished case: its summary, its files (path in the run folder -> bytes, without
    summary.json), the worker's host and time for it [s]. ``complete`` is False when no run
    record exists (the worker was lost): the driver then writes no summary.json, so that
    ``--resume`` runs the case again."""

    key: str
    summary: dict[str, Any]
    files: dict[str, bytes] = field(default_factory=dict)
    host: str = ""
    worker_s: float = 0.0
    complete: bool = True


# --------------------------------------------------------------------------- environment


def bad_input_types() -> tuple[type[BaseException], ...]:
    """Errors that mean bad input (abort the sweep, exit 2) rather than a failed run."""
    types: list[type[BaseException]] = [ScenarioError, FileNotFoundError, WorkerMismatch]
    with contextlib.suppress(Exception):
        from twin.interface import PlantConfigError

        types.append(PlantConfigError)
    with contextlib.suppress(Exception):
        from learning.io import LearningFileError  # type: ignore[import-not-found]

        types.append(LearningFileError)
    return tuple(types)


@functools.cache
def project_version() -> str:
    """``<package version>+<hash of the source>``: the installed version and a hash of
    every .py, .toml and .xml file of the project's packages and models (two checkouts of
    one version with different code differ here)."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    folders = [root / p for p in PACKAGES] + [root / "models"]
    for folder in folders:
        for path in sorted(folder.rglob("*")):
            if path.suffix in (".py", ".toml", ".xml") and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(root)).encode())
                h.update(path.read_bytes())
    try:
        version = importlib.metadata.version("skistunt")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    return f"{version}+{h.hexdigest()[:12]}"


def file_hash(path: Path) -> str | None:
    """sha256 of a file (None if it is missing)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def gp_files(plants: Iterable[str], settings: RunSettings) -> dict[str, Path]:
    """The GP file each plant's runs use ({} with ``use_gp`` off)."""
    if not settings.use_gp:
        return {}
    from scenarios.gp_adapter import default_gp_path

    return {p: Path(settings.gp_path or default_gp_path(p)) for p in sorted(set(plants))}


def fingerprint(plants: Iterable[str], settings: RunSettings) -> dict[str, Any]:
    """What must agree between the driver and a worker: the project version and the hash
    of every GP file in use (``{"version": ..., "gp": {plant: sha256 | None}}``)."""
    gps = gp_files(plants, settings)
    return {"version": project_version(), "gp": {p: file_hash(f) for p, f in gps.items()}}


def ensure_gp_files(plants: Iterable[str], settings: RunSettings) -> None:
    """On the driver: fit the analytic plant's default GP now if a run will need it, so that
    the fingerprint covers it (the runner would fit it at its first run)."""
    if settings.use_gp and settings.gp_path is None and "analytic" in set(plants):
        from scenarios.gp_adapter import ensure_default_analytic_gp

        ensure_default_analytic_gp()


def mismatch(expected: Mapping[str, Any], actual: Mapping[str, Any]) -> str | None:
    """One line saying how ``actual`` differs from ``expected`` (None if it does not)."""
    if actual.get("version") != expected.get("version"):
        return f"project version {actual.get('version')} (driver {expected.get('version')})"
    for plant, want in (expected.get("gp") or {}).items():
        got = (actual.get("gp") or {}).get(plant)
        if got != want:
            have = "missing" if got is None else f"sha256 {str(got)[:12]}"
            return f"GP file of the {plant} plant {have} (driver {str(want)[:12]})"
    return None


# --------------------------------------------------------------------------- start once


_WARM: set[tuple[Any, ...]] = set()


def pin_threads() -> None:
    """One BLAS/OpenMP thread in this process: the 20 ms loop's small products gain
    nothing from threads, and workers on one machine would oversubscribe its cores."""
    for var in THREAD_VARS:
        os.environ[var] = "1"
    with contextlib.suppress(Exception):
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)


def _cached_residuals() -> None:
    """Make ``scenarios.gp_adapter.residual_for_plant`` return one object per (plant, file,
    file version, variance) in this process. The GP residual is read-only once built (its
    factors are computed in the constructor), so runs that share it are the runs they
    would be with a fresh one. Idempotent."""
    gp_adapter = importlib.import_module("scenarios.gp_adapter")
    original = gp_adapter.residual_for_plant
    if getattr(original, "cache", None) is not None:
        return
    cache: dict[tuple[Any, ...], Any] = {}

    def residual_for_plant(plant: str, gp_path: Path | None, variance: str | None = None) -> Any:
        # the file as it is now (a default GP refitted or a file replaced is a new entry)
        path = Path(gp_path) if gp_path is not None else gp_adapter.default_gp_path(plant)
        try:
            st = os.stat(path)
            stamp = (st.st_mtime_ns, st.st_size)
        except OSError:
            stamp = None  # not there yet: the analytic default is fitted at first use
        key = (plant, str(gp_path), str(path), stamp, variance)
        if key not in cache:
            cache[key] = original(plant, gp_path, variance)
        return cache[key]

    residual_for_plant.cache = cache  # type: ignore[attr-defined]
    residual_for_plant.__doc__ = original.__doc__
    gp_adapter.residual_for_plant = residual_for_plant


def warm_up(plants: Iterable[str], settings: RunSettings) -> float:
    """Pay this process's start-up once: threads pinned, the runner imported, and the GP
    of each plant loaded (and kept, :func:`_cached_residuals`). Returns the time it took
    [s] (0 when already warm)."""
    todo = [(p, settings.use_gp, settings.gp_path) for p in sorted(set(plants))]
    todo = [k for k in todo if k not in _WARM]
    if not todo:
        return 0.0
    t0 = time.perf_counter()
    pin_threads()
    runner = importlib.import_module("scenarios.runner")
    load = getattr(runner, "load_residual", None)  # a stand-in runner (tests) has none
    if settings.use_gp and load is not None:
        # best effort: if the runner's or the adapter's way of loading changed, the runs
        # load the GP themselves (and say so if the file is bad): only time is lost
        with contextlib.suppress(Exception):
            _cached_residuals()
        for plant, _, _ in todo:
            with contextlib.suppress(Exception):
                opts = runner.RunOptions(
                    plant=plant, seed=0, out_dir=Path("."), use_gp=True, gp_path=settings.gp_path
                )
                load(plant, opts)
    _WARM.update(todo)
    return time.perf_counter() - t0


# --------------------------------------------------------------------------- one case


def run_with_runner(spec: ScenarioSpec, options: dict[str, Any]) -> dict[str, Any]:
    """Default run function: ``scenarios.runner.run_scenario`` -> its summary dict."""
    # via importlib so that a module registered in sys.modules (tests' fakes) wins
    runner = importlib.import_module("scenarios.runner")
    record = runner.run_scenario(spec, runner.RunOptions(**options))
    return dict(record.summary)


def error_summary(case: Case, settings: RunSettings, message: str, wall_s: float) -> dict[str, Any]:
    """The summary of a run that ended in an exception (no record of its own)."""
    return {
        "scenario": case.spec.name,
        "plant": settings.plant or case.spec.plant,
        "seed": case.seed,
        "horizon": case.spec.horizon,
        "speed_mps": case.spec.vehicle.speed_mps,
        "success": False,
        "error": message,
        "failure_reason": "error",
        "wall_s": wall_s,
    }


def lost_result(case: Case, settings: RunSettings, what: str, exc: BaseException) -> CaseResult:
    """The row of a case whose worker was lost (``what`` says how); no record on disk."""
    message = f"{what}: {type(exc).__name__}: {exc}".splitlines()[0]
    return CaseResult(case.key, error_summary(case, settings, message, 0.0), complete=False)


@functools.lru_cache(maxsize=16)
def _own_fingerprint(plant: str, settings: RunSettings) -> dict[str, Any]:
    """This process's fingerprint, once per (plant, settings): hashing a GP file per task
    would cost ~20 ms a run."""
    return fingerprint([plant], settings)


def run_case(
    case: Case,
    settings: RunSettings,
    run_fn: RunFn | None = None,
    expected: Mapping[str, Any] | None = None,
) -> CaseResult:
    """Run one case in a temporary folder and return its files (module docstring).

    ``run_fn(spec, options) -> summary`` replaces the runner (tests). ``expected``: the
    driver's :func:`fingerprint`; a worker whose own differs raises WorkerMismatch. Bad
    input raises; any other exception of the run becomes a summary with ``error``."""
    plant = settings.plant or case.spec.plant
    if expected is not None:
        why = mismatch(expected, _own_fingerprint(plant, settings))
        if why:
            raise WorkerMismatch(f"worker {socket.gethostname()}: {why}")
    t0 = time.perf_counter()
    if run_fn is None:
        warm_up([plant], settings)  # once per process: counted in this case's worker_s
        run_fn = run_with_runner
    with tempfile.TemporaryDirectory(prefix="skistunt-run-") as tmp:
        try:
            summary = dict(run_fn(case.spec, case.options(settings, Path(tmp))))
        except bad_input_types():
            raise
        except Exception as exc:  # a crashed run is a result of the sweep, not its end
            message = f"{type(exc).__name__}: {exc}".splitlines()[0]
            summary = error_summary(case, settings, message, time.perf_counter() - t0)
        files = {
            p.relative_to(tmp).as_posix(): p.read_bytes()
            for p in sorted(Path(tmp).rglob("*"))
            if p.is_file() and p.name != results.SUMMARY
        }
    return CaseResult(
        key=case.key,
        summary=summary,
        files=files,
        host=socket.gethostname(),
        worker_s=time.perf_counter() - t0,
    )


def store_result(out: Path, result: CaseResult, case_id: str) -> dict[str, Any]:
    """Write a case's files into ``out/<key>`` (driver side): the old summary.json goes
    first, so that a half-written folder never looks complete; the new one last, with the
    host, the worker's time and the case id that ``--resume`` checks. Returns that
    summary."""
    folder = out / result.key
    folder.mkdir(parents=True, exist_ok=True)
    (folder / results.SUMMARY).unlink(missing_ok=True)
    for rel, data in result.files.items():
        results.atomic_write_bytes(folder / rel, data)
    summary = {**result.summary, "host": result.host, "case": result.key, "case_id": case_id}
    summary["worker_s"] = result.worker_s
    summary["out_dir"] = str(folder)
    results.write_summary(folder / results.SUMMARY, summary)
    return summary
