"""Feature sets, residual targets and the synthetic paper plant (no GP fitting here)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from control import nominal
from control.params import TruckParams
from learning.dataset import make_dataset, synthetic_dataset
from learning.features import CAUSAL, FEATURE_SETS, PAPER, FeatureSet, get_feature_set
from learning.residuals import (
    TARGET_NAMES,
    nominal_accelerations,
    nominal_from_samples,
    residual_targets,
)
from learning.samples import RAW_COLUMNS, Samples
from learning.synthetic import ExcitationRanges, generate_excitation, paper_plant_accelerations

P_NOM = TruckParams.paper_nominal()
P_TRUE = TruckParams.paper_table1()


def test_feature_sets_are_documented_column_lists() -> None:
    assert CAUSAL.columns == ("x_dot", "y_dot", "roll", "roll_rate", "steer", "speed", "steer_rate")
    assert PAPER.columns == (
        "x_dot", "y_dot", "x_dd", "y_dd", "roll", "roll_rate", "roll_dd", "steer", "speed"
    )  # fmt: skip
    assert PAPER.leaks_target and not CAUSAL.leaks_target
    assert get_feature_set("causal") is CAUSAL
    with pytest.raises(ValueError, match="unknown feature set"):
        get_feature_set("nope")
    with pytest.raises(ValueError, match="unknown columns"):
        FeatureSet("bad", ("roll", "x_ddd"))


@pytest.mark.parametrize("name", sorted(FEATURE_SETS))
def test_roll_jacobian_is_unit_vector_at_roll(name: str) -> None:
    fs = FEATURE_SETS[name]
    e = fs.roll_jacobian()
    assert e.shape == (fs.dim,)
    assert e[fs.index("roll")] == 1.0 and np.sum(np.abs(e)) == 1.0
    # consistent with a finite difference of the feature builder in roll (others held fixed)
    s = generate_excitation(5, 3)
    cols = s.columns()
    bumped = dict(cols, roll=cols["roll"] + 1e-3)
    fd = (fs.build_from_columns(bumped) - fs.build_from_columns(cols)) / 1e-3
    np.testing.assert_allclose(fd, np.tile(e, (5, 1)), atol=1e-9)


def test_build_matches_vector_and_columns() -> None:
    s = generate_excitation(7, 1)
    X = CAUSAL.build(s)
    assert X.shape == (7, 7)
    row = {c: float(s[c][2]) for c in RAW_COLUMNS}
    np.testing.assert_array_equal(CAUSAL.vector(**row), X[2])
    np.testing.assert_array_equal(CAUSAL.build_from_columns(s.columns()), X)
    with pytest.raises(KeyError):
        CAUSAL.vector(roll=0.0)


def test_samples_validation() -> None:
    with pytest.raises(ValueError, match="missing required"):
        Samples.from_columns({"roll": np.zeros(3)})
    cols = generate_excitation(3, 0).columns()
    with pytest.raises(ValueError, match="unknown raw columns"):
        Samples.from_columns({**cols, "rol": np.zeros(3)})
    bad = dict(cols, roll=np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="NaN"):
        Samples.from_columns(bad)


def _scalar_nominal(p: TruckParams, s: Samples, i: int, extended: bool) -> np.ndarray:
    v, yaw, roll = s["speed"][i], s["yaw"][i], s["roll"][i]
    u_yaw = nominal.yaw_rate_from_steer(p, v, s["steer"][i], roll)
    a = nominal.accelerations(p, v, yaw, roll, s["speed_rate"][i], u_yaw)
    if extended:
        yaw_dd = nominal.yaw_accel(
            p, v, s["speed_rate"][i], s["steer"][i], s["steer_rate"][i], roll, s["roll_rate"][i]
        )
        a[2] += nominal.yaw_accel_roll_term(p, roll, yaw_dd)
    return a


@pytest.mark.parametrize("variant", ["simplified", "extended"])
def test_vectorised_nominal_matches_control_nominal(variant: str) -> None:
    s = generate_excitation(20, 5)
    A = nominal_from_samples(P_TRUE, s, variant)  # type: ignore[arg-type]
    assert A.shape == (20, 3)
    for i in range(20):
        np.testing.assert_allclose(
            A[i], _scalar_nominal(P_TRUE, s, i, variant == "extended"), rtol=1e-12, atol=1e-12
        )


@pytest.mark.parametrize("variant", ["simplified", "extended"])
def test_residual_of_nominal_against_itself_is_zero(variant: str) -> None:
    s = generate_excitation(50, 2)
    acc = nominal_from_samples(P_NOM, s, variant)  # type: ignore[arg-type]
    cols = dict(s.columns(), x_dd=acc[:, 0], y_dd=acc[:, 1], roll_dd=acc[:, 2])
    selfmade = Samples.from_columns(cols)
    r = residual_targets(P_NOM, selfmade, variant)  # type: ignore[arg-type]
    np.testing.assert_allclose(r, 0.0, atol=1e-12)


def test_extended_term_vanishes_without_rates() -> None:
    s = generate_excitation(30, 4)
    kw = {
        "speed": s["speed"], "yaw": s["yaw"], "roll": s["roll"], "steer": s["steer"],
        "roll_rate": np.zeros(30), "steer_rate": np.zeros(30), "speed_rate": np.zeros(30),
    }  # fmt: skip
    simp = nominal_accelerations(P_NOM, variant="simplified", **kw)
    ext = nominal_accelerations(P_NOM, variant="extended", **kw)
    np.testing.assert_allclose(ext, simp, atol=1e-12)
    # ... and does not vanish with them (the term exists)
    kw["steer_rate"] = np.ones(30)
    ext = nominal_accelerations(P_NOM, variant="extended", **kw)
    assert np.min(np.abs(ext[:, 2] - simp[:, 2])) > 1e-3
    np.testing.assert_array_equal(ext[:, :2], simp[:, :2])  # planar part unchanged


def test_paper_plant_without_unmodelled_terms_is_the_nominal_model() -> None:
    s = generate_excitation(40, 6)
    u_v = s["speed_rate"]
    u_yaw = np.array(
        [
            nominal.yaw_rate_from_steer(P_NOM, v, d, r)
            for v, d, r in zip(s["speed"], s["steer"], s["roll"], strict=True)
        ]
    )
    acc = paper_plant_accelerations(
        P_NOM, speed=s["speed"], yaw=s["yaw"], roll=s["roll"], roll_rate=np.zeros(40),
        u_v=u_v, u_yaw=u_yaw,
    )  # fmt: skip
    # with roll_rate = 0 only f_ux, f_uy and 0.25 v^2 sin(roll) remain
    v, yaw, roll = s["speed"], s["yaw"], s["roll"]
    fu = np.column_stack(
        [0.5 * v * np.cos(yaw) ** 2 * np.sin(yaw), 0.5 * v * np.cos(yaw) * np.sin(yaw),
         0.25 * v**2 * np.sin(roll)]
    )  # fmt: skip
    nom = nominal_accelerations(
        P_NOM, speed=v, yaw=yaw, roll=roll, roll_rate=np.zeros(40), steer=s["steer"],
        steer_rate=s["steer_rate"], speed_rate=u_v,
    )  # fmt: skip
    np.testing.assert_allclose(acc - fu, nom, rtol=1e-12, atol=1e-12)


def test_synthetic_residual_is_the_papers_unmodelled_dynamics() -> None:
    ds = synthetic_dataset(200, 11)
    s = ds.samples
    v, yaw, roll, rr = s["speed"], s["yaw"], s["roll"], s["roll_rate"]
    u_yaw = v * np.tan(s["steer"]) / (P_NOM.wheelbase * np.cos(roll + P_NOM.phi_g))
    mlg = P_NOM.mass * P_NOM.l_g
    expect = np.column_stack(
        [
            0.5 * v * np.cos(yaw) ** 2 * np.sin(yaw),
            0.5 * v * np.cos(yaw) * np.sin(yaw),
            (1 / 1.35 - 1.0) * (mlg * 9.81 * np.sin(roll) + mlg * v * np.cos(roll) * u_yaw)
            + 0.25 * v**2 * np.sin(roll)
            - 0.25 * rr,
        ]
    )
    np.testing.assert_allclose(ds.targets, expect, rtol=1e-10, atol=1e-10)
    assert ds.targets.shape == (200, 3) and ds.features.shape == (200, CAUSAL.dim)


def test_excitation_ranges_seeding_and_noise() -> None:
    r = ExcitationRanges()
    a = generate_excitation(500, 7)
    b = generate_excitation(500, 7)
    c = generate_excitation(500, 8)
    np.testing.assert_array_equal(a.data, b.data)
    assert not np.array_equal(a.data, c.data)
    assert a["speed"].min() >= r.speed[0] and a["speed"].max() <= r.speed[1]
    assert np.degrees(a["roll"]).min() >= -15 and np.degrees(a["roll"]).max() <= 10
    assert np.degrees(np.abs(a["steer"])).max() <= 30
    np.testing.assert_allclose(a["x_dot"], a["speed"] * np.cos(a["yaw"]))
    noisy = generate_excitation(500, 7, noise_std=(0.1, 0.1, 0.5))
    d = noisy.data - a.data
    std = [np.std(d[:, RAW_COLUMNS.index(c)]) for c in TARGET_NAMES]
    np.testing.assert_allclose(std, [0.1, 0.1, 0.5], rtol=0.15)
    with pytest.raises(ValueError):
        ExcitationRanges(speed=(0.0, 1.0))


def test_dataset_refeaturise_and_training_wheel_filter() -> None:
    s = generate_excitation(20, 1)
    tw = np.zeros(20, dtype=bool)
    tw[:5] = True
    s = Samples(s.data, tw)
    ds = make_dataset(s, P_NOM, feature_set="causal")
    paper = ds.with_feature_set("paper")
    assert paper.features.shape == (20, 9)
    np.testing.assert_array_equal(paper.targets, ds.targets)
    np.testing.assert_array_equal(paper.features[:, PAPER.index("roll_dd")], s["roll_dd"])
    assert len(ds.without_training_wheel()) == 15
    assert math.isfinite(float(np.sum(ds.targets)))


def test_samples_from_records_with_duck_typed_records() -> None:
    from types import SimpleNamespace as NS

    from learning.samples import samples_from_records

    t = np.arange(5) * 0.02
    steer = np.array([0.0, 0.01, 0.03, 0.03, 0.02])
    speed = np.array([2.0, 2.02, 2.04, 2.04, 2.0])
    states = [
        NS(t=t[i], x=0.0, y=0.0, yaw=0.1, roll=0.01, roll_rate=0.0, speed=speed[i],
           steer=steer[i], yaw_rate=0.0, x_dot=speed[i], y_dot=0.0)
        for i in range(5)
    ]  # fmt: skip
    cmds = [NS(speed=2.0, steer=0.05)] * 5
    accs = [NS(x_dd=1.0, y_dd=2.0, roll_dd=3.0)] * 5
    s = samples_from_records(states, cmds, accs, training_wheel=np.array([0, 0, 1, 0, 0], bool))
    np.testing.assert_allclose(s["steer_rate"][1:], np.diff(steer) / 0.02)
    assert s["steer_rate"][0] == s["steer_rate"][1]
    np.testing.assert_allclose(s["speed_rate"][1:], np.diff(speed) / 0.02)
    np.testing.assert_array_equal(s["cmd_steer"], 0.05)
    np.testing.assert_array_equal(s["roll_dd"], 3.0)
    assert s.training_wheel.tolist() == [False, False, True, False, False]
    with pytest.raises(ValueError, match="differ in length"):
        samples_from_records(states, cmds[:4], accs)


@pytest.mark.parametrize("name", sorted(n for n, fs in FEATURE_SETS.items() if not fs.leaks_target))
def test_training_rows_and_a_query_from_the_same_observed_state_have_the_same_features(
    name: str,
) -> None:
    """The one feature function: a data set's row (``make_dataset``, from raw columns) and the
    controller's query (``control.residual.ResidualQuery`` of the same observed state and steer
    rate) give the same features bit for bit through ``FeatureSet.build_from_columns``."""
    from control.residual import ResidualQuery
    from control.types import TruckState

    fs = FEATURE_SETS[name]
    s = generate_excitation(6, 9)
    ds = make_dataset(s, P_NOM, feature_set=fs)
    for i in range(6):
        obs = TruckState(*(float(s[c][i]) for c in TruckState.field_names()))
        q = ResidualQuery.single(
            x_dot=obs.x_dot, y_dot=obs.y_dot, roll=obs.roll, roll_rate=obs.roll_rate,
            steer=obs.steer, speed=obs.speed, steer_rate=float(s["steer_rate"][i]),
        )  # fmt: skip
        np.testing.assert_array_equal(fs.build_from_columns(q), ds.features[i : i + 1])
    # a batch of queries is the batch of rows
    q = ResidualQuery(
        **{c: s[c] for c in ("x_dot", "y_dot", "roll", "roll_rate", "steer", "speed", "steer_rate")}
    )
    np.testing.assert_array_equal(fs.build_from_columns(q), ds.features)
    np.testing.assert_array_equal(fs.build_from_columns(s), fs.build_from_columns(s.columns()))
    if "steer_rate" in fs.columns:
        with pytest.raises(KeyError, match="needs columns"):
            fs.build_from_columns(TruckState(*np.zeros(11)))  # a state has no steer rate
