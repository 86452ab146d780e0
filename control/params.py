"""Physical parameters of the truck (paper Table I) as a frozen dataclass.

Symbols follow the paper (Sec. II): m mass [kg], J_t roll inertia about the contact
line C1C2 [kg m^2], l1 wheelbase [m], x_G, y_G, z_G the CoM in the local frame H at the
rear contact point C2 [m] (x along C1C2, y lateral from the contact line to the CoM
projection in four-wheel pose, z up), g gravity [m/s^2].

Derived: l_G = sqrt(y_G^2 + z_G^2) [m], the pendulum length; phi_G = pi/2 - atan(z_G/y_G)
[rad], the rotation from the four-wheel pose to the balanced pose (40.8 deg for Table I;
the table rounds it to 40).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class TruckParams:
    """Parameters of the nominal (paper) model. All SI units."""

    mass: float = 11.4
    roll_inertia: float = 1.35
    wheelbase: float = 0.48
    x_g: float = 0.24
    y_g: float = 0.25
    z_g: float = 0.29
    gravity: float = 9.81

    def __post_init__(self) -> None:
        for name in ("mass", "roll_inertia", "wheelbase", "y_g", "z_g", "gravity"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"TruckParams.{name} must be finite and > 0, got {value!r}")

    @property
    def l_g(self) -> float:
        """Pendulum length l_G = sqrt(y_G^2 + z_G^2) [m]."""
        return math.hypot(self.y_g, self.z_g)

    @property
    def phi_g(self) -> float:
        """Balance offset phi_G = pi/2 - atan(z_G / y_G) [rad] (roll of the four-wheel pose is -phi_G)."""
        return math.pi / 2 - math.atan(self.z_g / self.y_g)

    def with_(self, **changes: float) -> TruckParams:
        """Copy with some fields changed (e.g. ``p.with_(roll_inertia=1.0)``)."""
        return replace(self, **changes)

    @classmethod
    def paper_table1(cls) -> TruckParams:
        """Table I as published: m = 11.4 kg, J_t = 1.35 kg m^2, l1 = 0.48 m, y_G = 0.25 m, z_G = 0.29 m."""
        return cls()

    @classmethod
    def paper_nominal(cls) -> TruckParams:
        """The paper's simulation nominal model: Table I with J_t = 1 kg m^2 (Sec. IV-A)."""
        return cls(roll_inertia=1.0)
