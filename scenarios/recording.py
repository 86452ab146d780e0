"""Rerun recording of a run – the only module that imports rerun (lazily: ~0.8 s).

Usage in the runner: ``rec = open_recorder(mode, out_dir, spec, plant)`` before the loop
(None when off), ``rec.add_poses(t)`` after each control step (one ``plant.body_poses()``
call, kept in lists: ~20-50 us), and ``rec.finish(trajectory, events, summary)`` once at
the end – also after Ctrl-C or a diverged simulation – which writes everything in a few
batched ``send_columns`` calls to ``recording.rrd`` (temp file + rename: a reader never
sees half a file).

Modes: ``save`` writes the file; ``spawn`` also opens it in a detached Rerun viewer at the
end of the run (falls back to ``save`` with a one-line note where there is no display: a
spawn there stalls ~10 s and drops the data); ``off`` writes nothing. ``RERUN=off`` in the
environment turns it off.

Entities (timeline ``sim_time``, seconds of simulated time):

* ``world`` – right-handed, z up. ``world/ground`` (thin box under everything),
  ``world/obstacles/<i>`` (cylinder, radius R, 1 m high), ``world/obstacles/<i>/buffer``
  (translucent disc radius R + R_eps) and ``.../buffer_edge`` (its outline),
  ``world/ramps/<i>`` (wedge mesh), ``world/goal`` or ``world/reference``,
  ``world/path`` (C2's path, one segment per step, coloured by roll on two wheels:
  blue = roll_min, green = balanced, red = roll_max; grey on four wheels).
* ``world/truck/<body>`` – one Transform3D per body per step (world pose; MuJoCo's wxyz
  quaternions reordered to Rerun's xyzw); ``world/truck/<body>/<geom>`` – the static
  shape in the body frame (MuJoCo geom pos/quat as a static transform; cylinders are
  centred in both; a Rerun capsule runs from z = 0 to z = length, so it is shifted by
  half its length).
* ``series/<group>/<name>`` – Scalars: roll and BEM target [deg], steer [deg], speed
  [m/s], yaw rate (planned/roll law/applied) [rad/s], obstacle barriers h_obs_i and
  psi_obs_min [m^2], roll barriers, GP sigma, solver and cycle time [ms], slack, contacts.
* ``events`` – TextLog of the plant's and runner's events (lift-off, touch-down,
  training wheel, slack used, ...), plus ``interrupted`` at the end of a cut-short run.
* ``run/status`` – static TextDocument (status and key metrics) and AnyValues
  (``status`` = completed | interrupted | error, ``error``, ``success``).
"""

from __future__ import annotations

import math
import os
import sys
import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scenarios.results import atomic_write_bytes, fsync_dir
from scenarios.spec import ScenarioSpec, ramp
from scenarios.spec import obstacles as spec_obstacles

if TYPE_CHECKING:
    from twin.poses import GeomShape

MODES: tuple[str, ...] = ("save", "spawn", "off")
RECORDING = "recording.rrd"
SNAPSHOT = "snapshot.png"
APP_ID = "skistunt"
TIMELINE = "sim_time"
OBSTACLE_HEIGHT = 1.0  # [m], as twin.scene draws them
GROUND_RGBA = (0.55, 0.6, 0.55, 1.0)  # as twin.scene's ground plane


@dataclass(frozen=True)
class Series:
    """One time series: trajectory ``column`` times ``scale`` logged at ``series/<entity>``."""

    entity: str
    column: str
    label: str
    scale: float = 1.0
    color: tuple[int, int, int] = (80, 80, 200)


