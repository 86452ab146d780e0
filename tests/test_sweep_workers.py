"""Workers that start once: a case run in a warm worker (runner imported, GP loaded and
kept from an earlier case) is the run a fresh `skistunt run` gives; fingerprints."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenarios.spec import load_scenario
from scenarios.sweep import build_cases
from scenarios.workers import (
    RunSettings,
    fingerprint,
    mismatch,
    project_version,
    run_case,
    store_result,
    warm_up,
)


def test_fingerprints_tell_versions_and_gp_files_apart(tmp_path: Path) -> None:
    settings = RunSettings(use_gp=False)
    mine = fingerprint(["twin"], settings)
    assert mine["version"] == project_version() and "+" in mine["version"]
    assert mismatch(mine, fingerprint(["twin"], settings)) is None
    assert "project version" in mismatch(mine, {**mine, "version": "x"})
    gp = tmp_path / "gp.npz"
    gp.write_bytes(b"one")
    with_gp = fingerprint(["twin"], RunSettings(gp_path=gp))
    gp.write_bytes(b"two")
    assert "GP file" in mismatch(with_gp, fingerprint(["twin"], RunSettings(gp_path=gp)))
    assert "missing" in mismatch(
        with_gp, fingerprint(["twin"], RunSettings(gp_path=tmp_path / "no"))
    )


@pytest.mark.slow
def test_a_warm_workers_run_is_a_fresh_processs_run(tmp_path: Path) -> None:
    fresh = tmp_path / "fresh"
    cmd = [sys.executable, "-m", "scenarios.cli", "run", "twin-obstacle", "--seed", "6",
           "--set", "duration_s=2", "--no-plots", "--rerun", "off", "--quiet", "--out", str(fresh)]  # fmt: skip
    subprocess.run(cmd, check=False, capture_output=True, timeout=300)
    spec = load_scenario("twin-obstacle", ["duration_s=2"])
    cases = build_cases([(spec.name, spec)], [], [5, 6], folder=False)
    settings = RunSettings(plots=False)
    warm_up(["twin"], settings)
    results = [run_case(c, settings) for c in cases]  # seed 6 reuses seed 5's GP
    store_result(tmp_path / "sweep", results[1], "id")
    warm = np.load(tmp_path / "sweep" / cases[1].key / "trajectory.npz")
    ref = np.load(fresh / "trajectory.npz")
    for key in ("x", "y", "roll", "steer", "gp_mean_roll", "gp_sigma_roll"):
        np.testing.assert_array_equal(ref[key], warm[key])
    assert results[1].worker_s - results[1].summary["wall_s"] < 1.0  # no GP load this time
