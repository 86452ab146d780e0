"""Random goal scenes by stated rules: ``skistunt scenes random --plant P --n N --seed S --out DIR``.

Each scene is a scenario file (``scene-000.toml``, ...) that ``load_scenario`` accepts and
``skistunt sweep DIR`` runs. The same ``(plant, n, seed)`` gives the same files byte for
byte (one ``numpy.random.Generator`` seeded with ``seed`` draws the scenes in order).

Rules (lengths [m], angles [deg], speeds [m/s]; every value is rounded as written to the
file, and the rules are checked on the rounded values: a draw that breaks one is drawn
again, with the number of obstacles kept):

* start C2 anywhere in [-10, 10]^2; goal at a distance D in [14, 28] on a uniform bearing;
* start heading within 60 deg of the goal's bearing (uniform);
* 0, 1 or 2 circular obstacles (equally likely), radius R in [1.0, 2.5], buffer 0.5, near
  the straight start-goal path: the centre within R + 1 of it sideways and between 25 % and
  75 % of D along it; obstacles at least 3 apart edge to edge, buffers included; start and
  goal at least 3 from every obstacle's buffer edge;
* cruise speed v in [2, 3.5]; the paper's roll band, ``safety.roll_max_deg = 10``,
  ``roll_min_deg = -10`` (the plant narrows it to what it physically allows);
* duration ceil(4 D / v + 10) s: room for a run three times as long as the straight drive,
  plus an initiation;
* analytic plant: two-wheel start at the cruise speed, goal tolerance 0.5;
* twin: four-wheel start at the cruise speed, ``[twin] randomize = true``, goal tolerance
  1.0, ``success.min_two_wheel_s = 1`` (the goal counts only on two wheels), and one of two initiations (equally likely): a
  ``sharp-turn`` at ``start_s`` in [0.5, 1.5] s with ``steer_deg = 30``, or a ``ramp``
  ``ramp_distance_m`` in [3, 6] ahead along the start heading (``start_s`` = the time to
  reach it at the start speed). The ramp lies on the straight path along the start
  heading, and the truck meets it at ~3.5 m/s, so that path is kept as clear as the gaps
  between obstacles: no obstacle's buffer edge comes within 3 m of its first
  ramp_distance + 4 m (an obstacle barrier keeps a truck at that speed ~2 m further out
  than its radius, ``control.planner.barrier_speed_coefficient``, and would push it off
  the ramp).

No ``[controller]`` keys are written: the scenes take the controller's defaults.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from scenarios import results
from scenarios.spec import ScenarioError, ScenarioSpec, dumps_toml, load_scenario

PLANTS: tuple[str, ...] = ("analytic", "twin")
FILE_PATTERN = "scene-{index:03d}.toml"
MAX_DRAWS = 10_000  # draws per scene before giving up (a scene is found in a few)


@dataclass(frozen=True)
class SceneRules:
    """The generator's rules (module docstring); lengths [m], angles [deg], speeds [m/s]."""

    start_box: float = 10.0  # start x and y in [-start_box, start_box]
    distance: tuple[float, float] = (14.0, 28.0)
    heading_off_max: float = 60.0
    obstacle_counts: tuple[int, ...] = (0, 1, 2)
    radius: tuple[float, float] = (1.0, 2.5)
    buffer: float = 0.5
    lateral_extra: float = 1.0  # centre within R + this of the straight path
    along: tuple[float, float] = (0.25, 0.75)  # fraction of D along the path
    gap_min: float = 3.0  # obstacle to obstacle, buffer edge to buffer edge
    endpoint_clear: float = 3.0  # start and goal to any buffer edge
    speed: tuple[float, float] = (2.0, 3.5)
    roll_band: tuple[float, float] = (-10.0, 10.0)
    analytic_goal_tolerance: float = 0.5
    twin_goal_tolerance: float = 1.0
    # on two wheels when it arrives (a stunt's goal counts on two wheels) and for at least this
    # long: a ramp 6 m out leaves 8 m of a 14 m scene, 2.3 s at 3.5 m/s
    twin_min_two_wheel_s: float = 1.0
    sharp_turn_start_s: tuple[float, float] = (0.5, 1.5)
    sharp_turn_steer_deg: float = 30.0
    ramp_distance: tuple[float, float] = (3.0, 6.0)
    ramp_path_extra: float = 4.0  # the ramp path runs ramp_distance + this along the heading
    ramp_path_clear: float = 3.0  # buffer edge to the ramp path, at least (as gap_min)

    def duration_s(self, distance: float, speed: float) -> float:
        """ceil(4 D / v + 10) [s]: three straight-line times and the initiation, with room."""
        return float(math.ceil(4.0 * distance / speed + 10.0))


RULES = SceneRules()


# --------------------------------------------------------------------------- geometry


