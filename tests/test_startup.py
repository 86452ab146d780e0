"""Start-up costs that a run pays before its first control cycle (issue 14): what the
runner's import pulls in, and the normal quantile that no longer needs scipy.stats."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from control.barriers import z_score

# Imported only where they are needed: scipy.stats never (0.7 s), matplotlib for plots
# (0.4 s), rerun for a recording (0.8 s), MuJoCo for the twin, scikit-learn for a fit.
NOT_AT_IMPORT = ("scipy.stats", "matplotlib", "rerun", "mujoco", "sklearn")


@pytest.mark.parametrize("p", [0.6, 0.9, 0.95, 0.99, 0.999999])
def test_z_score_is_the_normal_quantile(p: float) -> None:
    from scipy.stats import norm

    assert z_score(p) == float(norm.ppf(0.5 + 0.5 * p))  # the same ndtri underneath


def test_importing_the_runner_leaves_heavy_modules_unloaded() -> None:
    code = (
        "import json, sys; import scenarios.runner, scenarios.gp_adapter; "
        f"print(json.dumps([m for m in {list(NOT_AT_IMPORT)!r} if m in sys.modules]))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout  # fmt: skip
    assert json.loads(out) == []
