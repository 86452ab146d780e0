"""Body poses and geom shapes of the truck, for visualisation (read-only, never control).

* :class:`BodyPoses` – world poses of every body of a compiled model at one instant:
  positions (nbody, 3) [m] and quaternions (nbody, 4) in MuJoCo's (w, x, y, z) order, with
  the body names (index = MuJoCo body id, 0 = world).
* :func:`body_poses` – the poses of a live ``MjData`` (the twin).
* :class:`KinematicTruck` – the poses of the truck model placed kinematically from the
  plant coordinates (x, y of C2, yaw, tilt, steer): sets the free joint and the two
  steering joints of a scratch ``MjData`` and calls ``mj_kinematics``. The analytic plant,
  which has no MuJoCo state, uses it to draw the same truck as the twin.
* :func:`geom_shapes` – the static shapes (box, cylinder, capsule, sphere, ellipsoid,
  mesh) of the truck's geoms, in their body frames, as plain values;
  :func:`truck_geometry` – the truck's body names and shapes from the model file.

Tilt is the chassis rotation about its forward axis (0 = four wheels down, positive =
left side up); the plants' roll coordinate is tilt - phi_G (twin.interface).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

from twin import names
from twin.scene import compile_spec, load_truck_spec

ShapeKind = Literal["box", "cylinder", "capsule", "sphere", "ellipsoid", "mesh"]

_KINDS: dict[int, ShapeKind] = {
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
}


@dataclass(frozen=True)
class BodyPoses:
    """World poses of all bodies at one instant.

    ``names[i]`` is body ``i`` (MuJoCo id; 0 is the world), ``pos`` (nbody, 3) [m],
    ``quat`` (nbody, 4) unit quaternions, (w, x, y, z) like MuJoCo (Rerun wants x, y, z, w).
    """

    names: tuple[str, ...]
    pos: np.ndarray
    quat: np.ndarray


@dataclass(frozen=True)
class GeomShape:
    """One geom in its body's frame, MuJoCo conventions.

    ``size``: MuJoCo ``geom_size`` [m] – box half-sizes; cylinder/capsule (radius,
    half-length along local z); sphere (radius, -, -); ellipsoid semi-axes; mesh unused.
    ``pos`` (3,) [m] and ``quat`` (4,) (w, x, y, z) place the geom in the body frame.
    ``rgba`` (4,) in [0, 1]. Meshes carry ``vertices`` (nv, 3) [m] in the geom frame and
    ``faces`` (nf, 3) vertex indices; other kinds have None.
    """

    name: str
    body: str
    kind: ShapeKind
    size: tuple[float, float, float]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    rgba: tuple[float, float, float, float]
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None


def body_names(model: mujoco.MjModel) -> tuple[str, ...]:
    """Names of all bodies, index = body id (unnamed bodies get ``body<id>``)."""
    return tuple(model.body(i).name or f"body{i}" for i in range(model.nbody))


def body_poses(
    model: mujoco.MjModel, data: mujoco.MjData, names_: tuple[str, ...] | None = None
) -> BodyPoses:
    """Copies of ``data.xpos`` and ``data.xquat`` (valid after mj_kinematics/mj_forward/
    mj_step). Pass ``names_`` (from :func:`body_names`) to skip the name lookups."""
    return BodyPoses(
        names=names_ if names_ is not None else body_names(model),
        pos=data.xpos.copy(),
        quat=data.xquat.copy(),
    )


def truck_body_ids(model: mujoco.MjModel) -> tuple[int, ...]:
    """Ids of the chassis and every body below it (the truck; not the world, ramps or
    obstacles)."""
    root = model.body(names.CHASSIS).id
    out = []
    for b in range(model.nbody):
        a = b
        while a > 0 and a != root:
            a = int(model.body_parentid[a])
        if a == root:
            out.append(b)
    return tuple(out)


def geom_shapes(
    model: mujoco.MjModel, bodies: tuple[int, ...] | None = None
) -> tuple[GeomShape, ...]:
    """Static shapes of the geoms on ``bodies`` (default: the truck's), skipping planes,
    height fields and other kinds Rerun has no primitive for."""
    wanted = set(truck_body_ids(model) if bodies is None else bodies)
    out: list[GeomShape] = []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        kind = _KINDS.get(int(model.geom_type[g]))
        if b not in wanted or kind is None:
            continue
        verts = faces = None
        if kind == "mesh":
            mid = int(model.geom_dataid[g])
            va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
            fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
            # compiled mesh vertices are in the geom frame (the compiler folds the mesh's
            # own offset into geom_pos/geom_quat)
            verts = model.mesh_vert[va : va + vn].astype(np.float64).copy()
            faces = model.mesh_face[fa : fa + fn].astype(np.int64).copy()
        out.append(
            GeomShape(
                name=model.geom(g).name or f"geom{g}",
                body=model.body(b).name or f"body{b}",
                kind=kind,
                size=tuple(float(v) for v in model.geom_size[g]),  # type: ignore[arg-type]
                pos=tuple(float(v) for v in model.geom_pos[g]),  # type: ignore[arg-type]
                quat=tuple(float(v) for v in model.geom_quat[g]),  # type: ignore[arg-type]
                rgba=tuple(float(v) for v in model.geom_rgba[g]),  # type: ignore[arg-type]
                vertices=verts,
                faces=faces,
            )
        )
    return tuple(out)


class KinematicTruck:
    """The truck model on a scratch ``MjData``, posed from plant coordinates.

    ``KinematicTruck(model_path=None)`` compiles ``models/truck.xml`` (or the given file)
    once (~tens of ms); :meth:`poses` then costs a few microseconds of MuJoCo plus the
    copies. Wheel spin is left at zero (the tyres are plain cylinders: spin is invisible).
    """

    def __init__(self, model_path: str | Path | None = None) -> None:
        self.model = compile_spec(load_truck_spec(model_path))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.names = body_names(m)
        self._qfree = int(m.joint(names.CHASSIS_FREE).qposadr[0])
        sfr, sfl = m.joint(names.STEER_FR), m.joint(names.STEER_FL)
        self._qfr, self._qfl = int(sfr.qposadr[0]), int(sfl.qposadr[0])
        self._range_fr = (float(m.jnt_range[sfr.id, 0]), float(m.jnt_range[sfr.id, 1]))
        self._ackermann = m.eq_data[m.equality(names.ACKERMANN).id, :5].copy()
        self._c2_body = m.site_pos[m.site(names.C2).id].copy()  # C2 in the chassis frame
        self.data.qpos[:] = m.qpos0

    def set_pose(self, x: float, y: float, yaw: float, tilt: float, steer: float) -> None:
        """Place C2 at (x, y, 0) [m], heading ``yaw`` [rad], tilted by ``tilt`` [rad] about
        the chassis x axis, right front wheel at ``steer`` [rad] (left by Ackermann), and
        run mj_kinematics. The chassis rotation is Rz(yaw) Rx(tilt), as in TruckTwin.reset."""
        d = self.data
        quat = np.zeros(4)
        qz = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        qx = np.array([math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0])
        mujoco.mju_mulQuat(quat, qz, qx)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        origin = np.array([x, y, 0.0]) - rot.reshape(3, 3) @ self._c2_body
        d.qpos[self._qfree : self._qfree + 3] = origin
        d.qpos[self._qfree + 3 : self._qfree + 7] = quat
        s = min(max(float(steer), self._range_fr[0]), self._range_fr[1])
        p = self._ackermann
        d.qpos[self._qfr] = s
        d.qpos[self._qfl] = p[0] + s * (p[1] + s * (p[2] + s * (p[3] + s * p[4])))
        mujoco.mj_kinematics(self.model, d)

    def poses(self, x: float, y: float, yaw: float, tilt: float, steer: float) -> BodyPoses:
        """Body poses of the truck at that pose (see :meth:`set_pose`)."""
        self.set_pose(x, y, yaw, tilt, steer)
        return body_poses(self.model, self.data, self.names)


@dataclass(frozen=True)
class TruckGeometry:
    """The truck's bodies (chassis subtree, by name, in body-id order) and geom shapes."""

    bodies: tuple[str, ...]
    shapes: tuple[GeomShape, ...]


@lru_cache(maxsize=4)
def truck_geometry(model_path: str | None = None) -> TruckGeometry:
    """Bodies and shapes of the truck file (default ``models/truck.xml``); compiled once
    per path. The twin's scene adds only world bodies (ground, ramps, obstacles), so its
    truck bodies carry the same names."""
    model = compile_spec(load_truck_spec(model_path))
    ids = truck_body_ids(model)
    all_names = body_names(model)
    return TruckGeometry(bodies=tuple(all_names[i] for i in ids), shapes=geom_shapes(model, ids))