DEG = 180.0 / math.pi
SERIES: tuple[Series, ...] = (
    Series("roll/roll", "roll", "roll [deg]", DEG, (200, 40, 40)),
    Series("roll/bem_target", "roll_target", "BEM target [deg]", DEG, (40, 40, 200)),
    Series("steer/steer", "steer", "steer [deg]", DEG, (200, 40, 40)),
    Series("steer/command", "cmd_steer", "command [deg]", DEG, (40, 40, 200)),
    Series("speed/speed", "speed", "speed [m/s]", 1.0, (200, 40, 40)),
    Series("speed/command", "cmd_speed", "command [m/s]", 1.0, (40, 40, 200)),
    Series("yaw_rate/planned", "u_yaw_plan", "MPC plan [rad/s]", 1.0, (40, 40, 200)),
    Series("yaw_rate/roll_law", "u_yaw_roll_law", "roll law [rad/s]", 1.0, (40, 160, 40)),
    Series("yaw_rate/applied", "u_yaw_applied", "applied [rad/s]", 1.0, (200, 40, 40)),
    Series("yaw_rate/actual", "yaw_rate", "actual [rad/s]", 1.0, (120, 120, 120)),
    Series("h_obs/psi_obs_min", "psi_obs_min", "psi_obs min (plan)", 1.0, (120, 120, 120)),
    Series("h_roll/h_roll", "h_roll", "h_roll", 1.0, (200, 40, 40)),
    Series("h_roll/h_roll_rate", "h_roll_rate", "h_roll_rate", 1.0, (40, 40, 200)),
    Series("gp_sigma/x", "gp_sigma_x", "sigma x_dd [m/s^2]", 1.0, (200, 40, 40)),
    Series("gp_sigma/y", "gp_sigma_y", "sigma y_dd [m/s^2]", 1.0, (40, 160, 40)),
    Series("gp_sigma/roll", "gp_sigma_roll", "sigma roll_dd [rad/s^2]", 1.0, (40, 40, 200)),
    Series("solver/solve_ms", "solve_ms", "QP solve [ms]", 1.0, (40, 40, 200)),
    Series("solver/cycle_ms", "cycle_ms", "control cycle [ms]", 1.0, (200, 40, 40)),
    Series("slack/sum", "slack_sum", "slack sum", 1.0, (200, 40, 40)),
    Series("slack/max", "slack_max", "slack max", 1.0, (40, 40, 200)),
    Series("contact/two_wheel", "two_wheel", "on two wheels", 1.0, (200, 40, 40)),
    Series("contact/training_wheel", "training_wheel", "training wheel", 1.0, (40, 40, 200)),
)
# tabs of the blueprint, in order (the roll plot has its own panel)
SERIES_TABS: tuple[tuple[str, str], ...] = (
    ("steer", "steer [deg]"),
    ("speed", "speed [m/s]"),
    ("yaw_rate", "yaw rate [rad/s]"),
    ("h_obs", "obstacle barriers [m^2]"),
    ("h_roll", "roll barriers"),
    ("gp_sigma", "GP sigma"),
    ("solver", "solver [ms]"),
    ("slack", "slack"),
    ("contact", "contacts"),
)
EVENT_LEVELS = {
    "collision": "ERROR",
    "rollover": "ERROR",
    "interrupted": "ERROR",
    "slack-used": "WARN",
    "training-wheel-on": "WARN",
}


def has_display() -> bool:
    """A viewer can open: macOS/Windows, or $DISPLAY / $WAYLAND_DISPLAY set."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def resolve_mode(mode: str) -> tuple[str, str | None]:
    """(effective mode, one-line note or None): ``RERUN=off`` wins; ``spawn`` without a
    display becomes ``save``. Raises ValueError for an unknown mode."""
    if mode not in MODES:
        raise ValueError(f"rerun mode must be one of {', '.join(MODES)}, got {mode!r}")
    if mode != "off" and os.environ.get("RERUN", "").strip().lower() in ("off", "0", "false"):
        return "off", None
    if mode == "spawn" and not has_display():
        return "save", "no display ($DISPLAY/$WAYLAND_DISPLAY unset): saving the recording instead"
    return mode, None


def open_recorder(
    mode: str, out_dir: str | Path, spec: ScenarioSpec, plant: Any, t0: float | None = None
) -> RunRecorder | None:
    """A recorder for this run, or None when recording is off (notes go to stderr).
    With ``t0`` [s] it records the plant's poses right away (the start pose)."""
    effective, note = resolve_mode(mode)
    if note:
        print(f"rerun: {note}", file=sys.stderr)
    if effective == "off":
        return None
    rec = RunRecorder(Path(out_dir), effective, spec, plant)
    if t0 is not None:
        rec.add_poses(t0)
    return rec


