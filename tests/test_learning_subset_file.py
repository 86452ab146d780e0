"""The "subset" variance's factors stored in a model file (schema v3): same predictions as
computing them at load, old files still load, damaged factors are refused in one line."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_learning_io import _rewrite  # tests/ is on sys.path (pytest's rootdir conftest)
from threadpoolctl import threadpool_limits

from learning import io as lio
from learning.dataset import synthetic_dataset
from learning.gp import GPConfig, ResidualGP, fit_dataset
from learning.io import LearningFileError, load_model, read_metadata, save_model
from learning.predictor import Prediction, ResidualPredictor

M = 40  # subset size for the small synthetic model


@pytest.fixture(scope="module")
def model() -> ResidualGP:
    ds = synthetic_dataset(120, 7, noise_std=(0.02, 0.02, 0.05))
    return fit_dataset(ds, GPConfig(max_points=120, holdout_fraction=0)).model


def _queries(model: ResidualGP, n: int = 80, seed: int = 0) -> np.ndarray:
    """Near the data and off it (physical feature units), (n, d)."""
    rng = np.random.default_rng(seed)
    Z = model.x_train[rng.integers(0, model.n_train, n)] + 0.3 * rng.standard_normal((n, model.dim))
    return Z * model.x_scale + model.x_mean


def _predict(pred: ResidualPredictor, X: np.ndarray) -> Prediction:
    return pred.predict(X, include_noise=True, mean_grad=True, variance_grad=True)


def _assert_same(a: Prediction, b: Prediction) -> None:
    for key in ("mean", "variance", "mean_grad", "variance_grad"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def _as_v2(src: Path, dst: Path) -> Path:
    """``src`` (saved without subset factors) as schema version 2 wrote it: no ``subset`` key."""
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(arrays.pop(lio.META_KEY).tobytes())
    assert meta.pop("subset") is None
    meta.pop("content_hash")
    return lio._atomic_savez(dst, arrays, dict(meta, schema_version=2))


def test_shipped_twin_gp_predicts_with_the_factors_of_its_stored_pivots() -> None:
    """The v3 file's stored factors are the subset variance of its stored pivots: predictions
    with them equal those with the factors rebuilt from the kernel at those pivots (to
    round-off), and the load never builds the (3, N, N) factors. Where this machine's greedy
    pivoting picks the same pivots (one BLAS thread, as in a run), the factors computed at
    load give the same predictions bit for bit. The pivots follow the last bits of K = L L^T
    (the first is an argmax over a constant diagonal), so another machine's BLAS may pick
    others: storing them is what makes the variance the same everywhere."""
    from scipy.linalg import cholesky, solve_triangular

    from learning.gp import SubsetFactors
    from learning.predictor import subset_factors
    from scenarios.gp_adapter import default_gp_path, residual_for_plant

    path = default_gp_path("twin")
    meta = read_metadata(path)
    assert meta["schema_version"] == 3 and meta["factors"] == "recomputed" and meta["subset"] == 250
    stored = load_model(path)
    assert stored.chol is None and stored.subset is not None and stored.subset.size == 250
    gp = residual_for_plant("twin", None)
    assert gp.predictor.model.chol is None  # the controller's GP: no full factors built
    X = _queries(stored, 200)
    idx = stored.subset.idx
    linv = np.stack([
        solve_triangular(cholesky(stored.kernel_block(o, idx[o]), lower=True), np.eye(idx.shape[1]), lower=True)
        for o in range(3)
    ])  # fmt: skip
    rebuilt = replace(stored, subset=SubsetFactors(idx=idx, linv=linv, residual=stored.subset.residual))
    a, b = _predict(ResidualPredictor(rebuilt, variance="subset"), X), _predict(gp.predictor, X)
    np.testing.assert_array_equal(a.mean, b.mean)
    for key in ("variance", "variance_grad"):
        np.testing.assert_allclose(getattr(a, key), getattr(b, key), rtol=1e-7, atol=1e-12, err_msg=key)
    # what a load without stored factors computes (``ResidualPredictor`` calls
    # ``subset_factors``, on one BLAS thread), computed once and handed to the predictor
    here = subset_factors(replace(stored, chol=None, subset=None), idx.shape[1])
    if np.array_equal(here.idx, idx):
        recomputed = ResidualPredictor(replace(stored, chol=None, subset=here), variance="subset")
        _assert_same(_predict(recomputed, X), _predict(gp.predictor, X))


def test_subset_factors_round_trip_and_match_computing_them(
    tmp_path: Path, model: ResidualGP
) -> None:
    for store in (True, False):
        path = save_model(tmp_path / f"gp-{store}.npz", model, store_factors=store, subset_size=M)
        back = load_model(path)
        assert read_metadata(path)["subset"] == M and back.subset is not None
        assert (back.chol is None) is (not store)  # rebuilt only when a mode needs it
        # what the predictor would compute from the factors this file gives
        with threadpool_limits(limits=1):
            fresh = ResidualPredictor(replace(back, subset=None), variance="subset", n_subset=M)
        X = _queries(model)
        _assert_same(
            _predict(fresh, X), _predict(ResidualPredictor(back, variance="subset", n_subset=M), X)
        )
        # the exact variance still works on a lean file: its factors are rebuilt on first use
        exact = ResidualPredictor(back, variance="exact").predict(X)
        ref = ResidualPredictor(model, variance="exact").predict(X)
        np.testing.assert_allclose(exact.variance, ref.variance, rtol=1e-6, atol=1e-12)
        # a model loaded with factors saves them again unchanged
        again = load_model(
            save_model(tmp_path / "again.npz", back, store_factors=store, subset_size=M)
        )
        assert again.subset is not None
        np.testing.assert_array_equal(again.subset.linv, back.subset.linv)


def test_version_2_file_still_loads_and_predicts_the_same(
    tmp_path: Path, model: ResidualGP
) -> None:
    v3 = save_model(tmp_path / "v3.npz", model, store_factors=False, subset_size=M)
    plain = save_model(tmp_path / "plain.npz", model, store_factors=False, subset_size=None)
    v2 = _as_v2(plain, tmp_path / "v2.npz")
    assert read_metadata(v2)["schema_version"] == 2
    old = load_model(v2)
    assert old.subset is None and old.chol is not None  # v2: factors rebuilt at load, as before
    with threadpool_limits(limits=1):
        a = ResidualPredictor(old, variance="subset", n_subset=M)
    b = ResidualPredictor(load_model(v3), variance="subset", n_subset=M)
    X = _queries(model)
    pa, pb = _predict(a, X), _predict(b, X)
    np.testing.assert_array_equal(pa.mean, pb.mean)
    # v2 rebuilt its factors with the process's BLAS threads, v3's came from one thread
    np.testing.assert_allclose(pa.variance, pb.variance, rtol=0, atol=1e-12)


def test_damaged_subset_factors_are_refused_in_one_line(tmp_path: Path, model: ResidualGP) -> None:
    src = save_model(tmp_path / "gp.npz", model, store_factors=False, subset_size=M)
    with np.load(src, allow_pickle=False) as npz:
        idx, linv = npz["subset_idx"].copy(), npz["subset_linv"].copy()
    scaled = linv * (1.0 + 1e-4)  # consistent in form, not with the kernel
    dup = idx.copy()
    dup[1, 1] = dup[1, 0]
    out = idx.copy()
    out[2, 3] = model.n_train
    upper = linv.copy()
    upper[0, 0, 1] = 1.0
    cases = {
        "kernel": ({"subset_linv": scaled}, None, "do not match the kernel"),
        "distinct": ({"subset_idx": dup}, None, "distinct"),
        "range": ({"subset_idx": out}, None, r"lie in \[0"),
        "triangular": ({"subset_linv": upper}, None, "lower triangular"),
        "dtype": ({"subset_idx": idx.astype(np.float64)}, None, "dtype"),
        "size": ({}, {"subset": M + 1}, "shape"),
        "meta": ({}, {"subset": "many"}, "metadata 'subset'"),
        "missing": ({}, {"subset": None}, "unexpected arrays"),
    }
    for name, (change, meta, pattern) in cases.items():
        bad = _rewrite(src, tmp_path / f"{name}.npz", change, meta)
        with pytest.raises(LearningFileError, match=pattern) as info:
            load_model(bad)
        assert "\n" not in str(info.value) and str(bad) in str(info.value), name
