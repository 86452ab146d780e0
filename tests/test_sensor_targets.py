"""Sensor targets of excitation runs on the twin (``collect_excitation(targets="sensor")``)
against the true-state targets of the same instants."""

from __future__ import annotations

import numpy as np
import pytest

from control.params import TruckParams
from learning.residuals import residual_targets
from learning.sensors import SensorFilterConfig
from scenarios.excitation import ExcitationConfig, ExcitationResult, collect_excitation

P = TruckParams.paper_table1()


@pytest.fixture(scope="module")
def noise_free() -> ExcitationResult:
    return collect_excitation(
        "twin", 150, 3, randomize=True, targets="sensor", progress=False,
        config=ExcitationConfig(episode_s=3.0),
    )  # fmt: skip


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a))))


def _ratios(est: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """Median and 90th percentile of |est - ref| (norm over axis 1 if 2-D), each over the rms
    of |ref|."""
    d, r = (np.abs(est - ref), np.abs(ref)) if est.ndim == 1 else (
        np.linalg.norm(est - ref, axis=1), np.linalg.norm(ref, axis=1))  # fmt: skip
    scale = _rms(r)
    return float(np.median(d)) / scale, float(np.percentile(d, 90)) / scale


def test_noise_free_sensor_targets_agree_with_the_true_ones(noise_free: ExcitationResult) -> None:
    """The same accelerations through two filters: the true rows' 20 ms central difference
    and the sensors' 60 ms cubic Savitzky-Golay (the raw readings themselves are exact:
    ``test_twin_sensors``). The two filters' gains agree within 2 % below 5 Hz and 4 % at
    10 Hz, where the truck's motion is, so the bulk of the samples must agree to a few %
    (median under 6 % of the rms acceleration). They part above ~15 Hz (at 20 Hz the
    difference passes 0.76, the smoothing 0.54): the steering servo rings at ~20 Hz for
    ~50 ms after each step of its command (the excitation's kicks and dither, ~10 % of the
    samples' windows), so the tail is bounded by that share (90th percentile under 25 %).
    The residuals must agree alike: the nominal model sees the same state but for the
    encoder's speed (~0.01 m/s from C2's). Training-wheel samples are left out (flagged)."""
    s, t = noise_free.samples, noise_free.true_samples
    assert t is not None and len(s) == len(t) == 150
    ok = ~s.training_wheel
    assert ok.sum() > 100
    rs, rt = residual_targets(P, s)[ok], residual_targets(P, t)[ok]
    pairs = {c: (s[c][ok], t[c][ok]) for c in ("x_dd", "y_dd", "roll_dd")}
    pairs["roll residual"] = (rs[:, 2], rt[:, 2])
    pairs["planar residual"] = (rs[:, :2], rt[:, :2])
    for name, (est, ref) in pairs.items():
        median, p90 = _ratios(est, ref)
        assert median < 0.06 and p90 < 0.25, (name, median, p90)


def test_rows_hold_the_controllers_observation_and_its_steer_rate(
    noise_free: ExcitationResult,
) -> None:
    s, t = noise_free.samples, noise_free.true_samples
    assert t is not None
    np.testing.assert_array_equal(s["t"], t["t"])  # the same instants
    for c in ("roll", "roll_rate", "yaw", "steer", "x_dot", "y_dot"):  # noise-free: as true
        np.testing.assert_allclose(s[c], t[c], atol=1e-12, err_msg=c)
    assert _rms(s["speed"] - t["speed"]) < 0.02  # the encoder is not C2's speed (slip)
    np.testing.assert_array_equal(s["cmd_steer"], t["cmd_steer"])


def test_steer_rate_is_the_controllers_measured_one() -> None:
    """(steer_obs(t_k) - steer_obs(t_(k-1))) / ctrl_dt, as ``learning.gp_steer_rate =
    "measured"`` computes it: with a sample every control period, each row's steer rate is
    the difference of its steer and the previous row's."""
    cfg = ExcitationConfig(episode_s=1.5, stride=1)
    r = collect_excitation("twin", 30, 2, targets="sensor", progress=False, config=cfg)
    s = r.samples
    np.testing.assert_allclose(np.diff(s["t"]), cfg.ctrl_dt, atol=1e-9)
    np.testing.assert_allclose(
        s["steer_rate"][1:], np.diff(s["steer"]) / cfg.ctrl_dt, rtol=1e-12, atol=1e-12
    )


def test_sensor_noise_reaches_the_targets_and_a_seed_reproduces_them() -> None:
    cfg = ExcitationConfig(episode_s=2.0)
    kw = dict(randomize=True, targets="sensor", progress=False, config=cfg)
    a = collect_excitation("twin", 40, 5, sensor_noise=1.0, **kw)  # type: ignore[arg-type]
    b = collect_excitation("twin", 40, 5, sensor_noise=1.0, **kw)  # type: ignore[arg-type]
    c = collect_excitation("twin", 40, 5, sensor_noise=0.0, **kw)  # type: ignore[arg-type]
    np.testing.assert_array_equal(a.samples.data, b.samples.data)
    assert not np.array_equal(a.samples["roll_dd"], c.samples["roll_dd"])
    assert a.targets == "sensor" and a.true_samples is not None


def test_sensor_targets_need_the_twin() -> None:
    with pytest.raises(ValueError, match="need the twin"):
        collect_excitation("analytic", 10, 0, targets="sensor", progress=False)
    with pytest.raises(ValueError, match="planar"):
        SensorFilterConfig(planar="gps")  # type: ignore[arg-type]


def test_filter_study_scores_every_candidate_on_the_same_samples() -> None:
    from scenarios import sensor_study

    lines = sensor_study.study(0.0, episodes=1, seed=0, per_episode=5)
    rows = [ln for ln in lines if ln.startswith("| accelerometer") or ln.startswith("| kinematic")]
    assert len(rows) == len(sensor_study.CANDIDATES)
    assert lines[-1].startswith("5 samples")
    assert sensor_study.main(["--noise", "x"]) == 2


def test_rows_need_a_margin_as_wide_as_the_filter() -> None:
    from scenarios.excitation import (
        log_sensor_episode,
        make_collect_plant,
        sensor_episode_rows,
    )

    cfg = ExcitationConfig(episode_s=1.0)
    ep = log_sensor_episode(make_collect_plant("twin", False), cfg, 0, 5, 3)
    with pytest.raises(ValueError, match="margin"):
        sensor_episode_rows(ep, cfg, SensorFilterConfig(), 5, 3)
