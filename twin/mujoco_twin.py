"""The MuJoCo digital twin behind the Plant interface (``twin.interface.Plant``).

Coordinates (paper, DESIGN 2): the reported position is the rear stunt-side contact point
C2 (outer edge of the right rear tyre); yaw is the heading of the chassis x axis; roll is
the chassis tilt about its forward axis (positive = left side up = leaning right) minus the
nominal balance angle phi_G of the model file, so roll = 0 is balanced on the right wheels,
-phi_G is four wheels down and roll > 0 leans toward the training wheel.  The reference
phi_G is measured once from the unrandomised model file; randomising the CoM moves the
true balance point away from roll = 0, as a mis-calibrated real truck would.

Steer is the right (stunt-side) front wheel angle, the exact bicycle-equivalent steer of
the contact line C1C2 (in four-wheel pose yaw_rate = v tan(steer) / l1 at C2); the left
wheel follows through the Ackermann equality of models/truck.xml.

Sensors (observed state): IMU orientation (roll, yaw), gyro (roll rate, yaw rate through
the Euler-rate relations), right rear wheel encoder (speed = r * omega_rr), steering
potentiometer, and a motion-capture-like position/velocity of C2.  Gaussian noise is added
in code (MuJoCo's sensor ``noise`` is metadata only) with standard deviations
``NOISE_STD * sensor_noise``; ``sensor_delay_s`` returns the observation of that long ago
(rounded to control periods).  The true state is noise- and delay-free.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from control.params import TruckParams
from twin import names
from twin import randomize as rnd
from twin.interface import (
    Command,
    Obstacle,
    PlantConfigError,
    PlantDivergedError,
    PlantEvent,
    PlantFlags,
    Ramp,
    RollBand,
    StartPose,
    TruckState,
    TrueAccelerations,
)
from twin.params import measure_truck_params, training_wheel_stop_tilt
from twin.poses import BodyPoses, body_names, body_poses, truck_body_ids
from twin.scene import build_scene_spec, compile_spec
from twin.sensors import RAW_STREAM, SensorReadings, noisy_readings

# Standard deviations of the sensor noise at sensor_noise = 1 (SI, radians), in the order
# of TruckState fields after t: x, y, yaw, roll, roll_rate, speed, steer, yaw_rate, x_dot, y_dot.
NOISE_STD = np.array([0.005, 0.005, 0.003, 0.002, 0.01, 0.01, 0.002, 0.005, 0.02, 0.02])

STEER_LIMIT = math.radians(30.0)  # servo ctrlrange [rad]
ROLLOVER_ROLL = math.radians(35.0)  # past the training wheel (which stops at +5 deg)
ROLLOVER_TILT_LEFT = math.radians(-60.0)  # chassis tilt toward the left side [rad]
LIFT_TILT = math.radians(1.0)  # below this the left wheels only hop (~1 cm) [rad]
TWO_WHEEL_TILT = math.radians(10.0)  # chassis tilt that counts as up on two wheels [rad]


@dataclass(frozen=True)
class TwinConfig:
    """Configuration of the twin.  Field names match the scenario files' ``[twin]`` section.

    ``friction`` is the tyres' absolute Coulomb mu (> y_G / z_G = 0.86 for a sharp-turn
    initiation); ``mass_scale`` scales every truck body's mass and inertia;
    ``com_height_scale`` scales the truck's CoM height z_G above the wheels' contact plane
    (the chassis body's CoM moved up by (s - 1) z_G m_truck / m_chassis; the balance angle
    changes with it, atan(y_G / z_G), while the controller keeps the nominal one); ``servo_delay_s``
    delays each steering/speed command; ``sensor_noise`` scales ``NOISE_STD`` (0 = off);
    ``randomize`` draws the ranges of ``twin.randomize`` from the reset seed.
    """

    timestep: float = 0.002
    randomize: bool = False
    friction: float = 1.2
    mass_scale: float = 1.0
    com_height_scale: float = 1.0
    servo_delay_s: float = 0.0
    sensor_noise: float = 0.0
    sensor_delay_s: float = 0.0
    # [rad] error of the balance-angle calibration: the observed roll is tilt - (phi_G + this),
    # as with a mis-calibrated IMU (the paper's experiment, DESIGN 2b: the truck balances
    # off-centre and drives a circle).
    phi_g_error: float = 0.0
    model_path: str | None = None
    check_warnings: bool = True
    history: int = 50  # last true states kept for PlantDivergedError
    ranges: rnd.RandomizationRanges = field(default_factory=rnd.RandomizationRanges)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.timestep) and 1e-4 <= self.timestep <= 0.01):
            raise PlantConfigError(
                f"twin.timestep must be in [1e-4, 0.01] s, got {self.timestep!r}"
            )
        for key in ("friction", "mass_scale"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise PlantConfigError(f"twin.{key} must be finite and > 0, got {v!r}")
        if not (math.isfinite(self.com_height_scale) and 0.5 <= self.com_height_scale <= 1.5):
            raise PlantConfigError(
                f"twin.com_height_scale must be in [0.5, 1.5], got {self.com_height_scale!r}"
            )
        if not (math.isfinite(self.phi_g_error) and abs(self.phi_g_error) <= math.radians(10)):
            raise PlantConfigError(
                f"twin.phi_g_error must be within +-10 deg, got {self.phi_g_error!r} rad"
            )
        for key in ("servo_delay_s", "sensor_noise", "sensor_delay_s"):
            v = getattr(self, key)
            if not (math.isfinite(v) and v >= 0):
                raise PlantConfigError(f"twin.{key} must be finite and >= 0, got {v!r}")


@dataclass
class _Ids:
    """MJCF names resolved to ids/addresses once per compiled scene."""

    chassis: int
    qpos_free: int
    qvel_free: int
    qpos_steer_fr: int
    qpos_steer_fl: int
    qvel_steer_fr: int
    qvel_steer_fl: int
    qpos_wheel: dict[str, int]
    qvel_wheel: dict[str, int]
    site_c2: int
    site_c1: int
    act_steer: int  # ctrl address (MuJoCo 4: an actuator may take several ctrl inputs)
    act_adr_steer: int  # act address of the servo's slew state
    act_drive_rl: int  # ctrl address
    act_drive_rr: int  # ctrl address
    sens_quat: slice
    sens_gyro: slice
    sens_enc_rr: int
    sens_steer: int
    sens_touch: dict[str, int]
    sens_training: int
    sens_shell: int
    sens_obstacles: int | None
    sens_ramps: int | None
    ackermann_poly: np.ndarray

    @classmethod
    def resolve(cls, m: mujoco.MjModel) -> _Ids:
        def sens_adr(name: str) -> int:
            return int(m.sensor_adr[m.sensor(name).id])

        def sens_slice(name: str) -> slice:
            s = m.sensor(name).id
            return slice(int(m.sensor_adr[s]), int(m.sensor_adr[s] + m.sensor_dim[s]))

        def maybe(name: str) -> int | None:
            return (
                sens_adr(name)
                if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name) >= 0
                else None
            )

        free = m.joint(names.CHASSIS_FREE)
        sfr, sfl = m.joint(names.STEER_FR), m.joint(names.STEER_FL)
        act = m.actuator(names.STEER_SERVO).id
        eq = m.equality(names.ACKERMANN).id
        return cls(
            chassis=m.body(names.CHASSIS).id,
            qpos_free=int(free.qposadr[0]),
            qvel_free=int(free.dofadr[0]),
            qpos_steer_fr=int(sfr.qposadr[0]),
            qpos_steer_fl=int(sfl.qposadr[0]),
            qvel_steer_fr=int(sfr.dofadr[0]),
            qvel_steer_fl=int(sfl.dofadr[0]),
            qpos_wheel={w: int(m.joint(names.wheel_joint(w)).qposadr[0]) for w in names.WHEELS},
            qvel_wheel={w: int(m.joint(names.wheel_joint(w)).dofadr[0]) for w in names.WHEELS},
            site_c2=m.site(names.C2).id,
            site_c1=m.site(names.C1).id,
            act_steer=int(m.actuator_ctrladr[act]),
            act_adr_steer=int(m.actuator_actadr[act]),
            act_drive_rl=int(m.actuator_ctrladr[m.actuator(names.DRIVE_RL).id]),
            act_drive_rr=int(m.actuator_ctrladr[m.actuator(names.DRIVE_RR).id]),
            sens_quat=sens_slice(names.IMU_QUAT),
            sens_gyro=sens_slice(names.IMU_GYRO),
            sens_enc_rr=sens_adr(names.encoder("rr")),
            sens_steer=sens_adr(names.STEER_POS),
            sens_touch={w: sens_adr(names.touch(w)) for w in names.WHEELS},
            sens_training=sens_adr(names.TOUCH_TRAINING),
            sens_shell=sens_adr(names.TOUCH_SHELL),
            sens_obstacles=maybe(names.TOUCH_OBSTACLES),
            sens_ramps=maybe(names.TOUCH_RAMPS),
            ackermann_poly=m.eq_data[eq, :5].copy(),
        )


def _euler_zyx(rot: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, tilt) of a rotation matrix R = Rz(yaw) Ry(pitch) Rx(tilt)."""
    yaw = math.atan2(rot[1, 0], rot[0, 0])
    pitch = math.asin(max(-1.0, min(1.0, -rot[2, 0])))
    tilt = math.atan2(rot[2, 1], rot[2, 2])
    return yaw, pitch, tilt


