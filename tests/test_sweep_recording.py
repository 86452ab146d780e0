"""The recording of a sweep, read back with Rerun's own reader: one entity tree per run."""

from __future__ import annotations

import re
from pathlib import Path

from rerun.chunk import RrdReader

from scenarios import recording
from scenarios.scenes import write_random_scenes
from scenarios.spec import load_scenario
from scenarios.sweep import build_cases, grid_axes, run_sweep

try:
    import test_scenarios_fakes as fakes
    from test_recording import rerun_verify
except ImportError:  # pragma: no cover
    from tests import test_scenarios_fakes as fakes
    from tests.test_recording import rerun_verify


def entity_tree(path: Path) -> dict[str, set[str]]:
    """{run: {entity below /runs/<run>/}} of every chunk in the file."""
    tree: dict[str, set[str]] = {}
    for chunk in RrdReader(path).stream():
        parts = re.split(r"(?<!\\)/", str(chunk.entity_path).strip("/"))
        if parts[0] == recording.SWEEP_ROOT and len(parts) > 2:
            tree.setdefault(parts[1], set()).add("/".join(parts[2:]))
    return tree


def test_sweep_recording_holds_one_entity_tree_per_run(tmp_path: Path) -> None:
    folder = tmp_path / "scenes"
    write_random_scenes(folder, "analytic", 2, 3)
    specs = [(p.stem, load_scenario(p)) for p in sorted(folder.glob("*.toml"))]
    cases = build_cases(specs, grid_axes([1, 5], None, []), [0, 1], folder=True)
    res = run_sweep(cases, tmp_path / "out", run_fn=fakes.fake_run_fn, rerun="save")
    assert res.recording == tmp_path / "out" / "sweep.rrd"
    tree = entity_tree(res.recording)
    names = {c.key.replace("/", ".") for c in cases}
    assert set(tree) == names  # one tree per run, nothing else under /runs
    for case in cases:
        entities = tree[case.key.replace("/", ".")]
        assert {"path", "roll", "h_roll", "h_roll_rate", "status", "scene/goal"} <= entities
        has_obstacles = bool(case.spec.obstacles)
        assert ("scene/obstacles" in entities) == has_obstacles
        assert ("h_obs" in entities) == has_obstacles
    assert len(RrdReader(res.recording).blueprints()) >= 1
    rerun_verify(res.recording)  # the viewer's own loader accepts it
    # the runs themselves record nothing of their own in a sweep
    assert not list((tmp_path / "out").rglob("recording.rrd"))


def test_no_recording_when_off(tmp_path: Path) -> None:
    spec = load_scenario("paper-a")
    cases = build_cases([(spec.name, spec)], [], [0], folder=False)
    res = run_sweep(cases, tmp_path, run_fn=fakes.fake_run_fn, rerun="off")
    assert res.recording is None and not (tmp_path / "sweep.rrd").exists()
