"""On-policy data (``scenarios.onpolicy``, ``skistunt collect --policy``) and refitting on
pooled data with a kept kernel (``skistunt train A B --hyperparameters-from M``)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

from learning.io import load_dataset, load_model
from learning.predictor import ResidualPredictor
from scenarios.cli import main
from scenarios.onpolicy import SamplingPlant, collect_on_policy, policy_specs
from scenarios.runner import RunOptions, run_scenario
from scenarios.spec import load_scenario, spec_to_toml, with_overrides

pytestmark = pytest.mark.slow

SHORT = ["duration_s=5"]


def _trajectory(wrap: bool, seed: int) -> dict[str, np.ndarray]:
    spec = load_scenario("twin-obstacle", SHORT)
    with tempfile.TemporaryDirectory() as tmp:
        opts = RunOptions(plant="twin", seed=seed, out_dir=Path(tmp), use_gp=False, plots=False)
        rec = run_scenario(spec, opts, wrap_plant=(lambda p: SamplingPlant(p)) if wrap else None)
    return rec.trajectory


def test_sampling_leaves_the_randomised_run_unchanged() -> None:
    """Stepping each period in two halves (to take the mid-period state) must not change
    the closed loop: same physics chunks, sensor noise keyed by time."""
    plain, sampled = _trajectory(False, 3), _trajectory(True, 3)
    for key in ("x", "y", "roll", "roll_rate", "steer", "speed", "cmd_steer"):
        assert np.array_equal(plain[key], sampled[key]), key


def test_on_policy_samples_are_two_wheel_central_differences() -> None:
    samples, logs = collect_on_policy(policy_specs(["twin-obstacle"], SHORT), [5], stride=2)
    (log,) = logs
    assert log.samples == len(samples) > 50
    # at most one sample every `stride` control periods of 20 ms
    assert len(samples) <= 5.0 / 0.02 / 2 + 1
    t = samples["t"]
    assert np.all(np.diff(t) >= 2 * 0.02 - 1e-9)
    # on two wheels, balanced: the roll stays near the band the scenario allows
    assert np.all(np.abs(np.degrees(samples["roll"])) < 15.0)
    assert np.all(samples["speed"] > 1.0)
    # the accelerations are differences of the true state across the period, so they
    # must be of the size the roll rate changes by (not, e.g., per physics step)
    assert np.all(np.abs(samples["roll_dd"]) < 50.0)
    # the log carries the run's own loop figures (the recipe ranks rounds by them)
    spec = load_scenario("twin-obstacle", SHORT)
    with tempfile.TemporaryDirectory() as tmp:
        opts = RunOptions(plant="twin", seed=5, out_dir=Path(tmp), use_gp=False, plots=False)
        summary = run_scenario(spec, opts).summary
    # (equal to round-off: 1e-7 here, not taken apart)
    assert log.roll_tracking_rms_deg == pytest.approx(summary["roll_tracking_rms_deg"], rel=1e-5)
    assert log.min_h_geometric == pytest.approx(summary["min_h_geometric"], rel=1e-5)
    assert log.min_h_geometric > 0.0


def test_collect_policy_then_refit_with_the_kernel_kept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = tmp_path / "short-obstacle.toml"
    scene.write_text(spec_to_toml(with_overrides(load_scenario("twin-obstacle"), SHORT)))
    exc, pol, base, pooled = (tmp_path / f for f in ("exc.npz", "pol.npz", "b.npz", "p.npz"))
    assert main(["collect", "--plant", "twin", "--randomize", "--samples", "60", "--seed", "2",
                 "--episode-s", "3", "--quiet", "--out", str(exc)]) == 0  # fmt: skip
    assert main(["collect", "--policy", str(scene), "--runs", "2", "--seed", "7",
                 "--quiet", "--out", str(pol)]) == 0  # fmt: skip
    ds = load_dataset(pol)
    assert ds.info["policy"] == [str(scene)] and ds.info["seeds"] == [7, 8]
    assert [r["seed"] for r in ds.info["runs"]] == [7, 8]
    assert ds.model_hash == load_dataset(exc).model_hash  # same MJCF: poolable
    assert main(["train", str(exc), "--max-samples", "48", "--quiet", "--out", str(base)]) == 0
    assert main(["train", str(exc), str(pol), "--hyperparameters-from", str(base),
                 "--max-samples", "10000", "--quiet", "--out", str(pooled)]) == 0  # fmt: skip
    capsys.readouterr()
    m0, m1 = load_model(base), load_model(pooled)
    h0, h1 = m0.hyperparameters(), m1.hyperparameters()
    np.testing.assert_allclose(h1.length_scales, h0.length_scales, rtol=1e-9)
    np.testing.assert_allclose(h1.signal_variance, h0.signal_variance, rtol=1e-9)
    np.testing.assert_allclose(h1.noise_variance, h0.noise_variance, rtol=1e-9)
    assert m1.n_train > m0.n_train
    assert m1.metadata.extra["reproduce"].count("skistunt collect") == 2
    # same kernel, more data: the posterior variance at the on-policy states cannot grow
    x = ds.with_feature_set(m0.feature_set).features
    v0 = ResidualPredictor(m0, variance="exact").predict(x).variance
    v1 = ResidualPredictor(m1, variance="exact").predict(x).variance
    assert np.all(v1 <= v0 + 1e-9)
    assert np.mean(v1) < 0.5 * np.mean(v0)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["collect", "--gp", "m.npz", "--out", "x.npz"], "--gp needs --policy"),
        (["collect", "--policy", "no-such-scenario", "--out", "x.npz"], "no-such-scenario"),
        (["collect", "--policy", "twin-obstacle", "--randomize", "--out", "x.npz"], "--randomize"),
    ],
)
def test_bad_policy_arguments_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    argv = [str(tmp_path / a) if a.endswith(".npz") else a for a in argv]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and needle in err