def finish(
    recorder: RunRecorder | None,
    trajectory: Mapping[str, np.ndarray],
    events: Sequence[Mapping[str, Any]],
    summary: Mapping[str, Any],
) -> dict[str, Any]:
    """Write the recording (if any) and return the summary entries ``recording`` (file
    name in the run folder, or None) and ``recording_s`` (time spent recording: pose
    queries in the loop plus the final write [s])."""
    if recorder is None:
        return {"recording": None, "recording_s": 0.0}
    path = recorder.finish(trajectory, events, summary)
    out: dict[str, Any] = {
        "recording": path.name if path is not None else None,
        "recording_s": recorder.pose_s + recorder.write_s,
    }
    if recorder.plant_name == "twin":
        png = recorder.snapshot(trajectory)
        out["snapshot"] = png.name if png is not None else None
    return out


class RunRecorder:
    """Collects body poses during a run and writes the whole recording at the end."""

    def __init__(self, out_dir: Path, mode: str, spec: ScenarioSpec, plant: Any) -> None:
        self.out_dir = out_dir
        self.mode = mode
        self.spec = spec
        self.plant_name = str(getattr(plant, "name", "plant"))
        self.path = out_dir / RECORDING
        self._poses_fn = getattr(plant, "body_poses", None)  # optional: fakes have none
        self._t: list[float] = []
        self._pos: list[np.ndarray] = []
        self._quat: list[np.ndarray] = []
        self._rows: np.ndarray | None = None  # indices of the truck bodies in BodyPoses
        self._bodies: tuple[str, ...] = ()
        self.pose_s = 0.0  # time spent in add_poses [s]
        self.write_s = 0.0  # time spent in finish [s]

    # ----------------------------------------------------------------- loop
    def add_poses(self, t: float) -> None:
        """Ask the plant for its body poses at sim time ``t`` [s] and keep the truck's."""
        if self._poses_fn is None:
            return
        t0 = time.perf_counter()
        poses = self._poses_fn()
        if self._rows is None:
            from twin.poses import truck_geometry

            wanted = truck_geometry().bodies
            present = [b for b in wanted if b in poses.names]
            self._bodies = tuple(present)
            self._rows = np.array([poses.names.index(b) for b in present], dtype=int)
        self._t.append(float(t))
        self._pos.append(poses.pos[self._rows])
        self._quat.append(poses.quat[self._rows])
        self.pose_s += time.perf_counter() - t0

    # ----------------------------------------------------------------- write
    def finish(
        self,
        trajectory: Mapping[str, np.ndarray],
        events: Sequence[Mapping[str, Any]],
        summary: Mapping[str, Any],
    ) -> Path | None:
        """Write ``recording.rrd`` (and open it in a viewer in spawn mode). Never
        raises for a Rerun problem: prints one line and returns None, so the run's other
        results are still written."""
        t0 = time.perf_counter()
        tmp = self.out_dir / f".{RECORDING}.{os.getpid()}.tmp"
        try:
            self._write(tmp, trajectory, events, summary)
            os.replace(tmp, self.path)
            fsync_dir(self.out_dir)
            if self.mode == "spawn":
                open_viewer(self.path)
        except Exception as exc:
            print(f"rerun: recording not written: {' '.join(str(exc).split())}", file=sys.stderr)
            tmp.unlink(missing_ok=True)
            return None
        finally:
            self.write_s = time.perf_counter() - t0
        return self.path

    def snapshot(self, tr: Mapping[str, np.ndarray]) -> Path | None:
        """``snapshot.png``: MuJoCo's offscreen picture of the truck at the middle of the
        longest two-wheel stretch (else the last step), from the recorded chassis pose.
        Best effort: one line on stderr and None when there is no GL context."""
        k = snapshot_step(tr)
        if k is None or not self._t or "chassis" not in self._bodies:
            return None
        if not has_display() and os.environ.get("MUJOCO_GL", "").lower() not in ("egl", "osmesa"):
            # GLFW would only fail (with warnings): mujoco was imported without MUJOCO_GL
            print("snapshot skipped: no display and MUJOCO_GL is not egl/osmesa", file=sys.stderr)
            return None
        try:
            import io

            from PIL import Image

            from twin.snapshot import SnapshotUnavailable, render_truck

            # pose row of that time (the poses start with the start pose at t0)
            i = int(np.searchsorted(self._t, float(tr["t"][k]) - 1e-9))
            i = min(i, len(self._t) - 1)
            j = self._bodies.index("chassis")
            rp = ramp(self.spec)
            img = render_truck(
                self._pos[i][j],
                self._quat[i][j],
                float(tr["steer"][k]) if "steer" in tr else 0.0,
                spec_obstacles(self.spec),
                [rp] if rp is not None else [],
            )
            buf = io.BytesIO()
            Image.fromarray(img).save(buf, format="PNG")
            return atomic_write_bytes(self.out_dir / SNAPSHOT, buf.getvalue())
        except SnapshotUnavailable as exc:
            print(f"snapshot skipped: no offscreen OpenGL ({exc})", file=sys.stderr)
        except Exception as exc:
            print(f"snapshot skipped: {' '.join(str(exc).split())}", file=sys.stderr)
        return None

    def _write(
        self,
        tmp: Path,
        tr: Mapping[str, np.ndarray],
        events: Sequence[Mapping[str, Any]],
        summary: Mapping[str, Any],
    ) -> None:
        import rerun as rr

        self.out_dir.mkdir(parents=True, exist_ok=True)
        rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        bp = blueprint(self.spec)
        rec.save(tmp, default_blueprint=bp)
        rec.send_recording_name(
            f"{self.spec.name} ({self.plant_name}, seed {summary.get('seed', '?')})"
        )
        try:
            self._log_scene(rr, rec, tr)
            self._log_truck(rr, rec)
            self._log_series(rr, rec, tr)
            self._log_events(rr, rec, tr, events, summary)
            self._log_status(rr, rec, summary)
        finally:
            rec.flush()
            rec.disconnect()

    def _log_scene(self, rr: Any, rec: Any, tr: Mapping[str, np.ndarray]) -> None:
        spec = self.spec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        xs = [spec.start.x] + [o.x for o in spec.obstacles]
        ys = [spec.start.y] + [o.y for o in spec.obstacles]
        reach = [0.0] + [o.radius + o.buffer for o in spec.obstacles]
        if spec.goal is not None:
            xs.append(spec.goal.x)
            ys.append(spec.goal.y)
        for key, out in (("x", xs), ("y", ys), ("ref_x", xs), ("ref_y", ys)):
            col = _finite(tr.get(key))
            if col.size:
                out.extend((float(col.min()), float(col.max())))
        pad = 3.0 + max(reach)
        lo = np.array([min(xs) - pad, min(ys) - pad])
        hi = np.array([max(xs) + pad, max(ys) + pad])
        rec.log(
            "world/ground",
            rr.Boxes3D(
                centers=[[*((lo + hi) / 2), -0.005]],
                half_sizes=[[*((hi - lo) / 2), 0.005]],
                colors=[_rgba8(GROUND_RGBA)],
                fill_mode="solid",
            ),
            static=True,
        )
        for i, o in enumerate(spec.obstacles):
            base = f"world/obstacles/{i}"
            rec.log(
                base,
                rr.Cylinders3D(
                    lengths=[OBSTACLE_HEIGHT],
                    radii=[o.radius],
                    centers=[[o.x, o.y, OBSTACLE_HEIGHT / 2]],
                    colors=[(180, 75, 75, 255)],
                    fill_mode="solid",
                    labels=[f"obstacle {i}: R = {o.radius:g} m, buffer {o.buffer:g} m"],
                ),
                static=True,
            )
            r = o.radius + o.buffer
            rec.log(
                f"{base}/buffer",
                rr.Cylinders3D(
                    lengths=[0.02],
                    radii=[r],
                    centers=[[o.x, o.y, 0.01]],
                    colors=[(230, 140, 60, 90)],
                    fill_mode="solid",
                ),
                static=True,
            )
            rec.log(
                f"{base}/buffer_edge",
                rr.LineStrips3D([_circle(o.x, o.y, r, 0.025)], colors=[(230, 120, 40, 255)],
                                radii=[0.02]),
                static=True,
            )  # fmt: skip
        rp = ramp(spec)
        if rp is not None:
            c, s = math.cos(rp.yaw), math.sin(rp.yaw)
            hw = rp.width / 2
            local = np.array(
                [[0, -hw, 0], [0, hw, 0], [rp.length, -hw, 0], [rp.length, hw, 0],
                 [rp.length, -hw, rp.height], [rp.length, hw, rp.height]]
            )  # fmt: skip
            px, py = rp.x - s * rp.lateral_offset, rp.y + c * rp.lateral_offset
            rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
            verts = local @ rot.T + [px, py, 0.0]
            tris = [[0, 2, 3], [0, 3, 1], [0, 1, 5], [0, 5, 4], [2, 4, 5], [2, 5, 3],
                    [0, 4, 2], [1, 3, 5]]  # fmt: skip
            rec.log(
                "world/ramps/0",
                rr.Mesh3D(vertex_positions=verts, triangle_indices=tris,
                          albedo_factor=(100, 100, 180, 255)),
                static=True,
            )  # fmt: skip
        if spec.goal is not None:
            g = spec.goal
            rec.log(
                "world/goal",
                rr.Points3D([[g.x, g.y, 0.05]], radii=[0.1], colors=[(30, 160, 30)],
                            labels=["goal"]),
                static=True,
            )  # fmt: skip
            rec.log(
                "world/goal/tolerance",
                rr.LineStrips3D([_circle(g.x, g.y, g.tolerance_m, 0.03)], colors=[(30, 160, 30)]),
                static=True,
            )
        elif "ref_x" in tr and "ref_y" in tr and len(tr["ref_x"]) > 1:
            pts = np.c_[tr["ref_x"], tr["ref_y"], np.full(len(tr["ref_x"]), 0.02)]
            rec.log(
                "world/reference",
                rr.LineStrips3D([pts], colors=[(30, 160, 30)], radii=[0.015]),
                static=True,
            )
        if "x" in tr and len(tr["x"]) > 1:
            pts = np.c_[tr["x"], tr["y"], np.full(len(tr["x"]), 0.03)]
            segs = np.stack([pts[:-1], pts[1:]], axis=1)
            two = np.asarray(tr.get("two_wheel", np.ones(len(pts), bool)), dtype=bool)
            colors = roll_colors(
                np.asarray(tr["roll"])[1:],
                two[1:],
                math.radians(spec.safety.roll_min_deg),
                math.radians(spec.safety.roll_max_deg),
            )
            rec.log("world/path", rr.LineStrips3D(segs, colors=colors, radii=[0.03]), static=True)

    def _log_truck(self, rr: Any, rec: Any) -> None:
        from twin.poses import truck_geometry

        geometry = truck_geometry()
        for shape in geometry.shapes:
            path = f"world/truck/{shape.body}/{shape.name}"
            rec.log(
                path,
                rr.Transform3D(translation=shape.pos, quaternion=_xyzw(np.array(shape.quat))),
                static=True,
            )
            rec.log(path, _shape_archetype(rr, shape), static=True)
        if not self._t:
            return
        times = [rr.TimeColumn(TIMELINE, duration=np.asarray(self._t))]
        pos = np.stack(self._pos)  # (T, nb, 3)
        quat = _xyzw(np.stack(self._quat))  # (T, nb, 4)
        for j, body in enumerate(self._bodies):
            rec.send_columns(
                f"world/truck/{body}",
                indexes=times,
                columns=rr.Transform3D.columns(translation=pos[:, j], quaternion=quat[:, j]),
            )

    def _log_series(self, rr: Any, rec: Any, tr: Mapping[str, np.ndarray]) -> None:
        if "t" not in tr or not len(tr["t"]):
            return
        times = [rr.TimeColumn(TIMELINE, duration=np.asarray(tr["t"], dtype=float))]
        obstacle_series = [
            Series(f"h_obs/obs_{i}", f"h_obs_{i}", f"h_obs {i}", 1.0, _palette(i))
            for i in range(len(self.spec.obstacles))
        ]
        for s in (*SERIES, *obstacle_series):
            if s.column not in tr:
                continue
            vals = np.asarray(tr[s.column], dtype=float) * s.scale
            vals = np.where(np.isfinite(vals), vals, np.nan)  # inf (no obstacle) = no point
            if np.all(np.isnan(vals)):
                continue
            path = f"series/{s.entity}"
            rec.log(path, rr.SeriesLines(names=s.label, colors=[s.color]), static=True)
            rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=vals))

    def _log_events(
        self,
        rr: Any,
        rec: Any,
        tr: Mapping[str, np.ndarray],
        events: Sequence[Mapping[str, Any]],
        summary: Mapping[str, Any],
    ) -> None:
        rows = [(float(e["t"]), str(e["kind"]), str(e.get("detail", ""))) for e in events]
        if summary.get("interrupted") or summary.get("error"):
            t_end = float(tr["t"][-1]) if "t" in tr and len(tr["t"]) else 0.0
            rows.append((t_end, "interrupted", str(summary.get("error") or "")))
        if not rows:
            return
        rows.sort(key=lambda r: r[0])
        rec.send_columns(
            "events",
            indexes=[rr.TimeColumn(TIMELINE, duration=[r[0] for r in rows])],
            columns=rr.TextLog.columns(
                text=[f"{k}: {d}" if d else k for _, k, d in rows],
                level=[EVENT_LEVELS.get(k, "INFO") for _, k, _ in rows],
            ),
        )

    def _log_status(self, rr: Any, rec: Any, summary: Mapping[str, Any]) -> None:
        status = run_status(summary)
        lines = [
            f"# {self.spec.name} on {self.plant_name}: {status}",
            "",
            f"* error: {summary['error']}" if summary.get("error") else "* error: none",
        ]
        for key in ("success", "reached_goal", "collided", "rolled_over", "min_clearance_m",
                    "min_h", "max_abs_roll_deg", "two_wheel_s", "training_wheel_s",
                    "slack_cycles", "cycle_ms_median", "sim_s", "wall_s"):  # fmt: skip
            if key in summary:
                v = summary[key]
                lines.append(f"* {key}: {v:.4g}" if isinstance(v, float) else f"* {key}: {v}")
        rec.log("run/status", rr.TextDocument("\n".join(lines), media_type="text/markdown"),
                static=True)  # fmt: skip
        rec.log(
            "run/status",
            rr.AnyValues(
                status=status,
                error=str(summary.get("error") or "none"),
                success=bool(summary.get("success")),
            ),
            static=True,
        )


