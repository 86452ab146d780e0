"""``skistunt collect | train | evaluate``: residual data, GP fit and held-out evaluation.

``scenarios.cli`` passes the arguments after the subcommand to :func:`collect`,
:func:`train` or :func:`evaluate`; each returns an exit code (0 ok, 2 bad input: one line
``skistunt: error: FILE: problem`` on stderr, no traceback, nothing unpickled)::

    skistunt collect --plant twin|analytic --samples N --seed S [--randomize]
                     [--features causal|causal_no_rate|causal_body|paper]
                     [--nominal simplified|extended] [--stride K] [--episode-s T]
                     [--targets true|sensor] [--sensor-noise S] [--planar accelerometer|kinematic]
                     [--set twin.KEY=VALUE ...] [--quiet] --out FILE.npz
    skistunt collect --policy SCENARIO[,SCENARIO...] [--runs N] [--gp MODEL.npz]
                     [--speeds V[,V...]] [--set KEY=VALUE ...] [--samples N] [--seed S]
                     [--stride K] [--state true|observed] [--quiet] --out FILE.npz
                                                                (on-policy: scenarios.onpolicy)
    skistunt train DATA.npz [DATA.npz ...] --out MODEL.npz [--features ...] [--nominal ...]
                   [--targets true|sensor] [--max-samples N] [--holdout DATA2.npz] [--seed S]
                   [--store-factors] [--keep-training-wheel] [--hyperparameters-from MODEL.npz]
                   [--quiet]
    skistunt evaluate MODEL.npz DATA.npz [--targets true|sensor] [--json]
                      [--include-training-wheel]

Targets. ``collect --targets true`` (the default) takes features and targets from the
plant's true state; ``--targets sensor`` (the twin) from what a real truck has: features
from the observation the controller queries with, accelerations from the raw sensors
filtered offline (``learning.sensors``), with the true-state rows of the same instants kept
beside them. The file records which (``learning.io``: ``targets``); ``train`` and
``evaluate`` use the file's own unless ``--targets`` picks the other (``true`` of a sensor
file: the true accelerations of its rows, with the observation's features and nominal state,
so nominal + GP is scored against what the truck did; ``sensor`` of a true file is an
error). ``--sensor-noise S`` scales the twin's sensor noise (default 0, the twin's and the
scenarios' default).

``train`` writes MODEL.npz and MODEL.report.json (hyperparameters in physical units, held-out
rmse / coverage / NLL per output, fit time). The model records its feature set, nominal
variant and nominal parameters; ``evaluate`` recomputes the data's features and residual
targets from the raw columns with exactly those, so a model is never scored against a
nominal model it was not trained for. ``evaluate --json`` prints one JSON object as its last
stdout line: ``{"x_dd": {"rmse_nominal", "rmse_gp", "coverage_2sigma", "nll", "n"}, ...}``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.cli import UsageError, parse_speeds

PROG = "skistunt"
EXIT_OK, EXIT_BAD_INPUT = 0, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


def _guard(fn: Callable[[list[str]], int]) -> Callable[[Sequence[str]], int]:
    """Turn bad input (usage, unreadable or invalid files) into one line and exit 2."""

    def run(argv: Sequence[str]) -> int:
        from learning.io import LearningFileError

        try:
            return fn(list(argv))
        except SystemExit as exc:  # --help
            return int(exc.code or 0)
        except (UsageError, LearningFileError) as exc:
            print(f"{PROG}: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return EXIT_BAD_INPUT

    run.__name__, run.__doc__ = fn.__name__, fn.__doc__
    return run


def _out_path(value: str, what: str = "--out") -> Path:
    p = Path(value)
    if p.suffix != ".npz":
        raise UsageError(f"{what} {value}: must end in .npz")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise UsageError(f"{what} {value}: directory {parent} does not exist")
    if p.is_dir():
        raise UsageError(f"{what} {value}: is a directory")
    return p


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and ``os.replace``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _command_line(cmd: str, argv: Sequence[str]) -> str:
    return shlex.join([PROG, cmd, *argv])


def report_path(model_path: Path) -> Path:
    """MODEL.npz -> MODEL.report.json (beside the model)."""
    return model_path.with_name(model_path.stem + ".report.json")


# --------------------------------------------------------------------------- collect
def _collect(argv: list[str]) -> int:
    """Excitation data on a plant -> residual data set (.npz)."""
    from learning.dataset import STATE_SOURCES, TARGET_SOURCES, make_dataset
    from learning.features import FEATURE_SETS
    from learning.io import save_dataset
    from learning.residuals import NOMINAL_VARIANTS
    from learning.sensors import PLANAR_SOURCES, SensorFilterConfig
    from scenarios.excitation import ExcitationConfig, collect_excitation, excitation_info

    ap = _Parser(prog=f"{PROG} collect", description="collect excitation data on a plant")
    ap.add_argument("--plant", choices=("twin", "analytic"), default="twin")
    ap.add_argument("--samples", type=_positive_int, default=1000, metavar="N")
    ap.add_argument("--seed", type=int, default=0, metavar="S")
    ap.add_argument("--randomize", action="store_true", help="a randomised twin per episode")
    ap.add_argument("--features", choices=tuple(FEATURE_SETS), default=None,
                    help="default: the plant's (PLANT_FEATURE_SETS)")  # fmt: skip
    ap.add_argument("--nominal", choices=NOMINAL_VARIANTS, default="simplified")
    ap.add_argument("--stride", type=_positive_int, default=None, metavar="K",
                    help="one sample every K control periods")  # fmt: skip
    ap.add_argument("--episode-s", type=float, default=None, metavar="T")
    ap.add_argument("--policy", default=None, metavar="SCENARIO[,SCENARIO...]",
                    help="on-policy data: sample along closed-loop runs of these scenarios "
                    "(scenarios.onpolicy) instead of excitation")  # fmt: skip
    ap.add_argument("--runs", type=_positive_int, default=4, metavar="N",
                    help="with --policy: seeds SEED .. SEED+N-1 of each scenario")  # fmt: skip
    ap.add_argument("--gp", default=None, metavar="MODEL.npz",
                    help="with --policy: the controller uses this GP (default: none)")  # fmt: skip
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="with --policy: override a key of every scenario, e.g. "
                    "vehicle.speed_mps=1.5; for excitation only twin.* keys, the twin's "
                    "mismatch, e.g. twin.phi_g_error_deg=3 (repeatable)")  # fmt: skip
    ap.add_argument("--speeds", default=None, metavar="V[,V...]",
                    help="with --policy: run every scenario at each of these speeds [m/s] "
                    "(a line reference is scaled with it)")  # fmt: skip
    ap.add_argument("--targets", choices=TARGET_SOURCES, default="true",
                    help="features and targets from the true state, or from the observation "
                    "and the raw sensors a real truck has (the twin; the true rows kept beside)")  # fmt: skip
    ap.add_argument("--state", choices=STATE_SOURCES, default="true",
                    help="with --policy: the samples' state columns from the true state or from "
                    "the observation the controller queries with (the accelerations are the "
                    "true state's either way; scenarios.onpolicy)")  # fmt: skip
    ap.add_argument("--sensor-noise", type=_nonnegative_float, default=None, metavar="S",
                    help="multiplier of the twin's sensor noise (default 0)")  # fmt: skip
    ap.add_argument("--planar", choices=PLANAR_SOURCES, default=None,
                    help="with --targets sensor: x_dd, y_dd from the accelerometer (default) or "
                    "the encoder and gyro")  # fmt: skip
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    ap.add_argument("--out", required=True, metavar="FILE.npz")
    args = ap.parse_args(argv)
    if args.features is None:
        from scenarios.gp_adapter import PLANT_FEATURE_SETS

        args.features = PLANT_FEATURE_SETS[args.plant]
    out = _out_path(args.out)
    if args.planar is not None and args.targets != "sensor":
        raise UsageError("--planar needs --targets sensor")
    if args.policy is not None:
        if args.targets != "true" or args.sensor_noise is not None:
            raise UsageError(
                "--targets sensor / --sensor-noise are for excitation runs (on-policy samples "
                "take the true state; a scenario's [twin] section sets its noise)"
            )
        return _collect_on_policy(args, argv, out)
    if args.gp is not None:
        raise UsageError("--gp needs --policy (excitation runs use no controller)")
    if args.speeds is not None:
        raise UsageError("--speeds needs --policy (it changes the scenarios)")
    if args.state != "true":
        raise UsageError("--state needs --policy (excitation: --targets sensor takes the observation)")
    twin = _excitation_twin(args)
    if args.samples > 1_000_000:
        raise UsageError(f"--samples {args.samples}: at most 1000000")
    if args.randomize and args.plant == "analytic":
        raise UsageError("--randomize needs --plant twin (the analytic plant has no randomisation)")
    if args.plant == "analytic" and (args.targets == "sensor" or args.sensor_noise is not None):
        raise UsageError(
            "--targets sensor / --sensor-noise need --plant twin (the analytic plant has no sensors)"
        )
    noise = args.sensor_noise or 0.0
    filt = SensorFilterConfig(**({} if args.planar is None else {"planar": args.planar}))
    changes: dict[str, Any] = {}
    if args.stride is not None:
        changes["stride"] = args.stride
    if args.episode_s is not None:
        if not (math.isfinite(args.episode_s) and args.episode_s > 1.0):
            raise UsageError(f"--episode-s {args.episode_s}: must be > 1 s")
        changes["episode_s"] = args.episode_s
    cfg = ExcitationConfig(**changes)

    t0 = time.perf_counter()
    try:
        res = collect_excitation(
            args.plant, args.samples, args.seed, randomize=args.randomize, config=cfg,
            progress=not args.quiet, targets=args.targets, sensor_filter=filt, sensor_noise=noise,
            twin=twin,
        )  # fmt: skip
    except RuntimeError as exc:  # every episode failing: the setup, not the input
        print(f"{PROG}: collect failed: {exc}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    info = excitation_info(
        res, cfg, plant=args.plant, randomize=args.randomize, seed=args.seed,
        command=_command_line("collect", argv), wall_s=round(wall, 3), targets=args.targets,
        sensor_noise=noise, overrides=list(args.overrides),
        **({"sensor_filter": asdict(filt)} if args.targets == "sensor" else {}),
    )  # fmt: skip
    ds = make_dataset(
        res.samples,
        res.nominal_params,
        feature_set=args.features,
        nominal_variant=args.nominal,
        seeds=(args.seed, *res.episode_seeds),
        model_hash=res.model_hash,
        source=f"scenarios.excitation on the {args.plant} plant"
        + (" (randomised per episode)" if args.randomize else "")
        + (", sensor targets" if args.targets == "sensor" else ""),
        info=info,
        target_source=args.targets,
        true_samples=res.true_samples,
    )
    save_dataset(out, ds)
    tw = int(ds.training_wheel.sum())
    print(f"{len(ds)} samples from {len(res.episodes)} episodes in {wall:.1f} s -> {out} "
          f"({out.stat().st_size / 1024:.0f} KiB)")  # fmt: skip
    print(f"episode ends: {info['episode_ends']}; training-wheel samples: {tw}")
    _print_residual_sizes(ds)
    if ds.true_samples is not None:
        _print_sensor_agreement(ds)
    return EXIT_OK


def _excitation_twin(args: argparse.Namespace) -> Any:
    """The twin keys of an excitation collect's ``--set`` (``scenarios.spec.TwinSpec``), or
    None without any; ``twin.randomize`` / ``twin.sensor_noise`` have their own flags."""
    if not args.overrides:
        return None
    if args.plant != "twin":
        raise UsageError("--set twin.KEY=VALUE needs --plant twin")
    from scenarios.spec import twin_spec_from_overrides

    for item in args.overrides:
        key = item.partition("=")[0].strip()
        if key in ("twin.randomize", "twin.sensor_noise"):
            raise UsageError(f"--set {key}: use --{key[5:].replace('_', '-')} for excitation runs")
    return twin_spec_from_overrides(args.overrides)


def _print_sensor_agreement(ds: Any) -> None:
    """Per output, the rms gap between the sensor residual and the true-state one of the
    same rows (training-wheel samples left out), against the true one's rms."""
    usable = ds.without_training_wheel()
    if not len(usable):
        return
    true = usable.with_targets("true").targets
    gap = np.sqrt(np.mean((usable.targets - true) ** 2, axis=0))
    size = np.sqrt(np.mean(true**2, axis=0))
    print("sensor vs true-state residual of the same rows (rms gap / rms true):")
    for name, g, t in zip(ds.target_names, gap, size, strict=True):
        print(f"  {name:8s} {g:8.4f} / {t:8.4f}")


