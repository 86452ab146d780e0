"""The twin's raw sensor readings (``TruckTwin.sensor_readings``): physics, noise, no side effects."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from learning.sensors import (
    euler_rates,
    euler_zyx,
    imu_acceleration,
    point_acceleration,
    quat_to_matrix,
)
from twin import sensors as ts
from twin.interface import Command, StartPose
from twin.mujoco_twin import TruckTwin, TwinConfig


def _kick(t: float) -> Command:
    """3 m/s with a 4 deg steer pulse from 0.3 to 0.5 s: roll and yaw accelerate."""
    return Command(3.0, math.radians(4.0) if 0.3 < t < 0.5 else 0.0)


def _drive(
    twin: TruckTwin, duration: float, read: bool = True
) -> tuple[np.ndarray, np.ndarray, list]:
    """Step ``twin`` one physics step at a time under ``_kick``: the readings (n, 15), the
    IMU site's world velocity (n, 3) and the true states after each step."""
    dt = twin.model.opt.timestep
    imu = twin.model.site("imu").id
    rows, vel, states = [], [], []
    for i in range(round(duration / dt)):
        twin.apply(_kick(i * dt))
        twin.advance(dt)
        if read:
            rows.append(twin.sensor_readings().as_array())
        v = np.zeros(6)
        mujoco.mj_objectVelocity(twin.model, twin.data, mujoco.mjtObj.mjOBJ_SITE, imu, v, 0)
        vel.append(v[3:].copy())
        states.append(twin.true_state())
    return np.array(rows), np.array(vel), states


def _twin(timestep: float = 0.002, noise: float = 0.0) -> TruckTwin:
    twin = TruckTwin(TwinConfig(timestep=timestep, sensor_noise=noise))
    twin.reset(StartPose(speed=3.0, mode="two-wheel", roll=0.02), seed=1)
    return twin


def test_accelerometer_minus_gravity_is_the_imu_sites_acceleration() -> None:
    """a = R f + g must be dv/dt of the IMU site. The integrator steps v_{n+1} = v_n + dt a_n
    in joint space; the site's velocity J(q) v adds J's change over the step, so the forward
    difference of the site velocity differs from a_n by O(dt): small against a, and halved
    when dt is halved (which a wrong sign, frame or gravity term would not be)."""
    err = {}
    for dt in (0.002, 0.001):
        rows, vel, _ = _drive(_twin(dt), 1.0)
        a = imu_acceleration(quat_to_matrix(rows[:, 1:5]), rows[:, 8:11], np.array([0, 0, -9.81]))
        fd = (vel[1:] - vel[:-1]) / dt
        err[dt] = float(np.sqrt(np.mean((fd - a[:-1]) ** 2)))
        assert err[dt] < 0.02 * float(np.sqrt(np.mean(a**2)))
    assert err[0.001] < 0.6 * err[0.002]


def test_accelerometer_reads_minus_gravity_at_rest() -> None:
    twin = TruckTwin(TwinConfig())
    twin.reset(StartPose(speed=0.0, mode="four-wheel"), seed=0)
    twin.advance(0.5)
    r = twin.sensor_readings()
    rot = quat_to_matrix(r.quat[None])[0]
    np.testing.assert_allclose(rot @ r.accel, [0.0, 0.0, 9.81], atol=0.02)
    np.testing.assert_allclose(r.gyro, 0.0, atol=1e-3)


def test_noise_free_gyro_and_attitude_give_the_observed_roll_yaw_and_rates() -> None:
    """The vectorised Euler maps of learning.sensors on the raw readings reproduce the twin's
    own observation (same sensors, same ZYX convention) and, without noise, the true state."""
    twin = _twin()
    rows, _, states = _drive(twin, 0.6)
    yaw, pitch, tilt = euler_zyx(quat_to_matrix(rows[:, 1:5]))
    roll_rate, yaw_rate = euler_rates(tilt, pitch, rows[:, 5:8])
    true = {
        k: np.array([getattr(s, k) for s in states])
        for k in ("yaw", "roll", "roll_rate", "yaw_rate", "steer")
    }
    np.testing.assert_allclose(roll_rate, true["roll_rate"], atol=1e-9)
    np.testing.assert_allclose(yaw_rate, true["yaw_rate"], atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - true["yaw"]))), 0.0, atol=1e-9)
    np.testing.assert_allclose(tilt - twin.phi_g, true["roll"], atol=1e-9)
    np.testing.assert_allclose(rows[:, 12], true["steer"], atol=1e-12)
    obs = twin.observe()
    assert rows[-1, 11] == pytest.approx(obs.speed, abs=1e-12)  # encoder x tyre radius


def test_reading_the_sensors_leaves_the_run_unchanged() -> None:
    _, _, read = _drive(_twin(noise=1.0), 0.4, read=True)
    _, _, blind = _drive(_twin(noise=1.0), 0.4, read=False)
    assert read == blind


