"""Mismatch sweeps: how the GP and the integral terms carry the controller when the twin is
not the truck the nominal model describes.

    python -m scenarios.mismatch --out DIR [--scene twin-obstacle] [--seeds 10] [--seed 1]
                                 [--jobs 2] [--only NAME,...] [--gp FILE] [--duration S] [--quiet]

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
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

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
    """One of the four controllers of the table."""

    label: str
    gp: bool
    integral: bool

    def argv(self) -> list[str]:
        out = [] if self.gp else ["--no-gp"]
        return out + ([] if self.integral else ["--set", "controller.integral=false"])


CONTROLLERS: tuple[Controller, ...] = (
    Controller("GP, integrals", True, True),
    Controller("no GP, integrals", False, True),
    Controller("GP only", True, False),
    Controller("no GP, no integrals", False, False),
)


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


def run_table(scene: str, out: Path, seeds: int, seed: int, jobs: int, only: set[str] | None,
              quiet: bool, gp: str | None = None, duration_s: float | None = None) -> dict[str, Any]:  # fmt: skip
    """Run every sweep (skipping finished cases) and return the table (``mismatch.json``);
    ``duration_s``: every run's duration [s] (None: the scene's)."""
    from control.config import ControllerConfig
    from scenarios.cli import main as cli

    rate_max = math.degrees(ControllerConfig().safety.roll_rate_max)
    table: dict[str, Any] = {"scene": scene, "seeds": seeds, "seed": seed, "gp": gp or "default",
                             "duration_s": duration_s, "roll_rate_max_deg_s": rate_max, "rows": []}  # fmt: skip
    for mm in MISMATCHES:
        if only is not None and mm.name not in only:
            continue
        cells: dict[str, dict[str, Any]] = {}
        for c in CONTROLLERS:
            folder = out / _slug(c.label) / _slug(mm.name)
            argv = ["sweep", scene, "--grid", f"{mm.key}={','.join(str(v) for v in mm.levels)}",
                    "--seeds", str(seeds), "--seed", str(seed), "--jobs", str(jobs),
                    "--no-plots", "--quiet", "--resume", "--out", str(folder), *c.argv()]  # fmt: skip
            if gp is not None and c.gp:
                argv += ["--gp", gp]
            if duration_s is not None:
                argv += ["--set", f"duration_s={duration_s:g}"]
            if not quiet:
                print(f"{mm.name} / {c.label}: skistunt {' '.join(argv)}", file=sys.stderr, flush=True)
            code = cli(argv)
            if code not in (0, 1):  # 1: some run failed its criteria, which the table counts
                raise RuntimeError(f"skistunt {' '.join(argv)} exited {code}")
            cells[c.label] = {"rows": _rows(folder / "sweep.csv"), "dir": str(folder)}
        for level in mm.levels:
            row: dict[str, Any] = {"mismatch": mm.name, "key": mm.key, "level": level, "unit": mm.unit}
            for c in CONTROLLERS:
                runs = [r for r in cells[c.label]["rows"] if _num(r.get(mm.key, "")) == level]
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
    for integral in (True, False):
        pair = [c for c in CONTROLLERS if c.integral == integral]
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
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = run_table(args.scene, out, args.seeds, args.seed, args.jobs, only, args.quiet, args.gp, args.duration)
    table["mismatches"] = [asdict(m) for m in MISMATCHES]
    atomic_write_text(out / "mismatch.json", json.dumps(table, indent=2) + "\n")
    md = table_markdown(table)
    atomic_write_text(out / "mismatch.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