def _nonnegative_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text}")
    return v


def _frame_line(fs: Any) -> str:
    """Which frame the planar rows (x_dd, y_dd) are in."""
    if fs.planar_frame == "velocity":
        return "planar rows in the velocity's frame: x_dd along it, y_dd normal to it (left)"
    return "planar rows in the world frame"


def _print_residual_sizes(ds: Any) -> None:
    """The nominal model, and per output the rms of the measured and the residual target."""
    rms = np.sqrt(np.mean(ds.targets**2, axis=0))
    measured = np.column_stack([ds.samples[c] for c in ds.target_names])
    from learning.features import velocity_direction

    direction = velocity_direction(ds.samples["x_dot"], ds.samples["y_dot"])
    measured = ds.feature_set.planar_from_world(direction, measured)
    meas = np.sqrt(np.mean(measured**2, 0))
    print(f"nominal: {ds.nominal_variant}, {ds.nominal_params}")
    print(_frame_line(ds.feature_set))
    for name, r, m in zip(ds.target_names, rms, meas, strict=True):
        print(f"  {name:8s} rms measured {m:8.4f}   rms residual {r:8.4f}")


def _collect_on_policy(args: argparse.Namespace, argv: list[str], out: Path) -> int:
    """``collect --policy``: samples along closed-loop scenario runs -> data set (.npz)."""
    from dataclasses import asdict

    from learning.dataset import make_dataset
    from learning.io import save_dataset
    from scenarios.excitation import model_file_hash, nominal_params_for
    from scenarios.onpolicy import collect_on_policy, policy_specs

    names = [n.strip() for n in args.policy.split(",") if n.strip()]
    if not names:
        raise UsageError("--policy: give at least one scenario name or file")
    speeds = parse_speeds(args.speeds) or []
    specs = policy_specs(names, args.overrides, speeds)  # bad input fails before any run
    gp = None if args.gp is None else Path(args.gp)
    if gp is not None and not gp.is_file():
        raise UsageError(f"--gp {gp}: no such file")
    if args.randomize or args.episode_s is not None:
        raise UsageError(
            "--randomize / --episode-s are for excitation; a scenario's [twin] section sets randomisation"
        )
    seeds = [args.seed + i for i in range(args.runs)]
    t0 = time.perf_counter()

    def report(log: Any) -> None:
        if not args.quiet:
            print(f"  {log.scenario} at {log.speed_mps:g} m/s, seed {log.seed}: "
                  f"{log.samples} samples ({log.outcome})",
                  file=sys.stderr, flush=True)  # fmt: skip

    samples, logs = collect_on_policy(
        specs, seeds, plant=args.plant, use_gp=gp is not None, gp_path=gp,
        stride=args.stride or 4, state=args.state, on_run=report,
    )  # fmt: skip
    if len(samples) > args.samples:  # an even random subset, in time order
        keep = np.sort(
            np.random.default_rng(args.seed).choice(len(samples), args.samples, replace=False)
        )
        samples = samples.select(keep)
    wall = time.perf_counter() - t0
    info = {
        "plant": args.plant,
        "policy": names,
        "seeds": seeds,
        "gp": None if gp is None else gp.name,
        "overrides": list(args.overrides),
        "speeds": speeds,
        "stride": args.stride or 4,
        "state": args.state,
        "command": _command_line("collect", argv),
        "wall_s": round(wall, 3),
        "runs": [asdict(lg) for lg in logs],
    }
    ds = make_dataset(
        samples,
        nominal_params_for(args.plant),
        feature_set=args.features,
        nominal_variant=args.nominal,
        seeds=tuple(seeds),
        model_hash=model_file_hash() if args.plant == "twin" else "analytic-paper",
        source=f"scenarios.onpolicy on the {args.plant} plant: {', '.join(names)}"
        + (" (observed state)" if args.state == "observed" else ""),
        info=info,
    )
    save_dataset(out, ds)
    ok = sum(lg.success for lg in logs)
    print(f"{len(ds)} samples from {len(logs)} runs ({ok} successful) in {wall:.1f} s -> {out}")
    _print_residual_sizes(ds)
    return EXIT_OK


