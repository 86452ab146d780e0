"""Shared fixtures."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from scenarios.runner import RunOptions, run_scenario
from scenarios.spec import load_scenario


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
