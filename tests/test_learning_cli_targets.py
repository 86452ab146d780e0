"""``skistunt collect --targets true|sensor`` through the file's metadata to train and evaluate."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from learning.io import load_dataset, load_model, read_metadata
from scenarios.cli import main


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _collect(path: Path, *extra: str) -> Path:
    argv = ["collect", "--plant", "twin", "--randomize", "--samples", "60", "--seed", "4",
            "--episode-s", "2", "--quiet", "--out", str(path), *extra]  # fmt: skip
    assert main(argv) == 0
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("targets")
    sensor = _collect(d / "sensor.npz", "--targets", "sensor", "--sensor-noise", "1")
    true = _collect(d / "true.npz")
    model = d / "gp.npz"
    argv = ["train", str(sensor), "--max-samples", "40", "--quiet", "--out", str(model)]
    assert main(argv) == 0
    return {"sensor": sensor, "true": true, "model": model, "dir": d}


def test_the_target_source_round_trips_through_the_file(files: dict[str, Path]) -> None:
    meta = read_metadata(files["sensor"])
    assert meta["targets"] == "sensor" and meta["true_raw"] is True
    assert meta["info"]["targets"] == "sensor" and meta["info"]["sensor_noise"] == 1.0
    assert meta["info"]["sensor_filter"]["planar"] == "accelerometer"
    assert "--targets sensor" in meta["info"]["command"]
    ds = load_dataset(files["sensor"])
    assert ds.target_source == "sensor" and ds.true_samples is not None
    # the default stays the true state, without a second set of rows
    meta = read_metadata(files["true"])
    assert meta["targets"] == "true" and meta["true_raw"] is False
    assert meta["info"]["sensor_noise"] == 0.0 and "sensor_filter" not in meta["info"]
    assert load_dataset(files["true"]).true_samples is None


def test_train_and_evaluate_use_the_files_targets_or_the_chosen_ones(
    capsys: pytest.CaptureFixture[str], files: dict[str, Path]
) -> None:
    model = load_model(files["model"])
    assert model.metadata.extra["targets"] == "sensor"
    report = json.loads(files["model"].with_name("gp.report.json").read_text())
    assert report["targets"] == "sensor"
    scores = {}
    for targets in ("sensor", "true"):
        code, out, _ = run(capsys, "evaluate", str(files["model"]), str(files["sensor"]),
                           "--targets", targets, "--json")  # fmt: skip
        assert code == 0 and f"{targets} targets (the GP's: sensor)" in out
        scores[targets] = json.loads(out.strip().splitlines()[-1])
    # the same rows, two sets of targets: the nominal model's error differs between them
    assert scores["sensor"]["roll_dd"]["n"] == scores["true"]["roll_dd"]["n"]
    assert scores["sensor"]["roll_dd"]["rmse_nominal"] != scores["true"]["roll_dd"]["rmse_nominal"]
    code, out, _ = run(capsys, "evaluate", str(files["model"]), str(files["sensor"]))
    assert code == 0 and "sensor targets" in out
    # a GP of the sensor file's true-state rows
    true_model = files["dir"] / "gp-true.npz"
    code, _, _ = run(capsys, "train", str(files["sensor"]), "--targets", "true",
                     "--max-samples", "40", "--quiet", "--out", str(true_model))  # fmt: skip
    assert code == 0 and load_model(true_model).metadata.extra["targets"] == "true"


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["collect", "--targets", "gps"], "invalid choice"),
        (["collect", "--sensor-noise", "-1"], "--sensor-noise"),
        (["collect", "--sensor-noise", "nan"], "--sensor-noise"),
        (["collect", "--sensor-noise", "lots"], "--sensor-noise"),
        (["collect", "--planar", "kinematic"], "--planar needs --targets sensor"),
        (["collect", "--plant", "analytic", "--targets", "sensor"], "need --plant twin"),
        (["collect", "--policy", "twin-obstacle", "--targets", "sensor"], "excitation runs"),
        (["evaluate", "MODEL", "TRUE", "--targets", "sensor"], "true-state targets only"),
        (["evaluate", "MODEL", "TRUE", "--targets", "both"], "invalid choice"),
        (["train", "SENSOR", "TRUE", "--out", "OUT"], "pass --targets"),
        (["train", "TRUE", "--targets", "sensor", "--out", "OUT"], "true-state targets only"),
    ],
)
def test_bad_target_options_exit_2_with_one_line(
    capsys: pytest.CaptureFixture[str], files: dict[str, Path], argv: list[str], needle: str
) -> None:
    names = {"MODEL": files["model"], "TRUE": files["true"], "SENSOR": files["sensor"],
             "OUT": files["dir"] / "never.npz"}  # fmt: skip
    argv = [str(names.get(a, a)) for a in argv]
    if argv[0] == "collect":
        argv += ["--out", str(files["dir"] / "never.npz")]
    code, out, err = run(capsys, *argv)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err
    assert not (files["dir"] / "never.npz").exists()