# --------------------------------------------------------------------------- train
def _prepare(ds: Any, feature_set: str | None, variant: str | None, params: Any = None,
             targets: str | None = None, path: Path | None = None) -> Any:  # fmt: skip
    """Re-featurise / re-target a data set from its raw columns if asked; ``targets`` picks
    the target source first (a sensor set's true accelerations; ``UsageError`` naming ``path``
    if the set has none)."""
    if targets is not None:
        try:
            ds = ds.with_targets(targets)
        except ValueError as exc:
            raise UsageError(f"{path or 'data'}: --targets {targets}: {exc}") from None
    if variant is not None and (variant != ds.nominal_variant or params is not None):
        ds = ds.with_nominal(variant, params)
    if feature_set is not None and feature_set != ds.feature_set.name:
        ds = ds.with_feature_set(feature_set)
    return ds


def _pooled(
    paths: list[Path], feature_set: str | None, variant: str | None, targets: str | None = None
) -> Any:
    """One data set from several files: each re-targeted to the first file's nominal model
    (or ``variant``) and re-featurised to its feature set (or ``feature_set``), with the
    target source ``targets`` (or the first file's, which every file must then have), the
    samples stacked; ``info["commands"]`` keeps every file's collect command (the reproduce
    line)."""
    from learning.dataset import make_dataset
    from learning.io import load_dataset
    from learning.samples import Samples

    first = _prepare(load_dataset(paths[0]), feature_set, variant, targets=targets, path=paths[0])
    if len(paths) == 1:
        return first
    parts = [first]
    for p in paths[1:]:
        ds = load_dataset(p)
        if ds.model_hash != first.model_hash:
            raise UsageError(
                f"{p}: plant model {ds.model_hash[:19]} differs from {paths[0]}'s "
                f"{first.model_hash[:19]} (pool data of one plant)"
            )
        if targets is None and ds.target_source != first.target_source:
            raise UsageError(
                f"{p}: {ds.target_source} targets, {paths[0]} {first.target_source} ones "
                "(pass --targets to pool one kind)"
            )
        fs, nv, params = first.feature_set.name, first.nominal_variant, first.nominal_params
        parts.append(_prepare(ds, fs, nv, params, targets=first.target_source, path=p))
    info = {
        "pooled_from": [p.name for p in paths],
        "commands": [d.info.get("command", "") for d in parts],
        "plant": first.info.get("plant", ""),
        "parts": [d.info for d in parts],
    }
    seeds = tuple(s for d in parts for s in d.seeds)
    pooled = make_dataset(
        Samples.concatenate([d.samples for d in parts]),
        first.nominal_params,
        feature_set=first.feature_set,
        nominal_variant=first.nominal_variant,
        seeds=seeds,
        model_hash=first.model_hash,
        source=" + ".join(d.source for d in parts),
        info=info,
        target_source=first.target_source,
    )
    return pooled


