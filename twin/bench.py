"""Real-time factor of the twin with a 20 ms control loop in Python (one core).

``real_time_factor(seconds, control_dt)`` balances the truck on two wheels at 3 m/s with
the simple roll law of ``twin.roll_law`` (evaluated in Python each period, as a controller
would be) and returns simulated seconds per wall-clock second.  Construction and reset are
not timed.  Target: >= 40 (DESIGN 2b).
"""

from __future__ import annotations

import time

from twin.interface import StartPose
from twin.mujoco_twin import TruckTwin, TwinConfig
from twin.roll_law import SimpleRollLaw


def real_time_factor(
    seconds: float = 10.0,
    control_dt: float = 0.02,
    config: TwinConfig | None = None,
    clock: str = "wall",
) -> float:
    """Simulated seconds per wall second (higher is faster).  ``clock="cpu"`` divides by
    this process's CPU time instead, which is what one free core would give on a machine
    shared with other jobs."""
    timer = time.perf_counter if clock == "wall" else time.process_time
    twin = TruckTwin(config or TwinConfig())
    law = SimpleRollLaw()
    speed = 3.0
    state = twin.reset(StartPose(mode="two-wheel", speed=speed), seed=0)
    steps = max(1, round(seconds / control_dt))
    t0 = timer()
    for _ in range(steps):
        twin.apply(law.command(state, speed))
        state = twin.advance(control_dt)
        twin.flags()
        twin.drain_events()
    wall = timer() - t0
    return (twin.true_state().t) / wall


if __name__ == "__main__":
    for ts in (0.001, 0.002):
        cfg = TwinConfig(timestep=ts)
        wall = real_time_factor(10.0, config=cfg)
        cpu = real_time_factor(10.0, config=cfg, clock="cpu")
        print(f"timestep {ts * 1e3:.0f} ms: real-time factor {wall:.1f} (wall), {cpu:.1f} (cpu)")
