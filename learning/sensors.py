"""Measured accelerations from raw sensor logs: what a real truck's data give.

The true-state targets (``scenarios.excitation``) difference the twin's exact velocities.
A real truck has an IMU (attitude, gyro, accelerometer), a rear wheel encoder and a steering
pot, sampled at a fixed rate, and its accelerations come from filtering and differentiating
those. This module does that on a :class:`SensorLog` (M uniformly spaced samples of one
continuous run): every function is pure and vectorised over the M samples.

Frames and symbols. R (M, 3, 3) is the attitude of the IMU frame in the world (from the
quaternion), omega_b the gyro (IMU frame), f the accelerometer's specific force (IMU frame),
g = (0, 0, -9.81) m/s^2 the gravity vector, r_b the lever arm from the IMU to C2 (IMU frame).
Roll and yaw are the ZYX Euler angles of R (R = Rz(yaw) Ry(pitch) Rx(tilt)); the paper's roll
is the tilt minus the balance angle phi_G, so roll_rate = d tilt / dt.

Filter. A Savitzky-Golay filter (``scipy.signal.savgol_filter``): a least-squares polynomial
of degree ``polyorder`` over a centred window of ``2 m + 1`` samples, evaluated (or
differentiated) at the window's centre. Why this one, for offline training data:

* zero phase: the window is centred, so the acceleration is paired with the state of the
  same instant (a causal filter's lag of about half its window would pair it with an older
  state, and the GP would learn that lag as a spurious roll-rate term, the reason the
  true-state targets are central differences too);
* finite support, +-m samples: a sample whose window holds a training-wheel impact, or runs
  past the end of an episode, is known exactly and is flagged or dropped (an IIR filter run
  forwards and backwards, such as a Butterworth ``filtfilt``, smears an impact over its whole
  impulse response and needs padding at the ends);
* exact on polynomials up to ``polyorder``: no bias on smooth motion (a moving average or a
  first-order fit would flatten the peaks of the roll acceleration).

The controller, which runs causally, never sees these targets: only the GP trained on them.

Outputs (:func:`sensor_accelerations`, each (M,)):

    roll_rate  = SG(tilt_rate(R, omega_b)),  roll_dd = SG'(tilt_rate(R, omega_b))  [rad/s], [rad/s^2]
    speed      = SGe(wheel_speed),  speed_rate (below)                             [m/s], [m/s^2]
    yaw        = yaw(R),  yaw_rate = SG(yaw_rate(R, omega_b))                      [rad], [rad/s]
    [x_dd, y_dd] planar acceleration of C2 in the world                            [m/s^2]

with SG / SG' the IMU's smoothing / first-derivative filter and SGe / SGe' the encoder's
(``SensorFilterConfig``). Two sources for the planar part
(``SensorFilterConfig.planar``):

``"accelerometer"`` (default) -- the rigid-body transfer of the IMU's acceleration to C2,
    a_imu = R f + g,   a_C2 = a_imu + alpha x r + omega x (omega x r),
    omega = R omega_b, alpha = R SG'(omega_b), r = R r_b, then [x_dd, y_dd] = SG(a_C2)[:2].
    (d/dt (R omega_b) = R omega_b' because R' omega_b = R (omega_b x omega_b) = 0.) This is
    the acceleration of C2 itself, slip and all; the lever-arm term needs the differentiated
    gyro (|r_b| ~ 0.45 m: a roll acceleration of 3 rad/s^2 moves the IMU ~1 m/s^2 relative to
    C2). The speed rate (the nominal model's u_v) is its part along the heading,
    speed_rate = [x_dd, y_dd] . t: the true d v / dt = a_C2 . t + yaw_rate (v_C2 . n) differs
    by the side-slip velocity times the yaw rate, which no sensor here gives and which is
    small (it is the whole tangential part of the true-state residual, ~0.01 m/s^2 rms); the
    differentiated encoder is 2-3x further off the true d v / dt (wheel slip and noise).
``"kinematic"`` -- C2 moving along the heading at the encoder speed,
    a_C2 = v' t + v yaw_rate n,   t = (cos yaw, sin yaw), n = (-sin yaw, cos yaw),
    speed_rate = v' = SGe'(wheel_speed). It needs no accelerometer but misses the tyres'
    side slip (d/dt of the lateral velocity) and counts the drive's slip as speed.

``docs/learning.md`` has the measured agreement of both with the true-state targets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np
from scipy.signal import savgol_filter

PlanarSource = Literal["accelerometer", "kinematic"]
PLANAR_SOURCES: tuple[str, ...] = get_args(PlanarSource)


@dataclass(frozen=True)
class SavGol:
    """One Savitzky-Golay filter: ``window_s`` [s] is the full window, rounded to the odd
    number of log samples 2 m + 1 with m = round(window_s / (2 dt)); ``polyorder`` the
    polynomial degree (< 2 m + 1)."""

    window_s: float
    polyorder: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.window_s) and self.window_s > 0):
            raise ValueError(f"SavGol.window_s must be finite and > 0, got {self.window_s!r}")
        if self.polyorder < 1:
            raise ValueError(f"SavGol.polyorder must be >= 1, got {self.polyorder}")

    def half_width(self, dt: float) -> int:
        """m: the window is the 2 m + 1 samples centred on the output sample."""
        m = max(1, round(0.5 * self.window_s / dt))
        if 2 * m + 1 <= self.polyorder:
            raise ValueError(
                f"a {self.window_s} s window at dt = {dt} s has {2 * m + 1} samples, too few "
                f"for a degree-{self.polyorder} polynomial"
            )
        return m


@dataclass(frozen=True)
class SensorFilterConfig:
    """The filters of the sensor targets (module docstring) and the planar source.

    ``imu`` filters the gyro and accelerometer channels: 60 ms, cubic, chosen on randomised
    twins against the true-state targets with and without the twin's sensor noise
    (``python -m scenarios.sensor_study``, ``docs/learning.md``): with the twin's noise its
    roll-acceleration gap is within 1 % of the best (0.35 rad/s^2 against a 2.4 rad/s^2
    residual) and its planar gap smaller than the shorter windows'; without noise the 20 ms
    quadratic, the true targets' own window, is closest (0.10 against 0.16), and with noise it
    is the worst (0.56). ``encoder`` smooths the wheel speed of the ``"kinematic"`` source (its
    derivative is that source's u_v, which cancels in the planar residual): 100 ms,
    quadratic."""

    imu: SavGol = field(default_factory=lambda: SavGol(0.06, 3))
    encoder: SavGol = field(default_factory=lambda: SavGol(0.10, 2))
    planar: PlanarSource = "accelerometer"

    def __post_init__(self) -> None:
        if self.planar not in PLANAR_SOURCES:
            raise ValueError(
                f"SensorFilterConfig.planar must be one of {PLANAR_SOURCES}, got {self.planar!r}"
            )

    def half_width(self, dt: float) -> int:
        """m of the widest filter the targets use (the encoder's only for the kinematic
        source): a target at log sample i depends on samples i - m .. i + m."""
        if self.planar == "accelerometer":
            return self.imu.half_width(dt)
        return max(self.imu.half_width(dt), self.encoder.half_width(dt))


@dataclass(frozen=True, eq=False)
class SensorLog:
    """M raw sensor samples of one continuous run at a fixed step ``dt`` (see
    ``twin.sensors`` for what each reading is).

    ``t`` (M,) [s]; ``quat`` (M, 4) IMU attitude (w, x, y, z); ``gyro`` (M, 3) [rad/s] and
    ``accel`` (M, 3) [m/s^2] in the IMU frame; ``wheel_speed`` (M,) [m/s]; ``imu_to_c2``
    (3,) [m] in the IMU frame; ``gravity`` (3,) [m/s^2] in the world."""

    t: np.ndarray
    quat: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    wheel_speed: np.ndarray
    imu_to_c2: np.ndarray
    gravity: np.ndarray

    def __post_init__(self) -> None:
        m = self.t.shape[0]
        shapes = {"t": (m,), "quat": (m, 4), "gyro": (m, 3), "accel": (m, 3),
                  "wheel_speed": (m,), "imu_to_c2": (3,), "gravity": (3,)}  # fmt: skip
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(
                    f"SensorLog.{name} has shape {np.shape(getattr(self, name))}, expected {shape}"
                )
        if m < 2:
            raise ValueError("SensorLog needs at least two samples")
        steps = np.diff(self.t)
        if not np.allclose(steps, steps[0], rtol=0, atol=1e-9) or steps[0] <= 0:
            raise ValueError("SensorLog.t must be uniformly spaced and increasing")

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def dt(self) -> float:
        """[s] the sample step."""
        return float(self.t[1] - self.t[0])


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (M, 3, 3) of unit quaternions (M, 4) (w, x, y, z): R v turns a
    vector from the rotated frame into the reference one."""
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def euler_zyx(rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(yaw, pitch, tilt) [rad], each (M,), of R = Rz(yaw) Ry(pitch) Rx(tilt), ``rot`` (M, 3, 3):
    yaw = atan2(R10, R00), pitch = asin(-R20), tilt = atan2(R21, R22)."""
    yaw = np.arctan2(rot[:, 1, 0], rot[:, 0, 0])
    pitch = np.arcsin(np.clip(-rot[:, 2, 0], -1.0, 1.0))
    tilt = np.arctan2(rot[:, 2, 1], rot[:, 2, 2])
    return yaw, pitch, tilt


def euler_rates(
    tilt: np.ndarray, pitch: np.ndarray, omega_body: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(tilt_rate, yaw_rate) [rad/s], each (M,), of the ZYX angles from the body-frame
    angular velocity (M, 3): with q = w_y sin(tilt) + w_z cos(tilt),
    tilt_rate = w_x + q tan(pitch), yaw_rate = q / cos(pitch) (|cos pitch| floored at 1e-6,
    the gimbal lock a truck on the ground never reaches)."""
    s, c = np.sin(tilt), np.cos(tilt)
    cp = np.cos(pitch)
    cp = np.where(np.abs(cp) > 1e-6, cp, 1e-6)
    q = omega_body[:, 1] * s + omega_body[:, 2] * c
    return omega_body[:, 0] + q * np.tan(pitch), q / cp


def savgol(y: np.ndarray, dt: float, cfg: SavGol, deriv: int = 0) -> np.ndarray:
    """Savitzky-Golay smoothing (``deriv = 0``) or d/dt (``deriv = 1``, units of y per s)
    of ``y`` (M, ...) sampled every ``dt`` [s], along axis 0, window 2 m + 1 samples
    (``cfg.half_width(dt)``), degree ``cfg.polyorder``. The first and last m outputs come from the polynomial fitted to the
    first / last window (``mode="interp"``); callers keep only samples at least m from an end."""
    m = cfg.half_width(dt)
    y = np.asarray(y, dtype=np.float64)
    if y.shape[0] < 2 * m + 1:
        raise ValueError(f"{y.shape[0]} samples are fewer than the filter's window of {2 * m + 1}")
    return savgol_filter(y, 2 * m + 1, cfg.polyorder, deriv=deriv, delta=dt, axis=0, mode="interp")


def imu_acceleration(rot: np.ndarray, accel: np.ndarray, gravity: np.ndarray) -> np.ndarray:
    """World acceleration of the IMU (M, 3) [m/s^2]: a = R f + g, from the specific force
    ``accel`` f (M, 3) in the IMU frame (which reads -R^T g at rest) and gravity g (3,)."""
    return np.einsum("nij,nj->ni", rot, accel) + np.asarray(gravity, dtype=np.float64)


def point_acceleration(
    a_ref: np.ndarray, omega: np.ndarray, alpha: np.ndarray, r: np.ndarray
) -> np.ndarray:
    """Acceleration (M, 3) of a point of a rigid body at r (M, 3) from a reference point
    accelerating at ``a_ref`` (M, 3), with the body's angular velocity ``omega`` and
    acceleration ``alpha`` (M, 3), all in one frame: a = a_ref + alpha x r + omega x (omega x r)."""
    return a_ref + np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))