def _usable(ds: Any, keep_tw: bool, path: Path, minimum: int) -> Any:
    out = ds if keep_tw else ds.without_training_wheel()
    if len(out) < minimum:
        raise UsageError(
            f"{path}: {len(out)} usable samples "
            f"({len(ds) - len(out)} of {len(ds)} touch the training wheel), need >= {minimum}"
        )
    return out


def _train(argv: list[str]) -> int:
    """Fit one GP per output on a data set; write MODEL.npz and MODEL.report.json."""
    from learning.dataset import TARGET_SOURCES
    from learning.features import FEATURE_SETS
    from learning.gp import GPConfig, fit_dataset
    from learning.io import file_digest, load_dataset, save_model
    from learning.residuals import NOMINAL_VARIANTS

    ap = _Parser(prog=f"{PROG} train", description="fit the GP residual model")
    ap.add_argument("data", nargs="+", metavar="DATA.npz",
                    help="one or more data sets, pooled (re-targeted to the first one's "
                    "nominal model and feature set)")  # fmt: skip
    ap.add_argument("--out", required=True, metavar="MODEL.npz")
    ap.add_argument("--features", choices=tuple(FEATURE_SETS), default=None,
                    help="default: the data file's")  # fmt: skip
    ap.add_argument("--nominal", choices=NOMINAL_VARIANTS, default=None,
                    help="default: the data file's")  # fmt: skip
    ap.add_argument("--targets", choices=TARGET_SOURCES, default=None,
                    help="default: the data file's (true of a sensor file: its true accelerations)")  # fmt: skip
    ap.add_argument("--max-samples", type=_positive_int, default=1000, metavar="N")
    ap.add_argument("--holdout", default=None, metavar="DATA2.npz",
                    help="held-out data (default: a random 20 %% of DATA)")  # fmt: skip
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--store-factors", action="store_true",
                    help="store the Cholesky factors (O(N^2) file) instead of rebuilding them")  # fmt: skip
    ap.add_argument("--keep-training-wheel", action="store_true")
    ap.add_argument("--hyperparameters-from", default=None, metavar="MODEL.npz",
                    help="keep this model's kernel (no optimisation), only condition on DATA")  # fmt: skip
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    out = _out_path(args.out)
    fixed = None
    if args.hyperparameters_from is not None:
        from learning.io import load_model

        source_model = load_model(Path(args.hyperparameters_from))
        fixed = source_model.hyperparameters()
    data_paths = [Path(d) for d in args.data]
    ds = _pooled(data_paths, args.features, args.nominal, args.targets)
    data_path = data_paths[0]
    ds = _usable(ds, args.keep_training_wheel, data_path, 3)
    val = None
    if args.holdout is not None:
        hp = Path(args.holdout)
        hold = load_dataset(hp)
        # the held-out residual is taken against the training data's nominal model
        hold = _prepare(hold, ds.feature_set.name, ds.nominal_variant, ds.nominal_params,
                        targets=ds.target_source, path=hp)  # fmt: skip
        val = _usable(hold, args.keep_training_wheel, hp, 1)
    if not args.quiet:
        n_fit = min(args.max_samples, len(ds) if val is not None else round(0.8 * len(ds)))
        print(f"fitting 3 GPs on {n_fit} points ({ds.feature_set.name} features, "
              f"{ds.nominal_variant} nominal, {ds.target_source} targets) ...",
              file=sys.stderr, flush=True)  # fmt: skip
    cfg = GPConfig(max_points=args.max_samples, seed=args.seed)
    if fixed is not None and tuple(fixed.feature_names) != ds.feature_set.columns:
        raise UsageError(
            f"--hyperparameters-from {args.hyperparameters_from}: its features "
            f"{list(fixed.feature_names)} differ from the data's {list(ds.feature_set.columns)} "
            "(pass --features)"
        )
    fit = fit_dataset(
        ds, cfg, validation=val, drop_training_wheel=not args.keep_training_wheel, fixed=fixed
    )
    commands = ds.info.get("commands") or [ds.info.get("command", "")]
    extra = {
        "command": _command_line("train", argv),
        "data_file": " ".join(p.name for p in data_paths),
        "data_file_sha256": " ".join(file_digest(p) for p in data_paths),
        "data_command": " && ".join(c for c in commands if c),
        "holdout_file": None if args.holdout is None else Path(args.holdout).name,
        "plant": ds.info.get("plant", ""),
        "targets": ds.target_source,
    }
    steps: list[str] = []
    if fixed is not None:  # the kernel's own model first: it has to exist before this fit
        extra["hyperparameters_from"] = Path(args.hyperparameters_from).name
        extra["hyperparameters_from_sha256"] = file_digest(Path(args.hyperparameters_from))
        steps += str(source_model.metadata.extra.get("reproduce", "")).split(" && ")
    steps += [c for c in commands if c]
    if any(steps):
        steps.append(extra["command"])
        # each step once, in order (the kernel's model and this fit share the excitation data)
        extra["reproduce"] = " && ".join(dict.fromkeys(c for c in steps if c))
    model = replace(fit.model, metadata=replace(fit.model.metadata, extra=extra))
    save_model(out, model, store_factors=args.store_factors)
    report = {
        "model": out.name,
        "feature_set": model.feature_set,
        "feature_names": list(model.feature_names),
        "nominal_variant": model.nominal_variant,
        "nominal_params": model.metadata.nominal_params,
        "targets": ds.target_source,
        "n_train": fit.report.n_train,
        "n_holdout": fit.report.n_holdout,
        "holdout": "file " + Path(args.holdout).name if args.holdout else "random 20 % split",
        "fit_time_s": fit.report.fit_time_s,
        "outputs": [asdict(o) for o in fit.report.outputs],
        "warnings": list(fit.report.warnings),
        "metadata": model.metadata.to_json_dict(),
    }
    rp = report_path(out)
    _atomic_write_text(rp, json.dumps(report, indent=2) + "\n")
    print(fit.report.summary())
    for o in fit.report.outputs:
        ls = ", ".join(f"{k} {v:.3g}" for k, v in o.length_scales.items())
        print(f"  {o.name:8s} length scales: {ls}")
    print(f"model -> {out} ({out.stat().st_size / 1024:.0f} KiB), report -> {rp}")
    return EXIT_OK


