"""Mismatch sweeps: how the GP and the integral terms carry the controller when the twin is
not the truck the nominal model describes.

    python -m scenarios.mismatch --out DIR [--scene twin-obstacle] [--seeds 10] [--seed 1]
                                 [--jobs 2] [--only NAME,...] [--gp FILE] [--duration S]
                                 [--own-gp [--own-gp-runs N] [--own-gp-rounds R]
                                  [--own-gp-state true|observed]] [--quiet]

Each mismatch (``MISMATCHES``: mass, CoM height, balance-angle calibration, tyre friction,
servo delay) is a twin key of the scenario files set to each of its levels, on top of the
scene's own randomisation, and runs under four controllers: with and without the GP, with
and without the integral terms (``controller.integral``). Every (mismatch, controller) is
one ``skistunt sweep SCENE --grid KEY=LEVELS`` into ``DIR/<controller>/<mismatch>/`` (so
``--resume`` of each sweep is what makes a re-run skip finished cases); ``DIR/mismatch.md``
and ``mismatch.json`` tabulate per level and controller: success, the roll-tracking rms on
two wheels (``summary.json`` ``roll_tracking_rms_deg``, mean over runs), h_min (the geometric
``min_h_geometric``, worst over runs), the runs that used barrier slack, and the runs past the
roll-rate bound. The nominal twin (no mismatch) is the first row.

``--own-gp`` adds two controllers with a GP made for each mismatched truck: the paper's claim is
that the GP learns the error of the truck it drives, and the shipped GP was made on the nominal
twin (randomised), so on a mismatched truck it is another truck's correction. For each level
the GP recipe (``skistunt gp-recipe``, ``scenarios.gp_recipe``) runs on that twin, as a user
would on a new truck: randomised excitation of this twin, then on-policy rounds on it
with the GP in the loop, without the integral terms (``--own-gp-runs`` runs per scenario and
round, at most ``--own-gp-rounds`` fits), into ``DIR/own-gp/<mismatch>-<level>/``.
``--own-gp-state observed`` makes the recipe's data in the frame the controller queries with
(``gp-recipe --state observed``), into ``DIR/own-gp-observed/`` and controllers of their own:
a balance-angle error is an error of the observation, which only that frame shows. Its policy
runs use seeds from ``gp_recipe.RecipeConfig.policy_seed`` on, which the table's seeds must not
reach (the scene is one of the policy's). Each level is then one sweep per controller (its GP
differs per level), into ``DIR/<controller>/<mismatch>/<level>/``.

``--duration S`` runs every case for S seconds instead of the scene's own duration. A mismatch
that moves the balance angle (a phi_G error, a CoM height) narrows the band the truck may
lean in, so it turns slower, and a run the scene's duration cuts short counts as a failure
although nothing unsafe happened: the two durations tell a slower truck from a failed one.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from learning.dataset import STATE_SOURCES, StateSource
from scenarios.results import atomic_write_text


@dataclass(frozen=True)
class Mismatch:
    """One mismatch: ``key`` (as ``--set`` takes it) at each of ``levels`` [``unit``]."""

    name: str
    key: str
    levels: tuple[float, ...]
    unit: str


MISMATCHES: tuple[Mismatch, ...] = (
    Mismatch("nominal", "twin.mass_scale", (1.0,), "x"),
    Mismatch("mass", "twin.mass_scale", (0.8, 1.3), "x"),
    Mismatch("CoM height", "twin.com_height_scale", (0.85, 0.95, 1.05, 1.15), "x"),
    Mismatch("phi_G error", "twin.phi_g_error_deg", (-3.0, 3.0), "deg"),
    Mismatch("friction", "twin.friction", (0.9, 1.3), "mu"),
    Mismatch("servo delay", "twin.servo_delay_s", (0.04, 0.08), "s"),
)


@dataclass(frozen=True)
class Controller:
    """One controller of the table; ``own_gp``: the GP made on each level's twin (``--own-gp``)
    instead of the plant's shipped one."""

    label: str
    gp: bool
    integral: bool
    own_gp: bool = False

    def argv(self) -> list[str]:
        """The sweep's arguments; the integral setting always explicit (unset, it follows
        the GP: ``scenarios.spec.controller_config``)."""
        gp = [] if self.gp else ["--no-gp"]
        return [*gp, "--set", f"controller.integral={'true' if self.integral else 'false'}"]


