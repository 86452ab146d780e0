"""Save/load of data sets and GP models: round trips and every kind of bad file."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from learning import io as lio
from learning.dataset import ResidualDataset, synthetic_dataset
from learning.gp import GPConfig, ResidualGP, fit_dataset
from learning.io import LearningFileError, load_dataset, load_model, save_dataset, save_model
from learning.predictor import ResidualPredictor


@pytest.fixture(scope="module")
def dataset() -> ResidualDataset:
    ds = synthetic_dataset(60, 5, noise_std=(0.01, 0.01, 0.05))
    tw = np.zeros(60, dtype=bool)
    tw[::7] = True  # some training-wheel samples, to see the flag survive
    from learning.dataset import make_dataset
    from learning.samples import Samples

    return make_dataset(
        Samples(ds.samples.data, tw),
        ds.nominal_params,
        feature_set=ds.feature_set,
        nominal_variant="extended",
        seeds=(5, 6),
        model_hash="sha256:abc",
        source="test",
    )


@pytest.fixture(scope="module")
def model(dataset: ResidualDataset) -> ResidualGP:
    return fit_dataset(dataset, GPConfig(max_points=60, holdout_fraction=0)).model


@pytest.fixture()
def no_pickle(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any attempt to unpickle during a load fails the test loudly."""

    def refuse(*_a: Any, **_k: Any) -> Any:
        raise AssertionError("pickle used while loading")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)


def test_dataset_round_trip(tmp_path: Path, dataset: ResidualDataset) -> None:
    path = save_dataset(tmp_path / "data.npz", dataset)
    back = load_dataset(path)
    np.testing.assert_array_equal(back.features, dataset.features)
    np.testing.assert_array_equal(back.targets, dataset.targets)
    np.testing.assert_array_equal(back.samples.data, dataset.samples.data)
    np.testing.assert_array_equal(back.training_wheel, dataset.training_wheel)
    assert back.feature_set == dataset.feature_set
    assert back.nominal_variant == "extended" and back.nominal_params == dataset.nominal_params
    assert back.seeds == (5, 6) and back.model_hash == "sha256:abc" and back.source == "test"
    assert back.digest() == dataset.digest()
    meta = lio.read_metadata(path)
    assert meta["schema_version"] == lio.SCHEMA_VERSION and meta["kind"] == lio.KIND_DATASET
    assert meta["target_names"] == ["x_dd", "y_dd", "roll_dd"]
    assert meta["units"]["targets"] == ["m/s^2", "m/s^2", "rad/s^2"]
    # raw columns allow another feature set
    assert back.with_feature_set("paper").features.shape == (60, 9)
    assert [p.name for p in tmp_path.iterdir()] == ["data.npz"]  # no temp file left behind


def test_model_round_trip_gives_identical_predictions(tmp_path: Path, model: ResidualGP) -> None:
    path = save_model(tmp_path / "gp.npz", model)
    back = load_model(path)
    X = synthetic_dataset(30, 99).features
    a = ResidualPredictor(model).predict(X, include_noise=True, mean_grad=True)
    b = ResidualPredictor(back).predict(X, include_noise=True, mean_grad=True)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.variance, b.variance)
    np.testing.assert_array_equal(a.mean_grad, b.mean_grad)
    assert back.metadata == model.metadata
    assert back.feature_names == model.feature_names and back.nominal_variant == "extended"
    assert lio.read_metadata(path)["kind"] == lio.KIND_MODEL
    # overwrite in place is atomic and leaves one file
    save_model(path, back)
    assert [p.name for p in tmp_path.iterdir()] == ["gp.npz"]


def _rewrite(src: Path, dst: Path, change: dict[str, np.ndarray], meta_change: dict | None = None,
             rehash: bool = True) -> Path:  # fmt: skip
    """Copy an archive with some arrays/metadata replaced (optionally with a fresh hash)."""
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(arrays.pop(lio.META_KEY).tobytes())
    arrays.update(change)
    meta.update(meta_change or {})
    if rehash:
        return lio._atomic_savez(
            dst, arrays, {k: v for k, v in meta.items() if k != "content_hash"}
        )
    arrays[lio.META_KEY] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    np.savez(dst, **arrays)
    return dst


@pytest.fixture(scope="module")
def good_files(tmp_path_factory: pytest.TempPathFactory, dataset, model) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("good")
    return {
        "dataset": save_dataset(d / "data.npz", dataset),
        "model": save_model(d / "gp.npz", model),
    }


