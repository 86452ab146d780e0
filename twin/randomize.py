"""Domain randomisation of the truck, drawn per seed.

With ``TwinConfig.randomize`` on, ``reset(start, seed)`` draws, from
``numpy.random.default_rng(seed)``, uniformly within these documented ranges:

==================  ===================================  =======================
quantity            range                                applied to
==================  ===================================  =======================
mass                x U(1 - 0.05, 1 + 0.05)              every truck body's mass
                                                         and inertia (CoM kept)
CoM height          + U(-0.01, +0.01) m                  chassis body CoM z
tyre friction       x U(1 - 0.10, 1 + 0.10)              the four tyres' mu
servo delay         + U(0, 0.02) s                       steering command delay
sensor noise        x U(0.5, 1.5)                        noise standard deviations
==================  ===================================  =======================

on top of the config's own ``mass_scale``, ``friction`` (the tyres' absolute mu),
``servo_delay_s`` and ``sensor_noise``.  Without ``randomize`` the sample is the
identity.  The model is always restored from the nominal snapshot first, so resets never
accumulate changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from twin import names


@dataclass(frozen=True)
class RandomizationRanges:
    mass_rel: float = 0.05
    com_height_m: float = 0.01
    friction_rel: float = 0.10
    servo_delay_max_s: float = 0.02
    noise_scale_range: tuple[float, float] = (0.5, 1.5)


@dataclass(frozen=True)
class RandomSample:
    """The multipliers/offsets drawn for one reset (identity when not randomising): mass and
    friction scales, the chassis CoM's height offset [m], the servo delay added [s], the
    sensor-noise scale."""

    mass_scale: float = 1.0
    com_dz: float = 0.0
    friction_scale: float = 1.0
    servo_delay_s: float = 0.0
    noise_scale: float = 1.0

    def as_record(self) -> dict[str, float]:
        """The draw as plain floats, for a run's record (``summary.json``, an episode log)."""
        return {k: float(getattr(self, k)) for k in self.__dataclass_fields__}


def draw(
    rng: np.random.Generator, ranges: RandomizationRanges = RandomizationRanges()
) -> RandomSample:
    """One sample; always draws the five numbers in the same order (determinism)."""
    u = rng.uniform(-1.0, 1.0, size=4)
    lo, hi = ranges.noise_scale_range
    return RandomSample(
        mass_scale=1.0 + ranges.mass_rel * u[0],
        com_dz=ranges.com_height_m * u[1],
        friction_scale=1.0 + ranges.friction_rel * u[2],
        servo_delay_s=ranges.servo_delay_max_s * 0.5 * (u[3] + 1.0),
        noise_scale=float(rng.uniform(lo, hi)),
    )


@dataclass
class NominalSnapshot:
    """Copies of the model fields randomisation touches, taken once after compiling."""

    body_ids: np.ndarray
    body_mass: np.ndarray
    body_inertia: np.ndarray
    chassis_id: int
    chassis_ipos: np.ndarray
    tyre_ids: np.ndarray
    tyre_friction: np.ndarray

    @classmethod
    def take(cls, model: mujoco.MjModel) -> NominalSnapshot:
        chassis = model.body(names.CHASSIS).id
        ids = np.array(
            [b for b in range(model.nbody) if _is_in_subtree(model, b, chassis)], dtype=int
        )
        tyres = np.array([model.geom(names.tyre(w)).id for w in names.WHEELS], dtype=int)
        return cls(
            body_ids=ids,
            body_mass=model.body_mass[ids].copy(),
            body_inertia=model.body_inertia[ids].copy(),
            chassis_id=chassis,
            chassis_ipos=model.body_ipos[chassis].copy(),
            tyre_ids=tyres,
            tyre_friction=model.geom_friction[tyres].copy(),
        )


def _is_in_subtree(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return False


def apply(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    nominal: NominalSnapshot,
    sample: RandomSample,
    *,
    mass_scale: float = 1.0,
    friction: float = 1.0,
    com_dz: float = 0.0,
) -> None:
    """Restore the nominal model, then apply config scales and the sample; recompute the
    derived constants (mj_setConst) so the solver sees the new masses. ``com_dz`` [m]: the
    config's shift of the chassis CoM along the chassis z axis, added to the sample's."""
    k = mass_scale * sample.mass_scale
    model.body_mass[nominal.body_ids] = nominal.body_mass * k
    model.body_inertia[nominal.body_ids] = nominal.body_inertia * k
    model.body_ipos[nominal.chassis_id] = nominal.chassis_ipos + np.array([0.0, 0.0, sample.com_dz + com_dz])
    fr = nominal.tyre_friction.copy()
    fr[:, 0] = friction * sample.friction_scale  # absolute tyre mu (config) x sample
    model.geom_friction[nominal.tyre_ids] = fr
    mujoco.mj_setConst(model, data)
