"""Sweeps (fake runner), the Table II markdown, and the plots."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pytest

import scenarios

try:  # the fakes module sits next to this file; tests/ may or may not be a package
    import test_scenarios_fakes as scenarios_fakes
except ImportError:  # pragma: no cover
    from tests import test_scenarios_fakes as scenarios_fakes
from scenarios.cli import main
from scenarios.plots import plot_comparison, plot_run
from scenarios.spec import ScenarioError, load_scenario
from scenarios.sweep import sweep


@pytest.fixture
def fake_runner(monkeypatch: pytest.MonkeyPatch):
    mod = scenarios_fakes.make_runner()
    monkeypatch.setitem(sys.modules, "scenarios.runner", mod)
    monkeypatch.setattr(scenarios, "runner", mod, raising=False)
    return mod


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_sweep_horizons_table_ii(tmp_path: Path, fake_runner) -> None:
    spec = load_scenario("paper-a")
    res = sweep(spec, [1, 5, 10, 15], None, [0], "analytic", tmp_path, 1)
    assert len(fake_runner.calls) == 4
    assert sorted(s.horizon for s, _ in fake_runner.calls) == [1, 5, 10, 15]
    rows = read_csv(res.csv_path)
    assert [r["horizon"] for r in rows] == ["1", "5", "10", "15"]
    md = res.md_path.read_text()
    assert "paper" in md and "8.0" in md and "0.92" in md  # the paper's Table II block
    assert md.count("\n| ") >= 5
    assert (tmp_path / "compare-v2.5.png").stat().st_size > 0
    assert (tmp_path / "H5-v2.5-s0" / "summary.json").exists()
    assert res.all_succeeded


def test_sweep_speeds_and_seeds_monte_carlo(tmp_path: Path, fake_runner) -> None:
    spec = load_scenario("paper-b")
    res = sweep(spec, None, [2.0, 5.0], [0, 1, 2], None, tmp_path, 1, plots=False)
    assert len(fake_runner.calls) == 6
    assert {s.vehicle.speed_mps for s, _ in fake_runner.calls} == {2.0, 5.0}
    assert {o.seed for _, o in fake_runner.calls} == {0, 1, 2}
    md = res.markdown
    assert "| 3/3 |" in md and "paper \\|roll" not in md


def test_sweep_records_failed_runs_and_aborts_on_bad_input(tmp_path: Path) -> None:
    spec = load_scenario("paper-a")

    def broken(spec, options):
        raise RuntimeError("diverged\nsecond line")

    res = sweep(spec, [1, 5], None, [0], None, tmp_path, 1, run_fn=broken, plots=False)
    assert not res.all_succeeded
    assert all(r["error"] == "RuntimeError: diverged" for r in res.rows)
    assert "ERROR" in res.markdown

    def bad(spec, options):
        raise ScenarioError("bad input")

    with pytest.raises(ScenarioError):
        sweep(spec, [1], None, [0], None, tmp_path / "b", 1, run_fn=bad)
    with pytest.raises(ScenarioError, match=r"controller\.horizon"):
        sweep(spec, [0], None, [0], None, tmp_path / "c", 1, run_fn=bad)


def test_sweep_parallel(tmp_path: Path) -> None:
    spec = load_scenario("paper-a")
    res = sweep(
        spec, [1, 5], None, [0], None, tmp_path, 2, run_fn=scenarios_fakes.fake_run_fn, plots=False
    )
    assert [r["horizon"] for r in res.rows] == [1, 5]
    assert res.all_succeeded


def test_cli_sweep(tmp_path: Path, fake_runner, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        ["sweep", "paper-b", "--speeds", "2,3", "--out", str(tmp_path), "--quiet", "--no-plots"]
    )
    assert code == 0
    assert "| 5 | 2 |" in capsys.readouterr().out
    assert len(read_csv(tmp_path / "sweep.csv")) == 2


def test_plots(tmp_path: Path) -> None:
    spec = load_scenario("paper-d")
    tr = scenarios_fakes.fake_trajectory(spec)
    paths = plot_run(tmp_path, spec, tr)
    names = {p.name for p in paths}
    assert names == {
        "trajectory.png",
        "roll.png",
        "steer.png",
        "barriers.png",
        "phase.png",
        "tracking.png",
    }
    assert all(p.stat().st_size > 1000 for p in paths)


def test_plots_tolerate_missing_columns(tmp_path: Path) -> None:
    spec = load_scenario("paper-a")
    tr = scenarios_fakes.fake_trajectory(spec)
    minimal = {k: tr[k] for k in ("t", "x", "y")}
    assert len(plot_run(tmp_path / "min", spec, minimal)) >= 4
    out = plot_comparison(tmp_path / "cmp.png", {"a": tr, "b": {**tr, "x": tr["x"] + 1}}, spec)
    assert out.stat().st_size > 1000
    assert (
        plot_run(tmp_path / "empty", spec, {"t": np.zeros(0), "x": np.zeros(0), "y": np.zeros(0)})
        == []
    )
