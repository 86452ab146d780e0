"""Sweeps over folders and grids, resume, the table's aggregates (fake runs: no plant)."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest

from scenarios.cli import main
from scenarios.scenes import write_random_scenes
from scenarios.spec import load_scenario
from scenarios.sweep import (
    arrival_stats,
    build_cases,
    grid_axes,
    parse_grid,
    run_sweep,
    split_values,
)
from scenarios.workers import RunSettings

try:
    import test_scenarios_fakes as fakes
except ImportError:  # pragma: no cover
    from tests import test_scenarios_fakes as fakes


def rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def scenes_folder(tmp_path: Path, n: int = 3) -> Path:
    folder = tmp_path / "scenes"
    write_random_scenes(folder, "analytic", n, 5)
    return folder


def scene_specs(folder: Path) -> list[tuple[str, Any]]:
    """The folder's scenes without obstacles: the fakes drive straight through them."""
    return [(p.stem, load_scenario(p, ["obstacles=[]"])) for p in sorted(folder.glob("*.toml"))]


def test_grid_values_split_at_top_level_commas() -> None:
    assert split_values("1, [2, 3], 'a,b', {x = 1, y = 2}") == [
        "1", "[2, 3]", "'a,b'", "{x = 1, y = 2}",
    ]  # fmt: skip
    axis = parse_grid("controller.kp=20,35")
    assert axis.key == "controller.kp" and axis.values == ("20", "35")
    assert axis.label("35") == "controller.kp=35"
    axes = grid_axes([1, 5], [2.0], [axis])
    assert [a.key for a in axes] == ["controller.horizon", "vehicle.speed_mps", "controller.kp"]