CONTROLLERS: tuple[Controller, ...] = (
    Controller("GP, integrals", True, True),
    Controller("no GP, integrals", False, True),
    Controller("GP only", True, False),
    Controller("no GP, no integrals", False, False),
)
OWN_GP_CONTROLLERS: tuple[Controller, ...] = (
    Controller("own GP, integrals", True, True, own_gp=True),
    Controller("own GP only", True, False, own_gp=True),
)


@dataclass(frozen=True)
class OwnGp:
    """How ``--own-gp`` makes each level's GP: ``runs`` per policy scenario and round, at most
    ``rounds`` fits after the excitation's (``gp_recipe.RecipeConfig``'s other defaults)."""

    runs: int = 4
    rounds: int = 3
    state: StateSource = "true"  # the recipe's --state: the frame of its data's state columns

    def recipe_argv(self, out: Path, key: str, level: float) -> list[str]:
        """``skistunt gp-recipe`` arguments for the twin with ``key`` = ``level``."""
        return ["--out", str(out), "--runs", str(self.runs), "--rounds-max", str(self.rounds),
                "--set", "controller.integral=false", "--set", f"{key}={level:g}",
                "--state", self.state, "--quiet"]  # fmt: skip

    def controllers(self) -> tuple[Controller, ...]:
        """``OWN_GP_CONTROLLERS``, labelled with the data's state when it is observed (their
        sweeps go to folders of their own)."""
        if self.state == "true":
            return OWN_GP_CONTROLLERS
        return tuple(replace(c, label=c.label.replace("own GP", f"own GP ({self.state} state)"))
                     for c in OWN_GP_CONTROLLERS)  # fmt: skip

    @property
    def root(self) -> str:
        """The folder under DIR of the recipes: ``own-gp``, ``own-gp-observed`` for
        observed-state data (a recipe folder holds one config)."""
        return "own-gp" if self.state == "true" else f"own-gp-{self.state}"

    def folder(self, out: Path, mm: Mismatch, level: float) -> Path:
        """Where the recipe for ``mm`` = ``level`` runs: ``DIR/<root>/<mismatch>-<level>/``."""
        return out / self.root / f"{_slug(mm.name)}-{level:g}"


def own_gp_seed_clash(seed: int, seeds: int, own: OwnGp) -> str | None:
    """Why the table's seeds [seed, seed + seeds) would reach the seeds the recipe's policy
    runs take (``gp_recipe.RecipeConfig.policy_seed_span`` at ``own``'s sizes), or None."""
    from scenarios.gp_recipe import RecipeConfig

    lo, hi = RecipeConfig(runs=own.runs, rounds_max=own.rounds).policy_seed_span()
    if seed <= hi and seed + seeds - 1 >= lo:
        return (f"--seed {seed} --seeds {seeds} reach seeds {lo}-{hi}, which --own-gp's recipe "
                "drives to collect its data: choose seeds outside them")  # fmt: skip
    return None


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text.lower()).strip("-")


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _num(v: str) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def cell_stats(rows: list[dict[str, str]], roll_rate_max_deg_s: float) -> dict[str, Any]:
    """The table's numbers for the runs of one (level, controller)."""
    track = [x for x in (_num(r["roll_tracking_rms_deg"]) for r in rows) if x is not None]
    h = [x for x in (_num(r["min_h_geometric"]) for r in rows) if x is not None]
    rate = [x for x in (_num(r["max_roll_rate_deg_s"]) for r in rows) if x is not None]
    return {
        "runs": len(rows),
        "success": sum(r["success"] == "True" for r in rows),
        "roll_tracking_rms_deg": statistics.fmean(track) if track else None,
        "h_min_worst": min(h) if h else None,
        "h_min_median": statistics.median(h) if h else None,
        "slack_runs": sum((_num(r["slack_cycles"]) or 0) > 0 for r in rows),
        "roll_rate_runs": sum(x > roll_rate_max_deg_s for x in rate),
    }


