"""The set of turns the truck can make, in one place (issue 12 item 1).

On two wheels the truck turns by leaning: balanced at roll phi (the BEM, eq 19) the steady
yaw rate u solves  K1 sin(phi) + mu(phi) + K2 v cos(phi) u = 0  (K1 = m g l_G / J_t,
K2 = m l_G / J_t, mu the learned roll residual), so the steady lateral acceleration is

    a(phi) = v u = -g tan(phi) - mu(phi) / (K2 cos(phi))            [m/s^2]

(left turns, a > 0, lean to the lifted side, phi < 0). A learnt planar residual a_n normal
to the velocity (drift: tyre slip, a slope, the paper plant's f_u) moves the path by v u +
a_n, and the yaw rate that cancels it comes out of the same roll band, so the path's lateral
acceleration in a turn at phi is a(phi) + a_n. The roll band [phi_lo, phi_hi] gives
the asymmetric band of lateral accelerations [-a_right, a_left] with
a_left = a(phi_lo) + a_n,lo, a_right = -a(phi_hi) - a_n,hi, and at speed v the curvature band

    kappa in [-a_right / v^2, a_left / v^2],

capped by the steering, kappa <= f tan(steer_max) / (l1 cos(phi + phi_G)) (eq 3), f =
``steer_hold_fraction`` (a steady turn leaves the rest of the steering to the roll law: at low
speed this, not the band, bounds the lean, ``TurnSet.lean_limits``). Braking
shrinks the turn as 1 / v^2: speed is the cheapest way to turn tighter. How fast the
lateral acceleration may change follows from the plan's roll-rate bound (the roll law
tracks the BEM within its bandwidth): d a / d t = g phi_dot / cos^2(phi) >= g phi_dot, with
phi_dot the rate a path's lean may change (``TurnConfig.path_roll_rate``).

On four wheels there is no lean: the kinematic turn a = v^2 kappa is limited to a fraction
of the lateral acceleration that lifts the inner wheels, g tan(phi_G) (beyond it the truck
would lift or slide), and by the steering at roll = -phi_G.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control.config import SafetyConfig, SteeringConfig, TurnConfig
from control.params import TruckParams
from control.types import RollBand

# A learnt or estimated correction never leaves a side of the turn set less than this share
# of its nominal turn: the planner must always be able to turn both ways, and a correction
# at the band's edge is where it was measured least.
MIN_SIDE_FRACTION = 0.1


@dataclass(frozen=True)
class TurnSet:
    """Lateral-acceleration limits [m/s^2] (both > 0), their rate limit [m/s^3], the
    steering's curvature caps [1/m], the speed range [m/s] and the speed-change limits
    [m/s^2] of one mode (two wheels, or four)."""

    a_left: float
    a_right: float
    a_rate_max: float
    kappa_cap_left: float
    kappa_cap_right: float
    v_min: float
    v_max: float
    brake_max: float
    accel_max: float
    two_wheel: bool

    def __post_init__(self) -> None:
        if not (self.a_left > 0 and self.a_right > 0):
            raise ValueError(f"turn set needs a_left, a_right > 0, got {self.a_left}, {self.a_right}")

    def kappa_limits(self, speed: float) -> tuple[float, float]:
        """(kappa_left, kappa_right) > 0 [1/m]: the tightest turn each way at ``speed``."""
        v2 = max(speed, 1e-3) ** 2
        return (min(self.a_left / v2, self.kappa_cap_left), min(self.a_right / v2, self.kappa_cap_right))

    def clip_kappa(self, speed: float, kappa: float) -> float:
        kl, kr = self.kappa_limits(speed)
        return min(max(kappa, -kr), kl)

    def lean_limits(self, speed: float, gravity: float) -> tuple[float, float]:
        """(lo, hi) [rad]: the leans whose steady turn the steering holds at ``speed`` within its
        cap, |tan(roll)| <= v^2 kappa_cap / g (nominal BEM); wider than any band at speed."""
        v2 = speed * speed
        return (-math.atan(v2 * self.kappa_cap_left / gravity), math.atan(v2 * self.kappa_cap_right / gravity))

    def turn_radius(self, speed: float, left: bool) -> float:
        """[m] The tightest turn's radius at ``speed`` to that side."""
        kl, kr = self.kappa_limits(speed)
        return 1.0 / (kl if left else kr)

    def scaled(self, fraction: float) -> TurnSet:
        """The same set with both lateral-acceleration limits times ``fraction`` (a plan
        leaves the rest to the feedback that follows it)."""
        from dataclasses import replace

        return replace(self, a_left=fraction * self.a_left, a_right=fraction * self.a_right)


