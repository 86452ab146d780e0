"""scenarios.recording: the .rrd read back with Rerun's own reader holds the scene, one
transform per truck body per step, the series of the trajectory, the events, and the run's
status; interrupted and diverged runs still leave a readable, marked recording."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader
from test_scenarios_fakes import fake_trajectory  # tests/ is on sys.path (rootdir-relative)

import scenarios.runner as runner
from scenarios import recording, results
from scenarios.cli import build_parser
from scenarios.runner import RunOptions, run_scenario
from scenarios.spec import load_scenario
from twin.interface import PlantDivergedError
from twin.poses import KinematicTruck, truck_geometry


def read_rrd(path: Path) -> tuple[dict[str, dict[str, list]], dict[str, dict[str, Any]], int]:
    """({entity: {column: rows}} of the temporal data, sorted by sim_time, with a
    ``sim_time`` column in seconds; {entity: {column: first row}} of the static data;
    number of blueprints)."""
    reader = RrdReader(path)
    temporal: dict[str, dict[str, list]] = {}
    static: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream():
        rb = chunk.to_record_batch()
        cols = {n: rb.column(i) for i, n in enumerate(rb.schema.names) if "RowId" not in n}
        if chunk.is_static:
            entry = static.setdefault(chunk.entity_path, {})
            entry.update({n: c.to_pylist()[0] for n, c in cols.items()})
            continue
        entry = temporal.setdefault(chunk.entity_path, {})
        for n, c in cols.items():
            vals = (c.cast(pa.int64()).to_numpy() * 1e-9).tolist() if n == recording.TIMELINE \
                else c.to_pylist()  # fmt: skip
            entry.setdefault(n, []).extend(vals)
    for entry in temporal.values():  # chunks may come in any order
        order = np.argsort(entry[recording.TIMELINE], kind="stable")
        for n in entry:
            entry[n] = [entry[n][i] for i in order]
    return temporal, static, len(reader.blueprints())


def rerun_verify(path: Path) -> None:
    """``rerun rrd verify`` (the viewer's own loader) accepts the file, where the CLI is."""
    exe = Path(sys.executable).with_name("rerun")
    if not exe.is_file():
        return
    proc = subprocess.run([str(exe), "rrd", "verify", str(path)], capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]


def series(temporal: dict[str, dict[str, list]], entity: str) -> np.ndarray:
    return np.array([row[0] for row in temporal[entity]["Scalars:scalars"]])


def _opts(tmp_path: Path, rerun: str = "save") -> RunOptions:
    return RunOptions(plant="analytic", seed=0, out_dir=tmp_path, rerun=rerun, use_gp=False,
                      plots=False)  # fmt: skip


# --------------------------------------------------------------------------- a real run


@pytest.fixture(scope="module")
def analytic_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Any, Path]:
    spec = load_scenario("paper-a", ["duration_s=1.0"])
    out = tmp_path_factory.mktemp("rec")
    rec = run_scenario(spec, _opts(out))
    return spec, rec, out / recording.RECORDING


