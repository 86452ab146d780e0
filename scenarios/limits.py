"""Bounds that a run's options must keep, beyond what the scenario schema checks.

``MAX_HORIZON = 50``: the MPC horizon H is at most 50 steps. Why this number: at the 20 ms
control period H = 50 looks 1 s ahead, about five times the roll dynamics' time constant
(1 / lambda ~ 0.22 s, DESIGN 2b), so a longer plan changes little; and the cycle grows
about linearly with H (median 2.7 / 6.1 / 9.8 ms at H = 15 / 30 / 50 on this 2-core
machine, `skistunt run paper-a --no-gp --set controller.horizon=H`), so at H = 50 it still
fits the 20 ms period with room, while past ~100 it no longer would (H = 500 ran for
minutes with no warning).
"""

from __future__ import annotations

from scenarios.spec import ScenarioError, ScenarioSpec

MAX_HORIZON = 50


def check_run_limits(spec: ScenarioSpec) -> None:
    """ScenarioError (one line naming the key) if ``spec`` is past a bound of this module."""
    if spec.horizon > MAX_HORIZON:
        where = spec.source.rsplit("/", 1)[-1] if spec.source else spec.name
        raise ScenarioError(
            f"{where}: controller.horizon must be <= {MAX_HORIZON} (1 s ahead at 20 ms; "
            f"the cycle grows with H), got {spec.horizon}"
        )
