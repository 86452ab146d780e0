"""The first plan made after time T of a run, as the planner returned it (a scratch tool, not part
of the package): its curvature [1/m] sample by sample (0.05 s apart), with the follower's
preview time, for a built-in scene run without the integral terms.

    python docs/history/scratch-session-16/plan_trace.py twin-slalom 1 25.0
"""

from __future__ import annotations

import sys
import tempfile

import numpy as np

from control import guidance
from scenarios.runner import RunOptions, run_scenario
from scenarios.spec import load_scenario


def main(scene: str, seed: int, t_from: float) -> None:
    original = guidance.Guidance._maybe_replan
    shown: list[bool] = []

    def traced(self, gs, obs, ref):  # type: ignore[no-untyped-def]
        out = original(self, gs, obs, ref)
        if out[1] and obs.t >= t_from and not shown:
            shown.append(True)
            path = out[0].path
            print(f"t = {obs.t:.2f} s, plan dt {path.dt:.3f} s, follower preview {self.preview_s:.2f} s, "
                  f"truck yaw {obs.yaw:.3f} rad, speed {obs.speed:.2f} m/s")
            print("kappa [1/m]:", np.round(np.asarray(path.kappa[:30]), 3))
        return out

    guidance.Guidance._maybe_replan = traced  # type: ignore[method-assign]
    spec = load_scenario(scene, ["controller.integral=false", f"duration_s={t_from + 0.5}"])
    with tempfile.TemporaryDirectory() as out:
        run_scenario(spec, RunOptions(plant="twin", seed=seed, out_dir=out, plots=False))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]))