def _sweep(cli: Any, scene: str, folder: Path, grid: str, seeds: int, seed: int, jobs: int,
           c: Controller, gp: str | None, duration_s: float | None, say: str | None) -> list[dict[str, str]]:  # fmt: skip
    """One ``skistunt sweep`` (finished cases skipped) and its ``sweep.csv`` rows."""
    argv = ["sweep", scene, "--grid", grid, "--seeds", str(seeds), "--seed", str(seed),
            "--jobs", str(jobs), "--no-plots", "--quiet", "--resume", "--out", str(folder), *c.argv()]  # fmt: skip
    if gp is not None and c.gp:
        argv += ["--gp", gp]
    if duration_s is not None:
        argv += ["--set", f"duration_s={duration_s:g}"]
    if say is not None:
        print(f"{say}: skistunt {' '.join(argv)}", file=sys.stderr, flush=True)
    code = cli(argv)
    if code not in (0, 1):  # 1: some run failed its criteria, which the table counts
        raise RuntimeError(f"skistunt {' '.join(argv)} exited {code}")
    return _rows(folder / "sweep.csv")


def own_gp_model(out: Path, mm: Mismatch, level: float, own: OwnGp, quiet: bool) -> Path:
    """The GP the recipe makes on the twin with ``mm.key`` = ``level`` (a finished recipe is
    reused: the recipe skips what exists)."""
    from scenarios.gp_recipe import main as recipe

    folder = own.folder(out, mm, level)
    model = folder / "gp.npz"
    if not model.exists():
        argv = own.recipe_argv(folder, mm.key, level)
        if not quiet:
            print(f"{mm.name} {level:g} {mm.unit}: skistunt gp-recipe {' '.join(argv)}", file=sys.stderr, flush=True)
        code = recipe(argv)
        if code != 0 or not model.exists():
            raise RuntimeError(f"skistunt gp-recipe {' '.join(argv)} exited {code}")
    return model


def run_table(scene: str, out: Path, seeds: int, seed: int, jobs: int, only: set[str] | None,
              quiet: bool, gp: str | None = None, duration_s: float | None = None,
              own: OwnGp | None = None) -> dict[str, Any]:  # fmt: skip
    """Run every sweep (skipping finished cases) and return the table (``mismatch.json``);
    ``duration_s``: every run's duration [s] (None: the scene's); ``own``: add its
    ``controllers`` with a GP made on each level's twin (module docstring)."""
    from control.config import ControllerConfig
    from scenarios.cli import main as cli

    rate_max = math.degrees(ControllerConfig().safety.roll_rate_max)
    controllers = CONTROLLERS + (own.controllers() if own is not None else ())
    table: dict[str, Any] = {"scene": scene, "seeds": seeds, "seed": seed, "gp": gp or "default",
                             "duration_s": duration_s, "roll_rate_max_deg_s": rate_max,
                             "own_gp": None if own is None else asdict(own),
                             "controllers": [asdict(c) for c in controllers], "rows": []}  # fmt: skip
    for mm in MISMATCHES:
        if only is not None and mm.name not in only:
            continue
        rows: dict[str, list[dict[str, str]]] = {}
        for c in CONTROLLERS:
            grid = f"{mm.key}={','.join(str(v) for v in mm.levels)}"
            say = None if quiet else f"{mm.name} / {c.label}"
            rows[c.label] = _sweep(cli, scene, out / _slug(c.label) / _slug(mm.name), grid, seeds, seed,
                                   jobs, c, gp, duration_s, say)  # fmt: skip
        for level in mm.levels:
            row: dict[str, Any] = {"mismatch": mm.name, "key": mm.key, "level": level, "unit": mm.unit}
            for c in CONTROLLERS:
                runs = [r for r in rows[c.label] if _num(r.get(mm.key, "")) == level]
                row[c.label] = cell_stats(runs, rate_max)
            if own is not None:
                model = own_gp_model(out, mm, level, own, quiet)
                row["own_gp_model"] = str(model)
                for c in own.controllers():
                    folder = out / _slug(c.label) / _slug(mm.name) / f"{level:g}"
                    say = None if quiet else f"{mm.name} {level:g} / {c.label}"
                    runs = _sweep(cli, scene, folder, f"{mm.key}={level}", seeds, seed, jobs, c,
                                  str(model), duration_s, say)  # fmt: skip
                    row[c.label] = cell_stats(runs, rate_max)
            table["rows"].append(row)
    return table


