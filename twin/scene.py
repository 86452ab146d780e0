"""Scene building with ``mujoco.MjSpec``: the truck file plus ground, ramps and obstacles.

World geoms use contype 1 / conaffinity 2 and the truck's geoms contype 2 / conaffinity 1,
so the truck collides with the world but never with itself.  The ground's friction is low
(0.1) on purpose: MuJoCo uses the larger friction of a contact pair, so the tyre's own
friction (randomised per seed) is what the truck drives on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import mujoco

from twin import names
from twin.interface import Obstacle, PlantConfigError, Ramp

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent.parent / "models" / "truck.xml"

GROUND_FRICTION = 0.1
WORLD_CONTYPE = 1
WORLD_CONAFFINITY = 2
OBSTACLE_HEIGHT = 1.0  # [m]


def load_truck_spec(model_path: str | Path | None = None) -> mujoco.MjSpec:
    """Parse the truck MJCF; a missing or broken file raises PlantConfigError (one line)."""
    path = Path(model_path) if model_path is not None else DEFAULT_MODEL_PATH
    if not path.is_file():
        raise PlantConfigError(f"truck model file not found: {path}")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # mujoco raises ValueError with a multi-line message
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PlantConfigError(f"cannot parse truck model {path}: {first}") from None
    _check_names(spec, path)
    return spec


def _check_names(spec: mujoco.MjSpec, path: Path) -> None:
    """The twin needs these elements; a model without them is not a truck model."""
    required = {
        "body": [names.CHASSIS, *(names.wheel_body(w) for w in names.WHEELS)],
        "joint": [
            names.CHASSIS_FREE,
            names.STEER_FR,
            *(names.wheel_joint(w) for w in names.WHEELS),
        ],
        "geom": [names.TRAINING_WHEEL, names.CHASSIS_SHELL, *(names.tyre(w) for w in names.WHEELS)],
        "site": [names.IMU, names.C2, names.C1],
        "actuator": [names.STEER_SERVO, names.DRIVE_RL, names.DRIVE_RR],
        "sensor": [names.IMU_QUAT, names.IMU_GYRO, *(names.encoder(w) for w in names.WHEELS)],
    }
    for kind, wanted in required.items():
        finder = getattr(spec, kind)
        for name in wanted:
            if finder(name) is None:
                raise PlantConfigError(f"truck model {path} has no {kind} named {name!r}")


def _world_geom(body: mujoco.MjsBody, **kwargs) -> mujoco.MjsGeom:
    geom = body.add_geom(**kwargs)
    geom.contype = WORLD_CONTYPE
    geom.conaffinity = WORLD_CONAFFINITY
    geom.condim = 3
    geom.friction = [GROUND_FRICTION, 0.0, 0.0]
    return geom


def build_scene_spec(
    model_path: str | Path | None = None,
    obstacles: Sequence[Obstacle] = (),
    ramps: Sequence[Ramp] = (),
    timestep: float | None = None,
) -> mujoco.MjSpec:
    """Truck + ground plane + wedge ramps + cylindrical obstacles, with contact sensors
    ``touch_obstacles`` (truck subtree vs the obstacles body) and ``touch_ramps``."""
    spec = load_truck_spec(model_path)
    if timestep is not None:
        spec.option.timestep = float(timestep)
    world = spec.worldbody
    _world_geom(
        world, name=names.GROUND, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 0.05]
    ).rgba = [0.55, 0.6, 0.55, 1.0]
    if obstacles:
        body = world.add_body(name=names.OBSTACLES_BODY)
        for i, ob in enumerate(obstacles):
            if not (math.isfinite(ob.radius) and ob.radius > 0):
                raise PlantConfigError(f"obstacle {i} radius must be > 0, got {ob.radius!r}")
            g = _world_geom(
                body,
                name=names.obstacle(i),
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[ob.radius, OBSTACLE_HEIGHT / 2, 0.0],
                pos=[ob.x, ob.y, OBSTACLE_HEIGHT / 2],
            )
            g.rgba = [0.7, 0.3, 0.3, 1.0]
        spec.add_sensor(
            name=names.TOUCH_OBSTACLES,
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_XBODY,
            objname=names.CHASSIS,
            reftype=mujoco.mjtObj.mjOBJ_BODY,
            refname=names.OBSTACLES_BODY,
            intprm=[1, 0, 1],
        )
    if ramps:
        body = world.add_body(name=names.RAMPS_BODY)
        for i, rp in enumerate(ramps):
            for key in ("length", "width", "height"):
                v = getattr(rp, key)
                if not (math.isfinite(v) and v > 0):
                    raise PlantConfigError(f"ramp {i} {key} must be > 0, got {v!r}")
            hw = rp.width / 2
            verts = [0, -hw, 0, 0, hw, 0, rp.length, -hw, 0, rp.length, hw, 0,
                     rp.length, -hw, rp.height, rp.length, hw, rp.height]  # fmt: skip
            spec.add_mesh(name=names.ramp_mesh(i), uservert=verts)
            c, s = math.cos(rp.yaw), math.sin(rp.yaw)
            px = rp.x - s * rp.lateral_offset
            py = rp.y + c * rp.lateral_offset
            g = _world_geom(
                body,
                name=names.ramp(i),
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=names.ramp_mesh(i),
                pos=[px, py, 0.0],
                quat=[math.cos(rp.yaw / 2), 0.0, 0.0, math.sin(rp.yaw / 2)],
            )
            g.rgba = [0.4, 0.4, 0.7, 1.0]
        spec.add_sensor(
            name=names.TOUCH_RAMPS,
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_XBODY,
            objname=names.CHASSIS,
            reftype=mujoco.mjtObj.mjOBJ_BODY,
            refname=names.RAMPS_BODY,
            intprm=[1, 0, 1],
        )
    return spec


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile; a compiler error becomes PlantConfigError with its first line."""
    try:
        return spec.compile()
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PlantConfigError(f"cannot compile truck scene: {first}") from None