def test_run_writes_a_recording_that_reads_back(analytic_run: tuple[Any, Any, Path]) -> None:
    spec, rec, path = analytic_run
    assert path.is_file() and rec.summary["recording"] == recording.RECORDING
    assert not list(path.parent.glob(".recording*"))  # no temp file left behind
    rerun_verify(path)
    temporal, static, blueprints = read_rrd(path)
    tr = rec.trajectory
    assert blueprints == 1
    # the roll series is the trajectory's roll, in degrees, at the trajectory's times
    np.testing.assert_allclose(series(temporal, "/series/roll/roll"), np.degrees(tr["roll"]))
    np.testing.assert_allclose(temporal["/series/roll/roll"][recording.TIMELINE], tr["t"],
                               atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(series(temporal, "/series/roll/bem_target"),
                               np.degrees(tr["roll_target"]))  # fmt: skip
    np.testing.assert_allclose(series(temporal, "/series/h_obs/obs_0"), tr["h_obs_0"])
    for name in ("h_roll/h_roll", "h_roll/h_roll_rate", "h_obs/psi_obs_min", "gp_sigma/roll",
                 "solver/solve_ms", "slack/sum", "steer/steer", "speed/speed"):  # fmt: skip
        assert len(series(temporal, f"/series/{name}")) == len(tr["t"]), name
    # one transform per truck body per step (plus the start pose)
    n = len(tr["t"]) + 1
    for body in truck_geometry().bodies:
        tf = temporal[f"/world/truck/{body}"]
        assert len(tf["Transform3D:translation"]) == n and len(tf["Transform3D:quaternion"]) == n
    # the chassis pose at the end is the kinematic pose of the final state, quaternion xyzw
    kin = KinematicTruck()
    poses = kin.poses(tr["x"][-1], tr["y"][-1], tr["yaw"][-1],
                      tr["roll"][-1] + math.radians(40.76), tr["steer"][-1])  # fmt: skip
    ch = temporal["/world/truck/chassis"]
    q_wxyz = poses.quat[poses.names.index("chassis")]
    q_xyzw = np.array(ch["Transform3D:quaternion"][-1][0])
    assert abs(float(q_xyzw @ q_wxyz[[1, 2, 3, 0]])) == pytest.approx(1.0, abs=1e-4)
    assert ch[recording.TIMELINE][-1] == pytest.approx(tr["t"][-1])
    # static scene: obstacle with its radius and buffer, the truck's tyres, ground, path
    ob = spec.obstacles[0]
    assert static["/world/obstacles/0"]["Cylinders3D:radii"] == [pytest.approx(ob.radius)]
    assert static["/world/obstacles/0/buffer"]["Cylinders3D:radii"] == [
        pytest.approx(ob.radius + ob.buffer)
    ]
    edge = np.array(static["/world/obstacles/0/buffer_edge"]["LineStrips3D:strips"][0])
    np.testing.assert_allclose(np.hypot(edge[:, 0] - ob.x, edge[:, 1] - ob.y),
                               ob.radius + ob.buffer, rtol=1e-5)  # fmt: skip
    assert static["/world/truck/wheel_rr/tyre_rr"]["Cylinders3D:radii"] == [pytest.approx(0.085)]
    assert "Boxes3D:half_sizes" in static["/world/truck/chassis/chassis_shell"]
    assert "Boxes3D:half_sizes" in static["/world/ground"]
    assert len(static["/world/path"]["LineStrips3D:strips"]) == len(tr["t"]) - 1
    assert static["/run/status"]["status"] == ["completed"]
    summary = results.read_summary(path.parent / results.SUMMARY)
    assert summary["recording"] == recording.RECORDING and summary["recording_s"] > 0


def test_rerun_off_writes_no_recording(tmp_path: Path) -> None:
    spec = load_scenario("paper-a", ["duration_s=0.1"])
    rec = run_scenario(spec, _opts(tmp_path, "off"))
    assert not (tmp_path / recording.RECORDING).exists() and rec.summary["recording"] is None


# --------------------------------------------------------------------------- interrupted runs


class _Cut:
    """Wraps the analytic plant; after ``n`` advances raises ``exc`` (body_poses still works)."""

    def __init__(self, inner: Any, n: int, exc: BaseException) -> None:
        self._inner, self._n, self._exc = inner, n, exc

    def advance(self, dt: float) -> Any:
        if self._n <= 0:
            raise self._exc
        self._n -= 1
        return self._inner.advance(dt)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


@pytest.mark.parametrize(
    ("exc", "reason"),
    [
        (PlantDivergedError("fake divergence"), "simulation diverged"),
        (KeyboardInterrupt(), "interrupted by the user"),
    ],
)
def test_cut_short_run_leaves_a_marked_recording(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, exc: BaseException, reason: str
) -> None:
    real = runner.make_plant
    monkeypatch.setattr(runner, "make_plant", lambda spec, name: _Cut(real(spec, name), 7, exc))
    spec = load_scenario("paper-a", ["duration_s=2.0"])
    if isinstance(exc, KeyboardInterrupt):
        with pytest.raises(KeyboardInterrupt):
            run_scenario(spec, _opts(tmp_path))
    else:
        run_scenario(spec, _opts(tmp_path))
    summary = results.read_summary(tmp_path / results.SUMMARY)
    assert summary["interrupted"] is True and reason in summary["error"]
    assert summary["recording"] == recording.RECORDING
    rerun_verify(tmp_path / recording.RECORDING)
    temporal, static, _ = read_rrd(tmp_path / recording.RECORDING)
    assert static["/run/status"]["status"] == ["interrupted"]
    assert reason in static["/run/status"]["error"][0]
    assert reason in static["/run/status"]["TextDocument:text"][0]
    log = temporal["/events"]
    assert log["TextLog:text"][-1][0].startswith("interrupted: ") and log["TextLog:level"][-1] == [
        "ERROR"
    ]
    assert len(series(temporal, "/series/roll/roll")) == 7
    assert len(temporal["/world/truck/chassis"]["Transform3D:translation"]) == 8


# --------------------------------------------------------------------------- units


def test_recorder_without_poses_writes_series_and_events(tmp_path: Path) -> None:
    """A plant without body_poses() (the test fakes) still gets a recording."""
    spec = load_scenario("offset-pair")
    tr = fake_trajectory(spec)
    events = [{"t": 0.2, "kind": "lift-off", "detail": "roll -30 deg"},
              {"t": 0.5, "kind": "slack-used", "detail": "0.1"}]  # fmt: skip
    rec = recording.open_recorder("save", tmp_path, spec, object(), 0.0)
    assert rec is not None
    out = recording.finish(rec, tr, events, {"success": True, "seed": 3})
    assert out["recording"] == recording.RECORDING
    temporal, static, _ = read_rrd(tmp_path / recording.RECORDING)
    assert [r[0] for r in temporal["/events"]["TextLog:text"]] == [
        "lift-off: roll -30 deg",
        "slack-used: 0.1",
    ]
    assert [r[0] for r in temporal["/events"]["TextLog:level"]] == ["INFO", "WARN"]
    for i, o in enumerate(spec.obstacles):
        np.testing.assert_allclose(series(temporal, f"/series/h_obs/obs_{i}"), tr[f"h_obs_{i}"])
        assert static[f"/world/obstacles/{i}"]["Cylinders3D:radii"] == [pytest.approx(o.radius)]
    assert not any(k.startswith("/world/truck/") for k in temporal)
    assert "/world/truck/chassis/chassis_shell" in static  # shapes are static
    assert static["/run/status"]["status"] == ["completed"]


def test_roll_colours() -> None:
    c = recording.roll_colors(np.array([-0.2, 0.0, 0.2, 0.1]), np.array([1, 1, 1, 0], bool),
                              -0.1, 0.1)  # fmt: skip
    assert c.shape == (4, 4) and c.dtype == np.uint8
    assert c[0, 2] > 200 and c[0, 0] < 60  # blue at roll_min
    assert c[1, 1] > 150 and c[1, 0] < 60 and c[1, 2] < 60  # green when balanced
    assert c[2, 0] > 200 and c[2, 2] < 60  # red at roll_max
    assert c[3, 0] == c[3, 1] == c[3, 2]  # grey on four wheels


def test_modes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(recording.sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("RERUN", raising=False)
    mode, note = recording.resolve_mode("spawn")
    assert mode == "save" and note and "\n" not in note
    monkeypatch.setenv("DISPLAY", ":0")
    assert recording.resolve_mode("spawn") == ("spawn", None)
    assert recording.resolve_mode("save") == ("save", None)
    monkeypatch.setenv("RERUN", "off")
    assert recording.resolve_mode("save") == ("off", None)
    with pytest.raises(ValueError, match="rerun mode"):
        recording.resolve_mode("maybe")


def test_cli_defaults(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RERUN", raising=False)
    assert build_parser().parse_args(["run", "paper-a"]).rerun == "save"
    assert build_parser().parse_args(["sweep", "paper-a"]).rerun == "off"


def test_snapshot_step_is_the_middle_of_the_longest_two_wheel_stretch() -> None:
    two = np.array([0, 1, 1, 0, 1, 1, 1, 1, 1, 0, 1], bool)
    assert recording.snapshot_step({"t": np.arange(11.0), "two_wheel": two}) == 6
    assert recording.snapshot_step({"t": np.arange(3.0), "two_wheel": np.zeros(3, bool)}) == 2
    assert recording.snapshot_step({"t": np.zeros(0)}) is None


def test_twin_run_records_its_own_body_poses(tmp_path: Path) -> None:
    spec = load_scenario("paper-a", ["duration_s=0.3", "plant=twin"])
    opts = RunOptions(plant="twin", seed=0, out_dir=tmp_path, rerun="save", use_gp=False,
                      plots=False)  # fmt: skip
    rec = run_scenario(spec, opts)
    temporal, _, _ = read_rrd(tmp_path / recording.RECORDING)
    tr = rec.trajectory
    ch = temporal["/world/truck/chassis"]
    assert len(ch["Transform3D:translation"]) == len(tr["t"]) + 1
    # C2 (the trajectory's x, y) is the chassis-frame point (0, -0.25, 0)
    q = np.array(ch["Transform3D:quaternion"][-1][0])  # x, y, z, w
    rot = np.zeros(9)

    mujoco.mju_quat2Mat(rot, q[[3, 0, 1, 2]])
    c2 = np.array(ch["Transform3D:translation"][-1][0]) + rot.reshape(3, 3) @ [0.0, -0.25, 0.0]
    np.testing.assert_allclose(c2[:2], [tr["x"][-1], tr["y"][-1]], atol=1e-5)
    assert "snapshot" in rec.summary  # written or skipped (no GL here), never an error


SNAPSHOT_SCRIPT = """
import mujoco
import numpy as np
from twin.poses import KinematicTruck
from twin.snapshot import SnapshotUnavailable, render_truck
k = KinematicTruck()
p = k.poses(0.0, 0.0, 0.3, 0.7114, 0.0)
i = p.names.index("chassis")
try:
    img = render_truck(p.pos[i], p.quat[i], 0.0, width=160, height=120)
except SnapshotUnavailable as exc:
    print("unavailable", exc)
else:
    print("ok", img.shape, img.dtype, int(img.std() > 5))
"""


def test_offscreen_snapshot_with_egl() -> None:
    env = {**os.environ, "MUJOCO_GL": "egl"}
    out = subprocess.run([sys.executable, "-c", SNAPSHOT_SCRIPT], env=env, capture_output=True,
                         text=True, timeout=120, check=True).stdout.strip()  # fmt: skip
    if out.startswith("unavailable"):
        pytest.skip(f"no EGL here: {out}")
    assert out == "ok (120, 160, 3) uint8 1"
