"""A residual-learning data set: features, targets and the raw samples they came from.

``ResidualDataset`` is what ``learning.io.save_dataset`` writes and what
``learning.gp.fit_dataset`` fits. Shapes: ``features`` (N, d), ``targets`` (N, 3) with
columns ``TARGET_NAMES`` = (x_dd, y_dd, roll_dd) [m/s^2, m/s^2, rad/s^2] (the planar pair
in the feature set's ``planar_frame``: world, or along and normal to the velocity),
``samples.data`` (N, len(RAW_COLUMNS)), ``samples.training_wheel`` (N,) bool.

Target source (``TargetSource``). ``"true"``: the raw columns come from the plant's true
state (``scenarios.excitation``'s central differences). ``"sensor"``: the state columns are
the plant's observation (what the controller queries with) and the accelerations come from
its raw sensors (``learning.sensors``), as a real truck gives them; such a set may carry
``true_samples``, the same rows from the true state, so one run can be scored on both
(``ResidualDataset.with_targets``: the observation's features against the true
accelerations).
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from control.params import TruckParams
from learning.features import DEFAULT_FEATURE_SET, FeatureSet, get_feature_set, velocity_direction
from learning.residuals import TARGET_NAMES, NominalVariant, check_variant, residual_targets
from learning.samples import RAW_COLUMNS, Samples

TargetSource = Literal["true", "sensor"]
TARGET_SOURCES: tuple[str, ...] = get_args(TargetSource)
# The frame of on-policy samples' state columns (``scenarios.onpolicy``): the plant's true
# state, or the observation the controller queries the GP with.
StateSource = Literal["true", "observed"]
STATE_SOURCES: tuple[str, ...] = get_args(StateSource)


def check_target_source(source: str) -> TargetSource:
    """Return ``source`` if known, else raise ``ValueError`` naming the known ones."""
    if source not in TARGET_SOURCES:
        raise ValueError(f"unknown target source {source!r}; known: {', '.join(TARGET_SOURCES)}")
    return source  # type: ignore[return-value]


# the columns a target source measures: the accelerations and the nominal model's u_v
MEASURED_COLUMNS: tuple[str, ...] = ("speed_rate", "x_dd", "y_dd", "roll_dd")


def true_accelerations_at(observed: Samples, true: Samples) -> Samples:
    """``observed``'s rows with ``MEASURED_COLUMNS`` taken from ``true`` (the same rows): the
    observed state and steer rate (features, nominal inputs), the true accelerations."""
    if len(observed) != len(true):
        raise ValueError(f"{len(observed)} observed rows against {len(true)} true ones")
    data = observed.data.copy()
    for c in MEASURED_COLUMNS:
        j = RAW_COLUMNS.index(c)
        data[:, j] = true.data[:, j]
    return Samples(data, observed.training_wheel)


def array_digest(*arrays: np.ndarray) -> str:
    """sha256 (hex) over dtype, shape and bytes of each array, in order."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class ResidualDataset:
    """Features and residual targets of ``N`` samples (see module docstring for shapes).

    ``nominal_params`` are the ``TruckParams`` the residual was computed against;
    ``seeds`` the seeds of whatever generated the data; ``model_hash`` identifies the plant
    model (e.g. sha256 of the MJCF, or ``"analytic-paper"``); ``source`` is free text;
    ``info`` free JSON-serialisable provenance (excitation settings, episodes, ...).
    ``target_source`` says where ``samples``' accelerations come from (module docstring); a
    ``"sensor"`` set may hold ``true_samples``: the same N rows (same flags) from the true
    state, every column true (the rows a true-target collect takes).
    """

    feature_set: FeatureSet
    features: np.ndarray
    targets: np.ndarray
    samples: Samples
    nominal_variant: NominalVariant
    nominal_params: TruckParams
    seeds: tuple[int, ...] = ()
    model_hash: str = ""
    source: str = ""
    target_names: tuple[str, ...] = field(default=TARGET_NAMES)
    info: dict[str, Any] = field(default_factory=dict)
    target_source: TargetSource = "true"
    true_samples: Samples | None = None

    def __post_init__(self) -> None:
        n = len(self.samples)
        check_variant(self.nominal_variant)
        check_target_source(self.target_source)
        if self.true_samples is not None:
            if self.target_source == "true":
                raise ValueError("true_samples belong to a sensor data set (its samples are true)")
            if len(self.true_samples) != n or not np.array_equal(
                self.true_samples.training_wheel, self.samples.training_wheel
            ):
                raise ValueError("true_samples must be the same rows as samples (length, flags)")
        if self.features.shape != (n, self.feature_set.dim):
            raise ValueError(
                f"features shape {self.features.shape} != ({n}, {self.feature_set.dim})"
            )
        if self.targets.shape != (n, 3):
            raise ValueError(f"targets shape {self.targets.shape} != ({n}, 3)")
        if tuple(self.target_names) != TARGET_NAMES:
            raise ValueError(f"target_names must be {TARGET_NAMES}, got {self.target_names}")
        if not (np.all(np.isfinite(self.features)) and np.all(np.isfinite(self.targets))):
            raise ValueError("features/targets contain NaN or inf")

    def __len__(self) -> int:
        return len(self.samples)

    @property
    def training_wheel(self) -> np.ndarray:
        return self.samples.training_wheel

    def digest(self) -> str:
        """Content hash of features, targets and raw samples (the ``data_hash`` of a fit)."""
        return array_digest(self.features, self.targets, self.samples.data, self.training_wheel)

    def select(self, index: np.ndarray) -> ResidualDataset:
        """Subset of rows (mask or integer index)."""
        return ResidualDataset(
            feature_set=self.feature_set,
            features=self.features[index],
            targets=self.targets[index],
            samples=self.samples.select(index),
            nominal_variant=self.nominal_variant,
            nominal_params=self.nominal_params,
            seeds=self.seeds,
            model_hash=self.model_hash,
            source=self.source,
            info=self.info,
            target_source=self.target_source,
            true_samples=None if self.true_samples is None else self.true_samples.select(index),
        )

    def without_training_wheel(self) -> ResidualDataset:
        """Drop samples where the outrigger touched (its force is in no model)."""
        return self.select(~self.training_wheel)

    def with_feature_set(self, feature_set: FeatureSet | str) -> ResidualDataset:
        """Same samples and targets, features rebuilt from the raw columns."""
        fs = get_feature_set(feature_set) if isinstance(feature_set, str) else feature_set
        return make_dataset(
            self.samples,
            self.nominal_params,
            feature_set=fs,
            nominal_variant=self.nominal_variant,
            seeds=self.seeds,
            model_hash=self.model_hash,
            source=self.source,
            info=self.info,
            target_source=self.target_source,
            true_samples=self.true_samples,
        )

    def with_nominal(
        self, variant: NominalVariant, params: TruckParams | None = None
    ) -> ResidualDataset:
        """Same samples and features, targets recomputed against another nominal model."""
        return make_dataset(
            self.samples,
            params or self.nominal_params,
            feature_set=self.feature_set,
            nominal_variant=variant,
            seeds=self.seeds,
            model_hash=self.model_hash,
            source=self.source,
            info=self.info,
            target_source=self.target_source,
            true_samples=self.true_samples,
        )

    def with_targets(self, source: TargetSource) -> ResidualDataset:
        """The data set scored against ``source``'s accelerations: itself if it is that
        source already; for ``"true"`` of a sensor set with ``true_samples``, the same rows
        with the true state's accelerations and d v / dt (``true_accelerations_at``): the
        features and the nominal model's state stay the observation, as the controller has
        them, so nominal + GP is scored against what the truck did. ``ValueError`` when the
        set lacks them."""
        check_target_source(source)
        if source == self.target_source:
            return self
        if source == "true" and self.true_samples is not None:
            return make_dataset(
                true_accelerations_at(self.samples, self.true_samples),
                self.nominal_params,
                feature_set=self.feature_set,
                nominal_variant=self.nominal_variant,
                seeds=self.seeds,
                model_hash=self.model_hash,
                source=self.source,
                info=self.info,
            )
        what = "true-state" if self.target_source == "true" else "sensor"
        raise ValueError(
            f"has {what} targets only (collect --targets sensor records the true ones beside)"
        )

    def params_dict(self) -> dict[str, float]:
        return asdict(self.nominal_params)


