"""Save and load data sets and GP models as ``.npz`` files, never with pickle.

Format (schema version ``SCHEMA_VERSION`` = 3; versions 1 and 2 still load). One ``.npz``
(zip) archive per object holding
only numeric arrays plus one ``uint8`` array ``__meta_json__`` with UTF-8 JSON metadata.
Embedding the JSON (instead of a sidecar file) keeps one file per object, so one
``os.replace`` makes a save atomic and metadata can never drift from its arrays.
Every load uses ``np.load(..., allow_pickle=False)``.

Data set (``kind = "residual_dataset"``):

=================  ===========  ====================================================
array              dtype        shape
=================  ===========  ====================================================
features           float64      (N, d), columns ``meta.feature_names``
targets            float64      (N, 3), columns x_dd, y_dd, roll_dd (residuals)
raw                float64      (N, len(RAW_COLUMNS)), columns ``meta.raw_names``
training_wheel     bool         (N,)
=================  ===========  ====================================================

JSON: ``schema_version, kind, feature_set, feature_names, target_names, raw_names, units
{features, targets, raw}, nominal_variant, nominal_params, seeds, model_hash, source,
n_samples, info`` (free provenance, e.g. the excitation settings; v2) ``, content_hash``,
and ``targets`` (``"true"`` or ``"sensor"``, ``learning.dataset.TargetSource``; absent in
older files: ``"true"``) with ``true_raw`` (bool): a sensor data set may add the array
``raw_true`` float64 (N, len(RAW_COLUMNS)), the same rows from the true state (its flags are
``training_wheel``). Readers that predate ``raw_true`` refuse such a file by its unexpected
array; every file they wrote loads here unchanged.

Model (``kind = "residual_gp"``): float64 arrays ``x_mean (d,), x_scale (d,), y_mean (3,),
y_scale (3,), x_train (N, d), alpha (3, N), chol (3, N, N) lower, length_scales (3, d),
signal_variance (3,), noise_variance (3,), log_marginal_likelihood (3,)`` (standardised
units, see ``learning.gp``). JSON: ``schema_version, kind, feature_set, feature_names,
output_names, nominal_variant, jitter, metadata (GPMetadata), factors, content_hash``.

``factors`` (v2) is ``"stored"`` (the (3, N, N) Cholesky factors are in the file, as in v1)
or ``"recomputed"``: ``chol`` is left out and rebuilt from ``x_train`` and the
hyperparameters exactly as scikit-learn built it (``learning.gp.cholesky_factors``). That
shrinks a 1000-point model from ~12 MB to ~0.1 MB; the predictions agree with the
stored-factor model to round-off (a test checks it).

``subset`` (v3) is m, or null: with m, three more arrays hold the factors of the
predictor's ``"subset"`` variance (``learning.gp.SubsetFactors``): ``subset_idx`` int64
(3, m), ``subset_linv`` (3, m, m) lower triangular, ``subset_residual`` (3,). They are
computed on save exactly as a load would compute them (from the factors the file will give,
on one BLAS thread), checked on load against the kernel (|L_S^-1 K[S, S] L_S^-T - I| <=
1e-8), and spare the load the (3, N, N) factors: a ``"recomputed"`` file with them rebuilds
``chol`` only when the ``"exact"`` or ``"lowrank"`` variance asks for it
(``ResidualGP.cholesky``), one without them (v1, v2, or ``subset_size=None``) at load as
before. For the shipped twin GP (N = 2500, m = 250) that is 0.9 MB more file for ~2 s and
0.3 GB less at load, with the predictions of the stored pivots (a test checks it; loaded
on another machine the greedy pivoting may pick other pivots, which is why they are stored).

``content_hash`` is the sha256 over the arrays (sorted by name; dtype, shape, bytes) and is
checked on load. Saves are atomic: a temporary file in the target directory, fsync,
``os.replace``, then fsync of the directory. Every load problem -- missing, empty,
truncated or corrupt file, pickled/object data, foreign archive, wrong keys, dtypes or
shapes, NaN/inf, hash mismatch, unknown schema -- raises :class:`LearningFileError`
(a ``ValueError``) with a one-line message naming the file and the problem.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
import zlib
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from control.params import TruckParams
from learning.dataset import ResidualDataset, array_digest, check_target_source
from learning.features import get_feature_set
from learning.gp import (
    DEFAULT_SUBSET,
    GPMetadata,
    ResidualGP,
    SubsetFactors,
    model_array_shapes,
)
from learning.residuals import NOMINAL_VARIANTS, TARGET_NAMES, TARGET_UNITS
from learning.samples import RAW_COLUMNS, RAW_UNITS, Samples

SCHEMA_VERSION = 3
READABLE_SCHEMA_VERSIONS = (1, 2, 3)
FACTORS = ("stored", "recomputed")
META_KEY = "__meta_json__"
KIND_DATASET = "residual_dataset"
KIND_MODEL = "residual_gp"

_MODEL_ARRAYS = (
    "x_mean",
    "x_scale",
    "y_mean",
    "y_scale",
    "x_train",
    "alpha",
    "chol",
    "length_scales",
    "signal_variance",
    "noise_variance",
    "log_marginal_likelihood",
)
_SUBSET_ARRAYS = ("subset_idx", "subset_linv", "subset_residual")
_INT_ARRAYS = ("subset_idx",)
_DATASET_ARRAYS = ("features", "targets", "raw", "training_wheel")
_TRUE_RAW = "raw_true"  # a sensor data set's true-state rows (module docstring)


class LearningFileError(ValueError):
    """A data set or model file that cannot be used; the message is one line naming it."""


def file_digest(path: str | os.PathLike[str]) -> str:
    """``sha256:<hex>`` of a file's bytes (provenance: which data file a model came from)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


