"""Residual data in the frame the controller queries with (``SamplingPlant(state="observed")``,
``collect --policy --state observed``, ``gp-recipe --state observed``) and excitation on a
mismatched twin (``collect --set twin.KEY=VALUE``)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from learning.io import load_dataset
from scenarios.cli import main
from scenarios.excitation import make_collect_plant
from scenarios.gp_recipe import Recipe, RecipeConfig
from scenarios.onpolicy import SamplingPlant
from scenarios.runner import RunOptions, run_scenario
from scenarios.spec import ScenarioError, load_scenario, twin_spec_from_overrides

PHI_G_ERROR_DEG = 3.0
SHORT = ["duration_s=4", f"twin.phi_g_error_deg={PHI_G_ERROR_DEG}"]


def _sampled_run(state: str) -> tuple[SamplingPlant, dict[str, np.ndarray]]:
    spec = load_scenario("twin-obstacle", SHORT)
    wrapped: list[SamplingPlant] = []

    def wrap(p):  # type: ignore[no-untyped-def]
        wrapped.append(SamplingPlant(p, stride=2, state=state))  # type: ignore[arg-type]
        return wrapped[-1]

    with tempfile.TemporaryDirectory() as tmp:
        opts = RunOptions(plant="twin", seed=4, out_dir=Path(tmp), use_gp=False, plots=False)
        rec = run_scenario(spec, opts, wrap_plant=wrap)
    return wrapped[0], rec.trajectory


@pytest.mark.slow
def test_observed_rows_carry_the_calibration_error_and_the_true_accelerations() -> None:
    """On a twin whose balance angle is mis-calibrated by 3 deg, the observed rows' roll is the
    true rows' less exactly that offset (no sensor noise), while the accelerations (true
    central differences) and the run itself are the same in both frames."""
    true_plant, true_run = _sampled_run("true")
    obs_plant, obs_run = _sampled_run("observed")
    for key in ("x", "y", "roll", "steer", "cmd_steer"):
        assert np.array_equal(true_run[key], obs_run[key]), key
    a, b = true_plant.samples(), obs_plant.samples()
    assert a is not None and b is not None and len(a) == len(b) > 20
    offset = a["roll"] - b["roll"]
    np.testing.assert_allclose(offset, math.radians(PHI_G_ERROR_DEG), atol=1e-9)
    for key in ("x_dd", "y_dd", "roll_dd", "speed_rate", "roll_rate", "x_dot", "y_dot"):
        np.testing.assert_allclose(a[key], b[key], atol=1e-9, err_msg=key)


def test_sampling_plant_refuses_an_unknown_state() -> None:
    with pytest.raises(ValueError, match="unknown state source 'sensor'"):
        SamplingPlant(object(), state="sensor")  # type: ignore[arg-type]


def test_twin_keys_without_a_scenario() -> None:
    tw = twin_spec_from_overrides(["twin.phi_g_error_deg=2.5", "twin.com_height_scale=1.1"])
    assert tw.phi_g_error_deg == 2.5 and tw.com_height_scale == 1.1
    plant = make_collect_plant("twin", randomize=True, twin=tw)
    cfg = plant.config  # type: ignore[attr-defined]
    assert cfg.phi_g_error == pytest.approx(math.radians(2.5)) and cfg.com_height_scale == 1.1
    assert cfg.randomize
    with pytest.raises(ScenarioError, match="only twin"):
        twin_spec_from_overrides(["controller.integral=false"])
    with pytest.raises(ScenarioError, match="com_height_scale"):
        twin_spec_from_overrides(["twin.com_height_scale=3"])


@pytest.mark.parametrize(
    "args, message",
    [
        (["--set", "controller.integral=false"], "only twin.* keys"),
        (["--set", "twin.randomize=true"], "use --randomize"),
        (["--state", "observed"], "--state needs --policy"),
        (["--plant", "analytic", "--set", "twin.mass_scale=1.1"], "needs --plant twin"),
    ],
)
def test_bad_excitation_keys_exit_2(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["collect", "--samples", "5", *args, "--out", str(tmp_path / "x.npz")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.slow
def test_excitation_on_a_mismatched_twin_records_its_keys(tmp_path: Path) -> None:
    """``collect --set twin.phi_g_error_deg=3 --targets sensor``: the observation's roll (the
    state columns) is the true rows' less the calibration error."""
    out = tmp_path / "e.npz"
    assert main(["collect", "--randomize", "--samples", "40", "--seed", "3", "--episode-s", "3",
                 "--targets", "sensor", "--set", f"twin.phi_g_error_deg={PHI_G_ERROR_DEG}",
                 "--quiet", "--out", str(out)]) == 0  # fmt: skip
    ds = load_dataset(out)
    assert ds.info["overrides"] == [f"twin.phi_g_error_deg={PHI_G_ERROR_DEG}"]
    assert ds.true_samples is not None
    gap = ds.true_samples["roll"] - ds.samples["roll"]
    # the IMU's roll against the true state's: the calibration error, to the attitude's noise (none)
    assert abs(float(np.median(gap)) - math.radians(PHI_G_ERROR_DEG)) < math.radians(0.1)


def test_recipe_takes_every_data_set_in_its_state_on_its_truck(tmp_path: Path, monkeypatch) -> None:
    """The recipe's collects and fits as a user would type them: the twin keys reach the
    excitation and held-out data too, and ``state="observed"`` asks for sensor excitation,
    observed on-policy states and true accelerations in every fit."""
    calls: list[tuple[str, list[str]]] = []

    def fake_cli(self, command, argv, target):  # type: ignore[no-untyped-def]
        calls.append((command, argv))
        raise _Stop

    class _Stop(Exception):
        pass

    monkeypatch.setattr(Recipe, "_cli", fake_cli)
    for state in ("true", "observed"):
        calls.clear()
        cfg = RecipeConfig(overrides=("controller.integral=false", "twin.phi_g_error_deg=3"), state=state)
        with pytest.raises(_Stop):
            Recipe(cfg, tmp_path / state, "test", quiet=True).run()
        command, argv = calls[0]
        assert command == "collect" and "--policy" not in argv
        assert argv[argv.index("--set") + 1] == "twin.phi_g_error_deg=3"
        assert "controller.integral=false" not in argv
        assert ("--targets" in argv and argv[argv.index("--targets") + 1] == "sensor") == (state == "observed")
    assert cfg.targets == "true" and RecipeConfig().targets is None


def test_recipe_config_records_without_later_fields() -> None:
    """A record made before a field existed reads as that field's default."""
    from dataclasses import asdict

    old = asdict(RecipeConfig())
    del old["state"]
    assert RecipeConfig.recorded(old) == RecipeConfig()
    with pytest.raises(ValueError, match="unknown key"):
        RecipeConfig.recorded({**old, "bogus": 1})