def test_grid_is_a_cross_product_with_seeds(tmp_path: Path, fake_runner) -> None:
    out = tmp_path / "out"
    argv = ["sweep", "paper-a", "--grid", "controller.kp=20,35", "--grid",
            "safety.roll_max_deg=8,10", "--seeds", "2", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    assert len(fake_runner.calls) == 8
    got = {(s.controller["kp"], s.safety.roll_max_deg, o.seed) for s, o in fake_runner.calls}
    assert got == {(kp, r, s) for kp in (20, 35) for r in (8.0, 10.0) for s in (0, 1)}
    table = rows(out / "sweep.csv")
    assert [r["controller.kp"] for r in table] == ["20"] * 4 + ["35"] * 4
    assert table[0]["case"] == "H5-v2.5-controller.kp=20-safety.roll_max_deg=8-s0"
    assert (out / table[0]["case"] / "summary.json").is_file()
    summary = json.loads((out / table[0]["case"] / "summary.json").read_text())
    assert summary["host"] and summary["case"] == table[0]["case"]


def test_folder_sweep_table_per_scene_and_in_aggregate(tmp_path: Path) -> None:
    folder = scenes_folder(tmp_path)
    specs = scene_specs(folder)
    cases = build_cases(specs, [], [0, 1, 2], folder=True)
    res = run_sweep(cases, tmp_path / "out", RunSettings(), run_fn=fakes.truncating_run_fn)
    table = rows(res.csv_path)
    assert [r["scene"] for r in table] == [s for s, _ in specs for _ in range(3)]
    assert table[0]["case"] == f"scene-000/H5-v{specs[0][1].vehicle.speed_mps:g}-s0"
    # odd seeds stop half-way: one of three per scene fails, with its reason
    assert [r["success"] for r in table] == ["True", "False", "True"] * 3
    assert {r["failure_reason"] for r in table if r["success"] == "False"} == {"goal-not-reached"}
    md = res.markdown
    for scene, _ in specs:
        assert f"| {scene} |" in md
    assert "| **all** |" in md and "| 6/9 |" in md
    assert md.count("goal-not-reached") == 3  # every failure listed
    # the arrival ratio over successful runs only
    ok = [r for r in res.rows if r["success"]]
    med, p90 = arrival_stats(res.rows)
    assert med == pytest.approx(sorted(r["arrival_ratio"] for r in ok)[len(ok) // 2])
    assert med <= p90
    assert f"{med:.2f}" in md


def test_arrival_stats_ignore_failures() -> None:
    rs: list[dict[str, Any]] = [
        {"success": True, "arrival_ratio": 1.0},
        {"success": True, "arrival_ratio": 2.0},
        {"success": True, "arrival_ratio": 3.0},
        {"success": False, "arrival_ratio": 100.0},
        {"success": True, "arrival_ratio": None},
    ]
    assert arrival_stats(rs) == (pytest.approx(2.0), pytest.approx(2.8))
    assert arrival_stats([{"success": False}]) == (None, None)


class Interrupt:
    """A run function that stops the sweep (Ctrl-C) when asked for its k-th run."""

    def __init__(self, k: int) -> None:
        self.k, self.calls = k, 0

    def __call__(self, spec, options):
        self.calls += 1
        if self.calls == self.k:
            raise KeyboardInterrupt
        return fakes.truncating_run_fn(spec, options)


def test_resume_after_an_interrupt_gives_the_uninterrupted_table(tmp_path: Path) -> None:
    folder = scenes_folder(tmp_path, 2)
    specs = scene_specs(folder)
    cases = build_cases(specs, grid_axes([1, 5], None, []), [0, 1], folder=True)
    assert len(cases) == 8
    whole = run_sweep(cases, tmp_path / "whole", run_fn=fakes.truncating_run_fn)

    cut = tmp_path / "cut"
    first = Interrupt(k=5)  # 4 runs done, the 5th interrupted
    with pytest.raises(KeyboardInterrupt):
        run_sweep(cases, cut, run_fn=first)
    assert len(rows(cut / "sweep.csv")) == 4  # the table of what finished
    assert "not run" in (cut / "sweep.md").read_text()
    # a record of an interrupted run is not complete: it is run again
    interrupted = cut / cases[1].key / "summary.json"
    data = json.loads(interrupted.read_text())
    interrupted.write_text(json.dumps({**data, "interrupted": True}))

    again = Interrupt(k=0)
    res = run_sweep(cases, cut, resume=True, run_fn=again)
    assert again.calls == 5 and res.n_kept == 3 and res.n_run == 5
    assert (cut / "sweep.csv").read_bytes() == (tmp_path / "whole" / "sweep.csv").read_bytes()
    assert res.markdown.split("\n", 3)[3] == whole.markdown.split("\n", 3)[3]

    # nothing left: a third sitting runs nothing; other settings make other cases
    assert run_sweep(cases, cut, resume=True, run_fn=Interrupt(0)).n_run == 0
    other = Interrupt(0)
    run_sweep(cases, cut, RunSettings(use_cbf=False), resume=True, run_fn=other)
    assert other.calls == 8


def test_cli_resume_and_progress(tmp_path: Path, fake_runner, capsys) -> None:
    out = tmp_path / "out"
    argv = ["sweep", "paper-b", "--speeds", "2,3", "--seeds", "2", "--out", str(out),
            "--no-plots"]  # fmt: skip
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "run/s" in err or "s/run" in err  # tqdm's rate
    before = (out / "sweep.csv").read_bytes()
    (out / "H5-v3-s1" / "summary.json").unlink()
    n = len(fake_runner.calls)
    assert main([*argv, "--resume", "--quiet"]) == 0
    assert len(fake_runner.calls) == n + 1
    assert (out / "sweep.csv").read_bytes() == before
    assert "1 runs in" in capsys.readouterr().out
    # a finished sweep resumed with a pool runs nothing and rewrites the same table
    assert main([*argv, "--resume", "--quiet", "--jobs", "2"]) == 0
    assert len(fake_runner.calls) == n + 1
    assert (out / "sweep.csv").read_bytes() == before


def test_folder_sweep_from_the_cli(tmp_path: Path, fake_runner, capsys) -> None:
    folder = scenes_folder(tmp_path, 2)
    out = tmp_path / "out"
    argv = ["sweep", str(folder), "--seeds", "2", "--out", str(out), "--quiet"]
    assert main([*argv, "--set", "obstacles=[]"]) == 0
    assert {r["scene"] for r in rows(out / "sweep.csv")} == {"scene-000", "scene-001"}
    assert "| **all** |" in capsys.readouterr().out
