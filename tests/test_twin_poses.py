"""twin.poses: kinematic body poses agree with the twin's own, shapes match the MJCF."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from control.params import TruckParams
from twin import names
from twin.analytic import AnalyticPlant
from twin.interface import StartPose
from twin.mujoco_twin import TruckTwin, TwinConfig
from twin.poses import KinematicTruck, body_names, geom_shapes, truck_body_ids


@pytest.fixture(scope="module")
def kin() -> KinematicTruck:
    return KinematicTruck()


def _site(k: KinematicTruck, name: str) -> np.ndarray:
    return k.data.site(name).xpos.copy()


def test_four_wheel_pose_puts_c2_and_every_tyre_on_the_ground(kin: KinematicTruck) -> None:
    p = kin.poses(1.0, -2.0, 0.7, 0.0, 0.0)
    np.testing.assert_allclose(_site(kin, names.C2), [1.0, -2.0, 0.0], atol=1e-12)
    for w in names.WHEELS:
        z = p.pos[p.names.index(names.wheel_body(w)), 2]
        assert z == pytest.approx(0.085, abs=1e-9)  # tyre radius: resting on the ground
    # chassis x axis along the heading
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, p.quat[p.names.index(names.CHASSIS)])
    np.testing.assert_allclose(rot.reshape(3, 3)[:, 0], [math.cos(0.7), math.sin(0.7), 0.0],
                               atol=1e-12)  # fmt: skip


def test_tilt_lifts_the_left_wheels_and_keeps_c1_c2_on_the_ground(kin: KinematicTruck) -> None:
    p = kin.poses(0.0, 0.0, 0.0, math.radians(40.8), 0.2)
    assert _site(kin, names.C2)[2] == pytest.approx(0.0, abs=1e-12)
    assert _site(kin, names.C1)[2] == pytest.approx(0.0, abs=1e-12)
    z = {w: p.pos[p.names.index(names.wheel_body(w)), 2] for w in names.WHEELS}
    assert z["rl"] > z["rr"] + 0.2 and z["fl"] > z["fr"] + 0.2
    np.testing.assert_allclose(np.linalg.norm(p.quat, axis=1), 1.0, atol=1e-12)


def test_kinematic_poses_equal_the_twin_at_reset(kin: KinematicTruck) -> None:
    twin = TruckTwin(TwinConfig())
    start = StartPose(x=2.0, y=1.0, yaw=0.4, speed=0.0, mode="two-wheel", roll=0.05, steer=0.1)
    s = twin.reset(start)
    tp = twin.body_poses()
    kp = kin.poses(s.x, s.y, s.yaw, s.roll + twin.phi_g, s.steer)
    for b in (names.CHASSIS, names.KNUCKLE_FL, names.KNUCKLE_FR, names.wheel_body("rr")):
        i, j = tp.names.index(b), kp.names.index(b)
        np.testing.assert_allclose(kp.pos[j], tp.pos[i], atol=1e-9)
        # q and -q are the same rotation
        assert abs(float(kp.quat[j] @ tp.quat[i])) == pytest.approx(1.0, abs=1e-9)
    assert tp.pos.shape == (twin.model.nbody, 3) and tp.quat.shape == (twin.model.nbody, 4)


def test_twin_poses_are_copies(kin: KinematicTruck) -> None:
    twin = TruckTwin(TwinConfig())
    twin.reset(StartPose(speed=1.0, mode="four-wheel"))
    p = twin.body_poses()
    before = p.pos.copy()
    twin.advance(0.02)
    np.testing.assert_array_equal(p.pos, before)
    assert not np.array_equal(twin.body_poses().pos, before)


def test_analytic_plant_poses_follow_its_state() -> None:
    plant = AnalyticPlant()
    s = plant.reset(StartPose(x=3.0, y=4.0, yaw=1.0, speed=2.0, mode="four-wheel"))
    p = plant.body_poses()
    ch = p.names.index(names.CHASSIS)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, p.quat[ch])
    np.testing.assert_allclose(rot.reshape(3, 3)[:, 2], [0, 0, 1], atol=1e-12)  # flat
    plant.reset(StartPose(x=3.0, y=4.0, yaw=1.0, speed=2.0, mode="two-wheel", roll=0.0))
    p = plant.body_poses()
    mujoco.mju_quat2Mat(rot, p.quat[ch])
    tilt = math.acos(float(rot.reshape(3, 3)[2, 2]))
    assert tilt == pytest.approx(TruckParams.paper_table1().phi_g, abs=1e-9)
    assert s.x == 3.0


def test_shapes_of_the_truck_match_the_mjcf(kin: KinematicTruck) -> None:
    shapes = {s.name: s for s in geom_shapes(kin.model)}
    tyre = shapes[names.tyre("rr")]
    assert tyre.kind == "cylinder" and tyre.body == names.wheel_body("rr")
    assert tyre.size[:2] == pytest.approx((0.085, 0.035))
    # zaxis="0 1 0": the cylinder axis is the wheel's y axis
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.array(tyre.quat))
    np.testing.assert_allclose(np.abs(rot.reshape(3, 3)[:, 2]), [0, 1, 0], atol=1e-9)
    assert shapes[names.CHASSIS_SHELL].kind == "box"
    assert shapes[names.TRAINING_WHEEL].kind == "sphere"
    assert shapes["training_arm"].kind == "capsule"
    truck = {kin.names[b] for b in truck_body_ids(kin.model)}
    assert {s.body for s in shapes.values()} <= truck and "world" not in truck


def test_mesh_shape_vertices_are_in_the_geom_frame() -> None:
    xml = """<mujoco><asset><mesh name="wedge" vertex="0 0 0 1 0 0 0 1 0 1 1 0 1 0 0.5 1 1 0.5"/>
      </asset><worldbody><body name="b" pos="1 2 0"><geom name="w" type="mesh" mesh="wedge"/>
      </body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    (shape,) = geom_shapes(m, bodies=(1,))
    assert shape.kind == "mesh" and shape.faces is not None and shape.vertices is not None
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.array(shape.quat))
    world = np.array([1.0, 2.0, 0.0]) + np.array(shape.pos) + shape.vertices @ rot.reshape(3, 3).T
    np.testing.assert_allclose(world.min(axis=0), [1, 2, 0], atol=1e-6)
    np.testing.assert_allclose(world.max(axis=0), [2, 3, 0.5], atol=1e-6)
    assert body_names(m) == ("world", "b")