def segment_distance(
    p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]
) -> float:
    """Distance [m] from point p to the segment a-b."""
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    den = dx * dx + dy * dy
    s = 0.0 if den == 0.0 else min(1.0, max(0.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / den))
    return math.hypot(p[0] - (ax + s * dx), p[1] - (ay + s * dy))


def rule_violations(spec: ScenarioSpec, rules: SceneRules = RULES) -> list[str]:
    """Every rule of the module docstring that ``spec`` breaks (empty: a valid scene).
    The generator draws again while this is not empty."""
    out: list[str] = []
    s, g = spec.start, spec.goal
    if g is None:
        return ["no goal"]
    start, goal = (s.x, s.y), (g.x, g.y)
    dist = math.hypot(g.x - s.x, g.y - s.y)
    if not rules.distance[0] <= dist <= rules.distance[1]:
        out.append(f"start-goal distance {dist:.3f} outside {rules.distance}")
    bearing = math.degrees(math.atan2(g.y - s.y, g.x - s.x))
    off = (s.yaw_deg - bearing + 180.0) % 360.0 - 180.0
    if abs(off) > rules.heading_off_max:
        out.append(f"start heading {off:.2f} deg off the goal bearing")
    if not rules.speed[0] <= spec.vehicle.speed_mps <= rules.speed[1]:
        out.append(f"speed {spec.vehicle.speed_mps} outside {rules.speed}")
    if len(spec.obstacles) not in rules.obstacle_counts:
        out.append(f"{len(spec.obstacles)} obstacles")
    ux, uy = (g.x - s.x) / dist, (g.y - s.y) / dist
    for i, o in enumerate(spec.obstacles):
        reach = o.radius + o.buffer
        if not rules.radius[0] <= o.radius <= rules.radius[1] or o.buffer != rules.buffer:
            out.append(f"obstacle {i}: radius {o.radius} / buffer {o.buffer}")
        along = ((o.x - s.x) * ux + (o.y - s.y) * uy) / dist
        side = abs(-(o.x - s.x) * uy + (o.y - s.y) * ux)
        if not rules.along[0] <= along <= rules.along[1]:
            out.append(f"obstacle {i}: {along:.3f} of the way along the path")
        if side > o.radius + rules.lateral_extra:
            out.append(f"obstacle {i}: {side:.3f} m beside the path")
        for label, p in (("start", start), ("goal", goal)):
            edge = math.hypot(p[0] - o.x, p[1] - o.y) - reach
            if edge < rules.endpoint_clear:
                out.append(f"obstacle {i}: {label} {edge:.3f} m from the buffer edge")
        for j, q in enumerate(spec.obstacles[:i]):
            gap = math.hypot(o.x - q.x, o.y - q.y) - reach - (q.radius + q.buffer)
            if gap < rules.gap_min:
                out.append(f"obstacles {j} and {i}: gap {gap:.3f} m")
    ini = spec.initiation
    if ini.kind == "ramp":
        length = (ini.ramp_distance_m or 0.0) + rules.ramp_path_extra
        yaw = math.radians(s.yaw_deg)
        end = (s.x + length * math.cos(yaw), s.y + length * math.sin(yaw))
        for i, o in enumerate(spec.obstacles):
            edge = segment_distance((o.x, o.y), start, end) - o.radius - o.buffer
            if edge < rules.ramp_path_clear:
                out.append(f"obstacle {i}: {edge:.3f} m from the ramp path")
    return out


# --------------------------------------------------------------------------- drawing


def _uniform(rng: np.random.Generator, lo_hi: tuple[float, float], digits: int) -> float:
    return round(float(rng.uniform(*lo_hi)), digits)


def draw_scene(
    rng: np.random.Generator, plant: str, index: int, seed: int, rules: SceneRules = RULES
) -> dict[str, Any]:
    """One scene as a TOML-shaped dict (``dumps_toml``), drawn from ``rng`` by the rules.

    Raises RuntimeError if no valid draw is found in MAX_DRAWS tries (it takes a few)."""
    if plant not in PLANTS:
        raise ScenarioError(f"--plant must be one of {', '.join(PLANTS)}, got {plant!r}")
    n_obstacles = int(rng.choice(rules.obstacle_counts))
    kind = str(rng.choice(["sharp-turn", "ramp"])) if plant == "twin" else "none"
    for _ in range(MAX_DRAWS):
        data = _draw_once(rng, plant, kind, n_obstacles, rules)
        data["name"] = f"rand-{plant}-s{seed}-{index:03d}"
        data["description"] = _describe(data, index, seed)
        spec = _parse(data)
        if not rule_violations(spec, rules):
            return data
    raise RuntimeError(f"no valid scene in {MAX_DRAWS} draws (plant {plant}, index {index})")