def open_viewer(path: Path) -> bool:
    """Start a detached Rerun viewer on the saved file (``rerun FILE``). Opening the file,
    rather than streaming over gRPC, cannot hang the run when the viewer fails to start
    (a display that is set but unusable): the run is over and the file is complete."""
    import shutil
    import subprocess

    exe = Path(sys.executable).with_name("rerun")  # ships with rerun-sdk; venv maybe not on PATH
    viewer = str(exe) if exe.is_file() else shutil.which("rerun")
    if viewer is None:
        print(f"rerun: no viewer executable found; open {path} with `rerun`", file=sys.stderr)
        return False
    subprocess.Popen(  # our own viewer binary on our own file
        [viewer, str(path)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # outlives the run; Ctrl-C in the terminal does not kill it
    )
    return True


def snapshot_step(tr: Mapping[str, np.ndarray]) -> int | None:
    """Row index in the middle of the longest run of ``two_wheel`` rows (the last row if
    there is none; None for an empty trajectory)."""
    n = len(tr["t"]) if "t" in tr else 0
    if n == 0:
        return None
    two = np.asarray(tr.get("two_wheel", np.zeros(n, bool)), dtype=bool)
    best, best_len, start = n - 1, 0, None
    for i, on in enumerate([*two.tolist(), False]):
        if on and start is None:
            start = i
        elif not on and start is not None:
            if i - start > best_len:
                best, best_len = (start + i - 1) // 2, i - start
            start = None
    return best


def run_status(summary: Mapping[str, Any]) -> str:
    """``interrupted`` (Ctrl-C or divergence), ``error`` or ``completed``."""
    if summary.get("interrupted"):
        return "interrupted"
    return "error" if summary.get("error") else "completed"


def blueprint(spec: ScenarioSpec) -> Any:
    """3D view (following the chassis) beside the roll plot, tabs of the other series,
    and the event log / run status."""
    import rerun.blueprint as rrb

    tabs = [rrb.TimeSeriesView(origin=f"series/{g}", name=name) for g, name in SERIES_TABS]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin="world",
                name=f"{spec.name}: truck",
                eye_controls=rrb.EyeControls3D(tracking_entity="world/truck/chassis"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="series/roll", name="roll and BEM target [deg]"),
                rrb.Tabs(*tabs),
                rrb.Tabs(
                    rrb.TextLogView(origin="events", name="events"),
                    rrb.TextDocumentView(origin="run", name="run status"),
                ),
                row_shares=[2, 2, 1],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


# --------------------------------------------------------------------------- helpers


def roll_colors(
    roll: np.ndarray, two_wheel: np.ndarray, roll_min: float, roll_max: float
) -> np.ndarray:
    """RGBA uint8 (n, 4): blue at roll_min, green at 0, red at roll_max [rad] (clipped),
    grey where the truck is on four wheels."""
    roll = np.asarray(roll, dtype=float)
    lo, hi = min(roll_min, -1e-6), max(roll_max, 1e-6)
    a = np.where(roll >= 0, np.clip(roll / hi, 0, 1), -np.clip(roll / lo, 0, 1))  # in [-1, 1]
    pos, neg = np.clip(a, 0, 1), np.clip(-a, 0, 1)
    rgb = np.stack([40 + 200 * pos, 180 - 140 * (pos + neg), 40 + 200 * neg], axis=1)
    rgb[~np.asarray(two_wheel, dtype=bool)] = 130
    out = np.empty((len(roll), 4), dtype=np.uint8)
    out[:, :3] = np.clip(rgb, 0, 255)
    out[:, 3] = 255
    return out


def _shape_archetype(rr: Any, s: GeomShape) -> Any:
    color = [_rgba8(s.rgba)]
    if s.kind == "box":
        return rr.Boxes3D(half_sizes=[s.size], colors=color, fill_mode="solid")
    if s.kind == "cylinder":
        return rr.Cylinders3D(lengths=[2 * s.size[1]], radii=[s.size[0]], colors=color,
                              fill_mode="solid")  # fmt: skip
    if s.kind == "capsule":
        return rr.Capsules3D(lengths=[2 * s.size[1]], radii=[s.size[0]], colors=color,
                             translations=[[0.0, 0.0, -s.size[1]]], fill_mode="solid")  # fmt: skip
    if s.kind == "sphere":
        return rr.Ellipsoids3D(half_sizes=[[s.size[0]] * 3], colors=color, fill_mode="solid")
    if s.kind == "ellipsoid":
        return rr.Ellipsoids3D(half_sizes=[s.size], colors=color, fill_mode="solid")
    return rr.Mesh3D(vertex_positions=s.vertices, triangle_indices=s.faces, albedo_factor=color[0])


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) -> Rerun (x, y, z, w), any leading shape."""
    return np.asarray(q_wxyz)[..., [1, 2, 3, 0]]


def _rgba8(rgba: Sequence[float]) -> tuple[int, int, int, int]:
    return tuple(round(255 * min(max(float(c), 0.0), 1.0)) for c in rgba)  # type: ignore[return-value]


def _circle(x: float, y: float, r: float, z: float, n: int = 72) -> np.ndarray:
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    return np.c_[x + r * np.cos(a), y + r * np.sin(a), np.full(n + 1, z)]


def _palette(i: int) -> tuple[int, int, int]:
    colors = ((200, 40, 40), (40, 40, 200), (40, 160, 40), (200, 120, 0), (140, 40, 160))
    return colors[i % len(colors)]


def _finite(col: Any) -> np.ndarray:
    if col is None:
        return np.zeros(0)
    a = np.asarray(col, dtype=float)
    return a[np.isfinite(a)]


# --------------------------------------------------------------------------- a sweep

SWEEP_RECORDING = "sweep.rrd"
SWEEP_ROOT = "runs"
# per run: (entity under runs/<run>/, trajectory column, scale, view) of its time series
SWEEP_SERIES: tuple[tuple[str, str, float, str], ...] = (
    ("roll", "roll", DEG, "roll [deg]"),
    ("h_obs", "h_obs_min", 1.0, "obstacle barrier, smallest [m^2]"),
    ("h_roll", "h_roll", 1.0, "roll barrier"),
    ("h_roll_rate", "h_roll_rate", 1.0, "roll-rate barrier"),
)


def sweep_entity(run: str, *parts: str) -> str:
    """``/runs/<run>/<parts>``: one subtree per run; the run's name is its case folder
    with ``/`` as ``.`` (``scene-000.H5-v3-s1``), escaped where Rerun needs it."""
    import rerun as rr

    return str(rr.new_entity_path([SWEEP_ROOT, run.replace("/", "."), *parts]))


def sweep_blueprint(runs: Sequence[str]) -> Any:
    """The paths of all runs in one 3D view, beside their roll, obstacle barrier and roll
    barriers overlaid, one plot each (Rerun's queries have no mid-path wildcard, so the
    plots list every run's series)."""
    import rerun.blueprint as rrb

    plots = [
        rrb.TimeSeriesView(
            origin="/", contents=[f"+ {sweep_entity(r, entity)}" for r in runs], name=name
        )
        for entity, _, _, name in SWEEP_SERIES
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=f"/{SWEEP_ROOT}", name="paths of all runs"),
            rrb.Vertical(*plots),
            column_shares=[1, 1],
        ),
        collapse_panels=True,
    )


