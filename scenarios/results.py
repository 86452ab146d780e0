"""Result files of a run, written atomically.

Every file is written to a temporary file in the same directory, flushed, fsync'ed and
moved into place with ``os.replace``: a reader (or a crash, or Ctrl-C) never sees half a
file, and an older complete file survives a failed rewrite. :func:`write_run` can be
called repeatedly (the runner calls it again on interrupt); each call replaces the set.

Files of a run directory:

* ``summary.json`` – the metrics of ``scenarios.metrics.summarize``; sorted keys,
  NaN/inf written as ``null``. Written last, so its presence marks a complete record.
* ``trajectory.npz`` – one 1-D array per column (float64 or bool, equal length, one row
  per control cycle); load with ``np.load(path, allow_pickle=False)`` or
  :func:`read_trajectory`.
* ``trajectory.csv`` – the same columns, header row, bools as 0/1, NaN as ``nan``.
* ``events.json`` – list of ``{"t": s, "kind": str, "detail": str}``.
* ``scenario.toml`` – the resolved scenario (every default filled in) as TOML, written
  by :func:`scenarios.spec.spec_to_toml`; ``skistunt run DIR/scenario.toml`` repeats it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

SUMMARY = "summary.json"
TRAJECTORY_NPZ = "trajectory.npz"
TRAJECTORY_CSV = "trajectory.csv"
EVENTS = "events.json"
SCENARIO = "scenario.toml"


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file in the same dir, fsync, replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; results and shipped models are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        # Also on KeyboardInterrupt: never leave temp files behind.
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)
    return path


def fsync_dir(directory: Path) -> None:
    # Makes the rename itself durable; not supported everywhere, hence best effort.
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Atomic UTF-8 text write."""
    return atomic_write_bytes(path, text.encode("utf-8"))


# --------------------------------------------------------------------------- JSON


def to_jsonable(obj: Any) -> Any:
    """Plain JSON values: numpy scalars/arrays to Python, NaN/inf to None, tuples to
    lists, Paths to str, dataclasses to dicts."""
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.ndarray):
        return [to_jsonable(x) for x in obj.tolist()]
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [to_jsonable(x) for x in obj]
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def dumps_json(obj: Any) -> str:
    """Sorted, indented JSON with NaN/inf as null (strict JSON, no NaN tokens)."""
    return json.dumps(to_jsonable(obj), sort_keys=True, indent=2, allow_nan=False) + "\n"


def write_summary(path: str | Path, summary: Mapping[str, Any]) -> Path:
    """Write ``summary.json`` atomically (sorted keys, NaN as null)."""
    return atomic_write_text(path, dumps_json(dict(summary)))


def read_summary(path: str | Path) -> dict[str, Any]:
    """Read a summary.json back."""
    return json.loads(Path(path).read_text("utf-8"))


def write_events(path: str | Path, events: Iterable[Any]) -> Path:
    """Write ``events.json``: a list of ``{"t", "kind", "detail"}`` objects. Accepts
    ``twin.interface.PlantEvent`` values or dicts."""
    rows = []
    for ev in events:
        d = dataclasses.asdict(ev) if dataclasses.is_dataclass(ev) else dict(ev)
        rows.append(d)
    return atomic_write_text(path, dumps_json(rows))


def read_events(path: str | Path) -> list[dict[str, Any]]:
    return json.loads(Path(path).read_text("utf-8"))


# --------------------------------------------------------------------------- trajectory


def check_trajectory(trajectory: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Columns as 1-D float64 or bool arrays of one length (ints become float64).

    Raises ValueError for object/str arrays, non-1-D columns or unequal lengths: the
    files must load without pickle.
    """
    out: dict[str, np.ndarray] = {}
    n: int | None = None
    for name, col in trajectory.items():
        if not isinstance(name, str) or not name or "," in name:
            raise ValueError(f"trajectory column name {name!r} must be a non-empty str, no ','")
        a = np.asarray(col)
        if a.ndim != 1:
            raise ValueError(f"trajectory column {name!r} must be 1-D, got shape {a.shape}")
        if a.dtype == np.bool_:
            pass
        elif np.issubdtype(a.dtype, np.number) and not np.issubdtype(a.dtype, np.complexfloating):
            a = a.astype(np.float64)
        else:
            raise ValueError(f"trajectory column {name!r} must be float or bool, got {a.dtype}")
        if n is None:
            n = len(a)
        elif len(a) != n:
            raise ValueError(f"trajectory column {name!r} has {len(a)} rows, expected {n}")
        out[name] = a
    return out


def write_trajectory_npz(path: str | Path, trajectory: Mapping[str, Any]) -> Path:
    """Write ``trajectory.npz`` atomically (no pickled objects)."""
    cols = check_trajectory(trajectory)
    buf = io.BytesIO()
    np.savez(buf, **cols)
    return atomic_write_bytes(path, buf.getvalue())


def read_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    """Read ``trajectory.npz`` (or a run directory containing one), never unpickling."""
    path = Path(path)
    if path.is_dir():
        path = path / TRAJECTORY_NPZ
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def write_trajectory_csv(path: str | Path, trajectory: Mapping[str, Any]) -> Path:
    """Write ``trajectory.csv`` atomically: header row, bools as 0/1, 10 significant
    digits, NaN as ``nan``."""
    cols = check_trajectory(trajectory)
    names = list(cols)
    lines = [",".join(names)]
    if names:
        # one %-format per row (bools as %d: 1 / 0; "%.10g" of NaN is "nan")
        row = ",".join("%d" if cols[k].dtype == np.bool_ else "%.10g" for k in names)
        lines += [row % r for r in zip(*(cols[k].tolist() for k in names), strict=True)]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def read_trajectory_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Read ``trajectory.csv`` back as float64 columns (bools come back as 0.0/1.0)."""
    text = Path(path).read_text("utf-8").splitlines()
    names = text[0].split(",") if text and text[0] else []
    rows = [line.split(",") for line in text[1:] if line]
    data = np.array(rows, dtype=np.float64).reshape(len(rows), len(names))
    return {k: data[:, j] for j, k in enumerate(names)}


# --------------------------------------------------------------------------- a run


def write_run(
    out_dir: str | Path,
    summary: Mapping[str, Any],
    trajectory: Mapping[str, Any],
    events: Iterable[Any],
    spec_text: Any = None,
) -> dict[str, Path]:
    """Write every result file of a run into ``out_dir`` (created if needed).

    ``spec_text``: the resolved scenario as TOML text, or a ``ScenarioSpec`` (converted
    with ``spec_to_toml``), or None to skip ``scenario.toml``. ``summary.json`` goes last
    so that its presence means the other files are complete. Returns {file kind: path}.
    Safe to call again (e.g. on interrupt): each file is replaced atomically.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    if spec_text is not None:
        if not isinstance(spec_text, str):
            from scenarios.spec import spec_to_toml

            spec_text = spec_to_toml(spec_text)
        paths["scenario"] = atomic_write_text(out / SCENARIO, spec_text)
    cols = check_trajectory(trajectory)
    paths["trajectory_npz"] = write_trajectory_npz(out / TRAJECTORY_NPZ, cols)
    paths["trajectory_csv"] = write_trajectory_csv(out / TRAJECTORY_CSV, cols)
    paths["events"] = write_events(out / EVENTS, events)
    paths["summary"] = write_summary(out / SUMMARY, summary)
    return paths