def _draw_once(
    rng: np.random.Generator, plant: str, kind: str, n_obstacles: int, rules: SceneRules
) -> dict[str, Any]:
    box = (-rules.start_box, rules.start_box)
    sx, sy = _uniform(rng, box, 2), _uniform(rng, box, 2)
    dist = float(rng.uniform(*rules.distance))
    bearing = float(rng.uniform(-180.0, 180.0))
    gx = round(sx + dist * math.cos(math.radians(bearing)), 2)
    gy = round(sy + dist * math.sin(math.radians(bearing)), 2)
    yaw = round(bearing + float(rng.uniform(-rules.heading_off_max, rules.heading_off_max)), 1)
    speed = _uniform(rng, rules.speed, 2)
    ux, uy = math.cos(math.radians(bearing)), math.sin(math.radians(bearing))
    obstacles = []
    for _ in range(n_obstacles):
        radius = _uniform(rng, rules.radius, 2)
        along = float(rng.uniform(*rules.along)) * dist
        side = float(rng.uniform(-1.0, 1.0)) * (radius + rules.lateral_extra)
        obstacles.append(
            {
                "x": round(sx + along * ux - side * uy, 2),
                "y": round(sy + along * uy + side * ux, 2),
                "radius": radius,
                "buffer": rules.buffer,
            }
        )
    true_dist = math.hypot(gx - sx, gy - sy)
    twin = plant == "twin"
    tolerance = rules.twin_goal_tolerance if twin else rules.analytic_goal_tolerance
    data: dict[str, Any] = {
        "name": "",
        "description": "",
        "plant": plant,
        "duration_s": rules.duration_s(true_dist, speed),
        "vehicle": {"speed_mps": speed},
        "start": {"x": sx, "y": sy, "yaw_deg": yaw, "mode": "four-wheel" if twin else "two-wheel"},
        "goal": {"x": gx, "y": gy, "tolerance_m": tolerance},
        "safety": {"roll_max_deg": rules.roll_band[1], "roll_min_deg": rules.roll_band[0]},
    }
    if twin:
        if kind == "sharp-turn":
            data["initiation"] = {
                "kind": kind,
                "start_s": _uniform(rng, rules.sharp_turn_start_s, 2),
                "steer_deg": rules.sharp_turn_steer_deg,
            }
        else:
            ramp_m = _uniform(rng, rules.ramp_distance, 2)
            data["initiation"] = {
                "kind": kind,
                "start_s": round(ramp_m / speed, 2),
                "ramp_distance_m": ramp_m,
            }
        data["twin"] = {"randomize": True}
        data["success"] = {"min_two_wheel_s": rules.twin_min_two_wheel_s}
    if obstacles:
        data["obstacles"] = obstacles
    return data


def _describe(data: dict[str, Any], index: int, seed: int) -> str:
    s, g = data["start"], data["goal"]
    dist = math.hypot(g["x"] - s["x"], g["y"] - s["y"])
    bearing = math.degrees(math.atan2(g["y"] - s["y"], g["x"] - s["x"]))
    off = (s["yaw_deg"] - bearing + 180.0) % 360.0 - 180.0
    ini = data.get("initiation", {}).get("kind")
    start = f"four wheels, {ini} initiation" if ini else "two wheels"
    n = len(data.get("obstacles", []))
    return (
        f"Random {data['plant']} scene {index} (generator seed {seed}): from {start} at "
        f"{data['vehicle']['speed_mps']:g} m/s, reach a goal {dist:.1f} m away (start heading "
        f"{off:+.0f} deg off its bearing) past {n} obstacle{'s' if n != 1 else ''}"
    )


def _parse(data: dict[str, Any]) -> ScenarioSpec:
    from scenarios.spec import parse_scenario

    return parse_scenario(data, str(data.get("name") or "scene"))


# --------------------------------------------------------------------------- files


def write_random_scenes(out_dir: str | Path, plant: str, n: int, seed: int) -> list[Path]:
    """Write ``n`` scenes ``scene-000.toml`` ... into ``out_dir`` and return their paths;
    each file is loaded back with ``load_scenario`` (a file that did not load would be a
    bug here, not bad input). Refuses a folder that already holds other .toml files (a
    folder sweep would run them too)."""
    if n < 1:
        raise ScenarioError(f"--n must be >= 1, got {n}")
    if seed < 0:
        raise ScenarioError(f"--seed must be >= 0, got {seed}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ScenarioError(f"--out {out}: exists and is not a folder")
    names = [FILE_PATTERN.format(index=i) for i in range(n)]
    if out.is_dir():
        others = sorted(p.name for p in out.glob("*.toml") if p.name not in names)
        if others:
            raise ScenarioError(
                f"--out {out} already holds other scenario files ({', '.join(others[:3])}"
                f"{', ...' if len(others) > 3 else ''}): use an empty folder"
            )
    rng = np.random.default_rng(seed)
    paths = []
    for i, name in enumerate(names):
        data = draw_scene(rng, plant, i, seed)
        path = results.atomic_write_text(out / name, dumps_toml(data))
        load_scenario(path)  # validates what was written
        paths.append(path)
    return paths
