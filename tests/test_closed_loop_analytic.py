"""Closed-loop properties on the paper's analytic plant, with the default GP (fitted once
and cached in $SKISTUNT_CACHE, ~45 s on a fresh machine) unless a test says otherwise."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from scenarios.gp_adapter import ensure_default_analytic_gp

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def gp_path() -> Path:
    return ensure_default_analytic_gp()


@pytest.fixture
def _run(run_builtin):
    def run(gp: Path | None, name: str, *overrides: str, cbf: bool = True, seed: int = 0):
        return run_builtin(name, *overrides, plant="analytic", seed=seed, cbf=cbf, gp=gp)

    return run


@pytest.mark.parametrize("horizon", [1, 5, 10, 15])
def test_paper_a_reaches_goal_without_touching_obstacle(_run, gp_path: Path, horizon: int) -> None:
    spec, rec = _run(gp_path, "paper-a", f"controller.horizon={horizon}")
    s = rec.summary
    assert s["reached_goal"] and not s["collided"] and not s["rolled_over"]
    # distance from C2 to the obstacle EDGE along the whole run
    tr = rec.trajectory
    ob = spec.obstacles[0]
    clearance = np.hypot(tr["x"] - ob.x, tr["y"] - ob.y) - ob.radius
    assert clearance.min() > 0
    assert s["min_clearance_m"] == pytest.approx(clearance.min(), abs=1e-9)
    assert (rec.out_dir / "summary.json").exists()


def test_no_cbf_drives_through_the_obstacle(_run, gp_path: Path) -> None:
    _, rec = _run(gp_path, "paper-a", cbf=False)
    assert rec.summary["collided"] and not rec.success


def test_head_on_tie_break_passes_on_the_documented_side(_run, gp_path: Path) -> None:
    """Head-on start: the truck turns LEFT (obstacle on its right), by design not round-off."""
    spec, rec = _run(gp_path, "paper-a")
    tr = rec.trajectory
    ob = spec.obstacles[0]
    # signed side of the path relative to the start->goal line: left of it is positive
    i = int(np.argmin(np.hypot(tr["x"] - ob.x, tr["y"] - ob.y)))
    d = np.array([tr["x"][i] - ob.x, tr["y"][i] - ob.y])
    heading = np.array([math.cos(math.radians(45)), math.sin(math.radians(45))])
    assert heading[0] * d[1] - heading[1] * d[0] > 0


def test_same_seed_same_run(_run, gp_path: Path) -> None:
    _, a = _run(gp_path, "paper-a", "controller.horizon=5")
    _, b = _run(gp_path, "paper-a", "controller.horizon=5")
    for key in ("x", "y", "roll", "cmd_steer"):
        np.testing.assert_array_equal(a.trajectory[key], b.trajectory[key])


def test_paper_c_roll_barriers_hold_roll_and_rate(_run, gp_path: Path) -> None:
    spec, rec = _run(gp_path, "paper-c")
    assert rec.success, rec.summary
    tr = rec.trajectory
    lifted = tr["two_wheel"].astype(bool)
    assert lifted.any()
    # the initiation completes: the balance law takes over and brings the roll up to the band
    balanced = tr["phase_balance"].astype(bool)
    assert balanced.any() and tr["roll"][balanced].max() > math.radians(spec.safety.roll_min_deg)
    roll_max = math.radians(spec.safety.roll_max_deg)
    assert tr["roll"][lifted].max() <= roll_max + math.radians(0.5)
    assert np.abs(tr["roll_rate"]).max() <= math.radians(spec.safety.roll_rate_max_deg_s)
    _, free = _run(gp_path, "paper-c", "safety.roll_cbf=false")
    # Without the barriers the roll rate passes its bound by far (~4x here). The roll angle
    # itself is held near the BEM by the roll law in this plant, so its peak is not asserted.
    assert np.abs(free.trajectory["roll_rate"]).max() > 1.5 * math.radians(
        spec.safety.roll_rate_max_deg_s
    )


@pytest.mark.parametrize(
    "name,overrides",
    [
        ("paper-b", ("vehicle.speed_mps=1.5",)),
        ("paper-b", ("vehicle.speed_mps=5.0",)),
        ("offset-pair", ()),
        ("turn-back", ()),
        ("head-on-fast", ()),
    ],
)
def test_other_layouts_speeds_and_headings_succeed(
    _run, gp_path: Path, name: str, overrides: tuple[str, ...]
) -> None:
    """Not tuned to the paper's four cases: slow and fast, two offset obstacles, a start
    heading away from the goal (a U-turn next to the analytic training wheel), a head-on
    start at 4 m/s whose way back is a left loop."""
    spec, rec = _run(gp_path, name, *overrides)
    s = rec.summary
    assert s["reached_goal"] and not s["collided"] and not s["rolled_over"], s
    tr = rec.trajectory
    for ob in spec.obstacles:
        assert (np.hypot(tr["x"] - ob.x, tr["y"] - ob.y) - ob.radius).min() > 0


def test_paper_a_without_gp_still_avoids_the_obstacle(_run) -> None:
    """The nominal model alone (J_t = 1 against 1.35, no f_u) keeps C2 off the obstacle."""
    spec, rec = _run(None, "paper-a")
    tr = rec.trajectory
    ob = spec.obstacles[0]
    assert (np.hypot(tr["x"] - ob.x, tr["y"] - ob.y) - ob.radius).min() > 0
    assert not rec.summary["collided"]


def test_paper_d_slalom_on_two_wheels_tracking_error_decays(_run, gp_path: Path) -> None:
    spec, rec = _run(gp_path, "paper-d")
    tr = rec.trajectory
    assert rec.success, rec.summary
    two = tr["two_wheel"].astype(bool)
    for j, ob in enumerate(spec.obstacles):
        i = int(np.argmin(tr[f"h_obs_{j}"]))
        assert two[i], f"obstacle {j} passed on four wheels"
        assert (np.hypot(tr["x"] - ob.x, tr["y"] - ob.y) - ob.radius).min() > 0
    balance = tr["phase_balance"].astype(bool) & (
        tr["t"] > tr["t"][tr["phase_balance"].astype(bool)][0] + 1.0
    )
    assert np.abs(tr["roll"][balance]).max() <= math.radians(spec.safety.roll_max_deg)
    err = np.hypot(tr["x"] - tr["ref_x"], tr["y"] - tr["ref_y"])
    n = len(err)
    assert err[-n // 10 :].max() < 0.2 * err.max()  # the last tenth is well below the peak
