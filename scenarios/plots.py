"""PNG plots of a run, like the paper's Figs. 2-6 (matplotlib, no display needed).

Uses ``matplotlib.figure.Figure`` directly (Agg canvas, no pyplot global state), so it is
safe in worker processes and never opens a window. Angles are plotted in degrees.
Missing trajectory columns just leave the corresponding curve out.

matplotlib is imported on the first figure, not with this module: the runner imports it for
every run, and matplotlib costs ~0.4 s of start-up that a run without plots (a sweep with
``--no-plots``, the Gymnasium environment) never needs.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from scenarios.metrics import reference_xy
from scenarios.spec import ScenarioSpec

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

Trajectory = Mapping[str, Any]
DPI = 120


def _deg(a: Any) -> np.ndarray:
    return np.degrees(np.asarray(a, dtype=float))


def _figure(w: float, h: float, **adjust: float) -> Figure:
    from matplotlib.figure import Figure

    # Fixed margins instead of a layout engine: constrained layout doubles the plot time.
    fig = Figure(figsize=(w, h))
    fig.subplots_adjust(**{"left": 0.11, "right": 0.97, "bottom": 0.1, "top": 0.92, **adjust})
    return fig


def _legend(ax: Axes) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8)


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _shade(ax: Axes, t: np.ndarray, mask: np.ndarray | None, color: str, label: str) -> None:
    """Shade the time spans where ``mask`` holds."""
    if mask is None or t.size == 0 or not np.any(mask):
        return
    m = np.asarray(mask, dtype=bool)
    edges = np.flatnonzero(np.diff(np.r_[0, m.astype(int), 0]))
    first = True
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(
            t[a],
            t[min(b, t.size - 1)],
            color=color,
            alpha=0.15,
            lw=0,
            label=label if first else None,
        )
        first = False


def _clip_h(ax: Axes, spec: ScenarioSpec, values: list[np.ndarray]) -> None:
    """Far from an obstacle h = d^2 - (R+R_eps)^2 is huge; keep the zero crossing visible."""
    if not spec.obstacles or not values:
        return
    v = np.concatenate([np.asarray(a, dtype=float) for a in values])
    v = v[np.isfinite(v)]
    if v.size == 0:
        return
    cap = 5.0 * max((o.radius + o.buffer) ** 2 for o in spec.obstacles)
    lo, hi = min(float(v.min()), 0.0), min(float(v.max()), cap)
    pad = 0.05 * (hi - lo) or 1.0
    ax.set_ylim(lo - pad, hi + pad)


def draw_scene(ax: Axes, spec: ScenarioSpec) -> None:
    """Obstacles (solid), their buffers (gray annulus), start, goal, reference line."""
    from matplotlib.patches import Circle

    for i, o in enumerate(spec.obstacles):
        if o.buffer > 0:
            ax.add_patch(
                Circle(
                    (o.x, o.y),
                    o.radius + o.buffer,
                    color="0.8",
                    zorder=1,
                    label="buffer $R_\\epsilon$" if i == 0 else None,
                )
            )
        ax.add_patch(
            Circle(
                (o.x, o.y), o.radius, color="0.3", zorder=2, label="obstacle" if i == 0 else None
            )
        )
    ax.plot(spec.start.x, spec.start.y, "o", color="tab:green", ms=7, zorder=5, label="start")
    if spec.goal is not None:
        g = spec.goal
        ax.plot(g.x, g.y, "*", color="tab:red", ms=12, zorder=5, label="goal")
        ax.add_patch(Circle((g.x, g.y), g.tolerance_m, fill=False, ec="tab:red", ls=":", zorder=4))
    if spec.reference is not None and spec.reference.kind == "line":
        r = spec.reference
        tt = np.array([0.0, spec.duration_s])
        ax.plot(r.x0 + r.vx * tt, r.y0 + r.vy * tt, "--", color="0.5", lw=1, label="reference")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)


def _time(traj: Trajectory) -> np.ndarray:
    return np.asarray(traj.get("t", np.zeros(0)), dtype=float)


def plot_trajectory(path: Path, spec: ScenarioSpec, traj: Trajectory) -> Path:
    fig = _figure(6, 6)
    ax = fig.add_subplot()
    draw_scene(ax, spec)
    x, y = np.asarray(traj["x"], dtype=float), np.asarray(traj["y"], dtype=float)
    ax.plot(x, y, color="tab:blue", lw=1.8, zorder=3, label="truck (C2)")
    two = traj.get("two_wheel")
    if two is not None and np.any(two):
        i = int(np.argmax(np.asarray(two, dtype=bool)))
        ax.plot(x[i], y[i], "^", color="tab:orange", ms=7, zorder=5, label="lift-off")
    for flag, marker, label in (("collided", "x", "collision"), ("rolled_over", "X", "rollover")):
        f = traj.get(flag)
        if f is not None and np.any(f):
            i = int(np.argmax(np.asarray(f, dtype=bool)))
            ax.plot(x[i], y[i], marker, color="k", ms=10, zorder=6, label=label)
    ax.set_title(f"{spec.name}: trajectory")
    _legend(ax)
    return _save(fig, path)


def plot_roll(path: Path, spec: ScenarioSpec, traj: Trajectory) -> Path:
    fig = _figure(7, 4, bottom=0.13)
    ax = fig.add_subplot()
    t = _time(traj)
    if "roll" in traj:
        ax.plot(t, _deg(traj["roll"]), color="tab:blue", label="roll (true)")
    obs = traj.get("roll_observed")
    if obs is not None and "roll" in traj and np.max(np.abs(obs - traj["roll"])) > 1e-3:
        # sensor noise or a calibration error: the controller tracks the target in this frame
        ax.plot(t, _deg(obs), color="tab:cyan", lw=0.8, label="roll (observed)")
    if "roll_target" in traj:
        ax.plot(t, _deg(traj["roll_target"]), "--", color="tab:orange", label="BEM target")
    ax.axhline(spec.safety.roll_max_deg, color="tab:red", lw=1, label="roll_max")
    ax.axhline(spec.safety.roll_min_deg, color="tab:red", lw=1, ls=":", label="roll_min")
    _shade(ax, t, traj.get("training_wheel"), "tab:purple", "training wheel")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("roll [deg]")
    ax.set_title(f"{spec.name}: roll (0 = balanced on two wheels)")
    ax.grid(True, alpha=0.3)
    _legend(ax)
    return _save(fig, path)


def plot_phase(path: Path, spec: ScenarioSpec, traj: Trajectory) -> Path:
    """Roll phase portrait with the roll and roll-rate bounds (paper Fig. 4a)."""
    fig = _figure(6, 5, bottom=0.12)
    ax = fig.add_subplot()
    ax.plot(_deg(traj["roll"]), _deg(traj["roll_rate"]), color="tab:blue")
    ax.axvline(spec.safety.roll_max_deg, color="tab:red", lw=1, label="roll_max")
    for s in (1, -1):
        ax.axhline(
            s * spec.safety.roll_rate_max_deg_s,
            color="tab:red",
            lw=1,
            ls="--",
            label="roll_rate_max" if s == 1 else None,
        )
    ax.set_xlabel("roll [deg]")
    ax.set_ylabel("roll rate [deg/s]")
    ax.set_title(f"{spec.name}: roll phase portrait")
    ax.grid(True, alpha=0.3)
    _legend(ax)
    return _save(fig, path)


def plot_steer(path: Path, spec: ScenarioSpec, traj: Trajectory) -> Path:
    fig = _figure(7, 4, bottom=0.13)
    ax = fig.add_subplot()
    t = _time(traj)
    if "steer" in traj:
        ax.plot(t, _deg(traj["steer"]), color="tab:blue", label="steer (plant)")
    if "cmd_steer" in traj:
        ax.plot(t, _deg(traj["cmd_steer"]), "--", color="tab:orange", lw=1, label="command")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("steer [deg]")
    ax.set_title(f"{spec.name}: steering")
    ax.grid(True, alpha=0.3)
    _legend(ax)
    return _save(fig, path)


def plot_barriers(path: Path, spec: ScenarioSpec, traj: Trajectory) -> Path:
    fig = _figure(7, 6, hspace=0.1)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    t = _time(traj)
    shown = []
    for i in range(len(spec.obstacles)):
        key = f"h_obs_{i}"
        if key in traj:
            shown.append(np.asarray(traj[key], dtype=float))
            ax1.plot(t, shown[-1], label=f"h obstacle {i}")
    if not shown and "h_obs_min" in traj:
        shown.append(np.asarray(traj["h_obs_min"], dtype=float))
        ax1.plot(t, shown[-1], label="h obstacles (min)")
    _clip_h(ax1, spec, shown)
    ax1.axhline(0.0, color="k", lw=1)
    ax1.set_ylabel("obstacle h [m$^2$]")
    ax1.set_title(f"{spec.name}: barrier values (safe: h >= 0)")
    ax1.grid(True, alpha=0.3)
    _legend(ax1)
    for key, label in (("h_roll", "h roll"), ("h_roll_rate", "h roll rate")):
        if key in traj:
            ax2.plot(t, np.asarray(traj[key], dtype=float), label=label)
    ax2.axhline(0.0, color="k", lw=1)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("roll h")
    ax2.grid(True, alpha=0.3)
    _legend(ax2)
    return _save(fig, path)


def plot_tracking(path: Path, spec: ScenarioSpec, traj: Trajectory) -> Path:
    """Planar and roll tracking errors (paper Fig. 6)."""
    fig = _figure(7, 5, hspace=0.1)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    t = _time(traj)
    x, y = np.asarray(traj["x"], dtype=float), np.asarray(traj["y"], dtype=float)
    rx, ry = reference_xy(spec, traj)
    ax1.plot(t, x - rx, label="x - x_d")
    ax1.plot(t, y - ry, label="y - y_d")
    ax1.plot(t, np.hypot(x - rx, y - ry), "k", lw=1, label="|r - r_d|")
    ax1.axhline(0.0, color="0.5", lw=0.8)
    ax1.set_ylabel("planar error [m]")
    ax1.set_title(f"{spec.name}: tracking errors")
    ax1.grid(True, alpha=0.3)
    _legend(ax1)
    if "roll" in traj and "roll_target" in traj:
        ax2.plot(t, _deg(traj["roll"]) - _deg(traj["roll_target"]), label="roll - BEM")
        _legend(ax2)
    ax2.axhline(0.0, color="0.5", lw=0.8)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("roll error [deg]")
    ax2.grid(True, alpha=0.3)
    return _save(fig, path)


def plot_run(out_dir: str | Path, spec: ScenarioSpec, trajectory: Trajectory) -> list[Path]:
    """All plots of one run into ``out_dir``: trajectory.png, roll.png, steer.png,
    barriers.png, plus phase.png (roll phase portrait) when roll_rate is logged and
    tracking.png for line references. Returns the written paths."""
    out = Path(out_dir)
    if len(_time(trajectory)) == 0 or "x" not in trajectory or "y" not in trajectory:
        return []
    paths = [
        plot_trajectory(out / "trajectory.png", spec, trajectory),
        plot_roll(out / "roll.png", spec, trajectory),
        plot_steer(out / "steer.png", spec, trajectory),
        plot_barriers(out / "barriers.png", spec, trajectory),
    ]
    if "roll" in trajectory and "roll_rate" in trajectory:
        paths.append(plot_phase(out / "phase.png", spec, trajectory))
    if spec.reference is not None and spec.reference.kind == "line":
        paths.append(plot_tracking(out / "tracking.png", spec, trajectory))
    return paths


def plot_comparison(
    out_path: str | Path, runs: Mapping[str, Trajectory], spec: ScenarioSpec, title: str = ""
) -> Path:
    """Overlay several runs of one scene (e.g. H = 1, 5, 10, 15 like the paper's Fig. 2):
    trajectory, roll, steering and the smallest obstacle barrier, one colour per label."""
    fig = _figure(12, 9, left=0.07, hspace=0.25, wspace=0.2)
    (a_xy, a_roll), (a_steer, a_h) = fig.subplots(2, 2)
    draw_scene(a_xy, spec)
    hs = []
    for label, traj in runs.items():
        t = _time(traj)
        if t.size == 0:
            continue
        (line,) = a_xy.plot(
            np.asarray(traj["x"]), np.asarray(traj["y"]), lw=1.5, zorder=3, label=label
        )
        c = line.get_color()
        if "roll" in traj:
            a_roll.plot(t, _deg(traj["roll"]), color=c, label=label)
        if "steer" in traj:
            a_steer.plot(t, _deg(traj["steer"]), color=c, label=label)
        if "h_obs_min" in traj:
            hs.append(np.asarray(traj["h_obs_min"], dtype=float))
            a_h.plot(t, hs[-1], color=c, label=label)
    _clip_h(a_h, spec, hs)
    _legend(a_xy)
    a_roll.axhline(spec.safety.roll_max_deg, color="tab:red", lw=1, label="roll_max")
    a_roll.set(xlabel="t [s]", ylabel="roll [deg]", title="roll")
    a_steer.set(xlabel="t [s]", ylabel="steer [deg]", title="steering")
    a_h.axhline(0.0, color="k", lw=1)
    a_h.set(xlabel="t [s]", ylabel="min obstacle h [m$^2$]", title="obstacle barrier")
    for ax in (a_roll, a_steer, a_h):
        ax.grid(True, alpha=0.3)
        _legend(ax)
    fig.suptitle(title or f"{spec.name}: comparison")
    return _save(fig, Path(out_path))
