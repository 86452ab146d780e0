"""The ``skistunt`` command line (console script ``skistunt = scenarios.cli:main``).

Subcommands::

    skistunt list
    skistunt run SCENARIO|FILE.toml [--plant analytic|twin] [--set KEY=VALUE ...]
                 [--seed N] [--out DIR] [--rerun save|spawn|off] [--no-cbf]
                 [--no-gp | --gp FILE] [--no-plots] [--quiet]
    skistunt sweep SCENARIO|FILE.toml|DIR [--horizons 1,5,10,15] [--speeds 2,3,4,5]
                 [--grid KEY=V1,V2,... ...] [--seeds N] [--seed BASE] [--plant ...]
                 [--out DIR] [--resume] [--set ...] [--jobs N]
                 [--cluster local|tcp://HOST:PORT] [--no-cbf] [--no-gp | --gp FILE]
                 [--rerun ...] [--no-plots] [--quiet]
    skistunt scenes random [--plant analytic|twin] [--n N] [--seed S] [--out DIR]
    skistunt bench [--json] [--cycles N]                  (scenarios.bench.main(args))
    skistunt collect|train|evaluate [ARGS ...]            (scenarios.learning_cli.<cmd>(argv))
    skistunt gp-recipe --out DIR [ARGS ...]               (scenarios.gp_recipe.main(argv))

Exit codes: 0 success; 1 ran but failed a safety or success criterion; 2 bad input
(one line ``skistunt: error: ...`` on stderr, no traceback); 130 interrupted (the
runner has written what it had).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from scenarios.recording import has_display
from scenarios.registry import BUILTIN
from scenarios.spec import MAX_HORIZON, ScenarioError, ScenarioSpec, load_scenario

PROG = "skistunt"
# how the controller may query a GP (scenarios.gp_adapter.residual_for_plant)
GP_POSTERIORS = ("exact", "subset", "lowrank", "sparse")
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """Bad command-line input found after parsing (exit 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse that raises instead of exiting, so ``main`` returns codes (and tests can
    call it) and every bad-input message is one line."""

    def error(self, message: str) -> Any:  # type: ignore[override]
        raise UsageError(message)


def _bad_input_types() -> tuple[type[BaseException], ...]:
    """Exception types that mean bad input. Only these (and not any ValueError) become
    exit 2: a ValueError from a bug should show its traceback."""
    from scenarios.cluster import ClusterError
    from scenarios.workers import WorkerMismatch

    types: list[type[BaseException]] = [
        ScenarioError,
        UsageError,
        ClusterError,
        WorkerMismatch,
        FileNotFoundError,
        IsADirectoryError,
        NotADirectoryError,
    ]
    with contextlib.suppress(Exception):
        from twin.interface import PlantConfigError

        types.append(PlantConfigError)
    with contextlib.suppress(Exception):
        from learning.io import LearningFileError  # type: ignore[import-not-found]

        types.append(LearningFileError)
    return tuple(types)


def _error_line(exc: BaseException) -> str:
    if isinstance(exc, FileNotFoundError | IsADirectoryError | NotADirectoryError) and (
        exc.filename
    ):
        msg = f"{exc.filename}: {exc.strerror or exc}"
    else:
        msg = str(exc) or type(exc).__name__
    return f"{PROG}: error: {' '.join(msg.split())}"


def _lazy(module: str, what: str) -> Any:
    """Import a module the lead provides; a missing one is a clear one-line error."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            raise UsageError(f"{what} is not available ({module} is missing)") from None
        raise


# --------------------------------------------------------------------------- parser


def _count(minimum: int) -> Any:
    """argparse type: an integer >= ``minimum`` (a bad one is a one-line usage error)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


def _add_run_options(p: argparse.ArgumentParser, *, sweep: bool) -> None:
    p.add_argument(
        "--plant",
        choices=("analytic", "twin"),
        default=None,
        help="plant to run on (default: the scenario file's)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. controller.horizon=10 (repeatable)",
    )
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="output directory")
    p.add_argument(
        "--rerun",
        choices=("save", "spawn", "off"),
        default="off" if sweep or os.environ.get("RERUN") == "off" else "save",
        help="Rerun recording: save "
        + ("sweep.rrd (every run in one file)" if sweep else "recording.rrd")
        + ", spawn a viewer, or off",
    )
    p.add_argument(
        "--no-cbf", action="store_true", help="turn off every barrier (obstacle and roll)"
    )
    gp = p.add_mutually_exclusive_group()
    gp.add_argument("--no-gp", action="store_true", help="nominal model only, no GP residual (the integral terms then stand in for it unless controller.integral is set)")
    gp.add_argument("--gp", type=Path, default=None, metavar="FILE", help="GP model file to use")
    p.add_argument(
        "--gp-posterior", choices=GP_POSTERIORS, default=None,
        help="how the controller queries the GP: the exact posterior, or the subset / low-rank "
        "variance, or the sparse (FITC) posterior (default: lowrank on the analytic plant, subset on the twin)",
    )  # fmt: skip
    p.add_argument("--no-plots", action="store_true", help="no PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Ski-stunt RC truck: digital twin and safe control")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sub.add_parser("list", help="list the built-in scenarios")

    run = sub.add_parser("run", help="run one scenario")
    run.add_argument("scenario", help="built-in scenario name or path to a .toml file")
    run.add_argument("--seed", type=_count(0), default=0, help="random seed, >= 0 (default 0)")
    _add_run_options(run, sweep=False)

    sw = sub.add_parser("sweep", help="sweep scenes, grids and seeds (Table II, Monte Carlo)")
    sw.add_argument(
        "scenario", help="built-in scenario name, a .toml file, or a folder of .toml files"
    )
    sw.add_argument("--horizons", default=None, metavar="H,...", help="e.g. 1,5,10,15")
    sw.add_argument("--speeds", default=None, metavar="V,...", help="speeds [m/s], e.g. 2,3,4,5")
    sw.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a grid axis over any --set key (repeatable: the cross product)",
    )
    sw.add_argument(
        "--seeds", type=_count(1), default=1, metavar="N", help="Monte-Carlo seeds per case"
    )
    sw.add_argument(
        "--seed", type=_count(0), default=0, metavar="BASE", help="first seed, >= 0 (default 0)"
    )
    sw.add_argument(
        "--jobs", type=_count(1), default=1, metavar="N", help="parallel worker processes"
    )
    sw.add_argument(
        "--cluster",
        default=None,
        metavar="local|tcp://HOST:PORT",
        help="run on Dask (the [cluster] extra): a LocalCluster of --jobs workers, or a "
        "running scheduler (default: $SKISTUNT_CLUSTER, else the local process pool)",
    )
    sw.add_argument("--resume", action="store_true", help="keep the complete runs already in --out")
    _add_run_options(sw, sweep=True)

    scenes = sub.add_parser("scenes", help="write scenario files")
    scenes_sub = scenes.add_subparsers(dest="scenes_command", required=True, parser_class=_Parser)
    rnd = scenes_sub.add_parser("random", help="random goal scenes by stated rules")
    rnd.add_argument("--plant", choices=("analytic", "twin"), default="analytic")
    rnd.add_argument("--n", type=_count(1), default=10, metavar="N", help="number of scenes")
    rnd.add_argument("--seed", type=_count(0), default=0, metavar="S", help="generator seed")
    rnd.add_argument("--out", type=Path, default=None, metavar="DIR", help="output folder")

    ch = sub.add_parser("characterise", help="measure what the guidance plans with on a plant")
    ch.add_argument("what", choices=("lift",), help="lift: the sharp turn's heading change and exit")
    ch.add_argument("--plant", choices=("analytic", "twin"), default="twin")
    ch.add_argument("--seeds", type=_count(1), default=20, metavar="N", help="randomised runs")
    ch.add_argument("--seed", type=_count(0), default=1000, metavar="S", help="first seed")
    ch.add_argument("--out", type=Path, default=None, metavar="FILE", help="default: the shipped file")
    ch.add_argument("--quiet", action="store_true", help="no per-run lines")

    bench = sub.add_parser("bench", help="time the controller per control cycle")
    bench.add_argument("--json", action="store_true", help="machine-readable output")
    bench.add_argument("--cycles", type=_count(1), default=None, metavar="N", help="cycles to time")
    bench.add_argument("--horizons", default=None, metavar="H,...", help="e.g. 1,5,10,15")

    for name, text in (
        ("collect", "collect excitation data on a plant"),
        ("train", "fit the GP residual model"),
        ("evaluate", "evaluate a GP model on held-out data"),
        ("gp-recipe", "the twin's GP in rounds with the GP in the loop"),
    ):
        # The learning commands parse their own options: pass everything through.
        p = sub.add_parser(name, help=text, add_help=False)
        p.add_argument("args", nargs=argparse.REMAINDER)
    return parser


# --------------------------------------------------------------------------- commands


def _cmd_list(_args: argparse.Namespace) -> int:
    from scenarios.registry import list_scenarios

    items = list_scenarios()
    width = max((len(n) for n, _ in items), default=0)
    for name, desc in items:
        print(f"{name:<{width}}  {desc}")
    return EXIT_OK


def _overrides(args: argparse.Namespace) -> list[str]:
    extra = [f"plant={args.plant}"] if args.plant else []
    return [*args.overrides, *extra]


def _check_gp(args: argparse.Namespace) -> None:
    if args.gp is not None and not args.gp.is_file():
        raise UsageError(f"--gp {args.gp}: no such file")
    if args.no_gp and args.gp_posterior is not None:
        raise UsageError("--gp-posterior: there is no GP with --no-gp")


def default_out_dir(scenario: str, plant: str, seed: int, kind: str = "") -> Path:
    """``runs/<scenario>-<plant>-<YYYYmmdd-HHMMSS>-s<seed>`` (``kind`` prefixes, e.g. sweep)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    prefix = f"{kind}-" if kind else ""
    return Path("runs") / f"{prefix}{scenario}-{plant}-{stamp}-s{seed}"


def _num(v: Any, spec: str) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return format(v, spec)
    return str(v)


SUMMARY_ROWS: tuple[tuple[str, str, str], ...] = (
    ("success", "success", ""),
    ("reached_goal", "reached goal", ""),
    ("tracked_reference", "tracked reference", ""),
    ("collided", "collided", ""),
    ("rolled_over", "rolled over", ""),
    ("min_clearance_m", "min clearance [m]", ".3f"),
    ("min_h", "min obstacle h [m^2]", ".3f"),
    ("max_abs_roll_deg", "max |roll|, two wheels [deg]", ".2f"),
    ("max_roll_rate_deg_s", "max |roll rate| [deg/s]", ".1f"),
    ("max_roll_rate_balance_deg_s", "max |roll rate|, balance [deg/s]", ".1f"),
    ("max_abs_curvature", "max |curvature| [1/m]", ".3f"),
    ("tracking_rms_m", "tracking rms [m]", ".3f"),
    ("two_wheel_s", "on two wheels [s]", ".2f"),
    ("training_wheel_s", "on training wheel [s]", ".2f"),
    ("slack_cycles", "cycles using slack", "d"),
    ("cycle_ms_median", "cycle median [ms]", ".2f"),
    ("cycle_ms_p95", "cycle p95 [ms]", ".2f"),
    ("sim_s", "simulated [s]", ".2f"),
    ("wall_s", "wall clock [s]", ".2f"),
)


def format_summary(summary: dict[str, Any]) -> str:
    """A short two-column table of the key metrics (keys absent or null are skipped
    when they do not apply, e.g. tracking for goal scenarios)."""
    head = (
        f"{summary.get('scenario')} on {summary.get('plant')}, seed {summary.get('seed')}, "
        f"H = {summary.get('horizon')}, v = {summary.get('speed_mps')} m/s, "
        f"CBF {'on' if summary.get('cbf') else 'off'}, GP {'on' if summary.get('gp') else 'off'}"
    )
    lines = [head]
    for key, label, spec in SUMMARY_ROWS:
        if key not in summary or (
            summary[key] is None and key in ("reached_goal", "tracked_reference", "tracking_rms_m")
        ):
            continue
        lines.append(f"  {label:<30} {_num(summary[key], spec)}")
    if summary.get("error"):
        lines.append(f"  {'error':<30} {summary['error']}")
    if summary.get("interrupted"):
        lines.append(f"  {'interrupted':<30} yes")
    return "\n".join(lines)


def _check_out(path: Path | None) -> None:
    if path is not None and path.exists() and not path.is_dir():
        raise UsageError(f"--out {path}: exists and is not a folder")


def _load(name_or_path: str | Path, args: argparse.Namespace) -> ScenarioSpec:
    """A scenario with the command line's --set and --plant."""
    spec = load_scenario(name_or_path, _overrides(args))
    return spec


def _cmd_run(args: argparse.Namespace) -> int:
    spec = _load(args.scenario, args)
    _check_gp(args)
    _check_out(args.out)
    runner = _lazy("scenarios.runner", "the scenario runner")
    out_dir = args.out or default_out_dir(spec.name, spec.plant, args.seed)
    options = runner.RunOptions(
        plant=spec.plant,
        seed=args.seed,
        out_dir=Path(out_dir),
        rerun=args.rerun,
        use_cbf=not args.no_cbf,
        use_gp=not args.no_gp,
        gp_path=args.gp,
        gp_posterior=args.gp_posterior,
        progress=not args.quiet,
        plots=not args.no_plots,
    )
    try:
        record = runner.run_scenario(spec, options)
    except KeyboardInterrupt:
        # The runner writes its partial record before re-raising.
        print(f"{PROG}: interrupted; partial results in {out_dir}", file=sys.stderr)
        _print_recording(Path(out_dir), None, sys.stderr)
        return EXIT_INTERRUPTED
    print(format_summary(dict(record.summary)))
    print(f"results: {record.out_dir}")
    _print_recording(Path(record.out_dir), record.summary, sys.stdout)
    return EXIT_OK if record.success else EXIT_FAILED


def _print_recording(out_dir: Path, summary: dict[str, Any] | None, stream: Any) -> None:
    """One line saying where this run's Rerun recording is (the summary's ``recording``;
    read from summary.json after an interrupt) and how to open it."""
    if summary is None:
        with contextlib.suppress(OSError, ValueError):
            summary = json.loads((out_dir / "summary.json").read_text("utf-8"))
    name = (summary or {}).get("recording")
    if name and (out_dir / name).is_file():
        rrd = out_dir / name
        print(f"recording: {rrd}  (open with: rerun {rrd})", file=stream)
    png = (summary or {}).get("snapshot")
    if png and (out_dir / png).is_file():
        print(f"snapshot: {out_dir / png}", file=stream)


def parse_number_list(text: str | None, kind: type, flag: str) -> list[Any] | None:
    """``"1,5, 10"`` -> [1, 5, 10] (``kind`` int or float); None for None; a one-line
    ``UsageError`` naming ``flag`` for anything else."""
    if text is None:
        return None
    try:
        values = [kind(x) for x in text.replace(" ", "").split(",") if x]
    except ValueError:
        raise UsageError(f"{flag} {text!r}: expected a comma-separated list of numbers") from None
    if not values:
        raise UsageError(f"{flag} {text!r}: empty list")
    return values


def parse_horizons(text: str | None) -> list[int] | None:
    """:func:`parse_number_list` of MPC horizons, each in [1, MAX_HORIZON]."""
    horizons = parse_number_list(text, int, "--horizons")
    bad = [h for h in horizons or () if not 1 <= h <= MAX_HORIZON]
    if bad:
        raise UsageError(f"--horizons: every horizon must be in [1, {MAX_HORIZON}], got {bad[0]}")
    return horizons


def parse_speeds(text: str | None, flag: str = "--speeds") -> list[float] | None:
    """:func:`parse_number_list` of speeds [m/s], each finite and > 0."""
    speeds = parse_number_list(text, float, flag)
    bad = [v for v in speeds or () if not (math.isfinite(v) and v > 0.0)]
    if bad:
        raise UsageError(f"{flag}: every speed must be finite and > 0 [m/s], got {bad[0]:g}")
    return speeds


def _scenes(args: argparse.Namespace) -> tuple[list[tuple[str, ScenarioSpec]], bool, str]:
    """(label, spec) of every scene of the sweep, whether it is a folder, and its name."""
    folder = Path(args.scenario)
    files = sorted(folder.glob("*.toml")) if folder.is_dir() else []
    # a built-in's name is the built-in, also where a folder of that name holds no scenes (the
    # results of an earlier `skistunt sweep twin-ramp --out twin-ramp`, say)
    if not folder.is_dir() or (not files and args.scenario in BUILTIN):
        spec = _load(args.scenario, args)
        return [(spec.name, spec)], False, spec.name
    if not files:
        raise UsageError(f"{folder}: no .toml scenario files in this folder")
    return [(f.stem, _load(f, args)) for f in files], True, folder.resolve().name


def _cmd_sweep(args: argparse.Namespace) -> int:
    from scenarios.cluster import require_distributed, resolve_address
    from scenarios.sweep import build_cases, grid_axes, parse_grid, run_sweep
    from scenarios.workers import RunSettings

    cluster = resolve_address(args.cluster)
    if cluster is not None:
        require_distributed()
    scenes, folder, name = _scenes(args)
    _check_gp(args)
    _check_out(args.out)
    if args.resume and args.out is None:
        raise UsageError("--resume needs --out DIR, the sweep folder to complete")
    horizons = parse_number_list(args.horizons, int, "--horizons")
    speeds = parse_speeds(args.speeds)
    if horizons and not all(1 <= h <= MAX_HORIZON for h in horizons):
        bad = next(h for h in horizons if not 1 <= h <= MAX_HORIZON)
        raise UsageError(f"--horizons: every horizon must be in [1, {MAX_HORIZON}], got {bad}")
    axes = grid_axes(horizons, speeds, [parse_grid(g) for g in args.grid])
    seeds = list(range(args.seed, args.seed + args.seeds))
    plant = args.plant if folder else scenes[0][1].plant
    cases = build_cases(scenes, axes, seeds, folder=folder, plant=plant)
    settings = RunSettings(
        plant=plant,
        use_cbf=not args.no_cbf,
        use_gp=not args.no_gp,
        gp_path=args.gp,
        plots=not args.no_plots,
        gp_posterior=args.gp_posterior,
    )
    out_dir = args.out or default_out_dir(name, plant or "mixed", args.seed, kind="sweep")
    try:
        result = run_sweep(
            cases,
            out_dir,
            settings,
            jobs=args.jobs,
            cluster=cluster,
            resume=args.resume,
            progress=not args.quiet,
            overlay_plots=not args.no_plots,
            rerun=args.rerun,
            title=name,
            compare_paper=not folder and name == "paper-a",
        )
    except KeyboardInterrupt:
        print(
            f"{PROG}: interrupted; partial sweep table in {out_dir} "
            f"(complete it with --resume --out {out_dir})",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    print(result.markdown, end="")
    print(f"results: {result.md_path.parent} (sweep.md, sweep.csv, sweep.json)")
    if result.recording is not None:
        print(f"recording: {result.recording}  (open with: rerun {result.recording})")
    print(result.throughput_line())
    return EXIT_OK if result.all_succeeded else EXIT_FAILED


def _cmd_scenes(args: argparse.Namespace) -> int:
    from scenarios.scenes import write_random_scenes

    out = args.out or Path(f"scenes-{args.plant}-s{args.seed}")
    paths = write_random_scenes(out, args.plant, args.n, args.seed)
    print(
        f"wrote {len(paths)} {args.plant} scenes to {out} ({paths[0].name} .. {paths[-1].name}); "
        f"run them with: {PROG} sweep {out}"
    )
    return EXIT_OK


def _cmd_characterise(args: argparse.Namespace) -> int:
    mod = _lazy("scenarios.characterise", f"'{PROG} characterise'")
    argv = [args.what, "--plant", args.plant, "--seeds", str(args.seeds), "--seed", str(args.seed)]
    argv += ["--out", str(args.out)] if args.out is not None else []
    return int(mod.main(argv + (["--quiet"] if args.quiet else [])))


def _cmd_bench(args: argparse.Namespace) -> int:
    parse_horizons(args.horizons)
    bench = _lazy("scenarios.bench", "the benchmark")
    return int(bench.main(args))


def _cmd_learning(args: argparse.Namespace) -> int:
    if args.command == "gp-recipe":
        return int(_lazy("scenarios.gp_recipe", f"'{PROG} gp-recipe'").main(list(args.args)))
    mod = _lazy("scenarios.learning_cli", f"'{PROG} {args.command}'")
    fn = getattr(mod, args.command, None)
    if fn is None:
        raise UsageError(f"'{PROG} {args.command}' is not available yet")
    return int(fn(list(args.args)))


LEARNING_COMMANDS = ("collect", "train", "evaluate", "gp-recipe")
COMMANDS = {
    "list": _cmd_list,
    "run": _cmd_run,
    "sweep": _cmd_sweep,
    "scenes": _cmd_scenes,
    "bench": _cmd_bench,
    "characterise": _cmd_characterise,
    "collect": _cmd_learning,
    "train": _cmd_learning,
    "evaluate": _cmd_learning,
    "gp-recipe": _cmd_learning,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (the console script passes it to sys.exit)."""
    bad_input = _bad_input_types()
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["run"] and not has_display():
        # MuJoCo picks its GL backend at import: the twin's snapshot needs EGL when headless
        os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        if argv and argv[0] in LEARNING_COMMANDS:
            # Passed through untouched: argparse.REMAINDER cannot start with an option.
            return _cmd_learning(argparse.Namespace(command=argv[0], args=argv[1:]))
        try:
            args = build_parser().parse_args(argv)
        except SystemExit as exc:  # --help: argparse prints and exits
            return int(exc.code or 0)
        return COMMANDS[args.command](args)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `skistunt run ... | head`: the reader left; the run is written
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # no flush error at exit
        return EXIT_OK
    except bad_input as exc:
        print(_error_line(exc), file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