def _euler_rates(tilt: float, pitch: float, w_body: np.ndarray) -> tuple[float, float]:
    """(tilt_rate, yaw_rate) from the body angular velocity for ZYX Euler angles."""
    s, c = math.sin(tilt), math.cos(tilt)
    cp = math.cos(pitch)
    cp = cp if abs(cp) > 1e-6 else 1e-6
    q = w_body[1] * s + w_body[2] * c
    return float(w_body[0] + q * math.tan(pitch)), float(q / cp)


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, q)
    return out.reshape(3, 3)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class TruckTwin:
    """MuJoCo truck implementing ``twin.interface.Plant`` (``name = "twin"``).

    ``TruckTwin(config, obstacles, ramps, params)``; ``params`` only overrides the balance
    reference phi_G used for the roll coordinate (default: measured from the model file).
    """

    name = "twin"

    def __init__(
        self,
        config: TwinConfig | None = None,
        obstacles: Sequence[Obstacle] = (),
        ramps: Sequence[Ramp] = (),
        params: TruckParams | None = None,
    ) -> None:
        self.config = config or TwinConfig()
        self.obstacles = tuple(obstacles)
        self.ramps = tuple(ramps)
        self.spec = build_scene_spec(
            self.config.model_path, self.obstacles, self.ramps, timestep=self.config.timestep
        )
        self.model = compile_spec(self.spec)
        self.data = mujoco.MjData(self.model)
        self.ids = _Ids.resolve(self.model)
        self.nominal = rnd.NominalSnapshot.take(self.model)
        measured = measure_truck_params(self.model)
        self.params = params or measured
        # [m] the chassis CoM shift that moves the whole truck's CoM by z_G (com_height_scale)
        truck_mass = float(self.nominal.body_mass.sum())
        chassis_mass = float(self.model.body_mass[self.nominal.chassis_id])
        self._com_dz_unit = measured.z_g * truck_mass / chassis_mass
        self.phi_g = self.params.phi_g
        self._stop_tilt = training_wheel_stop_tilt(self.model)
        self.wheel_radius = float(self.model.geom_size[self.model.geom(names.tyre("rr")).id, 0])
        rear_l = self.model.body(names.wheel_body("rl")).pos
        rear_r = self.model.body(names.wheel_body("rr")).pos
        self.rear_track = float(abs(rear_l[1] - rear_r[1]))
        c2 = self.model.site_pos[self.ids.site_c2]
        c1 = self.model.site_pos[self.ids.site_c1]
        self.wheelbase = float(np.linalg.norm(c1 - c2))
        self._c2_body = c2.copy()
        self._sample = rnd.RandomSample()
        self._noise_key = 0
        self._pending: deque[tuple[float, Command]] = deque()
        self._command = Command(0.0, 0.0)
        self._history: deque[TruckState] = deque(maxlen=self.config.history)
        self._obs_history: deque[TruckState] = deque(maxlen=1000)
        self._events: list[PlantEvent] = []
        self._flags = PlantFlags(False, False, False, False, False)
        self._prev_true: TruckState | None = None
        self._true: TruckState | None = None
        self._acc = TrueAccelerations(0.0, 0.0, 0.0)
        self._collided_latch = False
        self._rolled_latch = False
        self._drive_gains: dict[int, tuple[float, float]] = {}
        self._body_names: tuple[str, ...] | None = None
        self._truck_bodies = frozenset(truck_body_ids(self.model))
        self._sens_accel: slice | None = None  # resolved by sensor_readings

    # ------------------------------------------------------------------ reset
    def reset(self, start: StartPose, seed: int = 0) -> TruckState:
        """Place the truck (four-wheel, or balanced on the right wheels at ``start.roll``)
        with consistent velocities: C2 moves at ``speed`` along ``yaw``, the chassis turns
        at the kinematic yaw rate of ``steer`` and rolls at ``roll_rate``, wheels spin at
        v / r.  Raises PlantConfigError for a non-finite start or one inside an obstacle."""
        self._check_start(start)
        m, d, ids = self.model, self.data, self.ids
        seq = np.random.SeedSequence(int(seed))
        rand_seq, noise_seq = seq.spawn(2)
        rand_rng = np.random.default_rng(rand_seq)
        self._sample = (
            rnd.draw(rand_rng, self.config.ranges) if self.config.randomize else rnd.RandomSample()
        )
        self._noise_key = int(noise_seq.generate_state(1)[0])
        rnd.apply(m, d, self.nominal, self._sample, mass_scale=self.config.mass_scale,
                  friction=self.config.friction,
                  com_dz=(self.config.com_height_scale - 1.0) * self._com_dz_unit)  # fmt: skip
        mujoco.mj_resetData(m, d)

        tilt = start.roll + self.phi_g if start.mode == "two-wheel" else 0.0
        roll_rate = start.roll_rate if start.mode == "two-wheel" else 0.0
        steer = float(np.clip(start.steer, -STEER_LIMIT, STEER_LIMIT))
        rot = np.zeros(9)
        quat = np.zeros(4)
        qz = np.array([math.cos(start.yaw / 2), 0, 0, math.sin(start.yaw / 2)])
        qx = np.array([math.cos(tilt / 2), math.sin(tilt / 2), 0, 0])
        mujoco.mju_mulQuat(quat, qz, qx)
        mujoco.mju_quat2Mat(rot, quat)
        rot = rot.reshape(3, 3)
        c2_world = np.array([start.x, start.y, 0.0])
        origin = c2_world - rot @ self._c2_body
        d.qpos[ids.qpos_free : ids.qpos_free + 3] = origin
        d.qpos[ids.qpos_free + 3 : ids.qpos_free + 7] = quat
        d.qpos[ids.qpos_steer_fr] = steer
        d.qpos[ids.qpos_steer_fl] = self._ackermann(steer)

        v = float(start.speed)
        heading = np.array([math.cos(start.yaw), math.sin(start.yaw), 0.0])
        ct = math.cos(tilt)
        yaw_rate = v * math.tan(steer) / (self.wheelbase * ct) if abs(ct) > 1e-3 else 0.0
        omega = roll_rate * heading + np.array([0.0, 0.0, yaw_rate])
        d.qvel[ids.qvel_free : ids.qvel_free + 3] = v * heading + np.cross(omega, origin - c2_world)
        d.qvel[ids.qvel_free + 3 : ids.qvel_free + 6] = rot.T @ omega
        for w in names.WHEELS:
            d.qvel[ids.qvel_wheel[w]] = v / self.wheel_radius
        d.act[ids.act_adr_steer] = steer  # slew state = current effective set-point
        self._command = Command(v, steer)
        self._pending.clear()
        self._set_ctrl(self._command)
        mujoco.mj_forward(m, d)

        self._events = []
        self._history.clear()
        self._obs_history.clear()
        self._collided_latch = False
        self._rolled_latch = False
        self._true = self._compute_true_state()
        self._prev_true = self._true
        self._acc = TrueAccelerations(0.0, 0.0, 0.0)
        self._flags = self._compute_flags(collided_now=False)
        self._history.append(self._true)
        self._obs_history.append(self._noisy(self._compute_observed()))
        return self.observe()

    def _check_start(self, start: StartPose) -> None:
        for key in ("x", "y", "yaw", "speed", "roll", "roll_rate", "steer"):
            v = getattr(start, key)
            if not math.isfinite(v):
                raise PlantConfigError(f"start.{key} must be finite, got {v!r}")
        if start.mode not in ("two-wheel", "four-wheel"):
            raise PlantConfigError(
                f"start.mode must be 'two-wheel' or 'four-wheel', got {start.mode!r}"
            )
        # Footprint of the truck at the start (rectangle around the chassis, plan view).
        c, s = math.cos(start.yaw), math.sin(start.yaw)
        xs = (-0.12, self.wheelbase + 0.12)
        ys = (-0.06, 2 * 0.25 + 0.06)  # from C2 (right edge) to the left side, with outrigger
        for i, ob in enumerate(self.obstacles):
            dx, dy = ob.x - start.x, ob.y - start.y
            lx, ly = c * dx + s * dy, -s * dx + c * dy  # obstacle centre in truck frame at C2
            px, py = min(max(lx, xs[0]), xs[1]), min(max(ly, ys[0]), ys[1])
            if math.hypot(lx - px, ly - py) < ob.radius:
                raise PlantConfigError(
                    f"start ({start.x:g}, {start.y:g}) puts the truck inside obstacle {i} at "
                    f"({ob.x:g}, {ob.y:g}) with radius {ob.radius:g}"
                )

    # ------------------------------------------------------------- commands
    def _ackermann(self, steer_fr: float) -> float:
        p = self.ids.ackermann_poly
        return float(
            p[0] + steer_fr * (p[1] + steer_fr * (p[2] + steer_fr * (p[3] + steer_fr * p[4])))
        )

    def _set_ctrl(self, cmd: Command) -> None:
        d, ids = self.data, self.ids
        d.ctrl[ids.act_steer] = float(np.clip(cmd.steer, -STEER_LIMIT, STEER_LIMIT))
        self._update_drive(cmd.speed)

    def _update_drive(self, speed: float) -> None:
        """Electronic differential: the right rear wheel (C2) turns at v / r, the left rear
        at v (1 - w kappa) / r with the path curvature kappa = tan(steer) / l1 at C2 (left turn:
        kappa > 0, the left wheel is the inner one and turns slower)."""
        d, ids = self.data, self.ids
        kappa = math.tan(float(d.qpos[ids.qpos_steer_fr])) / self.wheelbase
        w_rr = speed / self.wheel_radius
        d.ctrl[ids.act_drive_rr] = w_rr
        d.ctrl[ids.act_drive_rl] = w_rr * (1.0 - self.rear_track * kappa)

    def apply(self, command: Command) -> None:
        """Set the speed-loop and steering-servo targets (after the servo delay, if any)."""
        if not (math.isfinite(command.speed) and math.isfinite(command.steer)):
            raise PlantDivergedError(f"non-finite command {command!r}", list(self._history))
        delay = self.config.servo_delay_s + self._sample.servo_delay_s
        if delay <= 0.0:
            self._pending.clear()
            self._command = command
            self._set_ctrl(command)
        else:
            self._pending.append((float(self.data.time) + delay, command))

    # -------------------------------------------------------------- stepping
    def advance(self, dt: float) -> TruckState:
        """Run round(dt / timestep) physics steps and return the observed state."""
        m, d = self.model, self.data
        n = max(1, round(dt / m.opt.timestep))
        per_step = self.ids.sens_obstacles is not None
        collided_now = False
        done = 0
        while done < n:
            chunk = n - done
            if self._pending:
                t_due = self._pending[0][0]
                k = math.ceil((t_due - float(d.time)) / m.opt.timestep - 1e-9)
                if k <= 0:
                    _, cmd = self._pending.popleft()
                    self._command = cmd
                    self._set_ctrl(cmd)
                    continue
                chunk = min(chunk, k)
            chunk = min(chunk, 5)  # refresh the differential's curvature every 5 ms
            if per_step:
                for _ in range(chunk):
                    mujoco.mj_step(m, d)
                    if d.sensordata[self.ids.sens_obstacles] > 0:
                        collided_now = True
            else:
                mujoco.mj_step(m, d, chunk)
            done += chunk
            self._update_drive(self._command.speed)
        mujoco.mj_forward(m, d)  # positions, sensors and contacts of the final state
        self._check_divergence()
        self._prev_true = self._true
        self._true = self._compute_true_state()
        self._history.append(self._true)
        span = self._true.t - self._prev_true.t
        if span > 0:
            p, q = self._prev_true, self._true
            self._acc = TrueAccelerations(
                x_dd=(q.x_dot - p.x_dot) / span,
                y_dd=(q.y_dot - p.y_dot) / span,
                roll_dd=(q.roll_rate - p.roll_rate) / span,
                extra={
                    "yaw_dd": (q.yaw_rate - p.yaw_rate) / span,
                    "speed_dd": (q.speed - p.speed) / span,
                    "steer_rate": (q.steer - p.steer) / span,
                    "dt": span,
                },
            )
        self._update_flags(collided_now)
        self._obs_history.append(self._noisy(self._compute_observed()))
        return self.observe()

    def _check_divergence(self) -> None:
        d = self.data
        # a NaN/inf anywhere makes the sum non-finite: one reduction instead of a scan each
        bad = not math.isfinite(
            float(np.sum(d.qpos)) + float(np.sum(d.qvel)) + float(np.sum(d.act))
        )
        warned = ""
        if self.config.check_warnings:
            counts = d.warning.number
            if np.any(counts > 0):
                warned = mujoco.mjtWarning(int(np.argmax(counts > 0))).name
        if bad or warned:
            why = "NaN/inf in the state" if bad else f"MuJoCo warning {warned}"
            raise PlantDivergedError(
                f"twin diverged at t = {d.time:.3f} s: {why}", list(self._history)
            )

    # --------------------------------------------------------------- states
    def _compute_true_state(self) -> TruckState:
        m, d, ids = self.model, self.data, self.ids
        rot = d.xmat[ids.chassis].reshape(3, 3)
        yaw, pitch, tilt = _euler_zyx(rot)
        w_body = d.qvel[ids.qvel_free + 3 : ids.qvel_free + 6]
        tilt_rate, yaw_rate = _euler_rates(tilt, pitch, w_body)
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, ids.site_c2, vel, 0)
        c2 = d.site_xpos[ids.site_c2]
        speed = vel[3] * math.cos(yaw) + vel[4] * math.sin(yaw)
        return TruckState(
            t=float(d.time), x=float(c2[0]), y=float(c2[1]), yaw=yaw, roll=tilt - self.phi_g,
            roll_rate=tilt_rate, speed=float(speed), steer=float(d.qpos[ids.qpos_steer_fr]),
            yaw_rate=yaw_rate, x_dot=float(vel[3]), y_dot=float(vel[4]),
        )  # fmt: skip

    def _compute_observed(self) -> TruckState:
        """The state as the sensors see it (before noise)."""
        d, ids = self.data, self.ids
        rot = _quat_to_mat(d.sensordata[ids.sens_quat])
        yaw, pitch, tilt = _euler_zyx(rot)
        tilt_rate, yaw_rate = _euler_rates(tilt, pitch, d.sensordata[ids.sens_gyro])
        t = self._true
        assert t is not None
        return TruckState(
            t=float(d.time), x=t.x, y=t.y, yaw=yaw,
            roll=tilt - self.phi_g - self.config.phi_g_error, roll_rate=tilt_rate,
            speed=float(d.sensordata[ids.sens_enc_rr]) * self.wheel_radius,
            steer=float(d.sensordata[ids.sens_steer]), yaw_rate=yaw_rate,
            x_dot=t.x_dot, y_dot=t.y_dot,
        )  # fmt: skip

    def _noisy(self, s: TruckState) -> TruckState:
        scale = self.config.sensor_noise * self._sample.noise_scale
        if scale <= 0:
            return s
        # The noise is a function of (seed, physics step), not of how many observations were
        # taken: a run stepped in half periods (scenarios.onpolicy) sees the same noise.
        step = round(s.t / self.model.opt.timestep)
        rng = np.random.default_rng([self._noise_key, step])
        a = s.as_array()
        a[1:] = a[1:] + scale * NOISE_STD * rng.standard_normal(NOISE_STD.size)
        a[3] = _wrap(a[3])
        return TruckState(*(float(v) for v in a))

    def observe(self) -> TruckState:
        """Latest observation (noisy if sensor_noise > 0), ``sensor_delay_s`` old."""
        if not self._obs_history:
            raise RuntimeError("call reset() first")
        delay = self.config.sensor_delay_s
        if delay <= 0:
            return self._obs_history[-1]
        t_want = self._obs_history[-1].t - delay + 1e-9
        for s in reversed(self._obs_history):
            if s.t <= t_want:
                return s
        return self._obs_history[0]

    def true_state(self) -> TruckState:
        if self._true is None:
            raise RuntimeError("call reset() first")
        return self._true

    def true_accelerations(self) -> TrueAccelerations:
        """Mean accelerations over the last ``advance``: (v(t1) - v(t0)) / (t1 - t0) of the
        true x_dot, y_dot of C2 and roll_rate; ``extra`` has yaw_dd, speed_dd, steer_rate."""
        return self._acc

    # ---------------------------------------------------------------- flags
    def contacts(self) -> dict[str, bool]:
        """Which truck parts touch the world now (wheels, training wheel, shell, ramps)."""
        sd, ids = self.data.sensordata, self.ids
        out = {w: bool(sd[ids.sens_touch[w]] > 0) for w in names.WHEELS}
        out["training"] = bool(sd[ids.sens_training] > 0)
        out["shell"] = bool(sd[ids.sens_shell] > 0)
        out["obstacle"] = bool(ids.sens_obstacles is not None and sd[ids.sens_obstacles] > 0)
        out["ramp"] = bool(ids.sens_ramps is not None and sd[ids.sens_ramps] > 0)
        return out

    def _compute_flags(self, collided_now: bool) -> PlantFlags:
        c = self.contacts()
        t = self._true
        assert t is not None
        tilt = t.roll + self.phi_g
        # on two wheels: the left wheels are off the ground and the truck is held up by the
        # right wheels or the training wheel (or is clearly tilted, e.g. bouncing on them)
        stunt = c["rr"] or c["fr"] or c["training"] or tilt > TWO_WHEEL_TILT
        lifted = not (c["rl"] or c["fl"]) and tilt > LIFT_TILT
        rolled = c["shell"] or t.roll > ROLLOVER_ROLL or tilt < ROLLOVER_TILT_LEFT
        self._rolled_latch = self._rolled_latch or rolled
        return PlantFlags(
            two_wheel=bool(stunt and lifted),
            training_wheel=c["training"],
            rolled_over=self._rolled_latch,
            collided=bool(collided_now or c["obstacle"]),
            on_ramp=c["ramp"],
        )

    def _update_flags(self, collided_now: bool) -> None:
        old = self._flags
        new = self._compute_flags(collided_now)
        t = float(self.data.time)
        ev = self._events
        if new.two_wheel and not old.two_wheel:
            ev.append(PlantEvent(t, "lift-off", f"roll {math.degrees(self._true.roll):.1f} deg"))
        if old.two_wheel and not new.two_wheel:
            ev.append(PlantEvent(t, "touch-down", f"roll {math.degrees(self._true.roll):.1f} deg"))
        if new.training_wheel != old.training_wheel:
            ev.append(
                PlantEvent(t, "training-wheel-on" if new.training_wheel else "training-wheel-off")
            )
        if new.rolled_over and not old.rolled_over:
            ev.append(PlantEvent(t, "rollover", f"roll {math.degrees(self._true.roll):.1f} deg"))
        if new.collided and not old.collided:
            ev.append(PlantEvent(t, "collision"))
        if new.on_ramp != old.on_ramp:
            ev.append(PlantEvent(t, "ramp-on" if new.on_ramp else "ramp-off"))
        self._flags = new

    def flags(self) -> PlantFlags:
        return self._flags

    def drain_events(self) -> list[PlantEvent]:
        out, self._events = self._events, []
        return out

    # ------------------------------------------------------------- helpers
    def set_coasting(self, coasting: bool) -> None:
        """Disengage (True) or re-engage (False) the drive: with the drive off the rear
        wheels roll free (no motor torque), for energy tests and coast-down runs."""
        m = self.model
        for name in (names.DRIVE_RL, names.DRIVE_RR):
            a = m.actuator(name).id
            if coasting:
                self._drive_gains.setdefault(
                    a, (m.actuator_gainprm[a, 0], m.actuator_biasprm[a, 2])
                )
                m.actuator_gainprm[a, 0] = 0.0
                m.actuator_biasprm[a, 2] = 0.0
            elif a in self._drive_gains:
                m.actuator_gainprm[a, 0], m.actuator_biasprm[a, 2] = self._drive_gains.pop(a)

    @property
    def random_sample(self) -> rnd.RandomSample:
        """What the last reset drew (identity without randomisation)."""
        return self._sample

    def roll_limits(self) -> RollBand:
        """[rad] The roll the twin physically allows, in the observed roll (tilt - phi_G -
        the calibration error): four wheels down at tilt 0, the training wheel's stop at the
        tilt where its sphere touches the ground (``twin.params.training_wheel_stop_tilt``,
        from the compiled model; the randomised CoM does not move it in this coordinate)."""
        offset = self.phi_g + self.config.phi_g_error
        return RollBand(-offset, self._stop_tilt - offset)

    def steering_time_constant(self) -> float:
        """[s] kv / kp of the steering servo (MuJoCo's pid actuator: biasprm = [0, -kp, -kv]),
        its lag to the set point; the randomised servo delay comes on top."""
        bias = self.model.actuator(names.STEER_SERVO).biasprm
        return float(bias[2] / bias[1])

    def footprint_radius(self) -> float:
        """[m] How far the truck's collision geoms reach beyond C2 in the ground plane, in
        the current pose: the largest horizontal distance from C2 to a corner of any truck
        geom's bounding box (``geom_aabb``, geom frame). The controller grows obstacles by it:
        its barriers keep only the point C2 outside R + R_eps."""
        m, d = self.model, self.data
        c2 = d.site_xpos[self.ids.site_c2]
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        reach = 0.0
        for g in range(m.ngeom):
            if m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0:
                continue  # visual only
            if int(m.geom_bodyid[g]) not in self._truck_bodies:
                continue
            centre, half = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            corners = (signs * half + centre) @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
            reach = max(reach, float(np.max(np.hypot(*(corners[:, :2] - c2[:2]).T))))
        return reach

    def body_poses(self) -> BodyPoses:
        """World poses of every body of the scene now (read-only, for visualisation):
        ``pos`` (nbody, 3) [m], ``quat`` (nbody, 4) (w, x, y, z), ``names`` by body id."""
        if self._body_names is None:
            self._body_names = body_names(self.model)
        return body_poses(self.model, self.data, self._body_names)

    def scene_xml(self) -> str:
        """The compiled scene as MJCF (save it beside a run)."""
        return self.spec.to_xml()

    @staticmethod
    def default_model_path() -> Path:
        from twin.scene import DEFAULT_MODEL_PATH

        return DEFAULT_MODEL_PATH

    # ------------------------------------------------------------- raw sensors
    def sensor_readings(self) -> SensorReadings:
        """The raw readings at the current physics state (after the last ``reset`` or
        ``advance``), as a real truck logs them (``twin.sensors``): IMU attitude, gyro and
        accelerometer in the IMU frame, the stunt-side rear encoder times the tyre radius,
        the steering pot, the last command sent. Noisy like the observation (its scale,
        its own stream, keyed by the physics step), never delayed: a log is time-stamped
        at acquisition, ``sensor_delay_s`` is the control path's latency."""
        if self._true is None:
            raise RuntimeError("call reset() first")
        d, ids = self.data, self.ids
        if self._sens_accel is None:
            s = self.model.sensor(names.IMU_ACCEL).id
            adr = int(self.model.sensor_adr[s])
            self._sens_accel = slice(adr, adr + 3)
        sd = d.sensordata
        sent = self._pending[-1][1] if self._pending else self._command
        clean = SensorReadings(
            t=float(d.time),
            quat=sd[ids.sens_quat].copy(),
            gyro=sd[ids.sens_gyro].copy(),
            accel=sd[self._sens_accel].copy(),
            wheel_speed=float(sd[ids.sens_enc_rr]) * self.wheel_radius,
            steer=float(sd[ids.sens_steer]),
            cmd_speed=float(sent.speed),
            cmd_steer=float(sent.steer),
        )
        scale = self.config.sensor_noise * self._sample.noise_scale
        if scale <= 0:
            return clean
        step = round(clean.t / self.model.opt.timestep)
        rng = np.random.default_rng([self._noise_key, step, RAW_STREAM])
        return noisy_readings(clean, scale, rng)

    def imu_to_c2(self) -> np.ndarray:
        """[m] (3,) The vector from the IMU to C2 in the IMU frame: the lever arm a real
        truck's mounting drawing gives (both are chassis sites; randomisation moves
        neither)."""
        m = self.model
        imu, c2 = m.site(names.IMU).id, self.ids.site_c2
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.site_quat[imu])
        return rot.reshape(3, 3).T @ (m.site_pos[c2] - m.site_pos[imu])

    def gravity(self) -> np.ndarray:
        """[m/s^2] (3,) The gravity vector in the world frame (MuJoCo's option)."""
        return np.array(self.model.opt.gravity, dtype=np.float64)
