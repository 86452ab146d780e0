"""The scenario-file schema of the controller's settings, derived from ``control.config``.

Every config field carries its unit and range in its metadata (``control.config.param``).
In a file a field in radians is written in degrees with a suffix (``steer_max`` ->
``steer_max_deg``, ``roll_rate_max`` -> ``roll_rate_max_deg_s``); every other field keeps its
name and SI unit. This module turns a config section into its file keys (``file_fields``),
builds the frozen "file view" dataclasses the scenario spec stores (``file_view``: the same
fields in file units, the defaults taken from the config, so each quantity has one
default), checks a value against a field's type and range (``check_value``), and turns file
values back into config keyword arguments (``to_config_kwargs``).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any, Literal

from control.config import ANGLE_UNITS, field_meta


@dataclass(frozen=True)
class FileField:
    """One config field as a scenario file sees it: ``key`` in the file, ``name`` in the
    config, ``scale`` = config value / file value, the type ``hint``, its ``unit`` (file
    unit), ``doc`` and the bounds in file units."""

    key: str
    name: str
    scale: float
    hint: Any
    unit: str
    doc: str
    default: Any
    bounds: dict[str, float]


def file_fields(cls: type) -> tuple[FileField, ...]:
    """The file fields of a config section (a frozen dataclass declared with ``param``)."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        meta = field_meta(f)
        unit = meta.get("unit", "")
        suffix, scale = ANGLE_UNITS.get(unit, ("", 1.0))
        file_unit = {"rad": "deg", "rad/s": "deg/s"}.get(unit, unit)
        bounds = {
            k: meta[k] / scale for k in ("gt", "ge", "le", "lt") if meta.get(k) is not None
        }
        default = f.default
        if scale != 1.0 and isinstance(default, float):
            default = default / scale
        elif scale != 1.0 and isinstance(default, tuple):
            default = tuple(v / scale for v in default)
        out.append(
            FileField(f.name + suffix, f.name, scale, hints[f.name], file_unit, meta.get("doc", ""), default, bounds)
        )
    return tuple(out)


def file_view(cls: type, name: str, extra: tuple[tuple[str, Any, Any], ...] = (), doc: str = "") -> type:
    """A frozen dataclass ``name`` with the file fields of ``cls`` (file units, the config's
    defaults) followed by ``extra`` (name, type, default) fields."""
    fields: list[tuple[str, Any, Any]] = [
        (ff.key, ff.hint, dataclasses.field(default=ff.default)) for ff in file_fields(cls)
    ]
    fields += [(n, t, dataclasses.field(default=d)) for n, t, d in extra]
    view = dataclasses.make_dataclass(name, fields, frozen=True)
    view.__doc__ = doc or f"``{cls.__module__}.{cls.__name__}`` in scenario-file units."
    view.__module__ = "scenarios.spec"
    return view


def check_value(ff: FileField, full: str, value: Any, fail: Any, check_float: Any) -> Any:
    """``value`` (file units) checked against the field's type and bounds; returns it in file
    units. ``fail(key, message)`` raises; ``check_float(key, v, **bounds)`` checks a number."""
    hint, bounds = ff.hint, ff.bounds
    origin = typing.get_origin(hint)
    if hint is bool:
        if not isinstance(value, bool):
            fail(full, "must be true or false, got " + show_value(value))
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(full, "must be an integer, got " + show_value(value))
        for k, op in (("ge", lambda a, b: a >= b), ("le", lambda a, b: a <= b), ("gt", lambda a, b: a > b), ("lt", lambda a, b: a < b)):
            if k in bounds and not op(value, bounds[k]):
                sign = {"ge": ">=", "le": "<=", "gt": ">", "lt": "<"}[k]
                fail(full, f"must be {sign} {bounds[k]:g}, got {value}")
        return value
    if hint is float:
        return check_float(full, value, **bounds)
    if origin is Literal:
        options = typing.get_args(hint)
        if not isinstance(value, str) or value not in options:
            fail(full, "must be one of " + ", ".join(f'"{o}"' for o in options) + ", got " + show_value(value))
        return value
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, list | tuple):
            fail(full, f"must be an array of {len(args)} numbers, got {show_value(value)}")
        if len(value) != len(args):
            fail(full, f"must have {len(args)} elements, got {len(value)}")
        return tuple(check_float(f"{full}[{i}]", v, **bounds) for i, v in enumerate(value))
    fail(full, f"has a type ({hint}) that scenario files cannot set")


def to_config_kwargs(fields: tuple[FileField, ...], values: dict[str, Any]) -> dict[str, Any]:
    """Config keyword arguments (SI, radians) from file values keyed by file key."""
    by_key = {ff.key: ff for ff in fields}
    out: dict[str, Any] = {}
    for key, v in values.items():
        ff = by_key[key]
        if ff.scale != 1.0 and isinstance(v, float | int) and not isinstance(v, bool):
            v = float(v) * ff.scale
        elif ff.scale != 1.0 and isinstance(v, tuple):
            v = tuple(float(e) * ff.scale for e in v)
        out[ff.name] = v
    return out


def show_value(v: Any) -> str:
    """A value as an error message names it ("true (a boolean)", "a table", ...)."""
    if isinstance(v, bool):
        return f"{str(v).lower()} (a boolean)"
    if isinstance(v, str):
        return f'"{v}" (a string)'
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "an array"
    return repr(v)
