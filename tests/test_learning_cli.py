"""``skistunt collect | train | evaluate`` end to end on small data, and every bad file."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from learning.io import load_dataset, load_model, read_metadata, save_dataset
from learning.residuals import TARGET_NAMES
from scenarios.cli import main


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def twin_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("data") / "twin.npz"
    assert main(["collect", "--plant", "twin", "--randomize", "--samples", "90", "--seed", "4",
                 "--episode-s", "3", "--quiet", "--out", str(path)]) == 0  # fmt: skip
    return path


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory, twin_data: Path) -> Path:
    path = tmp_path_factory.mktemp("model") / "gp.npz"
    assert (
        main(["train", str(twin_data), "--max-samples", "60", "--quiet", "--out", str(path)]) == 0
    )
    return path


def test_collect_writes_a_self_describing_data_set(twin_data: Path) -> None:
    ds = load_dataset(twin_data)
    meta = read_metadata(twin_data)
    assert len(ds) == 90 and meta["n_samples"] == 90
    assert meta["target_names"] == list(TARGET_NAMES)
    assert meta["units"]["targets"] == ["m/s^2", "m/s^2", "rad/s^2"]
    assert len(meta["units"]["raw"]) == len(meta["raw_names"])
    assert ds.model_hash.startswith("sha256:") and len(ds.model_hash) == 7 + 64
    assert ds.seeds[0] == 4 and len(ds.seeds) == 1 + len(ds.info["episodes"])
    assert ds.info["randomize"] is True and ds.info["command"].startswith("skistunt collect")
    # randomised: every episode draws its own twin
    draws = {e["randomization"]["mass_scale"] for e in ds.info["episodes"]}
    assert len(draws) == len(ds.info["episodes"]) > 1
    assert ds.training_wheel.dtype == np.bool_
    # excitation covers what the issue asks: speed within 1.2-5 m/s, on two wheels
    speed = ds.samples["speed"]
    assert speed.min() > 1.0 and speed.max() < 5.3
    assert np.all(np.abs(ds.samples["roll"]) < math.radians(30))
    # residual = measured - nominal
    assert not np.allclose(ds.targets, 0)
    assert ds.nominal_variant == "simplified" and ds.feature_set.name == "causal_body"


def test_collect_is_deterministic_for_a_seed(tmp_path: Path) -> None:
    args = ["collect", "--plant", "twin", "--randomize", "--samples", "25", "--episode-s", "2",
            "--quiet"]  # fmt: skip
    for name, seed in (("a", "7"), ("b", "7"), ("c", "8")):
        assert main([*args, "--seed", seed, "--out", str(tmp_path / f"{name}.npz")]) == 0
    a, b, c = (load_dataset(tmp_path / f"{n}.npz") for n in "abc")
    np.testing.assert_array_equal(a.samples.data, b.samples.data)
    assert not np.array_equal(a.samples.data[:, 1:], c.samples.data[:, 1:])


def test_collect_on_the_analytic_plant_gives_the_papers_residual(tmp_path: Path) -> None:
    """On the paper's plant the roll residual is known in closed form (learning.synthetic):
    the central differences must reproduce it."""
    from control.nominal import roll_accel, yaw_rate_from_steer
    from control.params import TruckParams
    from learning.synthetic import paper_unmodeled

    out = tmp_path / "an.npz"
    assert main(["collect", "--plant", "analytic", "--samples", "40", "--seed", "1",
                 "--quiet", "--out", str(out)]) == 0  # fmt: skip
    ds = load_dataset(out)
    s = ds.samples
    true_p, nom = TruckParams.paper_table1(), TruckParams.paper_nominal()
    assert ds.nominal_params == nom
    ok = ~ds.training_wheel
    expect = []
    for r, rr, v, st, yaw in zip(s["roll"], s["roll_rate"], s["speed"], s["steer"], s["yaw"],
                                  strict=True):  # fmt: skip
        u = yaw_rate_from_steer(true_p, v, st, r)
        fu = paper_unmodeled(v, yaw, r, rr)[0, 2]
        expect.append(roll_accel(true_p, r, v, u) + fu - roll_accel(nom, r, v, u))
    # period-mean vs instantaneous: O(h^2) apart (h = 10 ms)
    np.testing.assert_allclose(ds.targets[ok, 2], np.array(expect)[ok], rtol=1e-2, atol=2e-3)


def test_train_and_evaluate(capsys: pytest.CaptureFixture[str], trained: Path,
                            twin_data: Path, tmp_path: Path) -> None:  # fmt: skip
    model = load_model(trained)
    assert model.feature_set == "causal_body" and model.nominal_variant == "simplified"
    assert model.metadata.nominal_params["roll_inertia"] == pytest.approx(1.35)
    assert model.metadata.extra["data_file_sha256"].startswith("sha256:")
    assert read_metadata(trained)["factors"] == "recomputed"
    report = json.loads(trained.with_name("gp.report.json").read_text())
    assert {o["name"] for o in report["outputs"]} == set(TARGET_NAMES)
    assert report["fit_time_s"] > 0 and report["n_train"] <= 60
    for o in report["outputs"]:
        assert set(o["length_scales"]) == set(model.feature_names)
        assert o["signal_variance"] > 0 and o["noise_variance"] > 0
        assert 0.0 <= o["coverage_2sigma"] <= 1.0

    code, out, err = run(capsys, "evaluate", str(trained), str(twin_data), "--json")
    assert code == 0, err
    result = json.loads(out.strip().splitlines()[-1])
    assert set(result) == set(TARGET_NAMES)
    for name in TARGET_NAMES:
        r = result[name]
        assert set(r) >= {"rmse_nominal", "rmse_gp", "coverage_2sigma", "nll"}
        assert all(math.isfinite(r[k]) for k in ("rmse_nominal", "rmse_gp", "nll"))
        assert 0.0 <= r["coverage_2sigma"] <= 1.0
        # on (mostly) its own training data the GP must beat the nominal model
        assert r["rmse_gp"] < r["rmse_nominal"]
    assert "rmse nominal" in out  # the human table above the JSON


def test_train_extended_is_recorded_and_evaluate_uses_it(
    capsys: pytest.CaptureFixture[str], twin_data: Path, tmp_path: Path
) -> None:
    ext = tmp_path / "ext.npz"
    code, _, err = run(capsys, "train", str(twin_data), "--nominal", "extended",
                       "--max-samples", "40", "--quiet", "--out", str(ext))  # fmt: skip
    assert code == 0, err
    assert load_model(ext).nominal_variant == "extended"
    code, out, _ = run(capsys, "evaluate", str(ext), str(twin_data), "--json")
    got = json.loads(out.strip().splitlines()[-1])
    # the nominal rmse is that of the model's own (extended) nominal, not the data file's
    ds = load_dataset(twin_data).without_training_wheel().with_nominal("extended")
    rms = np.sqrt(np.mean(ds.targets**2, axis=0))
    assert got["roll_dd"]["rmse_nominal"] == pytest.approx(rms[2], rel=1e-9)


# ------------------------------------------------------------------------- bad input
def _bad_files(tmp: Path, good: Path) -> dict[str, Path]:
    blob = good.read_bytes()
    files: dict[str, Path] = {}

    def put(name: str, data: bytes) -> None:
        files[name] = tmp / f"{name}.npz"
        files[name].write_bytes(data)

    files["missing"] = tmp / "missing.npz"
    put("empty", b"")
    put("truncated", blob[: len(blob) // 2])
    put("garbage", np.random.default_rng(1).bytes(2000))
    put("pickle", pickle.dumps({"features": np.zeros((3, 7))}))
    files["object_array"] = tmp / "object_array.npz"
    np.savez(files["object_array"], features=np.array([None, {"x": 1}], dtype=object))
    files["foreign"] = tmp / "foreign.npz"
    np.savez(files["foreign"], weights=np.ones((4, 4)))
    return files


@pytest.fixture()
def no_pickle(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("pickle used")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)


def _assert_one_line_exit_2(code: int, err: str, path: Path) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("skistunt: error:") and str(path) in lines[0], err
    assert "Traceback" not in err


def test_bad_data_and_model_files_exit_2_with_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, twin_data: Path, trained: Path,
    no_pickle: None,
) -> None:  # fmt: skip
    for name, bad in _bad_files(tmp_path, twin_data).items():
        out = tmp_path / f"m-{name}.npz"
        code, _, err = run(capsys, "train", str(bad), "--quiet", "--out", str(out))
        _assert_one_line_exit_2(code, err, bad)
        assert not out.exists()
        code, _, err = run(capsys, "evaluate", str(trained), str(bad), "--json")
        _assert_one_line_exit_2(code, err, bad)
        code, _, err = run(capsys, "evaluate", str(bad), str(twin_data), "--json")
        _assert_one_line_exit_2(code, err, bad)
    # a model where a data set is expected, and the other way round
    code, _, err = run(capsys, "train", str(trained), "--out", str(tmp_path / "x.npz"))
    _assert_one_line_exit_2(code, err, trained)
    code, _, err = run(capsys, "evaluate", str(twin_data), str(twin_data))
    _assert_one_line_exit_2(code, err, twin_data)


def test_data_set_without_usable_samples_exits_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, twin_data: Path
) -> None:
    from learning.dataset import make_dataset
    from learning.samples import Samples

    ds = load_dataset(twin_data)
    all_tw = make_dataset(Samples(ds.samples.data, np.ones(len(ds), bool)), ds.nominal_params)
    path = save_dataset(tmp_path / "tw.npz", all_tw)
    code, _, err = run(capsys, "train", str(path), "--out", str(tmp_path / "m.npz"))
    _assert_one_line_exit_2(code, err, path)


@pytest.mark.parametrize(
    "argv",
    [
        ["collect", "--samples", "0", "--out", "x.npz"],
        ["collect", "--samples", "10", "--out", "no/such/dir/x.npz"],
        ["collect", "--samples", "10", "--out", "x.txt"],
        ["collect", "--plant", "analytic", "--randomize", "--out", "x.npz"],
        ["collect", "--plant", "moon", "--out", "x.npz"],
        ["collect", "--samples", "10"],
        ["collect", "--policy", "twin-slalom", "--speeds", "0", "--out", "x.npz"],
        ["collect", "--policy", "twin-slalom", "--speeds", "1.5,x", "--out", "x.npz"],
        ["collect", "--policy", "twin-slalom", "--set", "vehicle.speed=3", "--out", "x.npz"],
        ["collect", "--policy", "no-such-scene", "--out", "x.npz"],
        ["collect", "--speeds", "1.5", "--out", "x.npz"],  # --speeds needs --policy
        ["train"],
        ["evaluate", "only-one.npz"],
    ],
)
def test_bad_arguments_exit_2(capsys: pytest.CaptureFixture[str], argv: list[str],
                              tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, *argv)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not list(tmp_path.iterdir())
