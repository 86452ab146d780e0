"""Closed-loop properties of the built-in twin scenarios on the MuJoCo truck (issue 5).

Each scenario runs on two randomised seeds here, with the full controller (the shipped twin
GP included); the 20-seed table is a CLI sweep: ``skistunt sweep twin-obstacle --seeds 20
--jobs 2 [--no-gp | --no-cbf]`` (docs/STATUS.md)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from scenarios.gp_adapter import default_gp_path

pytestmark = pytest.mark.slow

TWIN_SCENARIOS = ["twin-sharp-turn", "twin-ramp", "twin-obstacle", "twin-slalom", "twin-circle"]


@pytest.fixture
def _run(run_builtin):
    def run(name: str, seed: int, *overrides: str, cbf: bool = True, gp: bool = False):
        path = default_gp_path("twin") if gp else None
        return run_builtin(name, *overrides, plant="twin", seed=seed, cbf=cbf, gp=path)

    return run


@pytest.mark.parametrize("seed", [3, 11])
@pytest.mark.parametrize("name", TWIN_SCENARIOS)
def test_twin_scenario_succeeds_on_two_wheels(_run, name: str, seed: int) -> None:
    spec, rec = _run(name, seed, gp=True)
    s = rec.summary
    assert s["gp_model"].startswith("gp:default-gp-twin.npz")
    assert s["success"], s
    assert not s["collided"] and not s["rolled_over"]
    assert s["two_wheel_s"] >= max(5.0, spec.success.min_two_wheel_s)
    tr = rec.trajectory
    up = tr["two_wheel"].astype(bool) & tr["phase_balance"].astype(bool)
    # Once balanced, the true roll stays below the training wheel (+4.8 deg) ...
    assert tr["roll"][up].max() < math.radians(4.8)
    # ... and, a second after the handover (a ramp's wheels may still bounce), the truck never
    # falls back onto four wheels.
    first = int(np.argmax(up)) + 50
    assert up[first:].all()
    for ob in spec.obstacles:
        assert (np.hypot(tr["x"] - ob.x, tr["y"] - ob.y) - ob.radius).min() > 0
    # past the lift the ramp is an obstacle: once C2 is clear of its footprint's disc on two
    # wheels, it never comes back over it
    from scenarios.spec import ramp

    r = ramp(spec)
    if r is not None:
        k = r.keep_out()
        d = np.hypot(tr["x"] - k.x, tr["y"] - k.y)
        clear = np.flatnonzero(up & (d > k.radius))
        assert clear.size and d[clear[0] :].min() > k.radius


def test_twin_gp_does_not_close_a_loop_through_the_steering(_run) -> None:
    """The GP learned the roll response to the steer RATE; queried at the rate the law has
    just applied, it fed the steering back on itself (156 deg/s median steer rate on
    twin-obstacle). Queried quasi-steady (the default), the steering stays as calm as
    without the GP, and the planned roll keeps within the band."""
    _, with_gp = _run("twin-obstacle", 4, gp=True)
    _, without = _run("twin-obstacle", 4)

    def steer_rate(rec) -> float:
        tr = rec.trajectory
        return float(np.median(np.abs(np.diff(tr["steer"]) / np.diff(tr["t"]))))

    assert steer_rate(with_gp) < max(3.0 * steer_rate(without), math.radians(10.0))
    tr = with_gp.trajectory
    # the target stays inside the band the run used (the plant's training wheel narrows it)
    assert np.all(tr["roll_target"] <= math.radians(with_gp.summary["roll_band_deg"][1]) + 1e-9)
    assert np.all(tr["gp_sigma_roll"] > 0)  # the GP was really queried


def test_twin_without_cbf_the_paper_law_hits_the_obstacle(_run) -> None:
    """The paper's law heads for the goal and leaves the avoiding to the barrier: without
    barriers it drives into the obstacle; with them it does not."""
    _, rec = _run("twin-obstacle", 3, "controller.guidance=paper", cbf=False)
    assert rec.summary["collided"] and not rec.success
    _, safe = _run("twin-obstacle", 3, "controller.guidance=paper")
    assert not safe.summary["collided"]


def test_twin_sharp_turn_respects_the_roll_rate_bound(_run) -> None:
    """The roll barriers filter the steering through the whole initiation: the true roll
    rate stays within its bound (plus the sampled-data slack of one control period)."""
    spec, rec = _run("twin-sharp-turn", 5)
    rate_max = math.radians(spec.safety.roll_rate_max_deg_s)
    assert np.abs(rec.trajectory["roll_rate"]).max() <= 1.1 * rate_max


def test_twin_circle_calibration_error_drives_a_circle(_run) -> None:
    """The paper's experiment: a phi_G error makes the truck balance off-centre, so it turns
    steadily; the nominal twin with no error drives straight. (Randomised twins have their
    own CoM offsets, i.e. their own calibration errors, so this compares nominal twins.)"""
    _, rec = _run("twin-circle", 2, "twin.randomize=false")
    tr = rec.trajectory
    late = tr["t"] > 8.0
    curvature = np.abs(tr["yaw_rate"][late] / tr["speed"][late])
    assert np.median(curvature) > 0.2  # a circle of radius below 5 m
    _, straight = _run("twin-circle", 2, "twin.randomize=false", "twin.phi_g_error_deg=0")
    tr0 = straight.trajectory
    late0 = tr0["t"] > 8.0
    assert np.median(np.abs(tr0["yaw_rate"][late0] / tr0["speed"][late0])) < 0.02


def test_roll_integral_action_removes_the_steady_roll_offset(_run) -> None:
    """controller.roll_ki: with a calibration error the roll law alone settles off its BEM
    target (the nominal drift is wrong there); the integral removes it. (Here integrated at
    any error: by default only within 1 deg, and this offset is ~2 deg.)"""

    def offset(ki: float) -> float:
        _, rec = _run("twin-circle", 4, "twin.randomize=false", f"controller.roll_ki={ki}",
                      "controller.roll_ki_band_deg=600")  # fmt: skip
        tr = rec.trajectory
        late = tr["t"] > 8.0
        return float(np.median(np.abs(tr["roll_observed"][late] - tr["roll_target"][late])))

    without = offset(0.0)
    assert without > math.radians(0.5)
    assert offset(20.0) < 0.1 * without


def test_a_ramp_start_toward_a_goal_holds_the_heading_onto_the_ramp(_run) -> None:
    """The ramp lies on the straight path from the start (scenarios.spec.ramp). With the
    goal off to the left the truck must not turn toward it on four wheels: it drives onto
    the ramp, lifts off, and then turns on two wheels to the goal."""
    variant = Path(__file__).parents[1] / "scenarios" / "variants" / "twin-goal-left.toml"
    spec, rec = _run(str(variant), 1, gp=True)
    tr = rec.trajectory
    before = tr["t"] < spec.initiation.start_s
    assert np.max(np.abs(tr["yaw"][before] - tr["yaw"][0])) < math.radians(2.0)
    assert tr["two_wheel"][tr["t"] > spec.initiation.start_s + 1.5].any()  # it lifted
    s = rec.summary
    assert s["reached_goal"] and not s["collided"] and not s["rolled_over"]


def test_a_run_and_the_same_seed_in_a_parallel_sweep_are_the_same_run(tmp_path, _run) -> None:
    """Both use one BLAS thread throughout (GP factors and products summed alike), so the
    20-seed tables describe exactly the runs `skistunt run --seed N` gives."""
    from scenarios.cli import main

    _, rec = _run("twin-obstacle", 6, "duration_s=4", gp=True)
    out = tmp_path / "sw"
    assert main(["sweep", "twin-obstacle", "--seeds", "2", "--seed", "5", "--jobs", "2",
                 "--set", "duration_s=4", "--no-plots", "--quiet", "--out", str(out)]) in (0, 1)  # fmt: skip
    (run_dir,) = [p for p in out.iterdir() if p.name.endswith("-s6")]
    swept = np.load(run_dir / "trajectory.npz")
    for key in ("x", "y", "roll", "steer", "gp_mean_roll"):
        np.testing.assert_array_equal(rec.trajectory[key], swept[key])


def test_a_sharp_turn_toward_a_line_comes_out_facing_it_without_a_loop(_run) -> None:
    """The approach is planned from the lift's model (control.initiation): on four wheels
    the truck turns to the entry heading from which the lift's own left turn brings it out
    toward the line. Once balanced it faces within 90 deg of the line's heading and never
    turns a full circle after that (the lift alone would leave it facing backwards)."""
    spec, rec = _run("twin-slalom", 4, "duration_s=15", gp=True)
    tr = rec.trajectory
    line_heading = math.atan2(spec.reference.vy, spec.reference.vx)
    rel = np.unwrap(tr["yaw"]) - line_heading
    balanced = tr["phase_balance"].astype(bool)
    first = int(np.argmax(balanced))
    recovered = first + 50  # a second after the handover
    rel_after = rel[recovered:] - 2 * math.pi * round(rel[recovered] / (2 * math.pi))
    assert abs(rel_after[0]) < math.radians(90.0)
    assert np.max(np.abs(rel_after)) < math.pi
    assert tr["two_wheel"][-50:].all()
    assert not rec.summary["collided"] and not rec.summary["rolled_over"]


def test_a_ramp_too_low_to_lift_the_truck_ends_the_run_as_an_initiation_timeout(_run) -> None:
    """initiation.timeout_s works: a 1 cm ramp never puts the truck on two wheels, and the
    run stops timeout_s after the ramp's foot with that reason, not at its duration."""
    spec, rec = _run("twin-ramp", 1, "initiation.ramp_height_m=0.01", "initiation.timeout_s=2.0")
    s = rec.summary
    assert not s["success"] and s["failure_reason"] == "initiation-timeout"
    assert s["sim_s"] < spec.duration_s - 3.0