# -- writing ----------------------------------------------------------------------------------
def _content_hash(arrays: dict[str, np.ndarray]) -> str:
    return array_digest(*(arrays[k] for k in sorted(arrays)))


def _atomic_savez(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Path:
    meta = dict(meta, content_hash=_content_hash(arrays))
    payload = dict(arrays)
    payload[META_KEY] = np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), np.uint8)
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp_name = tempfile.mkstemp(dir=directory, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, allow_pickle=False, **payload)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp_name, 0o644)  # mkstemp makes 0600; data files are meant to be shared
        os.replace(tmp_name, path)
    except BaseException:
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
        raise
    try:  # make the rename itself durable; not every filesystem allows fsync on a directory
        dir_fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass
    return path


def save_dataset(path: str | os.PathLike[str], dataset: ResidualDataset) -> Path:
    """Write ``dataset`` atomically to ``path`` (see module docstring for the format)."""
    fs = dataset.feature_set
    arrays = {
        "features": np.ascontiguousarray(dataset.features, dtype=np.float64),
        "targets": np.ascontiguousarray(dataset.targets, dtype=np.float64),
        "raw": np.ascontiguousarray(dataset.samples.data, dtype=np.float64),
        "training_wheel": np.ascontiguousarray(dataset.training_wheel, dtype=np.bool_),
    }
    if dataset.true_samples is not None:
        arrays[_TRUE_RAW] = np.ascontiguousarray(dataset.true_samples.data, dtype=np.float64)
    meta = {
        "schema_version": SCHEMA_VERSION,
        "kind": KIND_DATASET,
        "feature_set": fs.name,
        "feature_names": list(fs.columns),
        "target_names": list(TARGET_NAMES),
        "raw_names": list(RAW_COLUMNS),
        "units": {
            "features": list(fs.units),
            "targets": list(TARGET_UNITS),
            "raw": [RAW_UNITS[c] for c in RAW_COLUMNS],
        },
        "nominal_variant": dataset.nominal_variant,
        "nominal_params": asdict(dataset.nominal_params),
        "info": dict(dataset.info),
        "seeds": [int(s) for s in dataset.seeds],
        "model_hash": dataset.model_hash,
        "source": dataset.source,
        "n_samples": len(dataset),
        "targets": dataset.target_source,
        "true_raw": dataset.true_samples is not None,
    }
    return _atomic_savez(Path(path), arrays, meta)


