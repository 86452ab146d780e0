"""The skistunt CLI: list, run (against a fake runner), exit codes, one-line errors."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

import scenarios

try:  # the fakes module sits next to this file; tests/ may or may not be a package
    import test_scenarios_fakes as scenarios_fakes
except ImportError:  # pragma: no cover
    from tests import test_scenarios_fakes as scenarios_fakes
from scenarios.cli import main
from scenarios.registry import BUILTIN


@pytest.fixture
def fake_runner(monkeypatch: pytest.MonkeyPatch):
    mod = scenarios_fakes.make_runner()
    monkeypatch.setitem(sys.modules, "scenarios.runner", mod)
    monkeypatch.setattr(scenarios, "runner", mod, raising=False)
    return mod


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("skistunt: error: ")
    assert "Traceback" not in err
    return lines[0]


def test_list_prints_one_line_per_builtin(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(BUILTIN)
    assert [ln.split()[0] for ln in lines] == list(BUILTIN)


def test_run_bad_toml_exits_2_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    Path("bad.toml").write_text("name = \n")
    assert main(["run", "bad.toml"]) == 2
    assert "bad.toml" in one_error_line(capsys)
    assert main(["run", "missing.toml"]) == 2
    assert "missing.toml" in one_error_line(capsys)


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "paper-a", "--set", "controller.horizon=0"],
        ["run", "paper-a", "--set", "controller.nope=1"],
        ["run", "paper-a", "--set", "horizon"],
        ["run", "paper-a", "--gp", "no-such-gp.npz"],
        ["run", "paper-a", "--no-gp", "--gp", "x.npz"],
        ["run", "paper-a", "--seed", "one"],
        ["run", "paper-a", "--plant", "gazebo"],
        ["sweep", "paper-a", "--horizons", "1,x"],
        ["sweep", "paper-a", "--horizons", "0,5"],
        ["sweep", "paper-a", "--speeds", "2,0"],
        ["sweep", "paper-a", "--speeds", "nan"],
        ["sweep", "twin-slalom", "--set", "vehicle.speed_mps=2.8"],  # the line moves at 2.26
        ["frobnicate"],
    ],
)
def test_bad_input_exits_2(
    argv: list[str], fake_runner, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    one_error_line(capsys)
    assert fake_runner.calls == []


def test_run_success_and_failure_codes(
    tmp_path: Path, fake_runner, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    code = main(
        [
            "run",
            "paper-b",
            "--out",
            str(out),
            "--seed",
            "7",
            "--no-gp",
            "--quiet",
            "--rerun",
            "off",
            "--plant",
            "twin",
        ]
    )
    assert code == 0
    spec, options = fake_runner.calls[-1]
    assert spec.name == "paper-b" and spec.plant == "twin"
    assert (options.plant, options.seed, options.use_gp, options.use_cbf) == (
        "twin",
        7,
        False,
        True,
    )
    assert options.out_dir == out and options.rerun == "off" and options.progress is False
    text = capsys.readouterr().out
    assert "success" in text and str(out) in text
    assert json.loads((out / "summary.json").read_text())["seed"] == 7
    # The goal moved out of reach: ran, but failed its success criterion -> exit 1.
    assert (
        main(["run", "paper-b", "--out", str(tmp_path / "r2"), "--quiet", "--set", "goal.x=100"])
        == 1
    )


def test_run_default_out_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fake_runner) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["run", "paper-a", "--seed", "3", "--quiet"]) == 0
    _, options = fake_runner.calls[-1]
    name = Path(options.out_dir).name
    assert Path(options.out_dir).parent == Path("runs")
    assert name.startswith("paper-a-analytic-") and name.endswith("-s3")


def test_run_interrupt_exits_130(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    mod = scenarios_fakes.make_runner(interrupt=True)
    monkeypatch.setitem(sys.modules, "scenarios.runner", mod)
    monkeypatch.setattr(scenarios, "runner", mod, raising=False)
    out = tmp_path / "run"
    assert main(["run", "paper-a", "--out", str(out), "--quiet"]) == 130
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True
    assert "interrupted" in capsys.readouterr().err


def test_missing_lead_modules_are_one_line_errors(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # None in sys.modules makes the import fail like a missing module.
    for name in ("scenarios.bench", "scenarios.learning_cli"):
        monkeypatch.setitem(sys.modules, name, None)
    assert main(["bench"]) == 2
    one_error_line(capsys)
    assert main(["train", "--whatever"]) == 2
    one_error_line(capsys)


def test_bench_and_learning_dispatch(monkeypatch: pytest.MonkeyPatch) -> None:
    import types

    seen = {}
    bench = types.ModuleType("scenarios.bench")
    bench.main = lambda args: seen.setdefault("bench", args) and 0  # type: ignore[attr-defined]
    lcli = types.ModuleType("scenarios.learning_cli")
    lcli.collect = lambda argv: seen.setdefault("collect", argv) and 0  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "scenarios.bench", bench)
    monkeypatch.setitem(sys.modules, "scenarios.learning_cli", lcli)
    assert main(["bench", "--json", "--cycles", "10"]) == 0
    assert seen["bench"].json is True and seen["bench"].cycles == 10
    assert main(["collect", "--plant", "twin", "--help"]) == 0
    assert seen["collect"] == ["--plant", "twin", "--help"]


def test_help_returns_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    assert "run" in capsys.readouterr().out
