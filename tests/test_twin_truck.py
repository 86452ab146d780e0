"""Integration tests of the full MuJoCo truck (models/truck.xml) behind the Plant interface.

Physical properties only: mass/CoM/inertia from the compiled model, the balance angle
found by tilting and releasing, the training-wheel stop, straight driving, coasting
energy, sharp-turn and ramp lift-off, 10 s closed-loop balance, determinism.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from control import nominal
from control.params import TruckParams
from twin import names
from twin.interface import Command, Obstacle, PlantDivergedError, Ramp, StartPose
from twin.mujoco_twin import TruckTwin, TwinConfig
from twin.params import measure_truck_params
from twin.roll_law import SimpleRollLaw
from twin.scene import DEFAULT_MODEL_PATH


@pytest.fixture(scope="module")
def twin() -> TruckTwin:
    return TruckTwin(TwinConfig())


def _body_sums(model: mujoco.MjModel) -> tuple[float, np.ndarray, float]:
    """Independent of twin.params: mass, CoM and inertia about the right contact line
    (x axis through the c2 site) by summing the bodies with the parallel-axis theorem."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    c2 = data.site(names.C2).xpos
    root = model.body(names.CHASSIS).id
    bodies = [b for b in range(1, model.nbody) if model.body_rootid[b] == root]
    mass = sum(model.body_mass[b] for b in bodies)
    com = sum(model.body_mass[b] * data.xipos[b] for b in bodies) / mass
    inertia = 0.0
    for b in bodies:
        rot = data.ximat[b].reshape(3, 3)
        ic = rot @ np.diag(model.body_inertia[b]) @ rot.T
        r = data.xipos[b] - c2
        inertia += ic[0, 0] + model.body_mass[b] * (r[1] ** 2 + r[2] ** 2)
    return mass, com - c2, inertia


def test_mass_com_and_inertia_of_the_model() -> None:
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL_PATH))
    mass, com, inertia = _body_sums(model)
    assert mass == pytest.approx(11.4, rel=1e-6)
    assert com[1] == pytest.approx(0.25, abs=1e-6)  # y_G from the right tyre edge
    assert com[2] == pytest.approx(0.29, abs=1e-6)  # z_G
    assert com[0] == pytest.approx(0.24, abs=1e-6)  # x_G
    # physically consistent: above m l_G^2 (point mass) and near 2.0 (DESIGN 2, item 7)
    assert mass * (com[1] ** 2 + com[2] ** 2) < inertia
    assert inertia == pytest.approx(2.0, abs=0.1)


def test_from_model_agrees_with_the_mjcf_within_one_percent() -> None:
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL_PATH))
    p = measure_truck_params(model)
    mass, com, inertia = _body_sums(model)
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    l1 = np.linalg.norm(d.site(names.C1).xpos - d.site(names.C2).xpos)
    for got, want in [
        (p.mass, mass),
        (p.wheelbase, l1),
        (p.x_g, com[0]),
        (p.y_g, com[1]),
        (p.z_g, com[2]),
        (p.roll_inertia, inertia),
    ]:
        assert got == pytest.approx(want, rel=0.01)


def _fall_direction(twin: TruckTwin, tilt: float) -> int:
    """Release at rest at chassis tilt ``tilt`` [rad]; +1 if it falls toward the training
    wheel, -1 if back onto four wheels."""
    twin.reset(StartPose(mode="two-wheel", roll=tilt - twin.phi_g, speed=0.0))
    s0 = twin.true_state()
    for _ in range(30):
        s = twin.advance(0.02)
    s = twin.true_state()
    return 1 if s.roll > s0.roll else -1


def test_balance_angle_by_tilt_and_release(twin: TruckTwin) -> None:
    lo, hi = math.radians(36.0), math.radians(45.0)  # the training wheel touches at ~45.8
    assert _fall_direction(twin, lo) == -1 and _fall_direction(twin, hi) == +1
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        if _fall_direction(twin, mid) < 0:
            lo = mid
        else:
            hi = mid
    balance = math.degrees(0.5 * (lo + hi))
    print(f"balance angle (tilt from four-wheel pose): {balance:.3f} deg")
    assert balance == pytest.approx(40.8, abs=0.5)


def test_released_past_balance_rests_on_the_training_wheel(twin: TruckTwin) -> None:
    twin.reset(StartPose(mode="two-wheel", roll=math.radians(1.0), speed=0.0))
    peak = -1.0
    for _ in range(150):
        s = twin.advance(0.02)
        peak = max(peak, s.roll)
    s = twin.true_state()
    print(f"training-wheel rest roll {math.degrees(s.roll):.2f} deg, peak {math.degrees(peak):.2f}")
    assert math.degrees(s.roll) == pytest.approx(5.0, abs=1.0)
    assert abs(s.roll_rate) < 1e-3
    assert math.degrees(peak) < 6.5  # no overshoot that would trip it over
    f = twin.flags()
    assert f.training_wheel and f.two_wheel and not f.rolled_over
    assert "training-wheel-on" in [e.kind for e in twin.drain_events()]


