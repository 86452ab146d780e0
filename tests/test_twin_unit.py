"""Unit tests of the twin's pieces on tiny inline MJCF (fast)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from twin import randomize as rnd
from twin.interface import Obstacle, PlantConfigError, StartPose
from twin.params import measure_truck_params
from twin.scene import load_truck_spec

# A "truck" that is a single box: mass 2 kg, size 0.4 x 0.2 x 0.1 (half 0.2 0.1 0.05),
# CoM at (0.3, 0, 0.15); contact line sites on y = -0.15 at x = 0.1 and x = 0.6.
BOX_TRUCK = """
<mujoco>
  <worldbody>
    <body name="chassis">
      <freejoint name="chassis_free"/>
      <geom type="box" size="0.2 0.1 0.05" pos="0.3 0 0.15" mass="2"/>
      <site name="c2" pos="0.1 -0.15 0"/>
      <site name="c1" pos="0.6 -0.15 0"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_measure_params_of_a_box_matches_hand_calculation() -> None:
    model = mujoco.MjModel.from_xml_string(BOX_TRUCK)
    p = measure_truck_params(model)
    m, b, c = 2.0, 0.2, 0.1  # mass, full side lengths in y and z
    ixx = m * (b**2 + c**2) / 12
    y_g, z_g = 0.15, 0.15
    assert p.mass == pytest.approx(m, rel=1e-9)
    assert p.wheelbase == pytest.approx(0.5, rel=1e-9)
    assert p.x_g == pytest.approx(0.2, rel=1e-9)
    assert p.y_g == pytest.approx(y_g, rel=1e-9)
    assert p.z_g == pytest.approx(z_g, rel=1e-9)
    # parallel-axis theorem about the contact line
    assert p.roll_inertia == pytest.approx(ixx + m * (y_g**2 + z_g**2), rel=1e-9)
    assert math.degrees(p.phi_g) == pytest.approx(45.0, abs=1e-9)


def test_missing_model_file_raises_config_error(tmp_path) -> None:
    with pytest.raises(PlantConfigError, match="not found"):
        load_truck_spec(tmp_path / "nope.xml")


def test_broken_model_file_raises_config_error(tmp_path) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='x'><geom type='sphere'")
    with pytest.raises(PlantConfigError) as info:
        load_truck_spec(bad)
    assert "\n" not in str(info.value)


def test_model_without_truck_parts_raises_config_error(tmp_path) -> None:
    f = tmp_path / "box.xml"
    f.write_text(BOX_TRUCK)
    with pytest.raises(PlantConfigError, match=r"no .* named"):
        load_truck_spec(f)


def test_randomisation_is_deterministic_and_within_ranges() -> None:
    r = rnd.RandomizationRanges()
    a = [rnd.draw(np.random.default_rng(s), r) for s in range(50)]
    b = [rnd.draw(np.random.default_rng(s), r) for s in range(50)]
    assert a == b
    for x in a:
        assert abs(x.mass_scale - 1) <= r.mass_rel
        assert abs(x.com_dz) <= r.com_height_m
        assert abs(x.friction_scale - 1) <= r.friction_rel
        assert 0 <= x.servo_delay_s <= r.servo_delay_max_s
        assert r.noise_scale_range[0] <= x.noise_scale <= r.noise_scale_range[1]


def test_twin_config_rejects_bad_values() -> None:
    from twin.mujoco_twin import TwinConfig

    with pytest.raises(PlantConfigError, match="friction"):
        TwinConfig(friction=-1.0)
    with pytest.raises(PlantConfigError, match="sensor_noise"):
        TwinConfig(sensor_noise=float("nan"))
    with pytest.raises(PlantConfigError, match="com_height_scale"):
        TwinConfig(com_height_scale=2.0)


@pytest.mark.parametrize("scale", [0.85, 1.15])
def test_com_height_scale_scales_the_measured_com_height(scale: float) -> None:
    """The truck's CoM height above the contact plane scales by the factor; the mass, the
    CoM's place along and across the contact line do not change."""
    from twin.mujoco_twin import TruckTwin, TwinConfig

    nominal = TruckTwin(TwinConfig())
    moved = TruckTwin(TwinConfig(com_height_scale=scale))
    for tw in (nominal, moved):
        tw.reset(StartPose(x=0.0, y=0.0, yaw=0.0, speed=0.0, mode="four-wheel"), seed=0)
    a, b = measure_truck_params(nominal.model), measure_truck_params(moved.model)
    assert b.z_g == pytest.approx(scale * a.z_g, rel=1e-9)
    assert (b.mass, b.x_g, b.y_g) == pytest.approx((a.mass, a.x_g, a.y_g), rel=1e-9)


def test_start_inside_obstacle_raises_config_error() -> None:
    from twin.mujoco_twin import TruckTwin, TwinConfig

    twin = TruckTwin(TwinConfig(), obstacles=[Obstacle(x=0.2, y=0.1, radius=0.5)])
    with pytest.raises(PlantConfigError, match="inside obstacle 0"):
        twin.reset(StartPose(x=0.0, y=0.0, mode="four-wheel"))
    twin.reset(StartPose(x=-3.0, y=0.0, mode="four-wheel"))  # clear of it: fine


def test_bad_model_path_through_twin_raises_config_error(tmp_path) -> None:
    from twin.mujoco_twin import TruckTwin, TwinConfig

    with pytest.raises(PlantConfigError):
        TruckTwin(TwinConfig(model_path=str(tmp_path / "missing.xml")))
