"""The command line shared by the tools that read a sweep's folder (``scenarios.breakdown``,
``scenarios.roll_tracking``, ``scenarios.plan_gap``): one folder argument, ``--json``,
one-line errors, and their markdown tables."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from scenarios.spec import ScenarioError


def folder_tool_main(
    name: str,
    doc: str,
    argv: list[str] | None,
    rows_of: Callable[[Path], list[dict[str, Any]]],
    print_rows: Callable[[list[dict[str, Any]]], None],
) -> int:
    """Parse ``SWEEP_DIR [--json]``, compute ``rows_of(folder)``, print them with
    ``print_rows`` (and as one JSON list on the last line with ``--json``). Exit 2 with one
    line naming the folder when it is missing, unreadable or holds no rows."""
    ap = argparse.ArgumentParser(prog=f"python -m scenarios.{name}", description=doc.split("\n")[0])
    ap.add_argument("sweep_dir", type=Path)
    ap.add_argument("--json", action="store_true", help="last line: the rows as one JSON list")
    args = ap.parse_args(argv)
    if not args.sweep_dir.is_dir():
        print(f"{name}: error: {args.sweep_dir}: no such folder", file=sys.stderr)
        return 2
    try:
        rows = rows_of(args.sweep_dir)
    except (OSError, ValueError, KeyError, ScenarioError) as exc:
        print(f"{name}: error: {args.sweep_dir}: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    if not rows:
        print(f"{name}: error: {args.sweep_dir}: no runs to read", file=sys.stderr)
        return 2
    print_rows(rows)
    if args.json:
        print(json.dumps(rows))
    return 0


def print_table(header: Sequence[str], rows: Sequence[Sequence[str]], text_columns: int = 1) -> None:
    """A markdown table: ``header``, then ``rows`` of cells already formatted; the first
    ``text_columns`` columns left-aligned, the numbers after them right-aligned."""
    print("| " + " | ".join(header) + " |")
    print("|" + "|".join("---" if i < text_columns else "---:" for i in range(len(header))) + "|")
    for r in rows:
        print("| " + " | ".join(r) + " |")


def fmt(v: float | None, spec: str = ".2f") -> str:
    """``v`` formatted by ``spec``, "-" for None."""
    return "-" if v is None else format(v, spec)