def usable_roll_band(safety: SafetyConfig, physical: RollBand | None) -> RollBand:
    """The band the controller plans and filters in: the scenario's [roll_min, roll_max]
    intersected with what the plant physically allows (``physical``, e.g. four wheels down to
    the training wheel's stop), each physical end less ``stop_clearance``. A plant that
    leaves no room raises ValueError."""
    band = RollBand(safety.roll_min, safety.roll_max)
    if physical is None:
        return band
    c = safety.stop_clearance
    lo, hi = max(band.lo, physical.lo + c), min(band.hi, physical.hi - c)
    if not lo < hi:
        raise ValueError(
            f"the plant allows roll in [{math.degrees(physical.lo):.1f}, {math.degrees(physical.hi):.1f}] deg: "
            f"nothing of safety's [{math.degrees(band.lo):.1f}, {math.degrees(band.hi):.1f}] deg is left "
            f"{math.degrees(c):.1f} deg inside it"
        )
    return RollBand(lo, hi)


def lateral_accel_at_roll(p: TruckParams, roll: float, roll_residual: float = 0.0) -> float:
    """Steady lateral acceleration [m/s^2] balanced at ``roll`` [rad] (module docstring):
    a = -g tan(roll) - mu / (K2 cos(roll)), ``roll_residual`` = mu [rad/s^2]."""
    k2 = p.mass * p.l_g / p.roll_inertia
    return -p.gravity * math.tan(roll) - roll_residual / (k2 * math.cos(roll))


def steer_curvature_cap(p: TruckParams, steer_max: float, roll: float) -> float:
    """[1/m] tan(steer_max) / (l1 cos(roll + phi_G)), the tightest turn the steering makes
    (eq 3), with roll + phi_G kept in [0, 80 deg] as in ``control.roll_law``."""
    r = min(max(roll + p.phi_g, 0.0), math.radians(80.0))
    return math.tan(steer_max) / (p.wheelbase * math.cos(r))


def two_wheel_turns(
    p: TruckParams,
    band: RollBand,
    turns: TurnConfig,
    steering: SteeringConfig,
    roll_residual: tuple[float, float] = (0.0, 0.0),
    lateral_residual: tuple[float, float] = (0.0, 0.0),
) -> TurnSet:
    """The turn set on two wheels for the roll ``band``; ``roll_residual`` = the learned roll
    residual mu [rad/s^2] balanced at (band.lo, band.hi), (0, 0) without a GP;
    ``lateral_residual`` = the learned planar residual normal to the velocity a_n [m/s^2]
    (> 0 left) in those two turns. The path turns with v u + a_n (the yaw rate u turns the
    velocity, a_n pushes it sideways: drift out of a turn is a_n < 0 in a left one), so the
    limits are a_left = a(band.lo) + a_n,lo and a_right = -a(band.hi) - a_n,hi. A residual
    that would leave less than a tenth of the nominal turn on a side is not believed that far
    (the nominal BEM's tenth is kept): the planner must always be able to turn both ways.
    The residual only ever narrows the set: a plan the truck cannot follow costs more than a
    slower one, and where the GP is thin its mean at the band's edge is least sure."""
    a_lo_nom = lateral_accel_at_roll(p, band.lo)
    a_hi_nom = -lateral_accel_at_roll(p, band.hi)
    a_left_learnt = lateral_accel_at_roll(p, band.lo, roll_residual[0]) + lateral_residual[0]
    a_right_learnt = -lateral_accel_at_roll(p, band.hi, roll_residual[1]) - lateral_residual[1]
    a_left = min(max(a_left_learnt, MIN_SIDE_FRACTION * a_lo_nom), a_lo_nom)
    a_right = min(max(a_right_learnt, MIN_SIDE_FRACTION * a_hi_nom), a_hi_nom)
    return TurnSet(
        a_left=a_left,
        a_right=a_right,
        a_rate_max=p.gravity * turns.path_roll_rate,
        kappa_cap_left=turns.steer_hold_fraction * steer_curvature_cap(p, steering.steer_max, band.lo),
        kappa_cap_right=turns.steer_hold_fraction * steer_curvature_cap(p, steering.steer_max, band.hi),
        v_min=turns.min_speed_two_wheel,
        v_max=turns.max_speed,
        brake_max=turns.brake_max,
        accel_max=turns.accel_max,
        two_wheel=True,
    )


def four_wheel_turns(p: TruckParams, turns: TurnConfig, steering: SteeringConfig) -> TurnSet:
    """The turn set on four wheels (module docstring). The lateral acceleration may change
    as fast as the steering allows at the slowest planned speed, v^2 steer_rate / l1 there."""
    a = turns.four_wheel_lateral_fraction * p.gravity * math.tan(p.phi_g)
    cap = steer_curvature_cap(p, steering.steer_max, -p.phi_g)
    v_lo = 1.0
    return TurnSet(
        a_left=a,
        a_right=a,
        a_rate_max=v_lo * v_lo * steering.steer_rate_max / p.wheelbase,
        kappa_cap_left=cap,
        kappa_cap_right=cap,
        v_min=v_lo,
        v_max=turns.max_speed,
        brake_max=turns.brake_max,
        accel_max=turns.accel_max,
        two_wheel=False,
    )
