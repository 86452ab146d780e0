"""learning.sensors: accelerations from raw sensor logs, on motions whose answer is known."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from learning.sensors import (
    SavGol,
    SensorFilterConfig,
    SensorLog,
    point_acceleration,
    quat_to_matrix,
    savgol,
    sensor_accelerations,
)

DT = 0.002
G = np.array([0.0, 0.0, -9.81])
R_C2_IMU = np.array([0.24, 0.25, 0.29])  # IMU from C2 in the body frame [m], as on the truck


def _quat_zx(yaw: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """(M, 4) quaternions of Rz(yaw) Rx(tilt)."""
    qz = np.column_stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)])
    qx = np.column_stack([np.cos(tilt / 2), np.sin(tilt / 2), 0 * tilt, 0 * tilt])
    out = np.empty_like(qz)
    for i in range(len(yaw)):
        mujoco.mju_mulQuat(out[i], qz[i], qx[i])
    return out


def _circle(t: np.ndarray) -> dict[str, np.ndarray]:
    """C2 on a circle of radius 4 m at 3 m/s, heading along the path, while the body rocks in
    roll at 1 Hz: positions, attitude and the exact gyro and accelerometer readings."""
    rc, v, amp, big = 4.0, 3.0, 0.1, 2 * math.pi
    w = v / rc
    tilt = 0.7 + amp * np.sin(big * t)
    tilt_dot = amp * big * np.cos(big * t)
    yaw = w * t
    rot = quat_to_matrix(_quat_zx(yaw, tilt))

    def imu_pos(tt: np.ndarray) -> np.ndarray:
        rr = quat_to_matrix(_quat_zx(w * tt, 0.7 + amp * np.sin(big * tt)))
        c2 = np.column_stack([rc * np.sin(w * tt), rc * (1 - np.cos(w * tt)), 0 * tt])
        return c2 + rr @ R_C2_IMU

    h = 1e-4  # central second difference: O(h^2) truncation, ~1e-7 m/s^2 round-off
    a_imu = (imu_pos(t + h) - 2 * imu_pos(t) + imu_pos(t - h)) / h**2
    omega_w = np.column_stack([tilt_dot * np.cos(yaw), tilt_dot * np.sin(yaw), w + 0 * t])
    return {
        "quat": _quat_zx(yaw, tilt),
        "gyro": np.einsum("nji,nj->ni", rot, omega_w),  # R^T omega
        "accel": np.einsum("nji,nj->ni", rot, a_imu - G),  # R^T (a - g)
        "speed": np.full_like(t, v),
        "x_dd": -rc * w**2 * np.sin(w * t),
        "y_dd": rc * w**2 * np.cos(w * t),
        "roll_rate": tilt_dot,
        "roll_dd": -amp * big**2 * np.sin(big * t),
    }


def _log(m: dict[str, np.ndarray], t: np.ndarray) -> SensorLog:
    return SensorLog(t=t, quat=m["quat"], gyro=m["gyro"], accel=m["accel"],
                     wheel_speed=m["speed"], imu_to_c2=-R_C2_IMU, gravity=G)  # fmt: skip


@pytest.mark.parametrize("planar", ["accelerometer", "kinematic"])
def test_known_motion_gives_its_accelerations(planar: str) -> None:
    """Frames, signs, gravity and the lever arm: on a rigid motion with exact readings the
    C2 acceleration, the roll rate and its derivative come out as the motion's own. The
    60 ms cubic filter attenuates a 1 Hz sinusoid by ~(2 pi f T)^4 / 200 ~ 1e-5 (T = 30 ms,
    the half window): the tolerances are about twice that times the 1 Hz amplitude, 0.63
    rad/s of roll rate, 3.9 rad/s^2 of roll acceleration and ~1.8 m/s^2 of it at C2
    through the 0.45 m lever arm."""
    t = np.arange(0.0, 2.0, DT)
    m = _circle(t)
    acc = sensor_accelerations(_log(m, t), SensorFilterConfig(planar=planar))  # type: ignore[arg-type]
    inner = slice(50, -50)  # away from the log's ends (the filter's half window is 15 samples)
    for name, tol in (("x_dd", 5e-5), ("y_dd", 5e-5), ("roll_rate", 1e-5), ("roll_dd", 1e-4)):
        np.testing.assert_allclose(
            getattr(acc, name)[inner], m[name][inner], atol=tol, err_msg=name
        )
    # constant speed: d v / dt = 0 (from the encoder exactly, from the accelerometer's part
    # along the heading to the filter's error on the lever-arm term)
    np.testing.assert_allclose(
        acc.speed_rate[inner], 0.0, atol=1e-9 if planar == "kinematic" else 5e-5
    )
    np.testing.assert_allclose(acc.yaw_rate[inner], 0.75, atol=1e-6)


def test_savgol_is_exact_on_polynomials_of_its_degree_and_zero_phase() -> None:
    t = np.arange(0.0, 1.0, DT)
    y = 1.0 - 2.0 * t + 3.0 * t**2 - 4.0 * t**3
    cfg = SavGol(0.06, 3)
    np.testing.assert_allclose(savgol(y, DT, cfg), y, atol=1e-9)
    np.testing.assert_allclose(savgol(y, DT, cfg, deriv=1), -2 + 6 * t - 12 * t**2, atol=1e-7)
    # zero phase: a symmetric pulse stays centred where it was
    pulse = np.exp(-(((t - 0.5) / 0.02) ** 2))
    assert int(np.argmax(savgol(pulse, DT, cfg))) == int(np.argmax(pulse))


def test_point_acceleration_is_the_second_derivative_of_a_spinning_point() -> None:
    """A point at r(t) = Rz(w t + a t^2 / 2) r0 about a fixed origin: r'' = alpha x r + w x (w x r)."""
    r0, w0, alpha = np.array([0.3, -0.2, 0.5]), 1.7, 0.9

    def pos(tt: float) -> np.ndarray:
        th = w0 * tt + 0.5 * alpha * tt**2
        c, s = math.cos(th), math.sin(th)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ r0

    t, h = 0.4, 1e-4
    fd = (pos(t + h) - 2 * pos(t) + pos(t - h)) / h**2
    om = np.array([[0.0, 0.0, w0 + alpha * t]])
    got = point_acceleration(np.zeros((1, 3)), om, np.array([[0.0, 0.0, alpha]]), pos(t)[None])
    np.testing.assert_allclose(got[0], fd, atol=1e-6)


def test_quat_to_matrix_matches_mujoco() -> None:
    rng = np.random.default_rng(0)
    q = rng.standard_normal((20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    ours = quat_to_matrix(q)
    for i in range(20):
        ref = np.zeros(9)
        mujoco.mju_quat2Mat(ref, q[i])
        np.testing.assert_allclose(ours[i], ref.reshape(3, 3), atol=1e-12)


def test_bad_configs_and_logs_raise() -> None:
    with pytest.raises(ValueError, match="planar"):
        SensorFilterConfig(planar="gps")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="window_s"):
        SavGol(-1.0, 2)
    with pytest.raises(ValueError, match="too few"):
        SavGol(0.004, 3).half_width(DT)
    t = np.arange(0.0, 0.1, DT)
    m = _circle(t)
    with pytest.raises(ValueError, match="uniformly"):
        _log(m, t * np.linspace(1.0, 1.1, len(t)))
    with pytest.raises(ValueError, match="shape"):
        SensorLog(t=t, quat=m["quat"][:, :3], gyro=m["gyro"], accel=m["accel"],
                  wheel_speed=m["speed"], imu_to_c2=-R_C2_IMU, gravity=G)  # fmt: skip


def test_the_margin_is_the_widest_filter_the_targets_use() -> None:
    acc, kin = SensorFilterConfig(), SensorFilterConfig(planar="kinematic")
    assert acc.half_width(DT) == acc.imu.half_width(DT) == 15  # 60 ms at 2 ms
    assert kin.half_width(DT) == kin.encoder.half_width(DT) == 25  # the encoder's 100 ms