def test_the_papers_band_on_the_twin_is_narrowed_to_the_training_wheel_and_succeeds(_run) -> None:
    """roll_max = 10 deg lies past the training wheel's stop: the controller plans within the
    band narrowed by the plant's stop, records it, and the truck never rides the outrigger."""
    _, rec = _run("twin-obstacle", 5, "safety.roll_max_deg=10", "safety.roll_min_deg=-10")
    s = rec.summary
    lo, hi = s["roll_band_deg"]
    stop = s["plant_roll_limits_deg"][1]
    assert hi < stop < 10.0 and lo == pytest.approx(-10.0)
    assert s["success"], s
    assert s["training_wheel_s"] == 0.0
    tr = rec.trajectory
    up = tr["two_wheel"].astype(bool) & tr["phase_balance"].astype(bool)
    assert tr["roll_target"][up].max() <= math.radians(hi) + 1e-9


def test_a_twin_run_records_which_truck_it_drove(_run) -> None:
    """summary.json's plant_randomization is the seed's draw: within the documented ranges,
    the same for the same seed, another for another seed."""
    from twin.randomize import RandomizationRanges

    a = _run("twin-obstacle", 6, "duration_s=0.2")[1].summary["plant_randomization"]
    nominal_com = _run("twin-obstacle", 6, "duration_s=0.2", "twin.randomize_com_height_m=0")[1].summary
    again = _run("twin-obstacle", 6, "duration_s=0.2")[1].summary["plant_randomization"]
    other = _run("twin-obstacle", 7, "duration_s=0.2")[1].summary["plant_randomization"]
    ranges = RandomizationRanges()
    assert a == again and a != other
    for d in (a, other):
        assert abs(d["com_dz"]) <= ranges.com_height_m and abs(d["mass_scale"] - 1.0) <= ranges.mass_rel
        assert 0.0 <= d["servo_delay_s"] <= ranges.servo_delay_max_s
    # with the CoM draw's range at 0 the truck keeps its CoM, the rest of the draw is the seed's
    assert nominal_com["plant_randomization"]["com_dz"] == 0.0
    assert nominal_com["plant_randomization"]["mass_scale"] == a["mass_scale"]


