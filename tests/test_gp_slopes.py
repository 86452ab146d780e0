"""The GP's steer loop through the roll law (scenarios.gp_slopes)."""

from __future__ import annotations

import math

import pytest

from control.config import ControllerConfig
from control.params import TruckParams
from control.residual import ResidualQuery, ZeroResidual
from scenarios.gp_slopes import main, steer_loop


def test_slopes_match_the_analytic_steer_map_and_a_wider_difference() -> None:
    from scenarios.gp_adapter import residual_for_plant

    gp, p, cfg = residual_for_plant("twin", None), TruckParams(), ControllerConfig()
    speed, roll = 2.0, math.radians(-3.0)
    r = steer_loop(gp, p, cfg, speed, roll)
    # kappa = d steer / d u of steer = atan(u l1 cos(roll + phi_G) / v)
    c = p.wheelbase * math.cos(roll + p.phi_g) / speed
    u = -p.gravity * math.tan(roll) / speed
    assert r.kappa == pytest.approx(c / (1.0 + (u * c) ** 2), rel=1e-6)
    # the GP's steer slope, by a difference half as wide (its steer length scale is ~0.06 rad)
    steer = math.radians(r.steer_deg)

    def mu(s: float) -> float:
        q = ResidualQuery.single(speed, 0.0, roll, 0.0, s, speed, 0.0)
        return float(gp.predict(q, variance=False, roll_gradient=False).mean[0, 2])

    from scenarios.gp_slopes import STEER_STEP

    half = 0.5 * STEER_STEP
    narrow = (mu(steer + half) - mu(steer - half)) / (2.0 * half)
    assert r.d_mu_d_steer == pytest.approx(narrow, rel=0.05, abs=0.2)
    beta = 1.0 - math.exp(-cfg.dt / cfg.steering.servo_time_constant)
    assert r.loop_gain == pytest.approx(r.d_mu_d_steer * beta * r.kappa / r.g_roll)


def test_no_gp_has_no_steer_loop() -> None:
    r = steer_loop(ZeroResidual(), TruckParams(), ControllerConfig(), 2.5, math.radians(3.0))
    assert (r.mu, r.d_mu_d_steer, r.loop_gain) == (0.0, 0.0, 0.0)


def test_a_missing_model_file_is_one_line(tmp_path, capsys) -> None:
    assert main(["--gp", str(tmp_path / "none.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "none.npz" in err
