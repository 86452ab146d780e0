"""Offscreen picture of the truck in its scene (MuJoCo's own renderer), best effort.

Headless machines need ``MUJOCO_GL=egl`` in the environment before anything imports
mujoco (the CLI sets it when there is no display); where no OpenGL context can be made,
:func:`render_truck` raises :class:`SnapshotUnavailable` with a one-line reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from twin import names
from twin.interface import Obstacle, Ramp
from twin.scene import build_scene_spec, compile_spec


class SnapshotUnavailable(RuntimeError):
    """No offscreen OpenGL context (no display and no EGL/OSMesa), or rendering failed."""


def render_truck(
    chassis_pos: Sequence[float],
    chassis_quat: Sequence[float],
    steer: float,
    obstacles: Sequence[Obstacle] = (),
    ramps: Sequence[Ramp] = (),
    *,
    width: int = 800,
    height: int = 600,
    distance: float = 3.0,
    azimuth_offset_deg: float = 40.0,
    elevation_deg: float = -20.0,
) -> np.ndarray:
    """RGB image (height, width, 3) uint8 of the truck with the chassis at world position
    ``chassis_pos`` [m] and orientation ``chassis_quat`` (w, x, y, z), right front wheel at
    ``steer`` [rad] (left by Ackermann), among the scene's obstacles and ramps.

    The camera looks at the chassis from behind and to the left of its heading (the lifted
    side), ``distance`` [m] away, ``elevation_deg`` below the horizon, so a truck on its
    right wheels shows its tilt."""
    spec = build_scene_spec(obstacles=obstacles, ramps=ramps)
    dress(spec)
    model = compile_spec(spec)
    model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
    model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
    data = mujoco.MjData(model)
    free = int(model.joint(names.CHASSIS_FREE).qposadr[0])
    data.qpos[free : free + 3] = chassis_pos
    data.qpos[free + 3 : free + 7] = chassis_quat
    p = model.eq_data[model.equality(names.ACKERMANN).id, :5]
    data.qpos[int(model.joint(names.STEER_FR).qposadr[0])] = steer
    data.qpos[int(model.joint(names.STEER_FL).qposadr[0])] = p[0] + steer * (
        p[1] + steer * (p[2] + steer * (p[3] + steer * p[4]))
    )
    mujoco.mj_forward(model, data)
    rot = data.xmat[model.body(names.CHASSIS).id].reshape(3, 3)
    yaw = math.degrees(math.atan2(rot[1, 0], rot[0, 0]))
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = data.subtree_com[model.body(names.CHASSIS).id]
    cam.distance = distance
    cam.azimuth = yaw - azimuth_offset_deg  # look along the heading, from the left rear
    cam.elevation = elevation_deg
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # no GL context: GLFW without display, EGL missing, ...
        raise SnapshotUnavailable(" ".join(str(exc).split()) or type(exc).__name__) from None
    try:
        renderer.update_scene(data, camera=cam)
        return renderer.render().copy()
    finally:
        renderer.close()


def dress(spec: mujoco.MjSpec) -> None:
    """Picture-only additions: a sun, a chequered ground (1 m squares) and a sky, so the
    tilt and the motion read at a glance (the twin's physics scene has neither)."""
    sun = spec.worldbody.add_light()
    sun.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
    sun.pos = [0.0, 0.0, 10.0]
    sun.dir = [0.3, 0.5, -1.0]
    sun.diffuse = [0.7, 0.7, 0.7]
    sun.castshadow = True
    tex = spec.add_texture(name="snapshot_grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                           rgb1=[0.62, 0.66, 0.62], rgb2=[0.5, 0.54, 0.5])  # fmt: skip
    mat = spec.add_material(name="snapshot_ground", texrepeat=[1.0, 1.0], texuniform=True)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    ground = spec.geom(names.GROUND)
    ground.material = mat.name
    ground.rgba = [1.0, 1.0, 1.0, 1.0]
    spec.add_texture(name="snapshot_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, width=256, height=256,
                     rgb1=[0.75, 0.85, 0.95], rgb2=[0.35, 0.5, 0.7])  # fmt: skip
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