def _bad_cases(tmp: Path, good: dict[str, Path], which: str) -> dict[str, tuple[Path, str]]:
    src = good[which]
    blob = src.read_bytes()
    cases: dict[str, tuple[Path, str]] = {}

    def put(name: str, data: bytes, match: str) -> None:
        p = tmp / f"{name}.npz"
        p.write_bytes(data)
        cases[name] = (p, match)

    cases["missing"] = (tmp / "does_not_exist.npz", "no such file")
    put("empty", b"", "empty file")
    put("random_bytes", np.random.default_rng(0).bytes(4096), "not an .npz archive")
    put("truncated", blob[: len(blob) // 2], "corrupt or truncated|npz")
    put("truncated_tail", blob[:-30], "corrupt or truncated|npz")
    flipped = bytearray(blob)
    flipped[len(blob) // 3] ^= 0xFF
    put("flipped_byte", bytes(flipped), "corrupt|hash")
    put("pickle_file", pickle.dumps({"features": np.zeros(3)}), "pickle refused")
    obj = tmp / "object_array.npz"
    np.savez(obj, features=np.array([{"a": 1}, None], dtype=object), targets=np.zeros((2, 3)))
    cases["object_array"] = (obj, "object array")
    foreign = tmp / "foreign.npz"
    np.savez(foreign, a=np.zeros(3), b=np.ones((2, 2)))
    cases["foreign_npz"] = (foreign, "not a skistunt")
    npy = tmp / "bare.npy"
    np.save(npy, np.zeros(4))
    cases["bare_npy"] = (npy, "bare .npy")
    key = "features" if which == "dataset" else "x_train"
    with np.load(src, allow_pickle=False) as npz:
        arr = npz[key]
    cases["wrong_dtype"] = (
        _rewrite(src, tmp / "dtype.npz", {key: arr.astype(np.float32)}),
        "dtype",
    )
    nan = arr.copy()
    nan[0, 0] = np.nan
    cases["nan"] = (_rewrite(src, tmp / "nan.npz", {key: nan}), "NaN")
    cases["wrong_shape"] = (_rewrite(src, tmp / "shape.npz", {key: arr[:, :-1]}), "shape|columns")
    cases["hash_mismatch"] = (
        _rewrite(src, tmp / "hash.npz", {key: arr + 1.0}, rehash=False),
        "content hash mismatch",
    )
    cases["schema"] = (
        _rewrite(src, tmp / "schema.npz", {}, {"schema_version": 99}),
        "schema version",
    )
    other = "residual_gp" if which == "dataset" else "residual_dataset"
    cases["wrong_kind"] = (_rewrite(src, tmp / "kind.npz", {}, {"kind": other}), "kind")
    cases["bad_feature_set"] = (
        _rewrite(src, tmp / "fs.npz", {}, {"feature_set": "nope"}),
        "unknown feature set",
    )
    bad_meta = tmp / "bad_meta.npz"
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays[lio.META_KEY] = np.frombuffer(b"{not json", np.uint8)
    np.savez(bad_meta, **arrays)
    cases["bad_json"] = (bad_meta, "JSON")
    extra = tmp / "extra.npz"
    _rewrite(src, extra, {"surprise": np.zeros(2)})
    cases["extra_key"] = (extra, "unexpected arrays")
    return cases


@pytest.mark.parametrize("which", ["dataset", "model"])
def test_every_bad_file_raises_one_line_learning_file_error(
    tmp_path: Path, good_files: dict[str, Path], which: str, no_pickle: None
) -> None:
    loader = load_dataset if which == "dataset" else load_model
    cases = _bad_cases(tmp_path, good_files, which)
    for name, (path, match) in cases.items():
        with pytest.raises(LearningFileError, match=match) as info:
            loader(path)
        msg = str(info.value)
        assert "\n" not in msg, (name, msg)
        assert str(path) in msg, (name, msg)
        assert isinstance(info.value, ValueError)
    # the good file still loads under the same no-pickle guard
    loader(good_files[which])


def test_model_specific_validation(tmp_path: Path, good_files: dict[str, Path]) -> None:
    src = good_files["model"]
    with np.load(src, allow_pickle=False) as npz:
        chol = npz["chol"].copy()
        scale = npz["y_scale"].copy()
    upper = chol.copy()
    upper[0, 0, 1] = 1.0
    with pytest.raises(LearningFileError, match="lower triangular"):
        load_model(_rewrite(src, tmp_path / "upper.npz", {"chol": upper}))
    scale[1] = -1.0
    with pytest.raises(LearningFileError, match="must be > 0"):
        load_model(_rewrite(src, tmp_path / "scale.npz", {"y_scale": scale}))
    with pytest.raises(LearningFileError, match="output names"):
        load_model(_rewrite(src, tmp_path / "out.npz", {}, {"output_names": ["a", "b", "c"]}))


def test_failed_save_leaves_no_partial_file(tmp_path: Path, model: ResidualGP, monkeypatch) -> None:
    target = tmp_path / "gp.npz"

    def boom(*_a: Any, **_k: Any) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError, match="disk full"):
        save_model(target, model)
    assert list(tmp_path.iterdir()) == []