def test_noise_has_the_documented_size_is_reproducible_and_independent_of_the_observation() -> None:
    noisy, clean = _twin(noise=1.0), _twin(noise=0.0)
    dt = noisy.model.opt.timestep
    d_gyro, d_acc, d_speed, d_obs_rr, d_gyro_x = [], [], [], [], []
    for i in range(1500):
        for tw in (noisy, clean):
            tw.apply(_kick(i * dt))
            tw.advance(dt)
        rn, rc = noisy.sensor_readings(), clean.sensor_readings()
        d_gyro.append(rn.gyro - rc.gyro)
        d_acc.append(rn.accel - rc.accel)
        d_speed.append(rn.wheel_speed - rc.wheel_speed)
        d_obs_rr.append(noisy.observe().roll_rate - clean.observe().roll_rate)
        d_gyro_x.append(rn.gyro[0] - rc.gyro[0])
        if i == 700:  # a second read of the same step draws the same noise
            again = noisy.sensor_readings()
            np.testing.assert_array_equal(again.as_array(), rn.as_array())
    # 1500 draws: the sample std is within ~2 % of the true one (1 sigma); 10 % is a bound
    assert np.std(d_gyro) == pytest.approx(ts.GYRO_STD, rel=0.1)
    assert np.std(d_acc) == pytest.approx(ts.ACCEL_STD, rel=0.1)
    assert np.std(d_speed) == pytest.approx(ts.WHEEL_SPEED_STD, rel=0.1)
    # its own stream: uncorrelated with the observation's roll-rate noise (|r| ~ 1/sqrt(1500))
    assert abs(np.corrcoef(d_obs_rr, d_gyro_x)[0, 1]) < 0.1


def test_commands_are_the_last_sent_even_behind_a_servo_delay() -> None:
    twin = TruckTwin(TwinConfig(servo_delay_s=0.05))
    twin.reset(StartPose(speed=2.0, mode="four-wheel"), seed=0)
    twin.apply(Command(2.5, 0.1))
    twin.advance(0.01)  # the servo has not seen it yet
    r = twin.sensor_readings()
    assert (r.cmd_speed, r.cmd_steer) == (2.5, 0.1)
    assert r.as_array().shape == (len(ts.SENSOR_FIELDS),)


def test_lever_arm_runs_from_the_imu_to_c2() -> None:
    twin = _twin()
    d = twin.data
    imu, c2 = twin.model.site("imu").id, twin.model.site("c2").id
    world = d.site_xmat[imu].reshape(3, 3) @ twin.imu_to_c2()
    np.testing.assert_allclose(d.site_xpos[imu] + world, d.site_xpos[c2], atol=1e-12)


def test_imu_moved_to_c2_by_the_lever_arm_is_c2s_acceleration() -> None:
    """a_C2 = a_imu + alpha x r + omega x (omega x r) (learning.sensors.point_acceleration)
    with omega from the gyro, alpha its forward difference and r the twin's lever arm must be
    dv/dt of C2: O(dt) apart as above, the gap halving with dt."""
    err = {}
    for dt in (0.002, 0.001):
        twin = _twin(dt)
        c2 = twin.model.site("c2").id
        rows, vel_c2 = [], []
        for i in range(round(1.0 / dt)):
            twin.apply(_kick(i * dt))
            twin.advance(dt)
            rows.append(twin.sensor_readings().as_array())
            v = np.zeros(6)
            mujoco.mj_objectVelocity(twin.model, twin.data, mujoco.mjtObj.mjOBJ_SITE, c2, v, 0)
            vel_c2.append(v[3:].copy())
        a_rows, vel = np.array(rows), np.array(vel_c2)
        rot = quat_to_matrix(a_rows[:, 1:5])
        omega = np.einsum("nij,nj->ni", rot, a_rows[:, 5:8])
        alpha = (omega[1:] - omega[:-1]) / dt
        r = np.einsum("nij,j->ni", rot, twin.imu_to_c2())
        a_imu = imu_acceleration(rot, a_rows[:, 8:11], twin.gravity())
        a_c2 = point_acceleration(a_imu[:-1], omega[:-1], alpha, r[:-1])
        fd = (vel[1:] - vel[:-1]) / dt
        err[dt] = float(np.sqrt(np.mean((fd - a_c2) ** 2)))
        assert err[dt] < 0.03 * float(np.sqrt(np.mean(a_c2**2)))
    assert err[0.001] < 0.6 * err[0.002]


def test_attitude_noise_turns_the_quaternion_about_its_own_axes() -> None:
    from scipy.spatial.transform import Rotation

    q = np.array([0.9, 0.1, 0.3, -0.2])
    q /= np.linalg.norm(q)
    dtheta = np.array([0.01, -0.02, 0.03])
    got = quat_to_matrix(ts.perturb_quat(q, dtheta)[None])[0]
    want = quat_to_matrix(q[None])[0] @ Rotation.from_rotvec(dtheta).as_matrix()
    np.testing.assert_allclose(got, want, atol=1e-12)
    np.testing.assert_array_equal(ts.perturb_quat(q, np.zeros(3)), q)
