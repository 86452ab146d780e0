"""Characterise a plant's sharp-turn lift for the initiation planner (``control.initiation``).

``skistunt characterise lift --plant twin --seeds 20`` runs the controller's own sharp turn
(four wheels at the entry speed, straight, no obstacles) on randomised plants and measures,
from the cycle the turn begins to the first cycle the truck is balanced again (on two wheels,
|roll - target| < 3 deg and |roll rate| < 10 deg/s), the heading change, the exit position in
the entry pose's frame, the duration and the exit speed. The median over the runs is written
as JSON (``scenarios/data/lift-<plant>.json`` by default, atomically) with the command that
made it; the run whose turn is that median gives the path on the way. ``load_lift_model``
reads it for the runner; a plant without the file is planned with the nominal model's lift.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from control.initiation import LiftModel
from scenarios import results

DATA_DIR = Path(__file__).resolve().parent / "data"
FORMAT = "skistunt-lift-model-v1"
BALANCED_ROLL_ERROR = math.radians(3.0)
BALANCED_ROLL_RATE = math.radians(10.0)


def lift_model_path(plant: str) -> Path:
    return DATA_DIR / f"lift-{plant}.json"


def load_lift_model(plant: str, path: Path | None = None) -> LiftModel | None:
    """The characterised lift of ``plant`` (None where there is no file)."""
    p = path or lift_model_path(plant)
    if not p.exists():
        return None
    data = json.loads(p.read_text())
    if data.get("format") != FORMAT:
        raise ValueError(f"{p}: not a {FORMAT} file")
    m = data["model"]
    return LiftModel(
        entry_speed=float(m["entry_speed"]), turn=float(m["turn"]), forward=float(m["forward"]),
        left=float(m["left"]), duration=float(m["duration"]), exit_speed=float(m["exit_speed"]),
        path_forward=tuple(m["path_forward"]), path_left=tuple(m["path_left"]),
        turn_spread=math.radians(float(data.get("turn_deg_std", 0.0))),
        source=f"characterised: {p.name}",
    )  # fmt: skip


def lift_outcome(tr: dict[str, np.ndarray]) -> dict[str, Any] | None:
    """The lift in one run's trajectory (module docstring), or None if it never lifted and
    balanced."""
    ini = np.flatnonzero(tr["phase_initiate"])
    if len(ini) == 0:
        return None
    i0 = int(ini[0])
    bal = (
        tr["phase_balance"].astype(bool)
        & tr["two_wheel"].astype(bool)
        & (np.abs(tr["roll_observed"] - tr["roll_target"]) < BALANCED_ROLL_ERROR)
        & (np.abs(tr["roll_rate_observed"]) < BALANCED_ROLL_RATE)
    )
    after = np.flatnonzero(bal[i0:])
    if len(after) == 0:
        return None
    i1 = i0 + int(after[0])
    x0, y0, yaw0 = (float(tr[k][i0 - 1 if i0 else 0]) for k in ("x", "y", "yaw"))
    c, s = math.cos(yaw0), math.sin(yaw0)
    dx, dy = tr["x"][i0 - 1 : i1 + 1] - x0, tr["y"][i0 - 1 : i1 + 1] - y0
    fwd, left = dx * c + dy * s, -dx * s + dy * c
    yaw = np.unwrap(tr["yaw"])
    return {
        "entry_speed": float(tr["speed"][max(i0 - 1, 0)]),
        "turn": float(yaw[i1] - yaw[max(i0 - 1, 0)]),
        "forward": float(fwd[-1]),
        "left": float(left[-1]),
        "duration": float(tr["t"][i1] - tr["t"][max(i0 - 1, 0)]),
        "exit_speed": float(tr["speed"][i1]),
        "path_forward": [float(v) for v in fwd[::5]] + [float(fwd[-1])],
        "path_left": [float(v) for v in left[::5]] + [float(left[-1])],
    }


def characterise_lift(plant: str, seeds: int, first_seed: int, out: Path, quiet: bool = False) -> dict[str, Any]:
    """Run the sharp turn on ``seeds`` randomised plants and write the median lift (module
    docstring). Returns the written document."""
    from scenarios.runner import RunOptions, run_scenario
    from scenarios.spec import loads_scenario

    text = f"""
name = "lift-characterisation"
plant = "{plant}"
duration_s = 8.0
[vehicle]
speed_mps = 3.0
[start]
mode = "four-wheel"
[reference]
kind = "free"
[initiation]
kind = "sharp-turn"
start_s = 1.0
[twin]
randomize = true
"""
    spec = loads_scenario(text, "lift-characterisation.toml")
    outcomes = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(first_seed, first_seed + seeds):
            rec = run_scenario(
                spec, RunOptions(plant=plant, seed=seed, out_dir=Path(tmp) / f"s{seed}", use_gp=False, plots=False)
            )
            o = lift_outcome(rec.trajectory)
            if not quiet:
                msg = "no lift" if o is None else f"turn {math.degrees(o['turn']):.0f} deg in {o['duration']:.2f} s"
                print(f"  seed {seed}: {msg}", file=sys.stderr)
            if o is not None:
                outcomes.append(o)
    if not outcomes:
        raise RuntimeError(f"no run lifted and balanced on the {plant} plant")
    keys = ("entry_speed", "turn", "forward", "left", "duration", "exit_speed")
    model: dict[str, Any] = {k: statistics.median(o[k] for o in outcomes) for k in keys}
    typical = min(outcomes, key=lambda o: abs(o["turn"] - model["turn"]))
    model["path_forward"], model["path_left"] = typical["path_forward"], typical["path_left"]
    doc = {
        "format": FORMAT,
        "plant": plant,
        "runs": len(outcomes),
        "seeds": [first_seed, first_seed + seeds - 1],
        "turn_deg_range": [math.degrees(min(o["turn"] for o in outcomes)), math.degrees(max(o["turn"] for o in outcomes))],
        "turn_deg_std": math.degrees(statistics.pstdev(o["turn"] for o in outcomes)),
        "reproduce": f"skistunt characterise lift --plant {plant} --seeds {seeds} --seed {first_seed}",
        "model": model,
    }
    results.atomic_write_text(out, json.dumps(doc, indent=2) + "\n")
    return doc


def main(argv: list[str]) -> int:
    """``skistunt characterise lift --plant P [--seeds N] [--seed S] [--out FILE]``."""
    import argparse

    p = argparse.ArgumentParser(prog="skistunt characterise")
    p.add_argument("what", choices=["lift"])
    p.add_argument("--plant", choices=["analytic", "twin"], default="twin")
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)
    if a.seeds < 1:
        p.error("--seeds must be >= 1")
    out = a.out or lift_model_path(a.plant)
    doc = characterise_lift(a.plant, a.seeds, a.seed, out, a.quiet)
    m = doc["model"]
    print(
        f"{a.plant}: lift turns {math.degrees(m['turn']):.0f} deg (range {doc['turn_deg_range'][0]:.0f}-"
        f"{doc['turn_deg_range'][1]:.0f}) in {m['duration']:.2f} s, exit ({m['forward']:.2f}, {m['left']:.2f}) m "
        f"at {m['exit_speed']:.2f} m/s; {doc['runs']} runs -> {out}"
    )
    return 0