def make_dataset(
    samples: Samples,
    nominal_params: TruckParams,
    *,
    feature_set: FeatureSet | str = DEFAULT_FEATURE_SET,
    nominal_variant: NominalVariant = "simplified",
    seeds: tuple[int, ...] = (),
    model_hash: str = "",
    source: str = "",
    info: dict[str, Any] | None = None,
    target_source: TargetSource = "true",
    true_samples: Samples | None = None,
) -> ResidualDataset:
    """A data set of ``samples``: features by ``feature_set.build``, targets by
    ``learning.residuals.residual_targets`` against ``nominal_params`` (the same two
    functions whatever the ``target_source``), the planar pair in the feature set's frame
    (``FeatureSet.planar_from_world``)."""
    fs = get_feature_set(feature_set) if isinstance(feature_set, str) else feature_set
    world = residual_targets(nominal_params, samples, nominal_variant)
    return ResidualDataset(
        feature_set=fs,
        features=fs.build(samples),
        targets=fs.planar_from_world(velocity_direction(samples["x_dot"], samples["y_dot"]), world),
        samples=samples,
        nominal_variant=nominal_variant,
        nominal_params=nominal_params,
        seeds=tuple(int(s) for s in seeds),
        model_hash=model_hash,
        source=source,
        info=dict(info or {}),
        target_source=target_source,
        true_samples=true_samples,
    )


def synthetic_dataset(
    n: int,
    seed: int,
    *,
    feature_set: FeatureSet | str = DEFAULT_FEATURE_SET,
    nominal_variant: NominalVariant = "simplified",
    noise_std: tuple[float, float, float] | None = None,
) -> ResidualDataset:
    """Excitation data on the paper's plant (``learning.synthetic``) against the paper's
    nominal model (J_t = 1): the paper's own GP training setup."""
    from learning.synthetic import generate_excitation

    samples = generate_excitation(n, seed, noise_std=noise_std)
    return make_dataset(
        samples,
        TruckParams.paper_nominal(),
        feature_set=feature_set,
        nominal_variant=nominal_variant,
        seeds=(seed,),
        model_hash="analytic-paper",
        source=f"learning.synthetic.generate_excitation(n={n}, seed={seed}, noise_std={noise_std})",
    )
