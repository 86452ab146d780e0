"""Every bad option value is one line on stderr and exit 2, before anything runs; run and
sweep take the same output options."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from scenarios.cli import main
from scenarios.spec import MAX_HORIZON

BAD = [
    ["run", "twin-obstacle", "--seed", "-5"],
    ["run", "paper-a", "--seed", "x"],
    ["run", "paper-a", "--set", f"controller.horizon={MAX_HORIZON + 1}"],
    ["run", "paper-a", "--set", "controller.horizon=500"],
    ["run", "paper-a", "--rerun", "loud"],
    ["run", "paper-a", "--plant", "moon"],
    ["sweep", "paper-a", "--seed", "-1"],
    ["sweep", "paper-a", "--seeds", "0"],
    ["sweep", "paper-a", "--jobs", "0"],
    ["sweep", "paper-a", "--horizons", f"1,{MAX_HORIZON + 1}"],
    ["sweep", "paper-a", "--grid", f"controller.horizon={MAX_HORIZON + 1}"],
    ["sweep", "paper-a", "--horizons", "1,5", "--grid", "controller.horizon=10"],
    ["sweep", "paper-a", "--speeds", "-1"],
    ["sweep", "paper-a", "--grid", "controller.kp"],
    ["sweep", "paper-a", "--grid", "=1,2"],
    ["sweep", "paper-a", "--grid", "controller.kp=1,,2"],
    ["sweep", "paper-a", "--grid", "controller.kp=1,1"],
    ["sweep", "paper-a", "--grid", "controller.no_such_key=1,2"],
    ["sweep", "paper-a", "--grid", "vehicle.speed_mps=fast"],
    ["sweep", "paper-a", "--cluster", "somewhere"],
    ["sweep", "paper-a", "--resume"],
    ["scenes", "random", "--n", "0"],
    ["scenes", "random", "--seed", "-1"],
    ["scenes", "random", "--plant", "mars"],
    ["scenes"],
    ["bench", "--cycles", "0"],
    ["characterise", "lift", "--seeds", "0"],
    ["characterise", "lift", "--seed", "-1"],
    ["characterise", "roll"],
    ["characterise", "lift", "--plant", "moon"],
    ["bench", "--horizons", f"5,{MAX_HORIZON + 1}"],
    ["run", "paper-a", "--gp-posterior", "approximate"],
    ["run", "paper-a", "--no-gp", "--gp-posterior", "sparse"],
    ["sweep", "paper-a", "--no-gp", "--gp-posterior", "exact"],
]


@pytest.mark.parametrize("argv", BAD, ids=[" ".join(a) for a in BAD])
def test_bad_input_is_one_line_and_exit_2(argv, fake_runner, capsys, tmp_path) -> None:
    # with --out (a run would not leave runs/ behind), except where its absence is the error
    with_out = argv[0] in ("run", "sweep") and "--resume" not in argv
    code = main([*argv, "--out", str(tmp_path / "o")] if with_out else argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("skistunt: error:"), err
    assert "Traceback" not in err
    assert not fake_runner.calls  # nothing ran


def test_bad_folders(tmp_path: Path, fake_runner, capsys) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    afile = tmp_path / "file"
    afile.write_text("x")
    for argv in (
        ["sweep", str(empty)],
        ["sweep", "paper-a", "--out", str(afile)],
        ["run", "paper-a", "--out", str(afile)],
        ["scenes", "random", "--out", str(afile)],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_builtin_name_is_the_builtin_beside_a_results_folder_of_that_name(
    tmp_path: Path, fake_runner, monkeypatch
) -> None:
    """`skistunt sweep paper-a --out paper-a` twice: the second call finds a folder named
    paper-a (the first call's results, no scenes in it) and still sweeps the built-in."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "paper-a").mkdir()
    assert main(["sweep", "paper-a", "--seeds", "1", "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert [spec.name for spec, _ in fake_runner.calls] == ["paper-a"]


def test_cluster_without_distributed_is_one_line(monkeypatch, capsys, fake_runner) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails as if not installed
    assert main(["sweep", "paper-a", "--cluster", "local"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "[cluster]" in err
    monkeypatch.setenv("SKISTUNT_CLUSTER", "tcp://127.0.0.1:1")
    assert main(["sweep", "paper-a"]) == 2  # the environment variable counts too
    assert "[cluster]" in capsys.readouterr().err


def test_run_and_sweep_take_the_same_output_options(fake_runner, tmp_path) -> None:
    from scenarios.cli import build_parser

    def options(command: str) -> set[str]:
        sub = next(a for a in build_parser()._subparsers._group_actions)
        return {s for a in sub.choices[command]._actions for s in a.option_strings}

    output = {"--out", "--rerun", "--no-plots", "--quiet", "--plant", "--set", "--no-cbf",
              "--no-gp", "--gp", "--gp-posterior", "--seed"}  # fmt: skip
    assert output <= options("run") and output <= options("sweep")
    assert main(["run", "paper-a", "--no-plots", "--quiet", "--out", str(tmp_path)]) == 0
    assert fake_runner.calls[-1][1].plots is False
    assert main(["run", "paper-a", "--quiet", "--gp-posterior", "sparse", "--out", str(tmp_path / "s")]) == 0
    assert fake_runner.calls[-1][1].gp_posterior == "sparse"