def test_four_wheels_straight_holds_speed_and_heading(twin: TruckTwin) -> None:
    twin.reset(StartPose(mode="four-wheel", speed=3.0))
    twin.apply(Command(3.0, 0.0))
    for _ in range(250):
        s = twin.advance(0.02)
    t = twin.true_state()
    assert s.speed == pytest.approx(3.0, abs=0.05)
    assert t.speed == pytest.approx(3.0, abs=0.05)
    assert abs(t.yaw) < 0.01 and abs(t.y) < 0.05
    assert t.x == pytest.approx(15.0, abs=0.3)
    assert t.roll == pytest.approx(-twin.phi_g, abs=math.radians(0.5))
    assert not twin.flags().two_wheel


def test_coasting_never_gains_energy() -> None:
    tw = TruckTwin(TwinConfig())
    tw.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    tw.reset(StartPose(mode="four-wheel", speed=3.0))
    tw.set_coasting(True)
    energies = []
    for _ in range(150):
        tw.advance(0.02)
        energies.append(float(np.sum(tw.data.energy)))
    tw.set_coasting(False)
    e = np.array(energies)
    assert np.all(np.diff(e) <= 1e-3)  # J, per 20 ms
    assert e[-1] <= e[0]
    assert tw.true_state().speed > 2.5  # rolls on, barely braked


@pytest.mark.slow
def test_sharp_turn_lifts_the_inner_wheels(twin: TruckTwin) -> None:
    # 3.5 m/s with 25 deg: lateral acceleration ~v^2 tan(25)/l1 = 11.9 m/s^2 > g y_G / z_G
    twin.reset(StartPose(mode="four-wheel", speed=3.5))
    twin.apply(Command(3.5, math.radians(25.0)))
    lifted_at = None
    for _ in range(75):
        s = twin.advance(0.02)
        if s.roll > math.radians(-25.0):
            lifted_at = s.t
            break
    print(f"sharp turn 3.5 m/s, 25 deg: roll passes -25 deg at t = {lifted_at}")
    assert lifted_at is not None
    assert twin.flags().two_wheel
    assert "lift-off" in [e.kind for e in twin.drain_events()]


@pytest.mark.slow
def test_ramp_under_the_left_side_lifts_it() -> None:
    ramp = Ramp(x=1.0, y=0.0, yaw=0.0, length=0.45, width=0.3, height=0.15, lateral_offset=0.465)
    tw = TruckTwin(TwinConfig(), ramps=[ramp])
    tw.reset(StartPose(mode="four-wheel", speed=3.5))
    tw.apply(Command(3.5, 0.0))
    peak = -math.pi
    for _ in range(50):
        tw.advance(0.02)
        peak = max(peak, tw.true_state().roll)
    kinds = [e.kind for e in tw.drain_events()]
    print(f"ramp 0.15 m / 0.45 m at 3.5 m/s: peak roll {math.degrees(peak):.1f} deg, {kinds}")
    assert "ramp-on" in kinds and "lift-off" in kinds
    assert peak > -tw.phi_g + math.radians(20.0)


@pytest.mark.slow
@pytest.mark.parametrize("speed", [1.5, 3.0, 5.0])
def test_roll_law_balances_for_ten_seconds(speed: float) -> None:
    tw = TruckTwin(TwinConfig(sensor_noise=1.0, randomize=True))
    law = SimpleRollLaw()
    s = tw.reset(StartPose(mode="two-wheel", roll=math.radians(1.0), speed=speed), seed=3)
    rolls = []
    for _ in range(500):
        tw.apply(law.command(s, speed))
        s = tw.advance(0.02)
        f = tw.flags()
        assert f.two_wheel and not f.training_wheel and not f.rolled_over, tw.true_state()
        rolls.append(tw.true_state().roll)
    r = np.degrees(rolls)
    print(
        f"v = {speed}: roll rms {np.sqrt(np.mean(r**2)):.3f} deg, max |roll| {np.abs(r).max():.3f}"
    )
    assert np.abs(r).max() < 5.0
    assert tw.true_state().speed == pytest.approx(speed, rel=0.05)


def _run(seed: int) -> np.ndarray:
    tw = TruckTwin(TwinConfig(sensor_noise=1.0, randomize=True, servo_delay_s=0.01))
    law = SimpleRollLaw()
    s = tw.reset(StartPose(mode="two-wheel", speed=3.0), seed=seed)
    out = []
    for _ in range(100):
        tw.apply(law.command(s, 3.0))
        s = tw.advance(0.02)
        out.append(np.concatenate([s.as_array(), tw.true_state().as_array()]))
    return np.array(out)


