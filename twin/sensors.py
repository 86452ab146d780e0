"""The raw sensor readings a real truck logs: IMU, rear wheel encoder, steering pot, command.

:class:`SensorReadings` is one time stamp's readings, in the sensors' own frames and units
(no conversion to the paper's coordinates, no delay):

===========  =======  ====================================================================
field        unit     meaning
===========  =======  ====================================================================
t            s        time stamp of the readings (the physics time they were taken at)
quat         --       (4,) attitude of the IMU frame in the world, unit quaternion (w, x, y, z)
gyro         rad/s    (3,) angular velocity of the IMU frame, in the IMU frame
accel        m/s^2    (3,) specific force f = R^T (a - g) in the IMU frame, g = (0, 0, -9.81):
                      the accelerometer reads +9.81 up at rest
wheel_speed  m/s      right (stunt-side) rear wheel encoder rate times the tyre radius
steer        rad      steering potentiometer (right front knuckle)
cmd_speed    m/s      the last speed command sent (``apply``), before any servo delay
cmd_steer    rad      the last steer command sent
===========  =======  ====================================================================

Noise. ``RAW_NOISE_STD`` are per-sample standard deviations at ``sensor_noise = 1``, scaled
as the observation's noise is (``TwinConfig.sensor_noise`` times the randomised
``noise_scale``). They are the observation's own (``twin.mujoco_twin.NOISE_STD``) where a
raw channel has one: the roll-rate std for every gyro axis, the roll / yaw std for the
attitude, speed and steer as they are; the accelerometer, which the observation does not
use, gets 0.05 m/s^2 (a consumer MEMS part, ~150 ug/sqrt(Hz), over the 250 Hz band of a
500 Hz log is ~0.02 m/s^2; doubled for vibration). The attitude noise is a small rotation
in the IMU frame, q_noisy = q * exp(dtheta / 2). The draws come from their own stream keyed by
(reset seed, physics step), like the observation's but independent of it (the twin adds the
observation's noise after converting to the paper's coordinates, so it cannot be the same
draw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

# per-sample standard deviations at sensor_noise = 1 (module docstring)
GYRO_STD = 0.01  # [rad/s] per axis, as the observed roll rate
ACCEL_STD = 0.05  # [m/s^2] per axis
ATTITUDE_STD = np.array([0.002, 0.002, 0.003])  # [rad] about the IMU x, y, z axes
WHEEL_SPEED_STD = 0.01  # [m/s], as the observed speed
STEER_STD = 0.002  # [rad], as the observed steer
# the raw-noise stream is [reset key, physics step, RAW_STREAM]; the observation's is
# [reset key, physics step]: distinct seeds, so the two draws are independent
RAW_STREAM = 1

SENSOR_FIELDS: tuple[str, ...] = (
    "t", "qw", "qx", "qy", "qz", "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z",
    "wheel_speed", "steer", "cmd_speed", "cmd_steer",
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class SensorReadings:
    """One time stamp's raw readings (module docstring for fields, frames and units)."""

    t: float
    quat: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    wheel_speed: float
    steer: float
    cmd_speed: float
    cmd_steer: float

    def as_array(self) -> np.ndarray:
        """The readings as one (len(SENSOR_FIELDS),) row, in ``SENSOR_FIELDS`` order."""
        return np.concatenate(
            [[self.t], self.quat, self.gyro, self.accel,
             [self.wheel_speed, self.steer, self.cmd_speed, self.cmd_steer]]
        )  # fmt: skip


def perturb_quat(quat: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
    """q * exp(dtheta / 2): ``quat`` (w, x, y, z) turned by the rotation vector ``dtheta``
    [rad] (3,) about its own (body) axes; unit norm."""
    x, y, z = (float(v) for v in dtheta)
    a = math.sqrt(x * x + y * y + z * z)
    k = 0.5 if a < 1e-12 else math.sin(0.5 * a) / a
    dq = np.array([math.cos(0.5 * a), k * x, k * y, k * z])
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(quat, dtype=np.float64), dq)
    mujoco.mju_normalize4(out)
    return out


def noisy_readings(clean: SensorReadings, scale: float, rng: np.random.Generator) -> SensorReadings:
    """``clean`` with Gaussian noise of ``scale`` times the ``*_STD`` values (commands are
    the truck's own numbers and stay exact); ``scale <= 0`` returns ``clean``."""
    if scale <= 0:
        return clean
    e = rng.standard_normal(11)
    return SensorReadings(
        t=clean.t,
        quat=perturb_quat(clean.quat, scale * ATTITUDE_STD * e[0:3]),
        gyro=clean.gyro + scale * GYRO_STD * e[3:6],
        accel=clean.accel + scale * ACCEL_STD * e[6:9],
        wheel_speed=clean.wheel_speed + scale * WHEEL_SPEED_STD * float(e[9]),
        steer=clean.steer + scale * STEER_STD * float(e[10]),
        cmd_speed=clean.cmd_speed,
        cmd_steer=clean.cmd_steer,
    )
