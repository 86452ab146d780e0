"""Measure the paper's truck parameters (TruckParams) from a compiled MuJoCo truck model.

Everything is measured in the four-wheel pose at ``qpos0`` (steer 0) in the chassis frame:

* ``mass``   total mass of the chassis subtree [kg],
* ``wheelbase`` l1 = |C1 - C2|, the sites on the stunt-side contact line [m],
* ``x_g``    CoM distance along C2 -> C1 [m],
* ``y_g``    horizontal distance of the CoM from the contact line C1C2 [m],
* ``z_g``    height of the CoM above the ground (the plane through C1C2) [m],
* ``roll_inertia`` J_t = q_dot^T M q_dot for a unit rigid-body rotation of the whole truck
  about the contact line (all other joints at rest), from ``mj_fullM`` [kg m^2],
* ``gravity`` |model.opt.gravity| [m/s^2].
"""

from __future__ import annotations

import mujoco
import numpy as np

from control.params import TruckParams
from twin import names


def _frames(model: mujoco.MjModel) -> tuple[mujoco.MjData, int, np.ndarray, np.ndarray]:
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    bid = model.body(names.CHASSIS).id
    return data, bid, data.xpos[bid].copy(), data.xmat[bid].reshape(3, 3).copy()


def contact_line(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """World positions of C2 and C1 at qpos0, shape (3,) each."""
    data, _, _, _ = _frames(model)
    return data.site(names.C2).xpos.copy(), data.site(names.C1).xpos.copy()


def roll_inertia_about_line(model: mujoco.MjModel, point: np.ndarray, axis: np.ndarray) -> float:
    """Inertia of the truck for a rigid rotation about the line (point, axis) [kg m^2],
    as q_dot^T M q_dot with q_dot the free-joint velocity of that rotation."""
    data, _, origin, rot = _frames(model)
    mujoco.mj_crb(model, data)
    u = axis / np.linalg.norm(axis)
    jnt = model.joint(names.CHASSIS_FREE)
    dof = int(jnt.dofadr[0])
    qvel = np.zeros(model.nv)
    qvel[dof : dof + 3] = np.cross(u, origin - point)  # free joint: world linear velocity
    qvel[dof + 3 : dof + 6] = rot.T @ u  # free joint: local angular velocity
    mass_matrix = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass_matrix)  # MuJoCo 4: (m, d, dst); data.qM is gone
    return float(qvel @ mass_matrix @ qvel)


def measure_truck_params(model: mujoco.MjModel) -> TruckParams:
    """TruckParams measured from the compiled model (see module docstring)."""
    data, bid, _, _ = _frames(model)
    c2 = data.site(names.C2).xpos.copy()
    c1 = data.site(names.C1).xpos.copy()
    com = data.subtree_com[bid].copy()
    line = c1 - c2
    l1 = float(np.linalg.norm(line))
    ex = line / l1
    up = np.array([0.0, 0.0, 1.0])
    ey = np.cross(up, ex)  # horizontal, perpendicular to the line (toward the CoM side)
    rel = com - c2
    y_g = abs(float(rel @ ey))
    z_g = float(rel @ up)
    return TruckParams(
        mass=float(model.body_subtreemass[bid]),
        roll_inertia=roll_inertia_about_line(model, c2, ex),
        wheelbase=l1,
        x_g=float(rel @ ex),
        y_g=y_g,
        z_g=z_g,
        gravity=float(np.linalg.norm(model.opt.gravity)),
    )


def training_wheel_stop_tilt(model: mujoco.MjModel) -> float:
    """[rad] Tilt from the four-wheel pose (a rotation about the contact line C1C2 onto the
    right wheels) at which the training wheel's sphere touches the ground, at ``qpos0``:
    bisection on the height of the rotated sphere's lowest point (Rodrigues' rotation)."""
    data, _, _, _ = _frames(model)
    c2 = data.site(names.C2).xpos.copy()
    c1 = data.site(names.C1).xpos.copy()
    gid = model.geom(names.TRAINING_WHEEL).id
    centre = data.geom_xpos[gid].copy() - c2
    radius = float(model.geom_size[gid, 0])
    axis = (c1 - c2) / np.linalg.norm(c1 - c2)

    def clearance(th: float) -> float:
        c, s = np.cos(th), np.sin(th)
        p = centre * c + np.cross(axis, centre) * s + axis * float(axis @ centre) * (1.0 - c)
        return float(p[2]) - radius

    lo, hi = 0.0, np.pi / 2
    if clearance(hi) > 0:
        return float(hi)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if clearance(mid) > 0 else (lo, mid)
    return float(0.5 * (lo + hi))
