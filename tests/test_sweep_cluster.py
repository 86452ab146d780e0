"""Sweeps on a Dask LocalCluster: the same table as the process pool, refused workers,
a lost worker's run sent again."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scenarios.cli import main
from scenarios.cluster import ClusterError, connect, matching_workers
from scenarios.spec import load_scenario
from scenarios.sweep import build_cases, run_sweep
from scenarios.workers import RunSettings, fingerprint

try:
    import test_scenarios_fakes as fakes
except ImportError:  # pragma: no cover
    from tests import test_scenarios_fakes as fakes

pytest.importorskip("distributed")
pytestmark = pytest.mark.slow


def test_local_cluster_gives_the_process_pool_table(tmp_path: Path) -> None:
    # the real runner on a short analytic scene without the GP (fast)
    base = ["sweep", "paper-a", "--set", "duration_s=1.5", "--horizons", "1,5", "--seeds", "2",
            "--no-gp", "--no-plots", "--quiet", "--jobs", "2"]  # fmt: skip
    assert main([*base, "--out", str(tmp_path / "pool")]) in (0, 1)
    assert main([*base, "--out", str(tmp_path / "dask"), "--cluster", "local"]) in (0, 1)
    pool = (tmp_path / "pool" / "sweep.csv").read_bytes()
    assert pool == (tmp_path / "dask" / "sweep.csv").read_bytes()
    assert len(pool.decode().splitlines()) == 5
    summary = json.loads((tmp_path / "dask" / "H5-v2.5-s1" / "summary.json").read_text())
    assert summary["host"] and summary["case"] == "H5-v2.5-s1"


def test_workers_of_another_version_are_refused(capsys) -> None:
    settings = RunSettings(use_gp=False)
    mine = fingerprint(["analytic"], settings)
    with connect("local", 2) as client:
        assert len(matching_workers(client, mine, ["analytic"], settings)) == 2
        with pytest.raises(ClusterError, match="project version"):
            matching_workers(client, {**mine, "version": "0.0.0+other"}, ["analytic"], settings)
        assert capsys.readouterr().err.count("refused worker") == 2
        gp = {**mine, "gp": {"analytic": "0" * 64}}
        with pytest.raises(ClusterError, match="GP file"):
            matching_workers(client, gp, ["analytic"], RunSettings(use_gp=True))


def test_a_lost_workers_run_is_sent_again(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv(fakes.CRASH_MARKER_ENV, str(tmp_path))  # the workers inherit it
    spec = load_scenario("paper-a")
    cases = build_cases([(spec.name, spec)], [], [0, 1, 2], folder=False)
    settings = RunSettings(use_gp=False)
    res = run_sweep(cases, tmp_path / "out", settings, cluster="local", jobs=2,
                    run_fn=fakes.crash_once_run_fn)  # fmt: skip
    assert (tmp_path / "seed-1").is_file()  # seed 1's first worker died
    assert [r["success"] for r in res.rows] == [True, True, True]
    assert (tmp_path / "out" / "H5-v2.5-s1" / "summary.json").is_file()