def _fast_roll_rate_rms(trajectory) -> float:
    """[deg/s] rms of the observed roll rate less its 0.5 s moving average, over the tracked
    rows whose target holds still (0.5 s either side included): a limit cycle's signature.
    The roll's answer to a target that steps (a new turn) is no cycle, and a run that reaches
    its next turn a little sooner would otherwise count it."""
    from scipy.ndimage import maximum_filter1d, uniform_filter1d

    from scenarios.metrics import roll_tracking_rows
    from scenarios.roll_tracking import MOVING_TARGET_DEG_S

    t = trajectory["t"]
    up = trajectory["two_wheel"].astype(bool) & trajectory["phase_balance"].astype(bool)
    moving = np.abs(np.degrees(np.gradient(trajectory["roll_target"], t))) > MOVING_TARGET_DEG_S
    sel = roll_tracking_rows(t, up) & ~maximum_filter1d(moving, 51)
    rate = np.degrees(trajectory["roll_rate_observed"])
    fast = rate - uniform_filter1d(rate, 25)
    return float(np.sqrt(np.mean(fast[sel] ** 2)))


def test_the_gp_closes_no_loop_through_the_steer_at_the_bands_edge(_run) -> None:
    """A truck of nominal CoM holding the weak side's edge at 1.5 m/s round twin-obstacle's
    obstacle: with the GP in the law (no integral terms) its roll rate cycles no more than
    without it (asked at the measured steer, the GP's steer slope closed an ~8 Hz cycle)."""
    common = ("duration_s=8", "twin.randomize_com_height_m=0", "controller.integral=false")
    _, with_gp = _run("twin-obstacle", 1, *common, gp=True)
    _, without = _run("twin-obstacle", 1, *common)
    assert with_gp.summary["two_wheel_s"] > 4.0
    assert _fast_roll_rate_rms(with_gp.trajectory) < 1.5 * _fast_roll_rate_rms(without.trajectory) + 0.2