def write_sweep_recording(
    path: str | Path, runs: Sequence[tuple[str, ScenarioSpec, Path]]
) -> Path | None:
    """One recording of a sweep: for each (case name, scenario, run folder) with a
    trajectory, under ``/runs/<run>/``: ``path`` (C2's path, one colour per run, static),
    ``scene/obstacles`` and ``scene/goal`` (static), the series of SWEEP_SERIES on the
    ``sim_time`` timeline, and ``status`` (AnyValues: scene, seed, success,
    failure_reason). Written to a temporary file and renamed; never raises for a Rerun
    problem (one line on stderr, None)."""
    import rerun as rr

    from scenarios.results import SUMMARY, TRAJECTORY_NPZ, read_summary, read_trajectory

    path = Path(path)
    present = [(n, s, f) for n, s, f in runs if (f / TRAJECTORY_NPZ).is_file()]
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        rec = rr.RecordingStream(APP_ID, recording_id=uuid.uuid4())
        rec.save(tmp, default_blueprint=sweep_blueprint([n for n, _, _ in present]))
        rec.send_recording_name(f"sweep of {len(present)} runs")
        try:
            for i, (name, spec, folder) in enumerate(present):
                tr = read_trajectory(folder / TRAJECTORY_NPZ)
                summary = read_summary(folder / SUMMARY) if (folder / SUMMARY).is_file() else {}
                _log_sweep_run(rr, rec, name, spec, tr, summary, _palette(i))
        finally:
            rec.flush()
            rec.disconnect()
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except Exception as exc:
        print(f"rerun: sweep recording not written: {' '.join(str(exc).split())}", file=sys.stderr)
        tmp.unlink(missing_ok=True)
        return None
    return path