def _fmt(v: Any, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def table_markdown(table: dict[str, Any]) -> str:
    """Two tables (with, without the integral terms), GP beside no GP."""
    runs_for = "the scene's duration" if table.get("duration_s") is None else f"{table['duration_s']:g} s"
    lines = [f"# Mismatch sweeps: {table['scene']}, {table['seeds']} seeds from {table['seed']}, {runs_for}", ""]
    lines.append(
        "success; roll-tracking rms [deg] (mean over runs); h_min worst [m^2]; runs with "
        f"slack; runs past {table['roll_rate_max_deg_s']:.0f} deg/s. Command: "
        "`python -m scenarios.mismatch`."
    )
    controllers = [Controller(**c) for c in table.get("controllers", [asdict(c) for c in CONTROLLERS])]
    if table.get("own_gp") is not None:
        own = OwnGp(**table["own_gp"])
        lines.append(
            "\n\"own GP\": a GP the recipe made on that level's twin (`--own-gp`; the models are "
            f"`{own.root}/<mismatch>-<level>/gp.npz`, data in the {own.state} state); \"GP\": the plant's "
            "shipped GP, made on the nominal twin."
        )
    for integral in (True, False):
        pair = [c for c in controllers if c.integral == integral]
        lines += ["", f"## {'With' if integral else 'Without'} the integral terms", ""]
        head = ["mismatch", "level"]
        for c in pair:
            head += [f"{c.label}: success", "roll rms", "h_min", "slack", "rate"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for row in table["rows"]:
            cells = [row["mismatch"], f"{row['level']:g} {row['unit']}"]
            for c in pair:
                s = row[c.label]
                cells += [f"{s['success']}/{s['runs']}", _fmt(s["roll_tracking_rms_deg"]),
                          _fmt(s["h_min_worst"]), str(s["slack_runs"]), str(s["roll_rate_runs"])]  # fmt: skip
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scenarios.mismatch", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--scene", default="twin-obstacle")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default=None, help="comma-separated mismatch names")
    ap.add_argument("--gp", default=None, help="the GP file of the GP rows (default: the plant's)")
    ap.add_argument("--duration", type=float, default=None, metavar="S",
                    help="every run's duration [s] (default: the scene's)")  # fmt: skip
    ap.add_argument("--own-gp", action="store_true",
                    help="add controllers with a GP the recipe makes on each level's twin")  # fmt: skip
    ap.add_argument("--own-gp-runs", type=int, default=OwnGp.runs, metavar="N",
                    help="--own-gp: policy runs per scenario and round")  # fmt: skip
    ap.add_argument("--own-gp-rounds", type=int, default=OwnGp.rounds, metavar="R",
                    help="--own-gp: at most this many on-policy fits")  # fmt: skip
    ap.add_argument("--own-gp-state", choices=STATE_SOURCES, default=OwnGp.state,
                    help="--own-gp: the recipe's --state (observed: the data in the frame the "
                    "controller queries with, so a calibration error can be learnt)")  # fmt: skip
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    names = {m.name for m in MISMATCHES}
    only = None if args.only is None else {s.strip() for s in args.only.split(",")}
    if only is not None and not only <= names:
        ap.error(f"--only: unknown {sorted(only - names)}; known: {', '.join(sorted(names))}")
    if args.seeds < 1 or args.jobs < 1:
        ap.error("--seeds and --jobs must be >= 1")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        ap.error(f"--duration must be a finite number of seconds > 0, got {args.duration:g}")
    own = None
    if args.own_gp:
        if args.own_gp_runs < 1 or args.own_gp_rounds < 1:
            ap.error("--own-gp-runs and --own-gp-rounds must be >= 1")
        own = OwnGp(runs=args.own_gp_runs, rounds=args.own_gp_rounds, state=args.own_gp_state)
        clash = own_gp_seed_clash(args.seed, args.seeds, own)
        if clash is not None:
            ap.error(clash)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = run_table(args.scene, out, args.seeds, args.seed, args.jobs, only, args.quiet, args.gp,
                      args.duration, own)  # fmt: skip
    table["mismatches"] = [asdict(m) for m in MISMATCHES]
    atomic_write_text(out / "mismatch.json", json.dumps(table, indent=2) + "\n")
    md = table_markdown(table)
    atomic_write_text(out / "mismatch.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
