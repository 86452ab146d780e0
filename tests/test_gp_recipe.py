"""``skistunt gp-recipe`` (``scenarios.gp_recipe``): rounds of on-policy data with the GP in
the loop, the record it keeps, and that it reproduces the shipped models."""

from __future__ import annotations

import json
import shlex
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from learning.io import load_dataset, load_model
from learning.predictor import ResidualPredictor
from scenarios.cli import main
from scenarios.gp_recipe import RecipeConfig

pytestmark = pytest.mark.slow

DATA = Path(__file__).resolve().parents[1] / "scenarios" / "data"
SHIPPED = DATA / "default-gp-twin.npz"
SMALL = DATA / "gp-recipe-small.npz"
SIZES = ("excitation_samples", "heldout_samples", "kernel_samples", "runs", "samples",
         "max_samples", "rounds_max", "duration_s", "policy")  # fmt: skip


def _recipe_args(model_path: Path) -> list[str]:
    """The recipe command stored in a model, as argv after ``skistunt``."""
    cmd = load_model(model_path).metadata.extra["reproduce"]
    argv = shlex.split(cmd)
    assert argv[:2] == ["skistunt", "gp-recipe"], cmd
    return argv[1:]


def _with_out(argv: list[str], out: Path) -> list[str]:
    """The command writing to ``out`` only: its --out replaced, any --ship dropped (a
    recorded --ship names a file in the repository, which a test must not overwrite)."""
    i = argv.index("--out")
    argv = [*argv[: i + 1], str(out), *argv[i + 2 :]]
    if "--ship" in argv:
        j = argv.index("--ship")
        argv = argv[:j] + argv[j + 2 :]
    return argv


def test_shipped_twin_gp_is_the_recipe_with_its_defaults() -> None:
    """The shipped GP comes from ``skistunt gp-recipe`` at the recipe's own defaults (the
    code that makes it is the code in the repository), and it chose its best round."""
    extra = load_model(SHIPPED).metadata.extra
    recipe = extra["recipe"]
    assert RecipeConfig.recorded(recipe["config"]) == RecipeConfig()
    scores = {
        r["round"]: r["onpolicy"]["roll_dd"]["rmse_gp"] / r["onpolicy"]["roll_dd"]["rmse_nominal"]
        for r in recipe["rounds"]
    }
    assert recipe["chosen_round"] == min(scores, key=scores.__getitem__)


def test_small_recipe_reproduces_its_shipped_file(tmp_path: Path) -> None:
    """Re-running the small recipe stored in ``gp-recipe-small.npz`` (the shipped recipe at
    small sizes: same code path, same defaults otherwise) gives the same model: its means on
    held-out excitation data agree with the shipped file's to a small fraction of the
    posterior's own standard deviation (the runs are deterministic; the tolerance only
    allows BLAS round-off between machines), and its record has every round scored."""
    small = json.loads(json.dumps(asdict(RecipeConfig.recorded(load_model(SMALL).metadata.extra["recipe"]["config"]))))
    full = json.loads(json.dumps(asdict(RecipeConfig())))
    assert {k: v for k, v in small.items() if k not in SIZES} == {
        k: v for k, v in full.items() if k not in SIZES
    }
    out = tmp_path / "recipe"
    assert main(_with_out(_recipe_args(SMALL), out)) == 0
    record = json.loads((out / "recipe.json").read_text())
    assert record["chosen_round"] is not None and record["stop_reason"]
    for r in record["rounds"]:
        assert r["onpolicy"]["n"] > 0 and r["heldout"]["n"] > 0
        assert r["onpolicy_runs"]["runs"] == len(small["policy"]) * small["runs"]
    held = load_dataset(out / "heldout.npz")
    shipped, again = ResidualPredictor(load_model(SMALL)), ResidualPredictor(load_model(out / "gp.npz"))
    features = held.with_feature_set(shipped.feature_set.name).features
    a, b = shipped.predict(features), again.predict(features)
    assert np.all(np.abs(a.mean - b.mean) <= 0.05 * np.sqrt(a.variance) + 1e-9)
    # a second run over the same folder keeps every step and chooses the same model
    assert main(_with_out(_recipe_args(SMALL), out)) == 0
    c = ResidualPredictor(load_model(out / "gp.npz")).predict(features)
    np.testing.assert_array_equal(b.mean, c.mean)


def test_recipe_bad_input_is_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["gp-recipe", "--out", str(tmp_path), "--runs", "0"]) == 2
    assert main(["gp-recipe", "--out", str(tmp_path), "--policy", "no-such-scene"]) == 2
    assert main(["gp-recipe", "--out", str(tmp_path), "--features", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("skistunt") for line in err), err
