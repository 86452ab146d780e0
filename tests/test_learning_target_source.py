"""Data sets of sensor targets beside their true-state rows: pairing, swapping, files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from control.params import TruckParams
from learning import io as lio
from learning.dataset import MEASURED_COLUMNS, ResidualDataset, make_dataset
from learning.io import LearningFileError, load_dataset, read_metadata, save_dataset
from learning.residuals import residual_targets
from learning.samples import RAW_COLUMNS, Samples
from learning.synthetic import generate_excitation

P = TruckParams.paper_table1()


def _pair(n: int = 40) -> ResidualDataset:
    """A sensor set whose samples are the true ones plus measurement noise, flags shared."""
    true = generate_excitation(n, 3)
    tw = np.zeros(n, dtype=bool)
    tw[::9] = True
    true = Samples(true.data, tw)
    noisy = Samples(
        true.data + 1e-3 * np.random.default_rng(0).standard_normal(true.data.shape), tw
    )
    return make_dataset(noisy, P, target_source="sensor", true_samples=true, seeds=(1,), source="t")


def test_true_targets_of_a_sensor_set_are_the_true_accelerations_at_the_observation() -> None:
    """Scored against the truth as the controller uses the GP: features and the nominal
    model's state from the observation, accelerations and d v / dt from the true state."""
    ds = _pair()
    t = ds.with_targets("true")
    assert t.target_source == "true" and t.true_samples is None
    np.testing.assert_array_equal(t.features, ds.features)  # the observation's
    for c in RAW_COLUMNS:
        want = ds.true_samples if c in MEASURED_COLUMNS else ds.samples  # type: ignore[union-attr]
        np.testing.assert_array_equal(t.samples[c], want[c], err_msg=c)  # type: ignore[index]
    np.testing.assert_array_equal(t.targets, residual_targets(P, t.samples))
    assert ds.with_targets("sensor") is ds
    with pytest.raises(ValueError, match="true-state targets only"):
        t.with_targets("sensor")
    with pytest.raises(ValueError, match="unknown target source"):
        ds.with_targets("gps")  # type: ignore[arg-type]


def test_selecting_rows_keeps_the_pairs() -> None:
    ds = _pair()
    kept = ds.without_training_wheel()
    assert len(kept) == len(ds) - int(ds.training_wheel.sum())
    np.testing.assert_array_equal(
        kept.true_samples.data,  # type: ignore[union-attr]
        ds.true_samples.data[~ds.training_wheel],  # type: ignore[union-attr]
    )
    assert kept.with_feature_set("causal_body").true_samples is not None
    assert kept.with_nominal("extended").true_samples is not None


def test_inconsistent_pairs_are_refused() -> None:
    ds = _pair()
    with pytest.raises(ValueError, match="same rows"):
        make_dataset(
            ds.samples, P, target_source="sensor", true_samples=ds.true_samples.select(np.arange(5))
        )  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="belong to a sensor"):
        make_dataset(ds.samples, P, target_source="true", true_samples=ds.true_samples)


def test_file_round_trip_records_the_source(tmp_path: Path) -> None:
    ds = _pair()
    path = save_dataset(tmp_path / "s.npz", ds)
    back = load_dataset(path)
    assert back.target_source == "sensor"
    np.testing.assert_array_equal(back.true_samples.data, ds.true_samples.data)  # type: ignore[union-attr]
    meta = read_metadata(path)
    assert meta["targets"] == "sensor" and meta["true_raw"] is True
    # a real truck's sensor set has no true rows
    real = make_dataset(ds.samples, P, target_source="sensor")
    back = load_dataset(save_dataset(tmp_path / "r.npz", real))
    assert back.target_source == "sensor" and back.true_samples is None
    # a file written before the target source existed is a true-state set
    plain = save_dataset(tmp_path / "p.npz", make_dataset(ds.true_samples, P))  # type: ignore[arg-type]
    arrays, meta = lio._read_npz(plain, lio.KIND_DATASET, lio._DATASET_ARRAYS)
    for key in ("targets", "true_raw"):
        meta.pop(key)
    meta.pop("content_hash")
    old = lio._atomic_savez(tmp_path / "old.npz", arrays, meta)
    assert load_dataset(old).target_source == "true"


@pytest.mark.parametrize(
    ("change", "match"),
    [({"targets": "gps"}, "unknown target source"), ({"true_raw": "yes"}, "true_raw"),
     ({"targets": "true"}, "belong to a sensor")],
)  # fmt: skip
def test_bad_target_metadata_is_a_one_line_file_error(
    tmp_path: Path, change: dict, match: str
) -> None:
    path = save_dataset(tmp_path / "s.npz", _pair())
    arrays, meta = lio._read_npz(path, lio.KIND_DATASET, (*lio._DATASET_ARRAYS, "raw_true"))
    meta.pop("content_hash")
    bad = lio._atomic_savez(tmp_path / "bad.npz", arrays, {**meta, **change})
    with pytest.raises(LearningFileError, match=match) as err:
        load_dataset(bad)
    assert "\n" not in str(err.value) and str(bad) in str(err.value)
    json.dumps(meta)  # the metadata stays plain JSON