def save_model(
    path: str | os.PathLike[str],
    model: ResidualGP,
    *,
    store_factors: bool = True,
    subset_size: int | None = DEFAULT_SUBSET,
) -> Path:
    """Write ``model`` atomically to ``path`` (see module docstring for the format).

    ``store_factors=False`` leaves the Cholesky factors out (``factors = "recomputed"``):
    the file holds O(N d) instead of O(N^2) numbers (the shipped default GP uses it).
    ``subset_size`` m < N also stores the ``"subset"`` variance's factors for m points (the
    model's own if it has them for that m, else computed from the factors a load of this
    file will give); None leaves them out."""
    names = _MODEL_ARRAYS if store_factors else tuple(k for k in _MODEL_ARRAYS if k != "chol")
    arrays = {
        k: np.ascontiguousarray(model.cholesky() if k == "chol" else getattr(model, k),
                                dtype=np.float64)
        for k in names
    }  # fmt: skip
    sub = _subset_to_store(model, store_factors, subset_size)
    if sub is not None:
        arrays["subset_idx"] = np.ascontiguousarray(sub.idx, dtype=np.int64)
        arrays["subset_linv"] = np.ascontiguousarray(sub.linv, dtype=np.float64)
        arrays["subset_residual"] = np.ascontiguousarray(sub.residual, dtype=np.float64)
    meta = {
        "subset": None if sub is None else sub.size,
        "factors": "stored" if store_factors else "recomputed",
        "schema_version": SCHEMA_VERSION,
        "kind": KIND_MODEL,
        "feature_set": model.feature_set,
        "feature_names": list(model.feature_names),
        "output_names": list(model.output_names),
        "nominal_variant": model.nominal_variant,
        "jitter": float(model.jitter),
        "metadata": model.metadata.to_json_dict(),
    }
    return _atomic_savez(Path(path), arrays, meta)


def _subset_to_store(
    model: ResidualGP, store_factors: bool, subset_size: int | None
) -> SubsetFactors | None:
    """The subset factors a file of ``model`` carries: computed from the Cholesky factors a
    load will see (the stored ones, or ``cholesky_factors`` rebuilt as on load), so that the
    file predicts exactly as if the loader had computed them itself."""
    if subset_size is None or subset_size >= model.n_train:
        return None
    if model.subset is not None and model.subset.size == subset_size:
        return model.subset
    from learning.predictor import subset_factors

    as_loaded = model if store_factors else replace(model, chol=None, subset=None)
    return subset_factors(as_loaded, subset_size)


# -- reading ----------------------------------------------------------------------------------
def _fail(path: Path, problem: str) -> LearningFileError:
    return LearningFileError(f"{path}: {' '.join(problem.split())}")