@dataclass(frozen=True, eq=False)
class SensorAccelerations:
    """Filtered signals of a :class:`SensorLog` (module docstring), each (M,), SI units."""

    roll_rate: np.ndarray
    roll_dd: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    speed: np.ndarray
    speed_rate: np.ndarray
    x_dd: np.ndarray
    y_dd: np.ndarray


def sensor_accelerations(log: SensorLog, cfg: SensorFilterConfig) -> SensorAccelerations:
    """The measured accelerations of ``log`` (module docstring for the maths). Valid at
    samples at least ``cfg.half_width(log.dt)`` from either end of the log."""
    dt = log.dt
    imu, enc = cfg.imu, cfg.encoder
    rot = quat_to_matrix(log.quat)
    yaw, pitch, tilt = euler_zyx(rot)
    roll_rate, yaw_rate = euler_rates(tilt, pitch, log.gyro)
    speed = savgol(log.wheel_speed, dt, enc)
    speed_rate = savgol(log.wheel_speed, dt, enc, deriv=1)
    yaw_rate_f = savgol(yaw_rate, dt, imu)
    if cfg.planar == "accelerometer":
        r = np.einsum("nij,j->ni", rot, np.asarray(log.imu_to_c2, dtype=np.float64))
        omega = np.einsum("nij,nj->ni", rot, log.gyro)
        alpha = np.einsum("nij,nj->ni", rot, savgol(log.gyro, dt, imu, deriv=1))
        a_c2 = point_acceleration(imu_acceleration(rot, log.accel, log.gravity), omega, alpha, r)
        planar = savgol(a_c2[:, :2], dt, imu)
        speed_rate = np.cos(yaw) * planar[:, 0] + np.sin(yaw) * planar[:, 1]
    else:
        c, s = np.cos(yaw), np.sin(yaw)
        planar = np.column_stack(
            [c * speed_rate - s * speed * yaw_rate_f, s * speed_rate + c * speed * yaw_rate_f]
        )
    return SensorAccelerations(
        roll_rate=savgol(roll_rate, dt, imu),
        roll_dd=savgol(roll_rate, dt, imu, deriv=1),
        yaw=yaw,
        yaw_rate=yaw_rate_f,
        speed=speed,
        speed_rate=speed_rate,
        x_dd=planar[:, 0],
        y_dd=planar[:, 1],
    )