def test_same_seed_same_run_bit_for_bit() -> None:
    a, b, c = _run(7), _run(7), _run(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_sensor_noise_depends_on_time_not_on_how_the_run_is_stepped() -> None:
    """Observations at the same instants agree whether each 20 ms period is one advance
    or two (the on-policy sampler steps in halves): noise is keyed by (seed, step)."""

    def observations(halves: bool) -> np.ndarray:
        tw = TruckTwin(TwinConfig(sensor_noise=1.0))
        law = SimpleRollLaw()
        s = tw.reset(StartPose(mode="two-wheel", speed=3.0), seed=11)
        out = []
        for _ in range(50):
            tw.apply(law.command(s, 3.0))
            if halves:
                tw.advance(0.01)
                s = tw.advance(0.01)
            else:
                s = tw.advance(0.02)
            out.append(s.as_array())
        return np.array(out)

    one, two = observations(False), observations(True)
    assert np.array_equal(one, two)
    assert np.std(np.diff(one[:, 4])) > 0  # the noise is on


def test_collision_with_an_obstacle_is_flagged() -> None:
    tw = TruckTwin(TwinConfig(), obstacles=[Obstacle(x=2.0, y=0.1, radius=0.3)])
    tw.reset(StartPose(mode="four-wheel", speed=2.0))
    tw.apply(Command(2.0, 0.0))
    hit = False
    for _ in range(75):
        tw.advance(0.02)
        hit = hit or tw.flags().collided
    assert hit
    assert "collision" in [e.kind for e in tw.drain_events()]


def test_nan_raises_diverged_with_last_states(twin: TruckTwin, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to ./MUJOCO_LOG.TXT
    twin.reset(StartPose(mode="four-wheel", speed=1.0))
    twin.advance(0.02)
    twin.data.qvel[0] = np.nan
    with pytest.raises(PlantDivergedError) as info:
        twin.advance(0.02)
    assert info.value.last_states


@pytest.mark.slow
def test_roll_dynamics_against_the_nominal_model() -> None:
    """Residual of the paper's roll model on the twin, per term (printed, -s to see)."""
    from twin.compare_nominal import roll_residuals

    r = roll_residuals(speed=3.0, seconds=6.0)
    for k, v in r.items():
        print(f"{k:28s} {v:9.4f}")
    # the twin's inertia is ~2.0 vs the nominal 1.35: every term is scaled by ~0.675
    expected = (
        TruckParams.paper_table1().roll_inertia
        / measure_truck_params(mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL_PATH))).roll_inertia
    )
    assert r["scale_gravity"] == pytest.approx(expected, rel=0.05)
    assert r["scale_steer_torque"] == pytest.approx(expected, rel=0.05)
    assert r["rms_residual_extended"] < r["rms_residual_nominal"]
    assert r["rms_residual_fitted"] < 0.1 * r["rms_roll_dd"]
    assert nominal.roll_drift(TruckParams.paper_table1(), 0.0) == 0.0


def test_the_controller_models_the_servo_lag_each_plant_reports(twin: TruckTwin) -> None:
    """The twin's steering servo (MuJoCo pid, kv / kp) has a lag, the analytic plant's steer is
    its command; ``scenarios.runner.build_controller`` gives the controller the plant's."""
    from scenarios.runner import build_controller, make_plant
    from scenarios.spec import controller_config, load_scenario

    servo = twin.model.actuator(names.STEER_SERVO)
    assert twin.steering_time_constant() == pytest.approx(-servo.biasprm[2] / -servo.biasprm[1])
    for name, plant_name in (("twin-obstacle", "twin"), ("paper-a", "analytic")):
        spec = load_scenario(name)
        plant = make_plant(spec, plant_name)
        plant.reset(StartPose(speed=2.0))
        cfg = controller_config(spec, use_cbf=True, use_gp=False)
        ctl, _ = build_controller(spec, plant_name, plant, cfg, None)
        assert ctl.cfg.steering.servo_time_constant == plant.steering_time_constant()
    assert make_plant(load_scenario("paper-a"), "analytic").steering_time_constant() == 0.0
    # a scenario's own servo model stands
    spec = load_scenario("paper-a", ["controller.servo_time_constant=0.05"])
    plant = make_plant(spec, "analytic")
    plant.reset(StartPose(speed=2.0))
    cfg = controller_config(spec, use_cbf=True, use_gp=False)
    assert build_controller(spec, "analytic", plant, cfg, None)[0].cfg.steering.servo_time_constant == 0.05
