"""``skistunt gp-recipe``: the twin's GP by data aggregation with the GP in the loop.

A GP fitted on excitation data alone extrapolates where the controller drives
(``scenarios.onpolicy``); one round of on-policy data collected *without* the GP still
leaves the GP's own closed loop unseen, so the states a GP-driven controller visits are the
ones its fit knows least. The recipe closes that loop in rounds (data aggregation, DAgger):

    round 0   excitation data E (randomised twins, seed ``excitation_seed``) -> GP_0, the
              kernel's hyperparameters fitted on ``kernel_samples`` points of E
    round r   D_r = on-policy samples of ``policy`` driven by the controller with GP_{r-1}
              (``overrides``, by default without the integral terms, so that the GP is the
              controller's only correction and its errors show in the states it visits),
              seeds ``policy_seed + 100 (r - 1)``; GP_{r-1} is scored on D_r (data it has
              not seen, from its own loop); GP_r = GP_0's kernel conditioned on
              E + D_1 + ... + D_r (at most ``max_samples`` points, a seeded random subset)

The twin keys of ``overrides`` (``twin.KEY=VALUE``: a mismatched truck) reach E and H too:
a GP made for a truck learns and is scored on that truck's excitation, not a nominal one's.

``state``: the frame of the data's state columns. ``"true"`` (the default): the twin's true
state. ``"observed"``: the observation the controller queries the GP with, in every data
set: E and H are collected with sensor targets (``collect --targets sensor``, whose files
keep the true accelerations beside) and D_r with ``--state observed``, and every fit and
score takes the true accelerations (``--targets true``) at the observed state. Only in this
frame can a GP learn an observation error such as a miscalibrated balance angle
(``scenarios.onpolicy``).

The recipe stops when a round's on-policy roll_dd error ratio (GP rmse / nominal rmse on its own
loop's data: each round's data differ, and the ratio is what the GP leaves of the nominal
model's error there) is not ``min_gain`` (relative) below the previous round's, or after
``rounds_max`` fits; the shipped model is the round with the least ratio. Every model is also scored on other-seed randomised excitation
data H (``heldout_seed``), the issue's held-out test.

Each step is the ``skistunt collect`` / ``train`` command a user would type (so every data
file and model carries its own command), run in-process; ``DIR/recipe.json`` is rewritten
atomically after every step (config, the rounds so far, the choice), so an interrupted run
leaves a valid record, and a re-run with the same config skips what exists. The chosen model
is written to ``DIR/gp.npz`` (and ``--ship PATH``) with the recipe and its command in
``metadata.extra``.

    skistunt gp-recipe --out DIR [--rounds-max R] [--runs N] [--samples N]
                       [--excitation-samples N] [--kernel-samples N] [--max-samples N]
                       [--features NAME] [--set KEY=VALUE ...] [--min-gain G]
                       [--duration-s T] [--state true|observed] [--ship PATH] [--quiet]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from learning.dataset import STATE_SOURCES, StateSource
from scenarios.gp_adapter import PLANT_FEATURE_SETS
from scenarios.results import atomic_write_bytes, atomic_write_text

PROG = "skistunt"
POLICY = ("twin-slalom", "twin-obstacle", "twin-circle", "twin-sharp-turn", "twin-ramp")


@dataclass(frozen=True)
class RecipeConfig:
    """The recipe (module docstring); sizes in samples, seeds as in ``skistunt collect``."""

    excitation_samples: int = 1250
    excitation_seed: int = 0
    heldout_samples: int = 1000
    heldout_seed: int = 1
    kernel_samples: int = 1000
    # With the steer rate: on the twin the roll residual's largest part is the yaw
    # acceleration the steer rate drives (the x_G term the paper's nominal drops); without
    # it the excitation's roll residual is noise to the GP (a fit on E + D_0 without it cut
    # the held-out roll_dd error by 7 %). The controller asks each state at its own steer
    # rate (controller.gp_steer_rate). Heading-free (``causal_body``): nothing the twin's GP
    # learns may turn with the heading, for the twin's floor does not.
    features: str = PLANT_FEATURE_SETS["twin"]
    policy: tuple[str, ...] = POLICY
    runs: int = 8  # per scenario and round
    policy_seed: int = 1000
    samples: int = 2500  # per round, a seeded random subset of the runs' samples
    overrides: tuple[str, ...] = ("controller.integral=false",)
    max_samples: int = 2500
    rounds_max: int = 4
    min_gain: float = 0.05
    duration_s: float | None = None  # None: each scenario's own
    state: StateSource = "true"  # the data's state columns (module docstring)

    @property
    def twin_overrides(self) -> tuple[str, ...]:
        """The ``twin.*`` keys of ``overrides``: the truck, for E and H as for D_r."""
        return tuple(o for o in self.overrides if o.partition("=")[0].strip().startswith("twin."))

    @property
    def targets(self) -> str | None:
        """The target source every fit and score pools (None: each file's own)."""
        return "true" if self.state == "observed" else None

    @classmethod
    def recorded(cls, config: dict[str, Any]) -> RecipeConfig:
        """The config a ``recipe.json`` (or a model's ``metadata.extra``) records; a key the
        record lacks (a field added later) takes its default, the value every recipe run
        before it had. ``ValueError`` for a key the config does not have."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(config) - names)
        if unknown:
            raise ValueError(f"recipe config: unknown key(s) {', '.join(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in config.items()})

    def policy_seed_of(self, r: int) -> int:
        """The first seed of round r's on-policy runs (r >= 1; its runs take ``runs`` seeds)."""
        return self.policy_seed + 100 * (r - 1)

    def policy_seed_span(self) -> tuple[int, int]:
        """(first, last) seed any round's on-policy runs may take: rounds 1 .. rounds_max + 1
        (the last model is scored on one more round of its own loop)."""
        return self.policy_seed, self.policy_seed_of(self.rounds_max + 1) + self.runs - 1

    def __post_init__(self) -> None:
        for name in ("excitation_samples", "heldout_samples", "kernel_samples", "runs",
                     "samples", "max_samples", "rounds_max"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.min_gain < 1.0:
            raise ValueError(f"min_gain must lie in [0, 1), got {self.min_gain}")
        if not self.policy:
            raise ValueError("policy: give at least one scenario")
        if self.duration_s is not None and not self.duration_s > 1.0:
            raise ValueError(f"duration_s must be > 1 s, got {self.duration_s}")
        if self.state not in STATE_SOURCES:
            raise ValueError(f"state must be one of {', '.join(STATE_SOURCES)}, got {self.state!r}")


@dataclass
class RoundRecord:
    """One model of the recipe and its scores (roll_dd rmse in rad/s^2)."""

    round: int
    model: str
    n_train: int
    data: list[str] = field(default_factory=list)
    heldout: dict[str, Any] = field(default_factory=dict)  # metrics on H
    onpolicy: dict[str, Any] | None = None  # metrics on D_{round+1}, its own loop
    onpolicy_runs: dict[str, Any] | None = None  # success / outcomes of that collection


def _metrics(model_path: Path, data_path: Path, targets: str | None = None) -> dict[str, Any]:
    """Per output: rmse of the nominal model and of nominal + GP, the cut, 2-sigma
    coverage (exact posterior, the observation noise included), against the data's
    ``targets`` (None: its own)."""
    from learning.io import load_dataset, load_model
    from learning.residuals import TARGET_NAMES
    from scenarios.learning_cli import evaluate_model_on

    m, ds = evaluate_model_on(load_model(model_path), load_dataset(data_path), path=data_path,
                              targets=targets)  # fmt: skip
    out: dict[str, Any] = {"n": len(ds)}
    for o, name in enumerate(TARGET_NAMES):
        rn, rg = float(m.rmse_nominal[o]), float(m.rmse_gp[o])
        out[name] = {
            "rmse_nominal": rn,
            "rmse_gp": rg,
            "cut": 1.0 - rg / rn if rn > 0 else 0.0,
            "coverage_2sigma": float(m.coverage_2sigma[o]),
        }
    return out


def _ratio(rec: RoundRecord) -> float:
    """rmse of nominal + GP over rmse of the nominal model, roll_dd, on the round's own loop."""
    assert rec.onpolicy is not None
    m = rec.onpolicy["roll_dd"]
    return m["rmse_gp"] / m["rmse_nominal"] if m["rmse_nominal"] > 0 else 1.0


class Recipe:
    """Runs the recipe into ``out`` (module docstring); ``log`` takes the progress lines."""

    def __init__(self, cfg: RecipeConfig, out: Path, command: str, quiet: bool = False) -> None:
        self.cfg, self.out, self.command, self.quiet = cfg, out, command, quiet
        self.rounds: list[RoundRecord] = []
        self.stop_reason = ""
        self.chosen: int | None = None
        self._t0 = time.perf_counter()

    # ------------------------------------------------------------------ steps
    def _say(self, line: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self._t0:7.1f} s] {line}", file=sys.stderr, flush=True)

    def _cli(self, command: str, argv: list[str], target: Path) -> None:
        """One ``skistunt`` learning command, its output kept in DIR/recipe.log; skipped
        when ``target`` exists from an earlier run of the same recipe."""
        if target.exists():
            self._say(f"{target.name}: exists, kept")
            return
        from scenarios import learning_cli

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            code = getattr(learning_cli, command)(argv)
        with open(self.out / "recipe.log", "a") as f:
            f.write(f"$ {PROG} {command} {shlex.join(argv)}\n{buf.getvalue()}\n")
        if code != 0:
            last = buf.getvalue().strip().splitlines()[-1:] or [""]
            raise RecipeError(f"{PROG} {command} failed (exit {code}): {last[0]}")

    def _record(self) -> None:
        record = {
            "command": self.command,
            "config": asdict(self.cfg),
            "rounds": [asdict(r) for r in self.rounds],
            "stop_reason": self.stop_reason,
            "chosen_round": self.chosen,
        }
        atomic_write_text(self.out / "recipe.json", json.dumps(record, indent=2) + "\n")

    def _collect_policy(self, r: int, gp: Path) -> tuple[Path, dict[str, Any]]:
        cfg = self.cfg
        path = self.out / f"onpolicy-{r}.npz"
        sets = list(cfg.overrides) + ([f"duration_s={cfg.duration_s}"] if cfg.duration_s else [])
        argv = [
            "--plant", "twin", "--policy", ",".join(cfg.policy), "--runs", str(cfg.runs),
            "--seed", str(cfg.policy_seed_of(r)), "--samples", str(cfg.samples),
            "--gp", str(gp), "--features", cfg.features, "--state", cfg.state, "--quiet",
            "--out", str(path),
        ]  # fmt: skip
        for s in sets:
            argv += ["--set", s]
        self._cli("collect", argv, path)
        from learning.io import load_dataset

        runs = load_dataset(path).info.get("runs", [])
        outcomes: dict[str, int] = {}
        for run in runs:
            outcomes[run["outcome"]] = outcomes.get(run["outcome"], 0) + 1
        # the loop's own figures beside the outcomes: the offline error does not rank GPs
        # the way the closed loop does (docs/learning.md, "Ranked by the loop")
        tracking = [x["roll_tracking_rms_deg"] for x in runs if x.get("roll_tracking_rms_deg") is not None]
        h_geo = [x["min_h_geometric"] for x in runs if x.get("min_h_geometric") is not None]
        summary = {"runs": len(runs), "success": sum(bool(x["success"]) for x in runs),
                   "outcomes": outcomes,
                   "roll_tracking_rms_deg_mean": sum(tracking) / len(tracking) if tracking else None,
                   "min_h_geometric_worst": min(h_geo) if h_geo else None}  # fmt: skip
        return path, summary

    def _train(self, r: int, data: list[Path], kernel: Path | None) -> Path:
        cfg = self.cfg
        path = self.out / f"gp-{r}.npz"
        argv = [str(p) for p in data] + ["--features", cfg.features, "--quiet", "--out", str(path)]
        if cfg.targets is not None:
            argv += ["--targets", cfg.targets]
        if kernel is None:
            argv += ["--max-samples", str(cfg.kernel_samples)]
        else:
            argv += ["--max-samples", str(cfg.max_samples), "--hyperparameters-from", str(kernel)]
        self._cli("train", argv, path)
        return path

    # ------------------------------------------------------------------ the loop
    def run(self) -> Path:
        cfg, out = self.cfg, self.out
        out.mkdir(parents=True, exist_ok=True)
        self._record()
        ex, ho = out / "excitation.npz", out / "heldout.npz"
        for path, n, seed in ((ex, cfg.excitation_samples, cfg.excitation_seed),
                              (ho, cfg.heldout_samples, cfg.heldout_seed)):  # fmt: skip
            argv = ["--plant", "twin", "--randomize", "--samples", str(n), "--seed", str(seed),
                    "--features", cfg.features, "--quiet", "--out", str(path)]  # fmt: skip
            if cfg.state == "observed":
                argv += ["--targets", "sensor"]
            for o in cfg.twin_overrides:
                argv += ["--set", o]
            self._cli("collect", argv, path)
        self._say("excitation and held-out data collected")
        gp0 = self._train(0, [ex], None)
        data = [ex]
        model = gp0
        for r in range(1, cfg.rounds_max + 2):
            rec = self._new_round(r - 1, model, data, ho)
            d_r, runs = self._collect_policy(r, model)
            rec.onpolicy, rec.onpolicy_runs = _metrics(model, d_r, cfg.targets), runs
            self._record()
            e = _ratio(rec)
            self._say(
                f"GP_{r - 1}: on-policy roll_dd rmse {rec.onpolicy['roll_dd']['rmse_gp']:.3f} (cut "
                f"{100 * rec.onpolicy['roll_dd']['cut']:.1f} %), held-out cut "
                f"{100 * rec.heldout['roll_dd']['cut']:.1f} %; its loop {runs['success']}/{runs['runs']}"
                + (f", roll tracking {runs['roll_tracking_rms_deg_mean']:.2f} deg"
                   if runs.get("roll_tracking_rms_deg_mean") is not None else "")
            )
            if len(self.rounds) >= 2:
                prev = _ratio(self.rounds[-2])
                if e > (1.0 - cfg.min_gain) * prev:
                    self.stop_reason = (
                        f"round {r - 1}'s on-policy roll_dd error ratio {e:.4f} is not "
                        f"{cfg.min_gain:.0%} below round {r - 2}'s {prev:.4f}"
                    )
                    break
            if r > cfg.rounds_max:
                self.stop_reason = f"rounds_max = {cfg.rounds_max} fits"
                break
            data = [*data, d_r]
            model = self._train(r, data, gp0)
        best = min(self.rounds, key=_ratio)
        self.chosen = best.round
        self._record()
        chosen = self._finish(out / best.model)
        self._say(f"chosen GP_{best.round} ({self.stop_reason}) -> {chosen}")
        return chosen

    def _new_round(self, r: int, model: Path, data: list[Path], ho: Path) -> RoundRecord:
        from learning.io import load_model

        n = load_model(model).n_train
        rec = RoundRecord(round=r, model=model.name, n_train=n, data=[p.name for p in data],
                          heldout=_metrics(model, ho, self.cfg.targets))  # fmt: skip
        self.rounds.append(rec)
        self._record()
        return rec

    def _finish(self, model_path: Path) -> Path:
        """DIR/gp.npz: the chosen model with the recipe in ``metadata.extra``."""
        from learning.io import load_model, save_model

        m = load_model(model_path)
        extra = dict(m.metadata.extra)
        extra["recipe"] = {
            "config": asdict(self.cfg),
            "chosen_round": self.chosen,
            "stop_reason": self.stop_reason,
            "rounds": [asdict(r) for r in self.rounds],
        }
        extra["reproduce"] = self.command
        final = replace(m, metadata=replace(m.metadata, extra=extra))
        path = self.out / "gp.npz"
        save_model(path, final, store_factors=False)
        return path


class RecipeError(RuntimeError):
    """A step of the recipe failed (its command's last line says why)."""


def _parser() -> argparse.ArgumentParser:
    from scenarios.learning_cli import _Parser

    d = RecipeConfig()
    ap = _Parser(prog=f"{PROG} gp-recipe", description="the twin's GP by data aggregation "
                 "with the GP in the loop (scenarios.gp_recipe)")  # fmt: skip
    ap.add_argument("--out", required=True, metavar="DIR")
    ap.add_argument("--rounds-max", type=int, default=d.rounds_max)
    ap.add_argument("--runs", type=int, default=d.runs, help="runs per scenario and round")
    ap.add_argument("--samples", type=int, default=d.samples, help="on-policy samples per round")
    ap.add_argument("--excitation-samples", type=int, default=d.excitation_samples)
    ap.add_argument("--heldout-samples", type=int, default=d.heldout_samples)
    ap.add_argument("--kernel-samples", type=int, default=d.kernel_samples)
    ap.add_argument("--max-samples", type=int, default=d.max_samples)
    ap.add_argument("--features", default=d.features)
    ap.add_argument("--policy", default=",".join(d.policy), metavar="SCENARIO[,SCENARIO...]")
    ap.add_argument("--set", dest="overrides", action="append", default=None, metavar="KEY=VALUE",
                    help=f"controller of the on-policy runs (default: {' '.join(d.overrides)}; "
                    "--set none for the defaults)")  # fmt: skip
    ap.add_argument("--min-gain", type=float, default=d.min_gain)
    ap.add_argument("--duration-s", type=float, default=None)
    ap.add_argument("--state", choices=STATE_SOURCES, default=d.state,
                    help="the data's state columns: the twin's true state, or the observation "
                    "the controller queries with (every data set; the accelerations are true)")  # fmt: skip
    ap.add_argument("--ship", default=None, metavar="PATH", help="also write the chosen model here")
    ap.add_argument("--quiet", action="store_true")
    return ap


def _recipe(argv: list[str]) -> int:
    from learning.features import FEATURE_SETS
    from scenarios.learning_cli import EXIT_OK, UsageError

    args = _parser().parse_args(argv)
    if args.features not in FEATURE_SETS:
        raise UsageError(f"--features {args.features}: unknown; known: {', '.join(FEATURE_SETS)}")
    overrides = (
        RecipeConfig().overrides
        if args.overrides is None
        else tuple(s for s in args.overrides if s != "none")
    )
    try:
        cfg = RecipeConfig(
            excitation_samples=args.excitation_samples, heldout_samples=args.heldout_samples,
            kernel_samples=args.kernel_samples, features=args.features,
            policy=tuple(n.strip() for n in args.policy.split(",") if n.strip()),
            runs=args.runs, samples=args.samples, overrides=overrides,
            max_samples=args.max_samples, rounds_max=args.rounds_max, min_gain=args.min_gain,
            duration_s=args.duration_s, state=args.state,
        )  # fmt: skip
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    from scenarios.onpolicy import policy_specs

    policy_specs(cfg.policy, cfg.overrides)  # bad scenario names or keys fail before any run
    out = Path(args.out)
    old = out / "recipe.json"
    if old.exists():
        prev = json.loads(old.read_text()).get("config")
        try:
            same = prev is None or RecipeConfig.recorded(prev) == cfg
        except (TypeError, ValueError):
            same = False
        if not same:
            raise UsageError(f"{out}: holds a recipe with another config; use a new --out")
    command = f"{PROG} gp-recipe {shlex.join(argv)}"
    try:
        chosen = Recipe(cfg, out, command, quiet=args.quiet).run()
    except RecipeError as exc:
        print(f"{PROG}: gp-recipe: {exc}", file=sys.stderr)
        return 1
    if args.ship:
        ship = atomic_write_bytes(Path(args.ship), chosen.read_bytes())
        print(f"shipped -> {ship}")
    print(f"model -> {chosen}; rounds: {out / 'recipe.json'}")
    return EXIT_OK


def main(argv: list[str]) -> int:
    from scenarios.learning_cli import _guard

    return int(_guard(_recipe)(argv))
