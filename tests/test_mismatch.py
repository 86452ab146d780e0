"""The mismatch study's driver (``scenarios.mismatch``) on the straight-line stand-in runner:
every (mismatch, controller) is one sweep with the mismatch's key set per level, and
``--duration`` reaches every run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scenarios.mismatch import CONTROLLERS, main


def test_every_controller_runs_each_level_for_the_duration_asked(tmp_path: Path, fake_runner) -> None:
    out = tmp_path / "mm"
    assert main(["--out", str(out), "--only", "mass", "--seeds", "1", "--jobs", "1",
                 "--duration", "3.5", "--quiet"]) == 0  # fmt: skip
    table = json.loads((out / "mismatch.json").read_text())
    assert table["duration_s"] == 3.5
    assert [row["level"] for row in table["rows"]] == [0.8, 1.3]
    # four controllers x two levels x one seed, every one at the duration asked
    assert len(fake_runner.calls) == len(CONTROLLERS) * 2
    assert {spec.duration_s for spec, _ in fake_runner.calls} == {3.5}
    for row in table["rows"]:
        assert all(row[c.label]["runs"] == 1 for c in CONTROLLERS)
    assert "3.5 s" in (out / "mismatch.md").read_text()


@pytest.mark.parametrize("bad", ["0", "-1", "nan"])
def test_a_bad_duration_is_refused(tmp_path: Path, bad: str, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--out", str(tmp_path / "mm"), "--duration", bad])
    assert exc.value.code == 2
    assert "--duration" in capsys.readouterr().err


def test_own_gp_makes_one_gp_per_level_on_that_twin_and_runs_with_it(
    tmp_path: Path, fake_runner, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--own-gp``: each level's recipe runs on the twin with that level set, and the two
    own-GP controllers of that level drive with that level's model."""
    import shutil

    import scenarios.gp_recipe as gp_recipe
    from scenarios.mismatch import OWN_GP_CONTROLLERS

    shipped = Path(__file__).resolve().parents[1] / "scenarios" / "data" / "default-gp-twin.npz"
    recipes: list[list[str]] = []

    def fake_recipe(argv: list[str]) -> int:
        recipes.append(argv)
        out = Path(argv[argv.index("--out") + 1])
        out.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shipped, out / "gp.npz")
        return 0

    monkeypatch.setattr(gp_recipe, "main", fake_recipe)
    out = tmp_path / "mm"
    assert main(["--out", str(out), "--only", "mass", "--seeds", "1", "--jobs", "1", "--own-gp",
                 "--own-gp-runs", "2", "--quiet"]) == 0  # fmt: skip
    assert len(recipes) == 2
    for argv, level in zip(recipes, ("0.8", "1.3"), strict=True):
        sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
        assert f"twin.mass_scale={level}" in sets and "controller.integral=false" in sets
        assert argv[argv.index("--runs") + 1] == "2"
    assert len(fake_runner.calls) == (len(CONTROLLERS) + len(OWN_GP_CONTROLLERS)) * 2
    own_runs = [(spec, opt) for spec, opt in fake_runner.calls if opt.gp_path is not None]
    assert len(own_runs) == 2 * len(OWN_GP_CONTROLLERS)
    for spec, opt in own_runs:
        level = spec.twin.mass_scale
        assert opt.use_gp and Path(opt.gp_path) == out / "own-gp" / f"mass-{level:g}" / "gp.npz"
    table = json.loads((out / "mismatch.json").read_text())
    for row in table["rows"]:
        assert all(row[c.label]["runs"] == 1 for c in (*CONTROLLERS, *OWN_GP_CONTROLLERS))
    assert "own GP only: success" in (out / "mismatch.md").read_text()
    # a re-run reuses the models
    assert main(["--out", str(out), "--only", "mass", "--seeds", "1", "--jobs", "1", "--own-gp",
                 "--own-gp-runs", "2", "--quiet"]) == 0  # fmt: skip
    assert len(recipes) == 2


@pytest.mark.parametrize("seed", ["995", "1303"])
def test_own_gp_refuses_seeds_its_recipe_drives(tmp_path: Path, seed: str, capsys) -> None:
    """The first policy seed, and the last one: with 3 rounds of 4 runs the recipe scores its
    last model on a fourth round, seeds 1300-1303."""
    with pytest.raises(SystemExit) as exc:
        main(["--out", str(tmp_path / "mm"), "--own-gp", "--seed", seed, "--seeds", "10",
              "--own-gp-runs", "4", "--own-gp-rounds", "3"])  # fmt: skip
    assert exc.value.code == 2
    assert "--own-gp's recipe" in capsys.readouterr().err


def test_recipe_seed_span_holds_every_round_it_collects() -> None:
    from scenarios.gp_recipe import RecipeConfig

    cfg = RecipeConfig(runs=4, rounds_max=3)
    lo, hi = cfg.policy_seed_span()
    seeds = {cfg.policy_seed_of(r) + i for r in range(1, cfg.rounds_max + 2) for i in range(cfg.runs)}
    assert min(seeds) == lo and max(seeds) == hi
