"""The random scene generator: deterministic for a seed, every file loads, and every rule
of scenarios.scenes holds (checked here with its own geometry, not the generator's)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from scenarios.cli import main
from scenarios.scenes import write_random_scenes
from scenarios.spec import ScenarioError, load_scenario


def _point_segment(p, a, b) -> float:
    ax, ay = a
    bx, by = b
    t = ((p[0] - ax) * (bx - ax) + (p[1] - ay) * (by - ay)) / ((bx - ax) ** 2 + (by - ay) ** 2)
    t = min(1.0, max(0.0, t))
    return math.dist(p, (ax + t * (bx - ax), ay + t * (by - ay)))


def check_rules(spec) -> None:
    s, g = spec.start, spec.goal
    start, goal = (s.x, s.y), (g.x, g.y)
    d = math.dist(start, goal)
    assert 14.0 <= d <= 28.0
    bearing = math.degrees(math.atan2(g.y - s.y, g.x - s.x))
    assert abs((s.yaw_deg - bearing + 180.0) % 360.0 - 180.0) <= 60.0
    assert 2.0 <= spec.vehicle.speed_mps <= 3.5
    assert (spec.safety.roll_max_deg, spec.safety.roll_min_deg) == (10.0, -10.0)
    assert spec.duration_s >= 4.0 * d / spec.vehicle.speed_mps + 10.0
    assert spec.controller == {}  # no [controller] keys
    assert len(spec.obstacles) <= 2
    for o in spec.obstacles:
        reach = o.radius + o.buffer
        assert 1.0 <= o.radius <= 2.5 and o.buffer == 0.5
        assert _point_segment((o.x, o.y), start, goal) <= o.radius + 1.0 + 1e-9
        along = ((o.x - s.x) * (g.x - s.x) + (o.y - s.y) * (g.y - s.y)) / d**2
        assert 0.25 <= along <= 0.75
        assert math.dist(start, (o.x, o.y)) - reach >= 3.0
        assert math.dist(goal, (o.x, o.y)) - reach >= 3.0
    if len(spec.obstacles) == 2:
        a, b = spec.obstacles
        assert (
            math.dist((a.x, a.y), (b.x, b.y)) - (a.radius + a.buffer) - (b.radius + b.buffer) >= 3.0
        )
    if spec.plant == "analytic":
        assert spec.start.mode == "two-wheel" and spec.start_speed_mps == spec.vehicle.speed_mps
        assert spec.goal.tolerance_m == 0.5 and spec.initiation.kind == "none"
        return
    assert spec.start.mode == "four-wheel" and spec.twin.randomize
    assert spec.goal.tolerance_m == 1.0 and spec.success.min_two_wheel_s == 1.0
    ini = spec.initiation
    assert ini.kind in ("sharp-turn", "ramp")
    if ini.kind == "sharp-turn":
        assert 0.5 <= ini.start_s <= 1.5 and ini.steer_deg == 30.0
    else:
        assert 3.0 <= ini.ramp_distance_m <= 6.0
        yaw = math.radians(s.yaw_deg)
        length = ini.ramp_distance_m + 4.0
        end = (s.x + length * math.cos(yaw), s.y + length * math.sin(yaw))
        for o in spec.obstacles:
            assert _point_segment((o.x, o.y), start, end) >= o.radius + o.buffer + 3.0 - 1e-9


@pytest.mark.parametrize("plant", ["analytic", "twin"])
def test_same_seed_same_files(tmp_path: Path, plant: str) -> None:
    a = write_random_scenes(tmp_path / "a", plant, 6, 11)
    b = write_random_scenes(tmp_path / "b", plant, 6, 11)
    assert [p.name for p in a] == [f"scene-{i:03d}.toml" for i in range(6)]
    assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]
    c = write_random_scenes(tmp_path / "c", plant, 6, 12)
    assert [p.read_bytes() for p in a] != [p.read_bytes() for p in c]


@pytest.mark.parametrize("plant", ["analytic", "twin"])
def test_every_rule_holds_on_many_seeds(tmp_path: Path, plant: str) -> None:
    counts, kinds = set(), set()
    for seed in range(25):
        for path in write_random_scenes(tmp_path / f"s{seed}", plant, 8, seed):
            spec = load_scenario(path)  # every file loads and validates
            assert spec.name == f"rand-{plant}-s{seed}-{path.stem.split('-')[1]}"
            assert spec.description and "\n" not in spec.description
            raw = tomllib.loads(path.read_text())
            assert "controller" not in raw and "pre_turn_deg" not in raw.get("initiation", {})
            check_rules(spec)
            counts.add(len(spec.obstacles))
            kinds.add(spec.initiation.kind)
    assert counts == {0, 1, 2}
    assert kinds == ({"sharp-turn", "ramp"} if plant == "twin" else {"none"})


def test_cli_scenes_random(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "scenes"
    argv = ["scenes", "random", "--plant", "twin", "--n", "3", "--seed", "7", "--out", str(out)]
    assert main(argv) == 0
    assert sorted(p.name for p in out.glob("*.toml")) == [
        "scene-000.toml", "scene-001.toml", "scene-002.toml",
    ]  # fmt: skip
    assert str(out) in capsys.readouterr().out
    assert main(argv) == 0  # the same files again: fine
    (out / "mine.toml").write_text("x = 1\n")
    assert main(argv) == 2  # a folder with other scenario files: refused


def test_bad_generator_input(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="--n"):
        write_random_scenes(tmp_path, "twin", 0, 1)
    with pytest.raises(ScenarioError, match="--seed"):
        write_random_scenes(tmp_path, "twin", 1, -1)
    with pytest.raises(ScenarioError, match="--plant"):
        write_random_scenes(tmp_path, "mars", 1, 1)
