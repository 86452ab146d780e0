"""The plant interface shared by the MuJoCo twin and the analytic plant.

Everything crossing this boundary is a plain frozen value in the paper's coordinates and
SI units (angles in radians):

* position (x, y) of the rear contact point C2 in the inertial frame [m],
* yaw psi [rad], yaw rate [rad/s],
* roll measured from the balanced two-wheel pose [rad]: 0 = CoM above the contact line
  C1C2, -phi_G = four wheels on the ground, > 0 leans toward the training wheel /
  full rollover,
* speed v along the heading [m/s] and planar velocity (x_dot, y_dot) [m/s],
* steer angle of the (virtual, bicycle) front wheel [rad], positive = left.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol

from control.types import Command, Obstacle, Ramp, RollBand, TruckState

# the value types live in control.types (DESIGN 3); re-exported for the plants' users
__all__ = [
    "Command",
    "Obstacle",
    "Plant",
    "PlantConfigError",
    "PlantDivergedError",
    "PlantEvent",
    "PlantFlags",
    "Ramp",
    "RollBand",
    "StartMode",
    "StartPose",
    "TruckState",
    "TrueAccelerations",
]

StartMode = Literal["two-wheel", "four-wheel"]






@dataclass(frozen=True)
class StartPose:
    """Initial condition. ``roll`` counts only in two-wheel mode (four-wheel rests at -phi_G)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    speed: float = 0.0
    mode: StartMode = "two-wheel"
    roll: float = 0.0
    roll_rate: float = 0.0
    steer: float = 0.0






@dataclass(frozen=True)
class PlantFlags:
    """Contact situation after the last ``advance`` (events are derived from changes)."""

    two_wheel: bool  # stunt-side wheels only (the other side lifted)
    training_wheel: bool  # the outrigger touches the ground
    rolled_over: bool  # beyond the training wheel / on the roof: the run is lost
    collided: bool  # touched or entered an obstacle
    on_ramp: bool = False


@dataclass(frozen=True)
class PlantEvent:
    """Something that happened at time ``t``: ``kind`` is one of lift-off, touch-down,
    training-wheel-on, training-wheel-off, rollover, collision, ramp-on, ramp-off."""

    t: float
    kind: str
    detail: str = ""


class PlantConfigError(ValueError):
    """Bad plant input (missing or broken model file, start inside an obstacle, ...).
    The message is one line naming what is wrong; the CLI turns it into exit code 2."""


class PlantDivergedError(RuntimeError):
    """The simulation produced NaN/inf or a MuJoCo warning. Carries the last states so the
    runner can still write what happened."""

    def __init__(self, message: str, last_states: list[TruckState] | None = None) -> None:
        super().__init__(message)
        self.last_states: list[TruckState] = list(last_states or [])


class Plant(Protocol):
    """What a plant offers the scenario runner.

    Usage: ``state = plant.reset(start)``; then per control period
    ``plant.apply(cmd); state = plant.advance(dt)``; ``plant.flags()`` and
    ``plant.drain_events()`` report contacts.
    """

    name: str

    def reset(self, start: StartPose, seed: int = 0) -> TruckState: ...

    def apply(self, command: Command) -> None: ...

    def advance(self, dt: float) -> TruckState: ...

    def observe(self) -> TruckState: ...

    def flags(self) -> PlantFlags: ...

    def drain_events(self) -> list[PlantEvent]: ...

    def roll_limits(self) -> RollBand:
        """[rad] The roll the plant physically allows, in the roll the controller observes:
        from four wheels down to the training wheel's stop (or the rollover angle without
        one). The controller plans and filters within the scenario's band intersected with it."""
        ...

    def steering_time_constant(self) -> float:
        """[s] The steering's first-order lag to its set point (0: the steer is the command);
        the controller's servo model takes it (``steering.servo_time_constant``)."""
        ...

    def true_state(self) -> TruckState:
        """Noise-free, delay-free state (for residual learning and metrics, never control)."""
        ...

    def true_accelerations(self) -> TrueAccelerations:
        """Accelerations over the last ``advance`` from the true state (for residual targets)."""
        ...


@dataclass(frozen=True)
class TrueAccelerations:
    """Ground-truth accelerations for residual learning: x_dd, y_dd [m/s^2] of C2 and
    roll_dd [rad/s^2], measured from the plant's true state (not the noisy sensors)."""

    x_dd: float
    y_dd: float
    roll_dd: float
    extra: dict[str, float] = field(default_factory=dict)