# --------------------------------------------------------------------------- evaluate
def evaluate_model_on(model: Any, ds: Any, *, keep_tw: bool = False, path: Path | None = None,
                      predictor: Any = None, targets: str | None = None):  # fmt: skip
    """Metrics of ``model`` on ``ds`` (with the target source ``targets``, default its own)
    re-targeted to the model's own nominal model and feature set:
    (``learning.gp.HeldOutMetrics``, the data set used)."""
    from control.params import TruckParams
    from learning.gp import evaluate

    params = TruckParams(**model.metadata.nominal_params) if model.metadata.nominal_params else None
    ds = _prepare(ds, model.feature_set, model.nominal_variant, params, targets=targets, path=path)
    ds = _usable(ds, keep_tw, path or Path("data"), 1)
    return evaluate(model, ds.features, ds.targets, predictor), ds


def _evaluate(argv: list[str]) -> int:
    """Score a model on a data set: rmse of the nominal model and of nominal + GP, 2-sigma
    coverage and NLL per output."""
    from learning.dataset import TARGET_SOURCES
    from learning.io import load_dataset, load_model
    from learning.residuals import TARGET_NAMES, TARGET_UNITS

    ap = _Parser(prog=f"{PROG} evaluate", description="evaluate a GP model on data")
    ap.add_argument("model", metavar="MODEL.npz")
    ap.add_argument("data", metavar="DATA.npz")
    ap.add_argument("--targets", choices=TARGET_SOURCES, default=None,
                    help="score against the data's true-state or sensor targets (default: the "
                    "file's own; true of a sensor file: its true accelerations at the observed features)")  # fmt: skip
    ap.add_argument("--json", action="store_true", help="last line: one JSON object")
    ap.add_argument("--include-training-wheel", action="store_true")
    ap.add_argument("--predictor", choices=("exact", "subset", "lowrank", "sparse"), default="exact",
                    help="the posterior to score: the exact one, or the variance approximations "
                    "and the sparse (FITC) posterior of learning.predictor / learning.sparse")  # fmt: skip
    ap.add_argument("--inducing", type=_positive_int, default=None,
                    help="inducing points per output of --predictor sparse")  # fmt: skip
    args = ap.parse_args(argv)
    model = load_model(Path(args.model))
    from learning.sparse import DEFAULT_INDUCING, make_predictor

    predictor = make_predictor(model, args.predictor, args.inducing or DEFAULT_INDUCING)
    raw = load_dataset(Path(args.data))
    if model.metadata.model_hash and raw.model_hash and model.metadata.model_hash != raw.model_hash:
        print(f"note: {args.data} comes from another plant model than the GP's training data",
              file=sys.stderr)  # fmt: skip
    m, ds = evaluate_model_on(model, raw, keep_tw=args.include_training_wheel, path=Path(args.data),
                              predictor=predictor, targets=args.targets)  # fmt: skip
    print(f"model {args.model}: {model.feature_set} features, {model.nominal_variant} nominal, "
          f"N_train = {model.n_train}; posterior: {args.predictor}"
          f"{f' (M = {predictor.n_inducing})' if args.predictor == 'sparse' else ''}")  # fmt: skip
    trained_on = model.metadata.extra.get("targets", "true")
    print(f"data  {args.data}: {len(ds)} samples used ({len(raw) - len(ds)} training-wheel "
          f"samples left out); {ds.target_source} targets (the GP's: {trained_on})")  # fmt: skip
    print(_frame_line(ds.feature_set))
    print(f"{'output':8s} {'unit':8s} {'rmse nominal':>13s} {'rmse GP':>10s} {'cut':>6s} "
          f"{'cover 2s':>9s} {'NLL':>8s}")  # fmt: skip
    result: dict[str, dict[str, float]] = {}
    for o, (name, unit) in enumerate(zip(TARGET_NAMES, TARGET_UNITS, strict=True)):
        rn, rg = float(m.rmse_nominal[o]), float(m.rmse_gp[o])
        cut = 1.0 - rg / rn if rn > 0 else 0.0
        print(f"{name:8s} {unit:8s} {rn:13.4f} {rg:10.4f} {100 * cut:5.1f}% "
              f"{float(m.coverage_2sigma[o]):9.3f} {float(m.nll[o]):8.3f}")  # fmt: skip
        result[name] = {
            "rmse_nominal": rn,
            "rmse_gp": rg,
            "coverage_2sigma": float(m.coverage_2sigma[o]),
            "nll": float(m.nll[o]),
            "n": len(ds),
        }
    if args.json:
        print(json.dumps(result, sort_keys=False))
    return EXIT_OK


collect = _guard(_collect)
train = _guard(_train)
evaluate = _guard(_evaluate)
