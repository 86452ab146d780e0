"""Shared fixtures."""

from __future__ import annotations

import itertools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import scenarios
from scenarios.runner import RunOptions, run_scenario
from scenarios.spec import load_scenario


@pytest.fixture
def fake_runner(monkeypatch: pytest.MonkeyPatch) -> Any:
    """``scenarios.runner`` replaced by the straight-line stand-in of test_scenarios_fakes
    (no plant, no controller); ``.calls`` lists every (spec, options) it ran."""
    try:
        import test_scenarios_fakes as fakes
    except ImportError:  # pragma: no cover
        from tests import test_scenarios_fakes as fakes
    mod = fakes.make_runner()
    monkeypatch.setitem(sys.modules, "scenarios.runner", mod)
    monkeypatch.setattr(scenarios, "runner", mod, raising=False)
    return mod


@pytest.fixture
def run_builtin(tmp_path: Path) -> Callable[..., tuple[Any, Any]]:
    """``run(name, *overrides, plant=, seed=0, cbf=True, gp=None)`` -> (spec, RunRecord): one
    closed-loop run of a built-in scenario, without plots, each into its own folder."""
    counter = itertools.count()

    def run(
        name: str,
        *overrides: str,
        plant: str,
        seed: int = 0,
        cbf: bool = True,
        gp: Path | None = None,
    ) -> tuple[Any, Any]:
        spec = load_scenario(name, list(overrides))
        opts = RunOptions(
            plant=plant,
            seed=seed,
            out_dir=tmp_path / f"{Path(name).stem}-{next(counter)}",  # a name or a file
            use_cbf=cbf,
            use_gp=gp is not None,
            gp_path=gp,
            plots=False,
        )
        return spec, run_scenario(spec, opts)

    return run
