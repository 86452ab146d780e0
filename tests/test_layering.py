"""The import rules of DESIGN.md section 3, checked on the source (not on what happens to be
imported at run time):

* ``control/`` imports nothing from ``twin/``, ``learning/``, ``scenarios/``, MuJoCo or rerun;
* ``twin/`` and ``learning/`` use only control's model modules and value types, never the
  controller's layers;
* only ``scenarios/recording.py`` imports rerun.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# what twin/ and learning/ may take from control/: the paper's model and the value types
CONTROL_MODEL_MODULES = {"control", "control.types", "control.params", "control.nominal", "control.residual"}


def _imports(path: Path) -> set[str]:
    """Every module a file imports (absolute names; ``from a import b`` gives a and a.b)."""
    tree = ast.parse(path.read_text(), str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package).glob("*.py"))


@pytest.mark.parametrize("path", _files("control"), ids=lambda p: p.name)
def test_control_imports_no_plant_learning_scenario_mujoco_or_rerun(path: Path) -> None:
    bad = {
        m for m in _imports(path)
        if m.split(".")[0] in {"twin", "learning", "scenarios", "mujoco", "rerun"}
    }  # fmt: skip
    assert not bad, f"{path.name} imports {sorted(bad)}"


@pytest.mark.parametrize("path", _files("twin") + _files("learning"), ids=lambda p: f"{p.parent.name}/{p.name}")
def test_twin_and_learning_use_only_controls_model_and_types(path: Path) -> None:
    taken = {m for m in _imports(path) if m.split(".")[0] == "control"}
    # "from control import nominal" lists control and control.nominal
    bad = {m for m in taken if m not in CONTROL_MODEL_MODULES and not any(
        m.startswith(ok + ".") and ok != "control" for ok in CONTROL_MODEL_MODULES)}  # fmt: skip
    assert not bad, f"{path.parent.name}/{path.name} imports the controller: {sorted(bad)}"


def test_only_the_recording_module_imports_rerun() -> None:
    users = [
        p.relative_to(ROOT).as_posix()
        for pkg in ("control", "twin", "learning", "scenarios")
        for p in _files(pkg)
        if any(m.split(".")[0] == "rerun" for m in _imports(p))
    ]
    assert users == ["scenarios/recording.py"]
