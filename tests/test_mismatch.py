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
