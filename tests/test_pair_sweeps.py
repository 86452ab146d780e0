"""``python -m scenarios.pair_sweeps``: two sweeps of the same scenes, run by run."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from scenarios.pair_sweeps import main, pair


def _sweep(folder: Path, rows: list[tuple[str, str, float | None]]) -> Path:
    """A sweep.csv of (scene, success, arrival ratio) rows, seed 1 each."""
    folder.mkdir()
    with (folder / "sweep.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["scene", "case", "seed", "success", "arrival_ratio"])
        for scene, ok, ratio in rows:
            w.writerow([scene, f"{scene}/H5-v3-s1", 1, ok, "" if ratio is None else ratio])
    return folder


def test_runs_are_paired_and_moves_counted(tmp_path: Path) -> None:
    a = _sweep(tmp_path / "a", [("s0", "True", 1.5), ("s1", "True", 2.0), ("s2", "True", 3.0), ("s3", "False", None)])
    b = _sweep(tmp_path / "b", [("s0", "True", 1.52), ("s1", "True", 1.4), ("s2", "True", 3.5), ("s3", "True", 2.2),
                                ("s4", "True", 1.0)])  # fmt: skip
    got = pair(a, b)
    assert (got["paired"], got["only_in_a"], got["only_in_b"]) == (4, 0, 1)
    assert (got["success_a"], got["success_b"]) == (3, 4)
    assert (got["moved"], got["better"], got["worse"]) == (2, 1, 1)  # s0 moved by 0.02 only
    assert got["median_difference"] == pytest.approx(0.02)
    assert got["mean_difference"] == pytest.approx((0.02 - 0.6 + 0.5) / 3)
    assert got["largest"][0] == {"run": "s1/H5-v3-s1", "a": 2.0, "b": 1.4}


def test_a_folder_without_a_finished_sweep_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = _sweep(tmp_path / "a", [("s0", "True", 1.5)])
    assert main([str(a), str(tmp_path / "none")]) == 2
    assert main([str(a), str(a), "--threshold", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "none" in err[0] and "--threshold" in err[1]
