"""Result writers: atomic (a failed replace leaves the old file intact), round-trip,
strict JSON (NaN as null), no pickled objects."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from scenarios import results
from scenarios.spec import load_scenario, loads_scenario
from twin.interface import PlantEvent


def traj(n: int = 5) -> dict[str, np.ndarray]:
    t = np.arange(n) * 0.02
    return {
        "t": t,
        "x": np.linspace(0, 1, n),
        "roll": np.full(n, np.nan),
        "two_wheel": np.arange(n) % 2 == 0,
        "count": np.arange(n),  # ints become float64
    }


def test_write_run_round_trips(tmp_path: Path) -> None:
    spec = load_scenario("paper-a")
    summary = {"b": 1, "a": float("nan"), "c": np.float64(2.5), "d": np.bool_(True), "e": (1, 2)}
    events = [PlantEvent(t=0.5, kind="lift-off"), {"t": 1.0, "kind": "touch-down", "detail": ""}]
    paths = results.write_run(tmp_path / "run", summary, traj(), events, spec)
    assert set(paths) == {"scenario", "trajectory_npz", "trajectory_csv", "events", "summary"}
    text = (tmp_path / "run" / "summary.json").read_text()
    assert "NaN" not in text
    loaded = json.loads(text)
    assert loaded == {"a": None, "b": 1, "c": 2.5, "d": True, "e": [1, 2]}
    assert list(loaded) == sorted(loaded)
    tr = results.read_trajectory(tmp_path / "run")
    assert tr["two_wheel"].dtype == np.bool_ and tr["count"].dtype == np.float64
    np.testing.assert_array_equal(tr["x"], traj()["x"])
    assert np.isnan(tr["roll"]).all()
    csv = results.read_trajectory_csv(tmp_path / "run" / "trajectory.csv")
    np.testing.assert_allclose(csv["x"], traj()["x"])
    np.testing.assert_array_equal(csv["two_wheel"], traj()["two_wheel"].astype(float))
    ev = results.read_events(tmp_path / "run" / "events.json")
    assert [e["kind"] for e in ev] == ["lift-off", "touch-down"]
    assert loads_scenario((tmp_path / "run" / "scenario.toml").read_text()) == spec
    # Calling again (as the runner does on interrupt) just replaces the files.
    results.write_run(tmp_path / "run", {"b": 2}, traj(3), [], "name = 'x'\n")
    assert results.read_summary(tmp_path / "run" / "summary.json") == {"b": 2}
    assert len(results.read_trajectory(tmp_path / "run")["t"]) == 3
    assert not [p for p in (tmp_path / "run").iterdir() if p.name.endswith(".tmp")]


def test_failed_replace_keeps_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "summary.json"
    results.write_summary(path, {"old": 1})
    results.write_trajectory_npz(tmp_path / "trajectory.npz", traj())

    def crash(src: str, dst: str) -> None:
        raise OSError("simulated crash")

    monkeypatch.setattr(os, "replace", crash)
    with pytest.raises(OSError, match="simulated"):
        results.write_summary(path, {"new": 2})
    with pytest.raises(OSError, match="simulated"):
        results.write_trajectory_npz(tmp_path / "trajectory.npz", traj(2))
    monkeypatch.undo()
    assert json.loads(path.read_text()) == {"old": 1}
    assert len(results.read_trajectory(tmp_path / "trajectory.npz")["t"]) == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json", "trajectory.npz"]


@pytest.mark.parametrize(
    "bad",
    [
        {"t": np.zeros(3), "x": np.zeros(4)},
        {"t": np.zeros((3, 2))},
        {"t": np.array(["a", "b"])},
        {"t": np.array([{}, {}], dtype=object)},
    ],
)
def test_trajectory_rejects_bad_columns(tmp_path: Path, bad: dict) -> None:
    with pytest.raises(ValueError):
        results.write_trajectory_npz(tmp_path / "t.npz", bad)
    assert not (tmp_path / "t.npz").exists()


def test_npz_loads_without_pickle(tmp_path: Path) -> None:
    results.write_trajectory_npz(tmp_path / "t.npz", traj())
    with np.load(tmp_path / "t.npz", allow_pickle=False) as z:
        assert set(z.files) == set(traj())


def test_atomic_writes_leave_a_file_others_can_read(tmp_path: Path) -> None:
    """The temporary file is private while it is written (mkstemp's 0600); the file moved into
    place is readable by all (0644), as a plain open would leave it under the usual umask."""
    path = results.atomic_write_text(tmp_path / "out" / "summary.json", "{}")
    assert path.read_text() == "{}"
    assert (path.stat().st_mode & 0o777) == 0o644
    assert [p.name for p in path.parent.iterdir()] == ["summary.json"]  # no temp file left
