"""Offscreen RGB frames of the truck in its scene for ``render_mode="rgb_array"``.

MuJoCo's own renderer on a picture-only copy of the twin's scene (the sun, chequered ground
and sky of :mod:`twin.snapshot`), compiled once per environment; a frame copies the joint
positions of the truck into it and looks at the chassis from behind and to the left of its
heading (the lifted side), so a truck on its right wheels shows its tilt.

Headless machines need ``MUJOCO_GL=egl`` (or ``osmesa``) in the environment before anything
imports mujoco (:mod:`scenarios.gym_env` sets it when it can); where no OpenGL context can
be made the first frame raises :class:`RenderUnavailable` with a one-line reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from twin import names
from twin.interface import Obstacle, Ramp
from twin.scene import build_scene_spec, compile_spec
from twin.snapshot import SnapshotUnavailable, dress  # frames dressed like snapshot.png


class RenderUnavailable(SnapshotUnavailable):
    """No offscreen OpenGL context (no display and no EGL/OSMesa), or rendering failed."""


class SceneRenderer:
    """``frame(qpos)`` -> (height, width, 3) uint8 of the scene with the truck at ``qpos``.

    ``qpos`` is in the layout of the twin's scene model, which is the truck file's own (the
    scene adds only fixed world bodies): the twin's ``data.qpos``, or the qpos of a
    ``twin.poses.KinematicTruck`` placed from the analytic plant's state. Camera: ``distance``
    [m] from the chassis centre of mass, ``azimuth_offset_deg`` to the left of the heading,
    ``elevation_deg`` below the horizon."""

    def __init__(
        self,
        obstacles: Sequence[Obstacle] = (),
        ramps: Sequence[Ramp] = (),
        *,
        width: int = 480,
        height: int = 360,
        model_path: str | None = None,
        distance: float = 3.5,
        azimuth_offset_deg: float = 40.0,
        elevation_deg: float = -20.0,
    ) -> None:
        spec = build_scene_spec(model_path, obstacles, ramps)
        dress(spec)
        self.model = compile_spec(spec)
        self.model.vis.global_.offwidth = max(int(self.model.vis.global_.offwidth), width)
        self.model.vis.global_.offheight = max(int(self.model.vis.global_.offheight), height)
        self.data = mujoco.MjData(self.model)
        self._chassis = self.model.body(names.CHASSIS).id
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._camera.distance = distance
        self._camera.elevation = elevation_deg
        self._azimuth_offset = azimuth_offset_deg
        self._size = (height, width)
        self._renderer: mujoco.Renderer | None = None

    def frame(self, qpos: np.ndarray) -> np.ndarray:
        """The picture with the scene's joints at ``qpos`` (nq,)."""
        if qpos.shape != (self.model.nq,):
            raise ValueError(f"qpos has shape {qpos.shape}, the scene has nq = {self.model.nq}")
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, *self._size)
            except Exception as exc:  # no GL context: GLFW without display, EGL missing, ...
                raise RenderUnavailable(" ".join(str(exc).split()) or type(exc).__name__) from None
        d = self.data
        d.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)  # subtree_com for the camera target
        mujoco.mj_camlight(self.model, d)
        rot = d.xmat[self._chassis].reshape(3, 3)
        self._camera.lookat[:] = d.subtree_com[self._chassis]
        self._camera.azimuth = math.degrees(math.atan2(rot[1, 0], rot[0, 0])) - self._azimuth_offset
        self._renderer.update_scene(d, camera=self._camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