def _read_npz(path: Path, kind: str, names: tuple[str, ...]) -> tuple[dict[str, np.ndarray], dict]:
    """Read every array of ``path`` (no pickle), check keys, meta, dtypes, finiteness, hash."""
    if not path.exists():
        raise _fail(path, "no such file")
    if not path.is_file():
        raise _fail(path, "not a regular file")
    if path.stat().st_size == 0:
        raise _fail(path, "empty file")
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise _fail(path, "a bare .npy array, not an .npz archive")
        with loaded as npz:
            arrays = {k: npz[k] for k in npz.files}
    except LearningFileError:
        raise
    except ValueError as exc:
        msg = str(exc)
        if "Object arrays" in msg:
            raise _fail(path, "contains an object array (pickle refused)") from None
        if "pickle" in msg:  # np.load's verdict on anything that is neither .npy nor zip
            raise _fail(
                path, "not an .npz archive (unrecognised or pickled content, pickle refused)"
            ) from None
        raise _fail(path, f"not a readable .npz archive ({msg})") from None
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, KeyError) as exc:
        raise _fail(
            path, f"corrupt or truncated .npz archive ({type(exc).__name__}: {exc})"
        ) from None

    if META_KEY not in arrays:
        raise _fail(path, f"no {META_KEY} entry: not a skistunt {kind} file")
    raw_meta = arrays.pop(META_KEY)
    if raw_meta.dtype != np.uint8 or raw_meta.ndim != 1:
        raise _fail(
            path, f"{META_KEY} must be a 1-D uint8 array, got {raw_meta.dtype} {raw_meta.shape}"
        )
    try:
        meta = json.loads(raw_meta.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _fail(path, f"metadata is not valid UTF-8 JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise _fail(path, "metadata is not a JSON object")
    if meta.get("kind") != kind:
        raise _fail(path, f"holds kind {meta.get('kind')!r}, expected {kind!r}")
    if meta.get("schema_version") not in READABLE_SCHEMA_VERSIONS:
        raise _fail(
            path,
            f"schema version {meta.get('schema_version')!r}, this code reads "
            f"{', '.join(map(str, READABLE_SCHEMA_VERSIONS))}",
        )
    if kind == KIND_MODEL and meta.get("factors", "stored") == "recomputed":
        names = tuple(k for k in names if k != "chol")
    if kind == KIND_MODEL and meta.get("subset") is not None:
        names = (*names, *_SUBSET_ARRAYS)
    if kind == KIND_DATASET and not isinstance(meta.get("true_raw", False), bool):
        raise _fail(path, "metadata 'true_raw' must be true or false")
    if kind == KIND_DATASET and meta.get("true_raw") is True:
        names = (*names, _TRUE_RAW)
    missing = [k for k in names if k not in arrays]
    extra = sorted(set(arrays) - set(names))
    if missing or extra:
        parts = ([f"missing arrays {missing}"] if missing else []) + (
            [f"unexpected arrays {extra}"] if extra else []
        )
        raise _fail(path, ", ".join(parts))
    for k, a in arrays.items():
        want = np.bool_ if k == "training_wheel" else np.int64 if k in _INT_ARRAYS else np.float64
        if a.dtype != want:
            raise _fail(path, f"array {k!r} has dtype {a.dtype}, expected {np.dtype(want)}")
        if want is np.float64 and not np.all(np.isfinite(a)):
            raise _fail(path, f"array {k!r} contains NaN or inf")
    if meta.get("content_hash") != _content_hash(arrays):
        raise _fail(path, "content hash mismatch (arrays were modified or damaged)")
    return arrays, meta


def _need(path: Path, meta: dict, key: str, typ: type | tuple[type, ...]) -> Any:
    if key not in meta:
        raise _fail(path, f"metadata has no {key!r}")
    value = meta[key]
    types = typ if isinstance(typ, tuple) else (typ,)
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
        raise _fail(path, f"metadata {key!r} has type {type(value).__name__}")
    return value


def _shape(path: Path, arrays: dict[str, np.ndarray], name: str, shape: tuple[int, ...]) -> None:
    if arrays[name].shape != shape:
        raise _fail(path, f"array {name!r} has shape {arrays[name].shape}, expected {shape}")


def _feature_names(path: Path, meta: dict) -> tuple[str, tuple[str, ...]]:
    fs_name = _need(path, meta, "feature_set", str)
    names = tuple(_need(path, meta, "feature_names", list))
    try:
        fs = get_feature_set(fs_name)
    except ValueError as exc:
        raise _fail(path, str(exc)) from None
    if names != fs.columns:
        raise _fail(path, f"feature names {list(names)} do not match feature set {fs_name!r}")
    return fs_name, names


def _variant(path: Path, meta: dict) -> str:
    variant = _need(path, meta, "nominal_variant", str)
    if variant not in NOMINAL_VARIANTS:
        raise _fail(path, f"unknown nominal variant {variant!r}")
    return variant


def load_dataset(path: str | os.PathLike[str]) -> ResidualDataset:
    """Read and validate a data set written by :func:`save_dataset`."""
    p = Path(path)
    arrays, meta = _read_npz(p, KIND_DATASET, _DATASET_ARRAYS)
    fs_name, names = _feature_names(p, meta)
    variant = _variant(p, meta)
    if tuple(_need(p, meta, "target_names", list)) != TARGET_NAMES:
        raise _fail(p, f"target names must be {list(TARGET_NAMES)}")
    if tuple(_need(p, meta, "raw_names", list)) != RAW_COLUMNS:
        raise _fail(p, "raw column names differ from this schema's RAW_COLUMNS")
    if arrays["features"].ndim != 2:
        raise _fail(p, f"array 'features' must be 2-D, got shape {arrays['features'].shape}")
    n = arrays["features"].shape[0]
    _shape(p, arrays, "features", (n, len(names)))
    _shape(p, arrays, "targets", (n, 3))
    _shape(p, arrays, "raw", (n, len(RAW_COLUMNS)))
    _shape(p, arrays, "training_wheel", (n,))
    targets = _need(p, meta, "targets", str) if "targets" in meta else "true"  # before: true
    try:
        check_target_source(targets)
    except ValueError as exc:
        raise _fail(p, str(exc)) from None
    true_raw = arrays.get(_TRUE_RAW)
    if true_raw is not None:
        _shape(p, arrays, _TRUE_RAW, (n, len(RAW_COLUMNS)))
    params_dict = _need(p, meta, "nominal_params", dict)
    info = _need(p, meta, "info", dict) if "info" in meta else {}  # v1 files have none
    seeds = _need(p, meta, "seeds", list)
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise _fail(p, "metadata 'seeds' must be a list of integers")
    try:
        params = TruckParams(**params_dict)
        return ResidualDataset(
            feature_set=get_feature_set(fs_name),
            features=arrays["features"],
            targets=arrays["targets"],
            samples=Samples(arrays["raw"], arrays["training_wheel"]),
            nominal_variant=variant,  # type: ignore[arg-type]
            nominal_params=params,
            seeds=tuple(seeds),
            model_hash=str(_need(p, meta, "model_hash", str)),
            source=str(_need(p, meta, "source", str)),
            info=info,
            target_source=targets,  # type: ignore[arg-type]
            true_samples=None if true_raw is None else Samples(true_raw, arrays["training_wheel"]),
        )
    except (TypeError, ValueError) as exc:
        raise _fail(p, f"inconsistent contents ({exc})") from None


def load_model(path: str | os.PathLike[str]) -> ResidualGP:
    """Read and validate a GP model written by :func:`save_model`."""
    p = Path(path)
    arrays, meta = _read_npz(p, KIND_MODEL, _MODEL_ARRAYS)
    fs_name, names = _feature_names(p, meta)
    variant = _variant(p, meta)
    if tuple(_need(p, meta, "output_names", list)) != TARGET_NAMES:
        raise _fail(p, f"output names must be {list(TARGET_NAMES)}")
    jitter = float(_need(p, meta, "jitter", (int, float)))
    if arrays["x_train"].ndim != 2:
        raise _fail(p, f"array 'x_train' must be 2-D, got shape {arrays['x_train'].shape}")
    n, d = arrays["x_train"].shape
    if d != len(names):
        raise _fail(p, f"x_train has {d} columns for {len(names)} feature names")
    for name, shape in model_array_shapes(n, d).items():
        if name in arrays:  # chol is absent when the factors are rebuilt below
            _shape(p, arrays, name, shape)
    for name in ("x_scale", "y_scale", "length_scales", "signal_variance", "noise_variance"):
        if not np.all(arrays[name] > 0):
            raise _fail(p, f"array {name!r} must be > 0")
    factors = meta.get("factors", "stored")
    if factors not in FACTORS:
        raise _fail(p, f"metadata 'factors' is {factors!r}, expected one of {list(FACTORS)}")
    m = meta.get("subset")
    if m is not None and (not isinstance(m, int) or isinstance(m, bool) or not 0 < m < n):
        raise _fail(p, f"metadata 'subset' is {m!r}, expected null or an integer in (0, {n})")
    if m is not None and arrays["subset_idx"].shape != (3, m):
        raise _fail(
            p, f"array 'subset_idx' has shape {arrays['subset_idx'].shape}, expected {(3, m)}"
        )
    chol = arrays.get("chol")
    if chol is not None:
        if not np.all(np.diagonal(chol, axis1=1, axis2=2) > 0):
            raise _fail(p, "Cholesky factors must have a positive diagonal")
        if np.any(np.triu(chol, k=1)):
            raise _fail(p, "Cholesky factors must be lower triangular")
    try:
        metadata = GPMetadata.from_json_dict(_need(p, meta, "metadata", dict))
        subset = None
        if m is not None:
            subset = SubsetFactors(arrays["subset_idx"], arrays["subset_linv"],
                                   arrays["subset_residual"])  # fmt: skip
        model = ResidualGP(
            feature_set=fs_name,
            feature_names=names,
            output_names=TARGET_NAMES,
            nominal_variant=variant,  # type: ignore[arg-type]
            jitter=jitter,
            metadata=metadata,
            subset=subset,
            **{k: arrays[k] for k in _MODEL_ARRAYS if k in arrays},
        )
        model.check_subset()
    except (TypeError, ValueError, KeyError) as exc:
        raise _fail(p, f"inconsistent contents ({exc})") from None
    if model.chol is None and model.subset is None:
        # no subset factors (v1, v2, subset_size=None): every variance mode needs the full
        # factors, so rebuild them now, where a broken file is reported as such
        try:
            model.cholesky()
        except ValueError as exc:
            raise _fail(p, str(exc)) from None
    return model


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The JSON metadata of a data set or model file (after full validation of the file)."""
    p = Path(path)
    kind = KIND_DATASET
    try:  # peek at the kind; any problem is reported by the full reader below
        with np.load(p, allow_pickle=False) as npz:
            if json.loads(npz[META_KEY].tobytes().decode("utf-8")).get("kind") == KIND_MODEL:
                kind = KIND_MODEL
    except Exception:
        pass
    names = _MODEL_ARRAYS if kind == KIND_MODEL else _DATASET_ARRAYS
    return _read_npz(p, kind, names)[1]
