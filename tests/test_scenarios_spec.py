"""Scenario files: every built-in loads; every bad input is a one-line ScenarioError
naming the key; --set overrides; mapping onto ControllerConfig (degrees -> radians)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from control.config import ControllerConfig
from scenarios.registry import BUILTIN, BUILTIN_DIR, list_scenarios
from scenarios.spec import (
    ScenarioError,
    controller_config,
    load_scenario,
    loads_scenario,
    obstacles,
    ramp,
    spec_to_toml,
    speed_overrides,
    start_pose,
    with_overrides,
)

GOOD = """
name = "t"
plant = "analytic"
duration_s = 10.0

[vehicle]
speed_mps = 2.5

[start]
x = 0.0
y = 0.0
yaw_deg = 45.0
mode = "two-wheel"
roll_deg = 0.0

[goal]
x = 10.0
y = 10.0

[[obstacles]]
x = 5.0
y = 5.0
radius = 2.5
buffer = 0.5

[controller]
horizon = 5

[safety]
roll_max_deg = 10.0
roll_rate_max_deg_s = 50.0
"""


def write(tmp_path: Path, text: str, name: str = "scenario.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def error_of(tmp_path: Path, text: str, overrides: list[str] | None = None) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(write(tmp_path, text)), overrides or [])
    msg = str(info.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_builtin_scenario_loads_and_maps(name: str) -> None:
    spec = load_scenario(name, [])
    assert spec.name == name
    assert spec.plant == ("twin" if name.startswith("twin-") else "analytic")
    assert (spec.goal is None) != (spec.reference is None)
    cfg = controller_config(spec, use_cbf=True, use_gp=True)
    assert isinstance(cfg, ControllerConfig)
    assert cfg.safety.roll_max == pytest.approx(math.radians(spec.safety.roll_max_deg))
    pose = start_pose(spec)
    assert pose.yaw == pytest.approx(math.radians(spec.start.yaw_deg))
    assert len(obstacles(spec)) == len(spec.obstacles)
    # The resolved spec written as TOML loads back to the same spec.
    assert loads_scenario(spec_to_toml(spec)) == spec


def test_registry_matches_files_and_lists_one_line_each() -> None:
    on_disk = {p.stem for p in BUILTIN_DIR.glob("*.toml")}
    assert on_disk == set(BUILTIN)
    items = list_scenarios()
    assert [n for n, _ in items] == list(BUILTIN)
    assert all(d and "\n" not in d for _, d in items)


def test_paper_numbers() -> None:
    a = load_scenario("paper-a")
    assert (a.obstacles[0].x, a.obstacles[0].y, a.obstacles[0].radius) == (5, 5, 2.5)
    assert a.obstacles[0].buffer == 0.5 and a.vehicle.speed_mps == 2.5
    assert (a.goal.x, a.goal.y) == (10, 10) and a.start.yaw_deg == 45
    c = load_scenario("paper-c")
    assert c.start.mode == "four-wheel" and c.initiation.kind == "sharp-turn"
    assert c.safety.roll_max_deg == 5 and c.safety.roll_rate_max_deg_s == 50
    d = load_scenario("paper-d")
    assert [(o.x, o.y) for o in d.obstacles] == [(20, 20), (27.5, 27.5), (35, 35)]
    assert d.reference.vx == d.reference.vy == 1.6 and d.initiation.start_s == 5
    assert d.vehicle.speed_mps == pytest.approx(1.6 * math.sqrt(2), rel=1e-6)


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (("radius = 2.5", "radius = -1.0"), "obstacles[0].radius"),
        (("radius = 2.5", "radius = 0"), "obstacles[0].radius"),
        (("buffer = 0.5", "buffer = -0.1"), "obstacles[0].buffer"),
        (("duration_s = 10.0", "duration_s = -1.0"), "duration_s"),
        (("duration_s = 10.0", "duration_s = nan"), "duration_s"),
        (("duration_s = 10.0", "duration_s = inf"), "duration_s"),
        (("duration_s = 10.0", 'duration_s = "long"'), "duration_s"),
        (("horizon = 5", "horizon = 0"), "controller.horizon"),
        (("horizon = 5", "horizon = -3"), "controller.horizon"),
        (("horizon = 5", "horizon = 5.5"), "controller.horizon"),
        (("horizon = 5", "horizon = true"), "controller.horizon"),
        (("speed_mps = 2.5", "speed_mps = true"), "vehicle.speed_mps"),
        (("speed_mps = 2.5", "speed_mps = 0.0"), "vehicle.speed_mps"),
        (("x = 10.0", "x = false"), "goal.x"),
        (("roll_max_deg = 10.0", "roll_max_deg = 90.0"), "safety.roll_max_deg"),
        (("roll_max_deg = 10.0", "roll_max_deg = -5.0"), "safety.roll_max_deg"),
        (('mode = "two-wheel"', 'mode = "three-wheel"'), "start.mode"),
        (('plant = "analytic"', 'plant = "gazebo"'), "plant"),
        (("horizon = 5", "horizon = 5\nbogus = 1"), "controller.bogus"),
        (("roll_deg = 0.0", "roll_deg = 0.0\ncolour = 1"), "start.colour"),
        (("buffer = 0.5", "buffer = 0.5\nheight = 1"), "obstacles[0].height"),
        (('name = "t"', 'name = "t"\nspeed = 3'), "speed"),
        (("horizon = 5", "horizon = 5\nsteer_max = 0.5"), "controller.steer_max"),
        (("horizon = 5", "horizon = 5\nroll_max_deg = 5"), "controller.roll_max_deg"),
        (("horizon = 5", 'horizon = 5\ncbf_gains = "complex"'), "controller.cbf_gains"),
        (("horizon = 5", "horizon = 5\nw_input = [1.0]"), "controller.w_input"),
        (
            ("speed_mps = 2.5", "speed_mps = 2.5\n[initiation]\nkind = 'sharp-turn'"),
            "initiation.kind",
        ),
    ],
)
def test_bad_values_name_the_key(tmp_path: Path, change: tuple[str, str], key: str) -> None:
    old, new = change
    assert old in GOOD
    msg = error_of(tmp_path, GOOD.replace(old, new, 1))
    assert msg.startswith("scenario.toml: ")
    assert key in msg


def test_good_file_loads_with_int_for_float(tmp_path: Path) -> None:
    spec = load_scenario(str(write(tmp_path, GOOD.replace("duration_s = 10.0", "duration_s = 10"))))
    assert spec.duration_s == 10.0 and isinstance(spec.duration_s, float)


def test_syntax_error(tmp_path: Path) -> None:
    msg = error_of(tmp_path, GOOD.replace("[vehicle]", "[vehicle"))
    assert "syntax" in msg and msg.startswith("scenario.toml")


def test_missing_file_and_unknown_name(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(str(tmp_path / "nope.toml"))
    with pytest.raises(ScenarioError, match="unknown scenario"):
        load_scenario("no-such-builtin")


def test_missing_required_keys(tmp_path: Path) -> None:
    assert "vehicle.speed_mps" in error_of(tmp_path, GOOD.replace("speed_mps = 2.5", ""))
    assert "duration_s" in error_of(tmp_path, GOOD.replace("duration_s = 10.0", ""))
    assert "vehicle" in error_of(tmp_path, GOOD.replace("[vehicle]\nspeed_mps = 2.5", ""))


def test_goal_xor_reference(tmp_path: Path) -> None:
    both = GOOD + "\n[reference]\nvx = 1.0\nvy = 1.0\n"
    assert "exactly one" in error_of(tmp_path, both)
    neither = GOOD.replace("[goal]\nx = 10.0\ny = 10.0", "")
    assert "exactly one" in error_of(tmp_path, neither)


def test_a_line_is_driven_at_its_own_speed(tmp_path: Path) -> None:
    """A cruise speed other than the line's would leave a steady along-track error, so the
    file must say one speed; the built-in lines do (paper-d, twin-slalom at 1.6 sqrt 2)."""
    line = GOOD.replace("[goal]\nx = 10.0\ny = 10.0", "[reference]\nvx = 1.5\nvy = 2.0")
    assert load_scenario(str(write(tmp_path, line))).reference.vx == 1.5  # |v| = 2.5
    msg = error_of(tmp_path, line, ["vehicle.speed_mps=2.8"])
    assert "vehicle.speed_mps 2.8" in msg and "2.5 m/s" in msg and "reference.vx" in msg
    faster = load_scenario(
        "twin-slalom", ["vehicle.speed_mps=2.8", "reference.vx=1.979899", "reference.vy=1.979899"]
    )
    assert faster.vehicle.speed_mps == 2.8
    # what sweep --speeds uses: the line scaled along its own direction
    slalom = load_scenario("twin-slalom")
    at = with_overrides(slalom, speed_overrides(slalom, 2.8))
    assert math.hypot(at.reference.vx, at.reference.vy) == pytest.approx(2.8, rel=1e-12)
    assert at.reference.vx == pytest.approx(at.reference.vy, rel=1e-12)
    assert speed_overrides(load_scenario("paper-a"), 3.0) == ["vehicle.speed_mps=3.0"]
    # at its own speed the line is not touched (2.2627417 is not exactly 1.6 sqrt 2)
    own = with_overrides(slalom, speed_overrides(slalom, slalom.vehicle.speed_mps))
    assert (own.reference.vx, own.reference.vy) == (slalom.reference.vx, slalom.reference.vy)


def test_start_and_goal_inside_obstacle(tmp_path: Path) -> None:
    msg = error_of(tmp_path, GOOD.replace("x = 0.0\ny = 0.0", "x = 4.0\ny = 4.5", 1))
    assert "start" in msg and "obstacles[0]" in msg
    # Inside the buffer (radius 2.5 < d = 2.83 < radius + buffer = 3) counts as inside.
    msg = error_of(tmp_path, GOOD, ["goal.x=7", "goal.y=7"])
    assert "goal" in msg and "obstacles[0]" in msg


def test_overrides_top_level_and_sections(tmp_path: Path) -> None:
    path = str(write(tmp_path, GOOD))
    spec = load_scenario(
        path,
        [
            "duration_s=20",
            "controller.horizon=10",
            "vehicle.speed_mps=3.5",
            "plant=twin",
            "obstacles[0].radius=1.5",
            "safety.roll_cbf=false",
            "controller.cbf_gains=paper",
            "controller.steer_max_deg=25",
            "controller.w_input=[1, 2]",
        ],
    )
    assert spec.duration_s == 20.0 and spec.horizon == 10 and spec.vehicle.speed_mps == 3.5
    assert spec.plant == "twin" and spec.obstacles[0].radius == 1.5
    assert spec.safety.roll_cbf is False
    cfg = controller_config(spec, use_cbf=True, use_gp=False)
    assert cfg.barriers.cbf_gains == "paper" and cfg.horizon == 10 and cfg.learning.use_gp is False
    assert cfg.steering.steer_max == pytest.approx(math.radians(25))
    assert cfg.mpc.w_input == (1.0, 2.0)
    assert cfg.safety.roll_cbf is False and cfg.barriers.use_cbf is True
    off = controller_config(load_scenario(path), use_cbf=False, use_gp=True)
    assert off.barriers.use_cbf is False
    # The same key with the other index syntax.
    assert load_scenario(path, ["obstacles.0.buffer=0.25"]).obstacles[0].buffer == 0.25


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("controller.nonsense=1", "controller.nonsense"),
        ("vehicle.wheels=4", "vehicle.wheels"),
        ("colour=red", "colour"),
        ("safety.roll_max_deg=true", "safety.roll_max_deg"),
        ("obstacles[0].radius=-2", "obstacles[0].radius"),
        ("obstacles[3].radius=2", "obstacles[3].radius"),
        ("controller.horizon=0", "controller.horizon"),
    ],
)
def test_bad_overrides_fail_naming_the_key(tmp_path: Path, override: str, key: str) -> None:
    msg = error_of(tmp_path, GOOD, [override])
    assert key in msg or key.replace("[", ".").replace("]", "") in msg


def test_override_syntax_errors(tmp_path: Path) -> None:
    assert "KEY=VALUE" in error_of(tmp_path, GOOD, ["controller.horizon"])
    assert "KEY=VALUE" in error_of(tmp_path, GOOD, ["=3"])
    assert "not a table" in error_of(tmp_path, GOOD, ["name.x=3"])


def test_unknown_override_is_marked(tmp_path: Path) -> None:
    assert "(from --set)" in error_of(tmp_path, GOOD, ["controller.nonsense=1"])


def test_with_overrides_revalidates() -> None:
    spec = load_scenario("paper-b")
    faster = with_overrides(spec, ["vehicle.speed_mps=5", "controller.horizon=15"])
    assert faster.vehicle.speed_mps == 5.0 and faster.horizon == 15
    assert faster.start_speed_mps == 5.0
    with pytest.raises(ScenarioError, match=r"controller\.horizon"):
        with_overrides(spec, ["controller.horizon=0"])


def test_ramp_and_four_wheel_start(tmp_path: Path) -> None:
    text = GOOD.replace('mode = "two-wheel"', 'mode = "four-wheel"') + (
        '\n[initiation]\nkind = "ramp"\nramp_distance_m = 2.0\n'
    )
    spec = load_scenario(str(write(tmp_path, text)))
    r = ramp(spec)
    assert r is not None
    assert r.x == pytest.approx(2 * math.cos(math.radians(45)))
    assert r.yaw == pytest.approx(math.radians(45))
    assert ramp(load_scenario("paper-a")) is None
    assert start_pose(spec).mode == "four-wheel"


def test_every_radian_config_field_has_a_degree_key() -> None:
    """The file schema comes from the config's metadata: every field in rad (rad/s) is
    written <name>_deg (<name>_deg_s) in a file and scaled, and the radian name itself is
    refused with a one-line hint."""
    import dataclasses

    from control import config
    from scenarios.spec import CONTROLLER_KEYS

    for section in config.SECTIONS:
        for f in dataclasses.fields(type(getattr(config.ControllerConfig(), section))):
            unit = f.metadata["unit"]
            key = f.name + {"rad": "_deg", "rad/s": "_deg_s"}.get(unit, "")
            assert key in CONTROLLER_KEYS, (section, f.name)
            assert CONTROLLER_KEYS[key][0] == section


def test_radian_name_without_its_unit_is_refused(tmp_path: Path) -> None:
    msg = error_of(tmp_path, GOOD, ["controller.steer_max=0.4"])
    assert "controller.steer_max_deg" in msg


def test_controller_field_names_are_unique_across_sections() -> None:
    import dataclasses

    from control import config

    names = [
        f.name
        for s in config.SECTIONS
        for f in dataclasses.fields(type(getattr(config.ControllerConfig(), s)))
    ]
    assert len(names) == len(set(names))


def test_every_config_field_has_a_unit_and_a_doc() -> None:
    import dataclasses

    from control import config

    sections = [*config.SECTIONS, "safety", "initiation"]
    for s in sections:
        for f in dataclasses.fields(type(getattr(config.ControllerConfig(), s))):
            assert "unit" in f.metadata and f.metadata["doc"], (s, f.name)


def test_rate_field_in_degrees(tmp_path: Path) -> None:
    spec = load_scenario(str(write(tmp_path, GOOD)), ["controller.plan_roll_rate_max_deg_s=20"])
    cfg = controller_config(spec, use_cbf=True, use_gp=True)
    assert cfg.turns.plan_roll_rate_max == pytest.approx(math.radians(20))


def test_controller_reference_and_initiation_config() -> None:
    from scenarios.spec import controller_reference

    d = load_scenario("paper-d")
    ref = controller_reference(d)
    assert ref.kind == "line" and ref.velocity == (1.6, 1.6)
    assert ref.point(10.0) == pytest.approx([16.0, 16.0])
    ini = controller_config(d, use_cbf=True, use_gp=True).initiation
    assert ini.kind == "sharp-turn" and ini.start_s == 5.0
    assert ini.steer == pytest.approx(math.radians(30.0))
    a = controller_reference(load_scenario("paper-a"))
    assert a.kind == "goal" and a.goal == (10.0, 10.0) and a.speed == 2.5


def test_ramp_is_placed_where_the_truck_is_at_start_s() -> None:
    """[initiation] kind = "ramp": the foot sits where C2 is at start_s (straight at the
    start speed), unless ramp_distance_m says otherwise."""
    from scenarios.spec import ramp

    spec = load_scenario("twin-ramp", ["initiation.start_s=2.0", "start.yaw_deg=30"])
    r = ramp(spec)
    assert r is not None
    dist = spec.start_speed_mps * 2.0
    assert r.x == pytest.approx(spec.start.x + dist * math.cos(math.radians(30)))
    assert r.y == pytest.approx(spec.start.y + dist * math.sin(math.radians(30)))
    fixed = ramp(load_scenario("twin-ramp", ["initiation.ramp_distance_m=1.5"]))
    assert fixed is not None and fixed.x == pytest.approx(1.5)


def test_the_twins_com_height_draw_range_is_a_checked_key(tmp_path: Path) -> None:
    from twin.randomize import RandomizationRanges

    spec = load_scenario("twin-obstacle", ["twin.randomize_com_height_m=0"])
    ranges = spec.twin.twin_config_kwargs()["ranges"]
    assert ranges.com_height_m == 0.0 and ranges.mass_rel == RandomizationRanges().mass_rel
    assert "ranges" not in load_scenario("twin-obstacle").twin.twin_config_kwargs()
    msg = error_of(tmp_path, GOOD + "\n[twin]\nrandomize_com_height_m = 0.2\n")
    assert "twin.randomize_com_height_m" in msg