def _log_sweep_run(
    rr: Any,
    rec: Any,
    name: str,
    spec: ScenarioSpec,
    tr: Mapping[str, np.ndarray],
    summary: Mapping[str, Any],
    color: tuple[int, int, int],
) -> None:
    if spec.obstacles:
        rec.log(
            sweep_entity(name, "scene", "obstacles"),
            rr.Cylinders3D(
                lengths=[OBSTACLE_HEIGHT] * len(spec.obstacles),
                radii=[o.radius for o in spec.obstacles],
                centers=[[o.x, o.y, OBSTACLE_HEIGHT / 2] for o in spec.obstacles],
                colors=[(180, 75, 75, 120)],
            ),
            static=True,
        )
    if spec.goal is not None:
        rec.log(
            sweep_entity(name, "scene", "goal"),
            rr.Points3D([[spec.goal.x, spec.goal.y, 0.05]], radii=[0.1], colors=[(30, 160, 30)]),
            static=True,
        )
    if "x" in tr and len(tr["x"]) > 1:
        pts = np.c_[tr["x"], tr["y"], np.full(len(tr["x"]), 0.03)]
        rec.log(sweep_entity(name, "path"), rr.LineStrips3D([pts], colors=[color], radii=[0.03]),
                static=True)  # fmt: skip
    if "t" in tr and len(tr["t"]):
        times = [rr.TimeColumn(TIMELINE, duration=np.asarray(tr["t"], dtype=float))]
        for entity, column, scale, _ in SWEEP_SERIES:
            if column not in tr:
                continue
            vals = np.asarray(tr[column], dtype=float) * scale
            vals = np.where(np.isfinite(vals), vals, np.nan)
            if np.all(np.isnan(vals)):
                continue
            ent = sweep_entity(name, entity)
            rec.log(ent, rr.SeriesLines(names=name, colors=[color]), static=True)
            rec.send_columns(ent, indexes=times, columns=rr.Scalars.columns(scalars=vals))
    rec.log(
        sweep_entity(name, "status"),
        rr.AnyValues(
            scene=str(summary.get("scenario", spec.name)),
            seed=int(summary.get("seed") or 0),
            success=bool(summary.get("success")),
            failure_reason=str(summary.get("failure_reason") or "none"),
        ),
        static=True,
    )
