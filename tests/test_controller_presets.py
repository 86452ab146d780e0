"""``controller.integral=false`` removes every correction the paper does not have (unset,
they are on only without the GP), and ``controller.preset=paper`` gives the paper's settings,
which a scenario's own keys override."""

from __future__ import annotations

import math

import pytest

from control.balance import Balance, BalanceState
from control.config import PRESETS, ControllerConfig
from control.guidance import Guidance, GuidanceState
from control.params import TruckParams
from control.residual import ZeroResidual
from control.types import RollBand, TruckState
from scenarios.spec import ScenarioError, controller_config, load_scenario

P = TruckParams.paper_nominal()
BAND = RollBand(math.radians(-12.0), math.radians(3.5))


def _turning(roll_offset: float) -> TruckState:
    """A steady right turn at 1.5 m/s holding ``roll_offset`` more roll than the BEM says."""
    speed, yaw_rate = 1.5, -0.3
    roll = math.atan(-speed * yaw_rate / P.gravity) + roll_offset
    return TruckState(0.0, 0.0, 0.0, 0.0, roll, 0.0, speed, 0.0, yaw_rate, speed, 0.0)


@pytest.mark.parametrize("integral", [True, False])
def test_integral_switch_freezes_every_integral_state(integral: bool) -> None:
    cfg = ControllerConfig().with_fields("balance", integral=integral)
    # the roll integral: a steady error inside its band
    bal = Balance(P, cfg, ZeroResidual())
    st = BalanceState()
    for _ in range(50):
        st = bal._roll_integral(st, math.radians(0.5))
    assert (st.roll_err_int != 0.0) is integral
    # the lean-offset estimate: a truck holding 0.6 deg more roll than the model
    g = Guidance(P, cfg, BAND, ())
    gs = GuidanceState(phase="balance")
    for _ in range(100):
        gs = g._estimate_lean_offset(gs, _turning(math.radians(0.6)), 0.0)
    assert (gs.lean_offset != 0.0) is integral


def test_paper_preset_sets_the_papers_values_and_file_keys_override_it() -> None:
    paper = ControllerConfig.preset("paper")
    assert paper.barriers.cbf_gains == "paper" and paper.barriers.paper_gamma == (1.0, 1.5)
    assert paper.balance.kd == 20.0 and paper.balance.kp == 35.0
    assert paper.barriers.margin == "paper" and not paper.balance.integral
    assert ControllerConfig.preset("project") == ControllerConfig()
    for section, changes in PRESETS["paper"].items():
        for name, value in changes.items():
            assert getattr(getattr(paper, section), name) == value

    spec = load_scenario("paper-a", ["controller.preset=paper", "controller.kd=15"])
    cfg = controller_config(spec, use_cbf=True, use_gp=True)
    assert cfg.balance.kd == 15.0  # the file's key wins
    assert cfg.barriers.cbf_gains == "paper" and not cfg.balance.integral  # the preset's rest


@pytest.mark.parametrize("preset", ["project", "paper"])
def test_integral_terms_default_to_on_only_without_the_gp(preset: str) -> None:
    """Unset, the integral terms stand in for the GP: on without it, off with it (the
    paper's preset has none either way); set in the scenario or by --set, they are what is
    set, GP or not."""
    spec = load_scenario("twin-obstacle", [f"controller.preset={preset}"])
    with_gp = controller_config(spec, use_cbf=True, use_gp=True).balance.integral
    without = controller_config(spec, use_cbf=True, use_gp=False).balance.integral
    assert (with_gp, without) == ((False, True) if preset == "project" else (False, False))
    for value in (True, False):
        forced = load_scenario("twin-obstacle", [f"controller.preset={preset}", f"controller.integral={str(value).lower()}"])
        for use_gp in (True, False):
            assert controller_config(forced, use_cbf=True, use_gp=use_gp).balance.integral is value


def test_unknown_preset_is_a_one_line_error() -> None:
    spec = load_scenario("paper-a", ["controller.preset=papers"])
    with pytest.raises(ScenarioError, match=r"controller\.preset must be one of") as exc:
        controller_config(spec, use_cbf=True, use_gp=True)
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="unknown controller preset"):
        ControllerConfig.preset("papers")
